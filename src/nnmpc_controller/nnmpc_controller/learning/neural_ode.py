"""The neural ODE model x_dot = NN(x, u) (DESIGN.md §6, the paper's §2.2): torch for training, numpy for control.

Three structures, chosen by name:

- ``blackbox`` (the paper's): the MLP gives all 12 state derivatives;
- ``graybox``: the kinematics are known (p_dot = v, eta_dot = W(eta) omega)
  and the MLP gives the 6 accelerations (v_dot, omega_dot);
- ``residual``: the rigid body is known too (its mass, inertia, gravity and
  mixer, :class:`RigidBody`, from the vehicle file), so the thrust points
  along the body's z axis exactly:
  v_dot = R(eta) (e3 T(u) / m + a) - g e3,
  omega_dot = I^-1 (tau(u) - omega x I omega) + alpha,
  and the MLP gives the residual (a, alpha) in the body frame from the
  body-frame velocity R^T v, the rates and the inputs (10 features): what
  rotor drag, induced inflow and parasitic drag depend on in still air.
  Its derivatives with respect to the attitude are then the rotation's,
  exactly, where the graybox network has to learn them.

The MLP has the paper's hidden sizes [24, 32, 64, 128, 128, 128, 64, 32, 24]
and tanh activations (smooth, so its Jacobians are too). Its features are
(graybox, blackbox) the attitude, velocity, rates and the four inputs, normalised: the dynamics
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
from quad_common.kinematics import rotation, rotation_derivatives, skew
from quad_common.params import QuadParams

__all__ = [
    "FEATURE_STATES",
    "PAPER_HIDDEN",
    "RESIDUAL_FEATURES",
    "STRUCTURES",
    "InputBatch",
    "ModelConfig",
    "NeuralModel",
    "Normalisation",
    "RigidBody",
    "TangentPass",
    "build_network",
    "network_pairs",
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
    "residual": (
        "known kinematics and rigid body (thrust along the body z axis, the vehicle's mass, inertia and mixer); "
        "the MLP gives the body-frame residual accelerations from the body-frame velocity, rates and inputs"
    ),
}
# the residual structure's features: the body-frame velocity R(eta)^T v, the rates and the inputs
RESIDUAL_FEATURES: tuple[str, ...] = ("vx_body", "vy_body", "vz_body", "p", "q", "r", "u1", "u2", "u3", "u4")
ACTIVATIONS = ("tanh",)
_NZ = N_STATE + N_INPUT  # zeta = (x, u), the arguments of f
_FEATURES_IN_ZETA = np.array([*FEATURE_STATES, *range(N_STATE, _NZ)])  # the 13 features' places in zeta
_KINEMATIC_STATES = np.array([3, 4, 5, 9, 10, 11])  # (eta, omega) in the state


@dataclass(frozen=True)
class RigidBody:
    """What the ``residual`` structure knows of its vehicle: mass [kg], gravity [m/s^2], the inertia (3 x 3,
    row by row) [kg m^2] and the mixer (4 x 4, row by row: u -> [T, tau_x, tau_y, tau_z]); validated."""

    mass: float
    gravity: float
    inertia: tuple[float, ...]
    mixer: tuple[float, ...]

    def __post_init__(self) -> None:
        values = (self.mass, self.gravity, *self.inertia, *self.mixer)
        if len(self.inertia) != 9 or len(self.mixer) != 16 or not all(math.isfinite(float(v)) for v in values):
            raise ConfigError("rigid body: need a finite mass, gravity, 9 inertia and 16 mixer entries")
        if not (self.mass > 0 and self.gravity > 0):
            raise ConfigError(f"rigid body: mass {self.mass} and gravity {self.gravity} must be > 0")
        inertia = self.inertia_matrix
        if not np.allclose(inertia, inertia.T) or np.linalg.eigvalsh(inertia).min() <= 0:
            raise ConfigError("rigid body: the inertia must be symmetric positive definite")
        if np.linalg.matrix_rank(self.mixer_matrix) < 4:
            raise ConfigError("rigid body: the mixer must have rank 4 (thrust and three moments)")

    @staticmethod
    def of_params(params: QuadParams) -> RigidBody:
        """The rigid body of a vehicle's constants (aerodynamic terms aside)."""
        return RigidBody(
            float(params.m),
            float(params.g),
            tuple(float(v) for v in params.inertia_matrix().ravel()),
            tuple(float(v) for v in params.mixer_array().ravel()),
        )

    @staticmethod
    def from_json(entry: Any) -> RigidBody:
        if not isinstance(entry, dict):
            raise ConfigError(f"rigid body {entry!r}: must be an object with mass, gravity, inertia and mixer")
        return RigidBody(
            float(entry["mass"]),
            float(entry["gravity"]),
            tuple(float(v) for v in entry["inertia"]),
            tuple(float(v) for v in entry["mixer"]),
        )

    @property
    def inertia_matrix(self) -> FloatArray:
        return np.array(self.inertia, dtype=np.float64).reshape(3, 3)

    @property
    def mixer_matrix(self) -> FloatArray:
        return np.array(self.mixer, dtype=np.float64).reshape(4, 4)


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the network; validated on construction. ``rigid_body`` is given for the ``residual``
    structure, and only for it."""

    structure: str = "graybox"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    activation: str = "tanh"
    rigid_body: RigidBody | None = None

    def __post_init__(self) -> None:
        self.check(self.structure, self.hidden, self.activation)
        if (self.structure == "residual") != (self.rigid_body is not None):
            raise ConfigError(
                f"model structure {self.structure!r}: "
                + ("needs the vehicle's rigid body" if self.rigid_body is None else "takes no rigid body")
            )

    @staticmethod
    def check(structure: str, hidden: tuple[int, ...], activation: str = "tanh") -> None:
        """Refuse an unknown structure or activation, or hidden sizes that are not positive integers."""
        if structure not in STRUCTURES:
            raise ConfigError(f"model structure {structure!r}: unknown; known: {', '.join(STRUCTURES)}")
        if activation not in ACTIVATIONS:
            raise ConfigError(f"model activation {activation!r}: unknown; known: {', '.join(ACTIVATIONS)}")
        if not hidden or not all(isinstance(h, int) and h > 0 for h in hidden):
            raise ConfigError(f"model hidden sizes {hidden!r}: need one or more positive integers")

    @property
    def n_features(self) -> int:
        return len(RESIDUAL_FEATURES) if self.structure == "residual" else len(FEATURE_STATES) + N_INPUT

    @property
    def feature_record(self) -> list[Any]:
        """What model.json says the features are: state indices (then the inputs), or the residual's names."""
        return list(RESIDUAL_FEATURES) if self.structure == "residual" else [int(i) for i in FEATURE_STATES]

    @property
    def n_outputs(self) -> int:
        return N_STATE if self.structure == "blackbox" else 6

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.n_features, *self.hidden, self.n_outputs)

    def to_json(self) -> dict[str, Any]:
        record = {**asdict(self), "hidden": list(self.hidden), "features": self.feature_record}
        if self.rigid_body is None:
            del record["rigid_body"]  # model.json of the other structures as before
        else:
            record["rigid_body"] = {**asdict(self.rigid_body)}
            record["rigid_body"]["inertia"] = list(self.rigid_body.inertia)
            record["rigid_body"]["mixer"] = list(self.rigid_body.mixer)
        return record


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


def network_pairs(
    config: ModelConfig, x: FloatArray, u: FloatArray, x_dot: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The network's features (n, n_features) and the outputs it must give (n, n_outputs) for states x (n, 12),
    inputs u (n, 4) and their derivatives x_dot (n, 12): what the normalisation is fitted on. For the residual
    structure the outputs are the body-frame residual accelerations R^T (v_dot + g e3) - e3 T / m and
    omega_dot - I^-1 (tau - omega x I omega)."""
    if config.rigid_body is None:
        features = np.concatenate([x[:, list(FEATURE_STATES)], u], 1)
        return features, x_dot if config.structure == "blackbox" else x_dot[:, 6:12]
    rigid = config.rigid_body
    r = rotation(np, x[:, 3:6])
    w = x[:, 9:12]
    v_body = np.einsum("nji,nj->ni", r, x[:, 6:9])
    wrench = u @ rigid.mixer_matrix.T
    a_body = np.einsum("nji,nj->ni", r, x_dot[:, 6:9] + np.array([0.0, 0.0, rigid.gravity]))
    a_body[:, 2] -= wrench[:, 0] / rigid.mass
    inertia = rigid.inertia_matrix
    nominal = (wrench[:, 1:4] - np.cross(w, w @ inertia.T)) @ np.linalg.inv(inertia).T
    return np.concatenate([v_body, w, u], 1), np.concatenate([a_body, x_dot[:, 9:12] - nominal], 1)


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
            rigid = config.rigid_body
            if rigid is not None:  # constants, not parameters nor state: model.json records them
                self._mixer_t = torch.tensor(rigid.mixer_matrix.T, dtype=torch.float32)
                self._inertia_t = torch.tensor(rigid.inertia_matrix.T, dtype=torch.float32)
                self._inertia_inv_t = torch.tensor(np.linalg.inv(rigid.inertia_matrix).T, dtype=torch.float32)

        def _residual(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            rigid = config.rigid_body
            assert rigid is not None
            eta, v, w = x[..., 3:6], x[..., 6:9], x[..., 9:12]
            r = rotation(torch, eta)
            v_body = (r.transpose(-1, -2) @ v.unsqueeze(-1)).squeeze(-1)
            feat = torch.cat([v_body, w, u], -1)
            y = self.out_mean + self.out_std * self.mlp((feat - self.in_mean) / self.in_std)
            wrench = u @ self._mixer_t
            a_body = torch.cat([y[..., 0:2], y[..., 2:3] + wrench[..., 0:1] / rigid.mass], -1)
            a_world = (r @ a_body.unsqueeze(-1)).squeeze(-1)
            v_dot = torch.cat([a_world[..., 0:2], a_world[..., 2:3] - rigid.gravity], -1)
            gyro = torch.linalg.cross(w, w @ self._inertia_t)
            w_dot = (wrench[..., 1:4] - gyro) @ self._inertia_inv_t + y[..., 3:6]
            return torch.cat([v, euler_rates(torch, eta, w), v_dot, w_dot], -1)

        def forward(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            if config.rigid_body is not None:
                return self._residual(x, u)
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
        rigid = config.rigid_body
        if rigid is not None:  # the residual structure's rigid body
            self._mixer_t = rigid.mixer_matrix.T.copy()
            self._inertia_t = rigid.inertia_matrix.T.copy()
            self._inertia_inv = np.linalg.inv(rigid.inertia_matrix)
            # the inputs' own rows of B, the same at every point: thrust / m along the body z axis (before R),
            # and I^-1 tau(u)
            self._thrust_rows = np.zeros((3, N_INPUT))
            self._thrust_rows[2] = self._mixer_t[:, 0] / rigid.mass
            self._torque_rows = self._inertia_inv @ self._mixer_t[:, 1:4].T

    @classmethod
    def from_network(cls, net: Any, model_id: str = "") -> NeuralModel:
        """From a torch module made by :func:`build_network`."""
        linears = [m for m in net.mlp if hasattr(m, "weight")]
        layers = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
        return cls(net.config, Normalisation.of_network(net), layers, model_id)

    def _features(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """The normalised features of (x, u), and R(eta) for the residual structure (else None)."""
        if self.config.rigid_body is None:
            return np.asarray(self.normalise(np.concatenate([x[..., self._feat_idx], u], -1)), dtype=np.float64), None
        r = rotation(np, x[..., 3:6])
        v_body = np.einsum("...ji,...j->...i", r, x[..., 6:9])
        return np.asarray(self.normalise(np.concatenate([v_body, x[..., 9:12], u], -1)), dtype=np.float64), r

    def _residual_rhs(self, x: FloatArray, u: FloatArray, r: FloatArray, y: FloatArray) -> FloatArray:
        """x_dot of the residual structure from R(eta) and the network's output y (..., 6)."""
        rigid = self.config.rigid_body
        assert rigid is not None
        w = x[..., 9:12]
        wrench = u @ self._mixer_t
        a_body = y[..., 0:3].copy()
        a_body[..., 2] += wrench[..., 0] / rigid.mass
        v_dot = np.einsum("...ij,...j->...i", r, a_body)
        v_dot[..., 2] -= rigid.gravity
        w_dot = (wrench[..., 1:4] - np.cross(w, w @ self._inertia_t)) @ self._inertia_inv.T + y[..., 3:6]
        return np.concatenate([x[..., 6:9], euler_rates(np, x[..., 3:6], w), v_dot, w_dot], -1)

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
        features, r = self._features(x, u)
        y = np.asarray(self.network(features), dtype=np.float64)
        if r is not None:
            return self._residual_rhs(x, u, r, y)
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
        h, rot = self._features(xs, us)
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
        if rot is not None:
            fx, a, bmat = self._residual_jacobians(xs, us, rot, y, np.asarray(jac, dtype=np.float64))
            return (
                fx.reshape(*batch, N_STATE),
                a.reshape(*batch, N_STATE, N_STATE),
                bmat.reshape(*batch, N_STATE, N_INPUT),
            )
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

    def _residual_jacobians(
        self, xs: FloatArray, us: FloatArray, r: FloatArray, y: FloatArray, jac: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """f, A and B of the residual structure at n points from R (n, 3, 3), the network's output y (n, 6) and
        its Jacobian (n, 6, 10) in the features (v_body, omega, u), by the chain rule through v_body = R^T v."""
        rigid = self.config.rigid_body
        assert rigid is not None
        n = xs.shape[0]
        eta, v, w = xs[:, 3:6], xs[:, 6:9], xs[:, 9:12]
        fx = self._residual_rhs(xs, us, r, y)
        a = np.zeros((n, N_STATE, N_STATE))
        bmat = np.zeros((n, N_STATE, N_INPUT))
        a[:, 0:3, 6:9] = np.eye(3)
        a[:, 3:6, 3:6], a[:, 3:6, 9:12] = euler_rates_jacobian(eta, w)
        d_r = rotation_derivatives(r, eta[:, 0])  # (n, 3, 3, angle)
        d_vbody = (v[:, None, :] @ d_r.reshape(n, 3, 9)).reshape(n, 3, 3)  # d v_body / d eta: sum_k dR_kij v_k
        r_t = r.transpose(0, 2, 1)
        j_lin, j_ang = jac[:, 0:3, :], jac[:, 3:6, :]
        a_body = y[:, 0:3].copy()
        a_body[:, 2] += (us @ self._mixer_t[:, 0]) / rigid.mass
        turned = (d_r.transpose(0, 1, 3, 2).reshape(n, 9, 3) @ a_body[:, :, None]).reshape(n, 3, 3)  # dR_j a_body
        a[:, 6:9, 3:6] = turned + r @ (j_lin[:, :, 0:3] @ d_vbody)
        a[:, 6:9, 6:9] = r @ j_lin[:, :, 0:3] @ r_t
        a[:, 6:9, 9:12] = r @ j_lin[:, :, 3:6]
        bmat[:, 6:9, :] = r @ (j_lin[:, :, 6:10] + self._thrust_rows)
        a[:, 9:12, 3:6] = j_ang[:, :, 0:3] @ d_vbody
        a[:, 9:12, 6:9] = j_ang[:, :, 0:3] @ r_t
        inertia = self._inertia_t.T
        d_gyro = skew(w) @ inertia - skew(w @ self._inertia_t)  # d (omega x I omega) / d omega
        a[:, 9:12, 9:12] = j_ang[:, :, 3:6] - self._inertia_inv @ d_gyro
        bmat[:, 9:12, :] = j_ang[:, :, 6:10] + self._torque_rows
        return fx, a, bmat

    def _no_second_order(self, what: str) -> None:
        if self.config.rigid_body is not None:
            raise ConfigError(
                f"{what}: the residual structure has no second-order pass (the nonlinear MPC nmpc-node flies "
                "graybox or blackbox models; the NNMPC flies any)"
            )

    def f_and_tangents(self, zeta: FloatArray) -> tuple[FloatArray, FloatArray, TangentPass]:
        """f (n, 12), d f / d zeta (n, 12, 16) at zeta = (x, u) (n, 16), and what :meth:`weighted_hessian` needs.

        Forward mode: the tangents G_l = d s_l / d features (width, n, 13) of
        each layer's pre-activation s_l go through the layers with the values
        (13 directions: position is not a feature), scattered into zeta's 16
        at the end. The network's values are those of :meth:`f`; the gray
        box's kinematics are in the factored form its Hessian is written in
        (``quad_common.euler_rates_factored``, equal to rounding).
        """
        self._no_second_order("f_and_tangents")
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
        self._no_second_order("weighted_hessian")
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
