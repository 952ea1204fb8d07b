"""The neural ODE model x_dot = NN(x, u) (DESIGN.md §6, the paper's §2.2): torch for training, numpy for control.

Two structures, chosen by name:

- ``blackbox`` (the paper's): the MLP gives all 12 state derivatives;
- ``graybox``: the kinematics are known (p_dot = v, eta_dot = W(eta) omega)
  and the MLP gives the 6 accelerations (v_dot, omega_dot).

The MLP has the paper's hidden sizes [24, 32, 64, 128, 128, 128, 64, 32, 24]
and tanh activations (smooth, so its Jacobians are too). Its features are
the attitude, velocity, rates and the four inputs, normalised: the dynamics
above the ground do not depend on position, so position is not a feature
(∂f/∂p = 0 exactly, as for the true model). Outputs are de-normalised with
the statistics of the training derivatives.

:class:`NeuralModel` is the one float64 evaluator of a trained network,
batched (no Python loop over outputs): values (:meth:`NeuralModel.f`),
analytic Jacobians by reverse mode (:meth:`NeuralModel.f_and_jacobians`,
what the NNMPC linearises every tick), forward tangents and the exact
Hessian of a weighted sum of outputs (:meth:`NeuralModel.f_and_tangents`,
:meth:`NeuralModel.weighted_hessian`, what the nonlinear MPC's IPOPT
callbacks use), and the layers on other array types
(:meth:`NeuralModel.network`, which writes the network into a CasADi
graph). The known kinematics are :mod:`quad_common.kinematics`. No rclpy
here; torch is imported only by the training side (:func:`build_network`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from quad_common import N_INPUT, N_STATE, euler_rates, euler_rates_factored, euler_rates_hessian, euler_rates_jacobian
from quad_common.errors import ConfigError

__all__ = [
    "FEATURE_STATES",
    "PAPER_HIDDEN",
    "STRUCTURES",
    "InputBatch",
    "ModelConfig",
    "NeuralModel",
    "Normalisation",
    "TangentPass",
    "build_network",
    "rk4_held",
    "rollout",
]

FloatArray = NDArray[np.float64]
ArrayLikeF = Any

PAPER_HIDDEN: tuple[int, ...] = (24, 32, 64, 128, 128, 128, 64, 32, 24)
FEATURE_STATES: tuple[int, ...] = tuple(range(3, 12))  # phi theta psi vx vy vz p q r
STRUCTURES: dict[str, str] = {
    "blackbox": "the MLP gives all 12 state derivatives (the paper's)",
    "graybox": "known kinematics p_dot = v, eta_dot = W(eta) omega; the MLP gives v_dot and omega_dot",
}
ACTIVATIONS = ("tanh",)
_NZ = N_STATE + N_INPUT  # zeta = (x, u), the arguments of f
_FEATURES_IN_ZETA = np.array([*FEATURE_STATES, *range(N_STATE, _NZ)])  # the 13 features' places in zeta
_KINEMATIC_STATES = np.array([3, 4, 5, 9, 10, 11])  # (eta, omega) in the state


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the network; validated on construction."""

    structure: str = "graybox"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    activation: str = "tanh"

    def __post_init__(self) -> None:
        if self.structure not in STRUCTURES:
            raise ConfigError(f"model structure {self.structure!r}: unknown; known: {', '.join(STRUCTURES)}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"model activation {self.activation!r}: unknown; known: {', '.join(ACTIVATIONS)}")
        if not self.hidden or not all(isinstance(h, int) and h > 0 for h in self.hidden):
            raise ConfigError(f"model hidden sizes {self.hidden!r}: need one or more positive integers")

    @property
    def n_features(self) -> int:
        return len(FEATURE_STATES) + N_INPUT

    @property
    def n_outputs(self) -> int:
        return N_STATE if self.structure == "blackbox" else 6

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.n_features, *self.hidden, self.n_outputs)

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "hidden": list(self.hidden), "features": [int(i) for i in FEATURE_STATES]}


@dataclass(frozen=True)
class Normalisation:
    """z = (feature - in_mean) / in_std; output = out_mean + out_std * mlp(z)."""

    in_mean: tuple[float, ...]
    in_std: tuple[float, ...]
    out_mean: tuple[float, ...]
    out_std: tuple[float, ...]

    def check(self, config: ModelConfig) -> None:
        for name, values, n in (
            ("in_mean", self.in_mean, config.n_features),
            ("in_std", self.in_std, config.n_features),
            ("out_mean", self.out_mean, config.n_outputs),
            ("out_std", self.out_std, config.n_outputs),
        ):
            if len(values) != n:
                raise ConfigError(f"normalisation {name}: {len(values)} values, the {config.structure} model needs {n}")
            if not all(math.isfinite(v) for v in values):
                raise ConfigError(f"normalisation {name}: non-finite value")
        if not all(v > 0 for v in (*self.in_std, *self.out_std)):
            raise ConfigError("normalisation: every std must be > 0")

    FIELDS = ("in_mean", "in_std", "out_mean", "out_std")

    @staticmethod
    def of_network(net: Any) -> Normalisation:
        """The normalisation stored as buffers in a module made by :func:`build_network`."""
        return Normalisation(*(tuple(float(v) for v in getattr(net, k).double().numpy()) for k in Normalisation.FIELDS))

    @staticmethod
    def fit(
        features: FloatArray, targets: FloatArray, floor: float = 1e-3, feature_floor: float = 0.05
    ) -> Normalisation:
        """From training features (n, n_features) and derivative targets (n, n_outputs).

        A feature that barely varies in the data gets a std of at least
        ``feature_floor``, so the network cannot blow up along a direction it never saw.
        """
        return Normalisation(
            tuple(float(v) for v in features.mean(0)),
            tuple(float(max(v, feature_floor)) for v in features.std(0)),
            tuple(float(v) for v in targets.mean(0)),
            tuple(float(max(v, floor)) for v in targets.std(0)),
        )


def rk4_held(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, substeps: int) -> Any:
    """``substeps`` classical RK4 steps of length ``h`` of x_dot = f(x, u) with u held.

    Only arithmetic on ``x``: numpy, torch and CasADi symbols alike.
    """
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


class InputBatch(Protocol):
    """Inputs (B, K, 4) as :func:`rollout` reads them: a numpy array or a torch tensor."""

    @property
    def shape(self) -> Sequence[int]: ...
    def __getitem__(self, key: tuple[slice, int], /) -> Any: ...


_Stacked = TypeVar("_Stacked")


def rollout(
    f: Callable[[Any, Any], Any],
    x0: Any,
    inputs: InputBatch,
    dt: float,
    substeps: int,
    stack: Callable[[list[Any]], _Stacked],
) -> _Stacked:
    """Integrate x_dot = f(x, u) from ``x0`` (B, 12) under inputs (B, K, 4) held per tick: RK4, ``substeps`` per tick.

    Works for numpy and torch alike; returns (B, K + 1, 12) including x0.
    """
    h = dt / substeps
    x = x0
    out = [x0]
    for k in range(inputs.shape[1]):
        x = rk4_held(f, x, inputs[:, k], h, substeps)
        out.append(x)
    return stack(out)


def build_network(config: ModelConfig, norm: Normalisation) -> Any:
    """The torch module of ``config`` (float32), with the normalisation as buffers."""
    import torch

    norm.check(config)

    class NeuralODE(torch.nn.Module):
        """x_dot = f(x, u); forward takes (..., 12) and (..., 4)."""

        in_mean: torch.Tensor  # the normalisation, registered as buffers below
        in_std: torch.Tensor
        out_mean: torch.Tensor
        out_std: torch.Tensor

        def __init__(self) -> None:
            super().__init__()
            sizes = config.layer_sizes
            layers: list[torch.nn.Module] = []
            for i in range(len(sizes) - 1):
                layers.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
                if i < len(sizes) - 2:
                    layers.append(torch.nn.Tanh())
            self.mlp = torch.nn.Sequential(*layers)
            for name in Normalisation.FIELDS:
                self.register_buffer(name, torch.tensor(getattr(norm, name), dtype=torch.float32))
            self.config = config

        def forward(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            feat = torch.cat([x[..., FEATURE_STATES[0] :], u], -1)
            hidden: torch.Tensor = self.mlp((feat - self.in_mean) / self.in_std)  # Module.__call__ is untyped
            y = self.out_mean + self.out_std * hidden
            if config.structure == "blackbox":
                return y
            return torch.cat([x[..., 6:9], euler_rates(torch, x[..., 3:6], x[..., 9:12]), y], -1)

    return NeuralODE()


class NeuralModel:
    """A trained neural ODE in float64 numpy: ``f``, analytic ``jacobians``, tangents and Hessians, ``predict``.

    Built from the layer weights ``[(W, b), ...]`` (W of shape (out, in)).
    Satisfies the controllers' dynamics-model interface (``f``, ``jacobians``).
    Everything a controller needs of the network is a public method here, so
    no caller reads the normalisation arrays or re-implements the layers.
    """

    def __init__(
        self,
        config: ModelConfig,
        norm: Normalisation,
        layers: Sequence[tuple[FloatArray, FloatArray]],
        model_id: str = "",
    ) -> None:
        norm.check(config)
        sizes = config.layer_sizes
        if len(layers) != len(sizes) - 1:
            raise ConfigError(f"{len(layers)} layers given, the architecture has {len(sizes) - 1}")
        self.weights: list[FloatArray] = []
        self.biases: list[FloatArray] = []
        for i, (w, b) in enumerate(layers):
            w, b = np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
                raise ConfigError(
                    f"layer {i}: weight {w.shape} / bias {b.shape}, expected {(sizes[i + 1], sizes[i])} / {(sizes[i + 1],)}"
                )
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ConfigError(f"layer {i}: non-finite weights")
            self.weights.append(w)
            self.biases.append(b)
        self.config = config
        self.norm = norm
        self.model_id = model_id
        self.name = f"neural-{config.structure}"
        self._in_mean = np.array(norm.in_mean)
        self._in_scale = 1.0 / np.array(norm.in_std)
        self._out_mean = np.array(norm.out_mean)
        self._out_std = np.array(norm.out_std)
        self._feat_idx = np.array(FEATURE_STATES)
        self._network_rows = slice(0, N_STATE) if config.structure == "blackbox" else slice(6, N_STATE)
        # The Jacobian pass's constants, contiguous: each hidden layer's W^T (forward), W (backward; the
        # first scaled by 1 / in_std, the normalisation's derivative), and d y / d h_last = out_std W_out.
        self._w_rows = [np.ascontiguousarray(w.T) for w in self.weights]
        self._w_back = [np.ascontiguousarray(w) for w in self.weights[:-1]]
        self._w_back[0] = self._w_back[0] * self._in_scale
        self._dy_dh = np.ascontiguousarray(self._out_std[:, None] * self.weights[-1])
        # the reverse pass of f_and_jacobians in float32: 2.7x faster at the cascade's 51 points (0.43 against
        # 1.17 ms on the project's machine), the Jacobians' relative error about 1e-6 (f stays float64)
        self._w_back32 = [w.astype(np.float32) for w in self._w_back]
        self._dy_dh32 = self._dy_dh.astype(np.float32)

    @classmethod
    def from_network(cls, net: Any, model_id: str = "") -> NeuralModel:
        """From a torch module made by :func:`build_network`."""
        linears = [m for m in net.mlp if hasattr(m, "weight")]
        layers = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
        return cls(net.config, Normalisation.of_network(net), layers, model_id)

    def _features(self, x: FloatArray, u: FloatArray) -> FloatArray:
        return np.asarray(self.normalise(np.concatenate([x[..., self._feat_idx], u], -1)), dtype=np.float64)

    def network(
        self,
        z: Any,
        tanh: Callable[[Any], Any] = np.tanh,
        affine: Callable[[Any, FloatArray, FloatArray], Any] | None = None,
    ) -> Any:
        """The MLP on normalised features ``z``, de-normalised: the plain forward pass.

        ``affine(h, W, b)`` is one layer's pre-activation; the default,
        ``h @ W.T + b``, takes rows (..., width) of numpy arrays. Only
        ``affine``, ``tanh`` and arithmetic with numpy constants are used, so
        CasADi columns work too, given ``casadi.tanh`` and ``W @ h + b``
        (see ``controllers.nmpc.symbolic``). ``z`` is
        ``(features - in_mean) / in_std`` (:meth:`normalise`). The derivative
        passes (:meth:`f_and_jacobians`, :meth:`f_and_tangents`) run the same
        layers keeping their activations, with the same operations.
        """
        layer = _affine_rows if affine is None else affine
        h = z
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            h = tanh(layer(h, w, b))
        return self._out_mean + self._out_std * layer(h, self.weights[-1], self.biases[-1])

    def normalise(self, features: Any) -> Any:
        """z = (features - in_mean) / in_std (as a product with 1 / in_std), features (..., 13) or a CasADi column (13, 1)."""
        return (features - self._in_mean) * self._in_scale

    def f(self, x: ArrayLikeF, u: ArrayLikeF) -> FloatArray:
        """x_dot for a state (12,) and input (4,), or batches (..., 12), (..., 4)."""
        x = np.asarray(x, dtype=np.float64)
        u = np.broadcast_to(
            np.asarray(u, dtype=np.float64), (*x.shape[:-1], N_INPUT)
        )  # one input for a batch of states
        y = np.asarray(self.network(self._features(x, u)), dtype=np.float64)
        if self.config.structure == "blackbox":
            return y
        return np.concatenate([x[..., 6:9], euler_rates(np, x[..., 3:6], x[..., 9:12]), y], -1)

    def jacobians(self, x: ArrayLikeF, u: ArrayLikeF) -> tuple[FloatArray, FloatArray]:
        """A = ∂f/∂x (..., 12, 12) and B = ∂f/∂u (..., 12, 4), analytic through the layers (float64)."""
        _, a, b = self._f_and_jacobians(x, u, single=False)
        return a, b

    def f_and_jacobians(self, x: ArrayLikeF, u: ArrayLikeF) -> tuple[FloatArray, FloatArray, FloatArray]:
        """f, A and B in one pass, the linearisation the MPC runs every tick: the forward activations are shared,
        f is float64 and the reverse pass float32 (the Jacobians within about 1e-6 of :meth:`jacobians`'s)."""
        return self._f_and_jacobians(x, u, single=True)

    def _f_and_jacobians(
        self, x: ArrayLikeF, u: ArrayLikeF, *, single: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        x = np.asarray(x, dtype=np.float64)
        u = np.broadcast_to(np.asarray(u, dtype=np.float64), (*x.shape[:-1], N_INPUT))
        batch = x.shape[:-1]
        xs, us = x.reshape(-1, N_STATE), u.reshape(-1, N_INPUT)
        h = self._features(xs, us)
        # Forward pass keeping each hidden layer's tanh derivative, then the Jacobian of the outputs
        # by the chain rule from the output back (reverse mode: the network has fewer outputs than
        # features), one matrix product over the whole batch per layer.
        n = xs.shape[0]
        slopes = []
        for w_t, b in zip(self._w_rows[:-1], self.biases[:-1]):
            h = h @ w_t
            h += b
            np.tanh(h, out=h)
            slope = h * h
            np.subtract(1.0, slope, out=slope)
            slopes.append(slope)
        y = h @ self._w_rows[-1]
        y += self.biases[-1]
        y *= self._out_std
        y += self._out_mean
        n_out = self._dy_dh.shape[0]
        if single:
            slopes = [s.astype(np.float32) for s in slopes]
        w_back, dy_dh = (self._w_back32, self._dy_dh32) if single else (self._w_back, self._dy_dh)
        jac = dy_dh[None, :, :] * slopes[-1][:, None, :]  # d y / d s_last, (n, n_out, width)
        for l in range(len(slopes) - 1, -1, -1):
            jac = jac.reshape(n * n_out, -1) @ w_back[l]  # d y / d h_{l-1} (the features for l = 0)
            if l > 0:
                jac = jac.reshape(n, n_out, -1)
                jac *= slopes[l - 1][:, None, :]
        jac = jac.reshape(n, n_out, -1)  # (n, n_out, n_features)
        nf = len(FEATURE_STATES)
        a = np.zeros((n, N_STATE, N_STATE))
        bmat = np.zeros((n, N_STATE, N_INPUT))
        rows = slice(0, N_STATE) if self.config.structure == "blackbox" else slice(6, N_STATE)
        a[:, rows, FEATURE_STATES[0] :] = jac[:, :, :nf]
        bmat[:, rows, :] = jac[:, :, nf:]
        if self.config.structure == "blackbox":
            fx = y
        else:
            eta, omega = xs[:, 3:6], xs[:, 9:12]
            fx = np.concatenate([xs[:, 6:9], euler_rates(np, eta, omega), y], -1)
            a[:, 0:3, 6:9] = np.eye(3)
            a[:, 3:6, 3:6], a[:, 3:6, 9:12] = euler_rates_jacobian(eta, omega)
        return fx.reshape(*batch, N_STATE), a.reshape(*batch, N_STATE, N_STATE), bmat.reshape(*batch, N_STATE, N_INPUT)

    def f_and_tangents(self, zeta: FloatArray) -> tuple[FloatArray, FloatArray, TangentPass]:
        """f (n, 12), d f / d zeta (n, 12, 16) at zeta = (x, u) (n, 16), and what :meth:`weighted_hessian` needs.

        Forward mode: the tangents G_l = d s_l / d features (width, n, 13) of
        each layer's pre-activation s_l go through the layers with the values
        (13 directions: position is not a feature), scattered into zeta's 16
        at the end. The network's values are those of :meth:`f`; the gray
        box's kinematics are in the factored form its Hessian is written in
        (``quad_common.euler_rates_factored``, equal to rounding).
        """
        n, nf = zeta.shape[0], _FEATURES_IN_ZETA.size
        s = self.normalise(zeta[:, _FEATURES_IN_ZETA]) @ self.weights[0].T + self.biases[0]
        g0 = self.weights[0] * self._in_scale  # d s_0 / d features, (width_0, 13)
        g = np.broadcast_to(g0[:, None, :], (g0.shape[0], n, nf))
        layers: list[tuple[FloatArray, FloatArray]] = []
        for w, b in zip(self.weights[1:], self.biases[1:]):
            h = np.tanh(s)
            layers.append((h, g))
            jac = (1.0 - h * h).T[:, :, None] * g  # d h_l / d features, (width, n, 13)
            s = h @ w.T + b
            # One BLAS product for all points and directions: (out, in) @ (in, n * 13).
            g = (w @ jac.reshape(jac.shape[0], -1)).reshape(w.shape[0], n, nf)
        rows = self._network_rows
        fx = np.zeros((n, N_STATE))
        df = np.zeros((n, N_STATE, _NZ))
        fx[:, rows] = self._out_mean + self._out_std * s
        df[:, rows, _FEATURES_IN_ZETA] = self._out_std[None, :, None] * g.transpose(1, 0, 2)
        if self.config.structure != "blackbox":
            eta, omega = zeta[:, 3:6], zeta[:, 9:12]
            fx[:, 0:3] = zeta[:, 6:9]
            df[:, 0:3, 6:9] = np.eye(3)
            fx[:, 3:6], df[:, 3:6, 3:6], df[:, 3:6, 9:12] = euler_rates_factored(eta, omega)
        return fx, df, TangentPass(zeta, layers)

    def weighted_hessian(self, tangents: TangentPass, alpha: FloatArray) -> FloatArray:
        """d2(alpha^T f) / d zeta^2 (n, 16, 16) at the points of ``tangents`` (from :meth:`f_and_tangents`), alpha (n, 12).

        Second-order adjoints: with hbar_l the adjoint of h_l = tanh(s_l),
        ``d2(beta^T y) / dz^2 = sum_l sum_j hbar_{l,j} tanh''(s_{l,j}) g g^T``
        (g = G_{l,j}, tanh'' = -2 tanh (1 - tanh^2)), plus the kinematics'
        own Hessian (:func:`quad_common.euler_rates_hessian`) for the gray box.
        """
        zeta, layers = tangents.zeta, tangents.layers
        n, nf = zeta.shape[0], _FEATURES_IN_ZETA.size
        beta = alpha[:, self._network_rows] * self._out_std  # adjoint of s_L, (n, n_out)
        adj_h = beta @ self.weights[-1]  # adjoint of h_{L-1}, (n, w)
        hess_feat = np.zeros((n, nf, nf))
        for l in range(len(layers) - 1, -1, -1):
            h, g = layers[l]
            d1 = 1.0 - h * h
            coef = adj_h * (-2.0 * h * d1)  # hbar * tanh''(s), (n, w)
            gt = g.transpose(1, 0, 2)  # (n, w, 13)
            hess_feat += np.matmul(gt.transpose(0, 2, 1), coef[:, :, None] * gt)
            if l > 0:
                adj_h = (adj_h * d1) @ self.weights[l]
        hess = np.zeros((n, _NZ, _NZ))
        hess[:, _FEATURES_IN_ZETA[:, None], _FEATURES_IN_ZETA[None, :]] = hess_feat
        if self.config.structure != "blackbox":
            kin = euler_rates_hessian(zeta[:, 3:6], zeta[:, 9:12], alpha[:, 3:6])
            hess[:, _KINEMATIC_STATES[:, None], _KINEMATIC_STATES[None, :]] += kin
        return hess

    def predict(self, x0: ArrayLikeF, inputs: ArrayLikeF, dt: float, substeps: int = 1) -> FloatArray:
        """Open-loop states (B, K + 1, 12) from x0 (B, 12) under inputs (B, K, 4) held per tick."""
        return rollout(
            self.f,
            np.asarray(x0, dtype=float),
            np.asarray(inputs, dtype=float),
            dt,
            substeps,
            lambda xs: np.stack(xs, 1),
        )

    def parameter_count(self) -> int:
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases)))


@dataclass(frozen=True)
class TangentPass:
    """The forward data of :meth:`NeuralModel.f_and_tangents` that its second derivative reuses.

    Attributes:
        zeta: the points (x, u), (n, 16).
        layers: per hidden layer, h_l = tanh(s_l) (n, width) and its pre-activation's tangent G_l (width, n, 13).
    """

    zeta: FloatArray
    layers: list[tuple[FloatArray, FloatArray]]


def _affine_rows(h: Any, w: FloatArray, b: FloatArray) -> Any:
    """One layer's pre-activation on rows (..., in): h W^T + b."""
    return h @ w.T + b
