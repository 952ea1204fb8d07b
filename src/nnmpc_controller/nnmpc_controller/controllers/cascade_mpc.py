"""The NNMPC: per-tick linearisation of a dynamics model and a two-stage cascade of condensed QPs (DESIGN.md §7).

Every tick, with x̄ the measured state and ū the last applied input:

1. **Linearise** the model once, ẋ ≈ A x + B u + c about (x̄, ū) (analytic
   Jacobians through the network for the neural ODE, eq. 12/25), with the
   affine term c kept (:mod:`..linearise`). With ``linearisation = "ltv"``
   the model is instead linearised at every step of the previous tick's
   predicted trajectory, shifted by one tick (eq. 29), or with
   ``linearisation_spacing_s`` > 0 at every round(spacing / dt)-th step,
   each point's model held over its block (every vehicle but the paper's:
   0.05 s, 10 points of a 50-step horizon at 100 Hz). With ``linearisation
   = "rti"`` (every vehicle but the paper's) the first point is the state
   the last tick predicted, and the linearisation, both stages' condensing
   and their QPs' Hessians are computed after the command
   (:meth:`CascadeMPC.prepare`, the real-time iteration's preparation).
2. **Position stage** ("thrust and attitude targets"). The states that
   position depends on, z = (x, y, z, φ, θ, vx, vy, vz, p, q), and three
   virtual inputs w = (U, dφ, dθ): the collective U = mean(u) and the roll
   and pitch differentials u4 − u2, u3 − u1, with the yaw differential held
   at ū's. The rotor inputs are u = ū + T (w − w̄), T the 4 × 3 map below, so
   the stage's model is the sub-block (A_zz, B_z T) of the same linearisation,
   discretised by ZOH. Its condensed QP (eqs. 18-22) tracks the reference
   position with the paper's Q restricted to z (attitude towards level) and
   R on Δw equal to the paper's R on Δu through T (R_w = 0.1 Tᵀ T). Its
   solution is the attitude plan (φ_k, θ_k, p_k, q_k) and the collective plan U_k.
3. **Attitude stage** ("rotor inputs"). States a = (φ, θ, ψ, p, q, r) plus
   an output for the collective, inputs the four rotors, the sub-block
   (A_aa, B_a) of the same linearisation: its QP tracks the position
   stage's (φ_k, θ_k) and, with a lighter weight, its planned rates
   (p_k, q_k), the reference yaw and U_k, under the hard limits
   u ∈ [u_min, u_max] and |Δu| ≤ Δu_max. Its first input is the command.

Both stages have Nu input moves; with ``move_blocking = "triangular"`` they
act at steps 0, 1, 3, 6, 10 (held in between and after), not on the first Nu
ticks, so a plan can still turn late in its 2 s. With ``disturbance_gain`` > 0 the model's residual on
the accelerations, measured over the last tick, is added to the affine term
and fades over the horizon (offset-free prediction, ``_update_disturbance``).

Each QP is OSQP set up once (:class:`..condensed_qp.CondensedQP`) and
warm-started; its status is checked by name. Any failure, a non-finite
state, or a tick over ``time_budget_ms`` goes to the
:class:`.fallback.FallbackLadder`. No rclpy here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nnmpc_controller.control.condensed_qp import (
    CondensedQP,
    PredictionBasis,
    move_counts,
    prediction_basis,
    prediction_matrices,
)
from nnmpc_controller.control.linearise import DiscreteAffine, affine_jacobians, discretise_zoh
from nnmpc_controller.controllers.base import ControlOutput
from nnmpc_controller.controllers.fallback import FallbackLadder
from nnmpc_controller.controllers.geometric import tilt_limit
from nnmpc_controller.errors import MPCConfigError
from quad_common import HORIZON_STEPS, TICK_S, Horizon, QuadParams
from quad_common.params import VEHICLE_HORIZON_S

# Every vehicle but the paper's: the model-error estimate's fading time constant in horizons (MPCConfig.for_vehicle).
DISTURBANCE_HOLD_HORIZONS = 6.0
# Every vehicle but the paper's: the LTV linearisation's spacing along the prediction [s] (MPCConfig.for_vehicle).
VEHICLE_LINEARISATION_SPACING_S = 0.05

if TYPE_CHECKING:
    from nnmpc_controller.control.models import DynamicsModel

__all__ = [
    "ATTITUDE_STATES",
    "DISTURBANCE_HOLD_HORIZONS",
    "POSITION_STATES",
    "VEHICLE_HORIZON_S",
    "VEHICLE_LINEARISATION_SPACING_S",
    "VIRTUAL_INPUT_MAP",
    "CascadeMPC",
    "MPCConfig",
    "MPCConfigError",
    "move_steps",
    "virtual_input_map",
]

FloatArray = NDArray[np.float64]

POSITION_STATES = (0, 1, 2, 3, 4, 6, 7, 8, 9, 10)  # x y z phi theta vx vy vz p q
ATTITUDE_STATES = (3, 4, 5, 9, 10, 11)  # phi theta psi p q r
# u - ū = T (w - w̄) for w = (U, u4 - u2, u3 - u1), yaw differential unchanged.
VIRTUAL_INPUT_MAP = np.array([[1.0, 0.0, -0.5], [1.0, -0.5, 0.0], [1.0, 0.0, 0.5], [1.0, 0.5, 0.0]])
_PAPER = QuadParams()  # the vehicle the defaults were tuned on


def virtual_input_map(params: QuadParams) -> tuple[FloatArray, FloatArray]:
    """(T (4, 3), G (3, 4)): u = ū + T (w − w̄) and w = G u for the position stage's virtual inputs w = (U, dφ, dθ).

    The paper's "+" layout: :data:`VIRTUAL_INPUT_MAP` (U the mean input, dφ = u4 − u2, dθ = u3 − u1). Any other
    mixer M: w = G u with G's rows M₀ / ΣM₀ (so U is the mean input for equal rotors) and √2 M₁ / ‖M₁‖,
    √2 M₂ / ‖M₂‖ (the paper's differentials, whose rows have norm √2), and T the inputs that move w with the
    yaw moment held: T = the first three columns of [G; M₃]⁻¹ (G T = I, M₃ T = 0), so every u splits into
    T G u plus a pure yaw-moment part. For the paper's mixer this is :data:`VIRTUAL_INPUT_MAP` and its
    pseudo-inverse up to rounding (kept exactly for the paper's equations).
    """
    if params.mixer is None:
        return VIRTUAL_INPUT_MAP.copy(), np.linalg.pinv(VIRTUAL_INPUT_MAP)
    m = params.mixer_array()
    g = np.vstack(
        [
            m[0] / np.sum(m[0]),
            math.sqrt(2.0) * m[1] / np.linalg.norm(m[1]),
            math.sqrt(2.0) * m[2] / np.linalg.norm(m[2]),
        ]
    )
    return np.asarray(np.linalg.inv(np.vstack([g, m[3]]))[:, :3], dtype=float), g


LINEARISATIONS = ("current", "ltv", "rti")
MOVE_BLOCKINGS = ("none", "quadratic", "triangular")


@dataclass(frozen=True)
class MPCConfig:
    """Weights, horizons and limits of the cascade. Defaults: DESIGN.md §7 where it speaks."""

    horizon: int = HORIZON_STEPS  # N, prediction steps of the position stage
    control_horizon: int = 5  # Nu, free input moves (held afterwards)
    move_blocking: str = "triangular"  # where the Nu moves act: "none" the first Nu steps; "triangular" 0 1 3 6 10 ...; "quadratic" 0 1 2 5 10 ...
    attitude_horizon: int = (
        20  # prediction steps of the attitude stage (shorter lets the rates build up: rd1 diverged at 10)
    )
    dt: float = TICK_S
    q_position: tuple[float, float, float] = (1.5, 5.0, 5.0)  # the paper's Q on x, y, z
    q_attitude: tuple[float, float, float] = (1.0, 1.0, 1.0)  # the paper's Q on phi, theta, psi
    q_velocity: float = 3.0  # on the reference velocity; the paper's Q has 0 (R_d3 diverged without it)
    r_input: float = 0.1  # the paper's R on each rotor's Δu
    q_attitude_track: float = 20.0  # attitude stage: weight on following the position stage's attitude plan
    q_collective_track: float = 20.0  # attitude stage: weight on following its collective plan
    q_rate_track: float = 1.0  # attitude stage: weight on following the position stage's planned roll and pitch rates
    du_max: float = 3.0  # per rotor per tick
    max_tilt_rad: float = 0.6  # bound on the planned roll/pitch (position stage)
    linearisation: str = "ltv"  # along the last prediction (eq. 29); "current": about (x̄, ū) only; "rti": see prepare()
    linearisation_spacing_s: float = 0.0  # > 0: LTV linearised every round(this / dt) steps, each held over its block
    disturbance_gain: float = 0.3  # filter gain of the model-residual estimate (0: off, 1: the last tick's residual)
    disturbance_tau_s: float = 0.3  # the estimate fades over the horizon with this time constant
    disturbance_max: float = 5.0  # bound on each estimated residual acceleration (m/s^2, rad/s^2)
    qp_max_iter: int = 400
    qp_eps: float = 1e-4
    time_budget_ms: float = 50.0  # a tick's compute above this is a failure (fallback)
    max_shift: int = 3
    horizon_s: float = 0.0  # > 0: both horizons in seconds (round(horizon_s / dt) steps), overriding the step counts

    def __post_init__(self) -> None:
        if isinstance(self.horizon_s, bool) or not (
            isinstance(self.horizon_s, (int, float)) and math.isfinite(self.horizon_s) and self.horizon_s >= 0.0
        ):
            raise MPCConfigError("horizon_s", self.horizon_s, "must be a finite number of seconds >= 0 (0: steps)")
        if self.horizon_s > 0.0 and math.isfinite(self.dt) and self.dt > 0:
            steps = max(2, round(self.horizon_s / self.dt))
            object.__setattr__(self, "horizon", steps)
            object.__setattr__(self, "attitude_horizon", steps)
            object.__setattr__(self, "control_horizon", min(self.control_horizon, steps))
        for name in ("horizon", "control_horizon", "attitude_horizon", "qp_max_iter", "max_shift"):
            value, low = getattr(self, name), 0 if name == "max_shift" else 1
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise MPCConfigError(name, value, f"must be an integer >= {low}")
        if self.control_horizon > min(self.horizon, self.attitude_horizon):
            raise MPCConfigError(
                "control_horizon",
                self.control_horizon,
                f"must not exceed 'horizon' = {self.horizon} or 'attitude_horizon' = {self.attitude_horizon}",
                involves=("horizon", "attitude_horizon"),
            )
        if self.attitude_horizon > self.horizon:
            # The attitude stage follows the position stage's plan, which is only `horizon` steps long.
            raise MPCConfigError(
                "attitude_horizon",
                self.attitude_horizon,
                f"must not exceed 'horizon' = {self.horizon} (the attitude stage tracks the position stage's plan)",
                involves=("horizon",),
            )
        if self.move_blocking not in MOVE_BLOCKINGS:
            raise MPCConfigError("move_blocking", self.move_blocking, f"one of {', '.join(MOVE_BLOCKINGS)}", sep=": ")
        for name in ("q_position", "q_attitude"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) and v >= 0 for v in value):
                raise MPCConfigError(name, value, "must be 3 finite values >= 0")
        for name in ("q_velocity", "q_attitude_track", "q_collective_track", "q_rate_track"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise MPCConfigError(name, getattr(self, name), "must be finite and >= 0")
        if not (math.isfinite(self.disturbance_gain) and 0.0 <= self.disturbance_gain <= 1.0):
            raise MPCConfigError("disturbance_gain", self.disturbance_gain, "must lie in [0, 1]")
        for name in (
            "dt",
            "r_input",
            "du_max",
            "max_tilt_rad",
            "qp_eps",
            "time_budget_ms",
            "disturbance_tau_s",
            "disturbance_max",
        ):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise MPCConfigError(name, getattr(self, name), "must be finite and > 0")
        if self.max_tilt_rad >= math.pi / 2:
            raise MPCConfigError("max_tilt_rad", self.max_tilt_rad, "must be below pi/2")
        if not (math.isfinite(self.linearisation_spacing_s) and self.linearisation_spacing_s >= 0.0):
            raise MPCConfigError(
                "linearisation_spacing_s", self.linearisation_spacing_s, "must be a finite number of seconds >= 0"
            )
        if self.linearisation not in LINEARISATIONS:
            raise MPCConfigError("linearisation", self.linearisation, f"one of {', '.join(LINEARISATIONS)}", sep=": ")

    @classmethod
    def for_vehicle(cls, params: QuadParams, dt: float) -> MPCConfig:
        """The defaults for ``params``'s vehicle at tick ``dt``: the paper's unchanged, any other's derived.

        The paper's vehicle keeps ``MPCConfig(dt=dt)`` exactly. Another vehicle, with alpha = 0.1 s / dt and
        s = the paper's input range (9) over the vehicle's, as ``NMPCConfig.for_vehicle`` derives its own:

        - both horizons: :data:`VEHICLE_HORIZON_S` in ticks (the paper's 20 ticks are 2 s of a slow vehicle);
        - ``du_max``: the paper's share of the input range per second, 3 / (alpha s);
        - ``r_input``: the paper's 0.1 (alpha s)^2 (a rate of change of the inputs in shares of the range weighs
          against the tracking error as the paper's does);
        - ``max_tilt_rad``: from the thrust, as the geometric controller's (``geometric.tilt_limit``: 60 degrees
          for the Hummingbird; the paper's 0.6 rad cannot turn a 5 m circle at 8 m/s, which needs 52);
        - ``q_attitude``: none on roll and pitch (the reference carries no attitude; the paper's weight pulls
          towards level against the tilt the reference's acceleration needs), the paper's on yaw;
        - ``time_budget_ms``: the paper's 50 ms, not a share of the tick: it is the guard against a runaway
          solve, and at 100 Hz the 50-step cascade takes about 10 ms on the project's 2-core machine (a
          realtime flight then holds the last command for the late tick);
        - ``linearisation_spacing_s``: :data:`VEHICLE_LINEARISATION_SPACING_S`, so the model is linearised at
          10 points of the 0.5 s horizon at any rate (at 100 Hz every 5th of 50 steps, each held over its 5):
          the Jacobians and the matrix exponentials were about half of the 100 Hz tick;
        - ``linearisation``: "rti" (:meth:`CascadeMPC.prepare`): the linearisation, the condensing and the
          Hessians, prepared after the command, are off the path from the odometry to the command (the
          Hummingbird's tick 0.45-0.55 against 1.52-1.79 ms in process; its tracking the same to 0.05 %);
        - ``disturbance_tau_s``: :data:`DISTURBANCE_HOLD_HORIZONS` horizons, so the model-error estimate fades
          by only e^(-1/6) = 15 % over the horizon. The paper's 0.3 s fades it within 3 of its 20 ticks; over
          a 0.5 s horizon it dropped most of a residual that changes little in 0.5 s (the Hummingbird's sweep:
          the NNMPC's error 27-64 % lower at 4-8 m/s with the estimate held, the oracle's unchanged).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise MPCConfigError("dt", dt, "must be a finite number > 0")
        if params.vehicle == _PAPER.vehicle and params.mixer is None:
            return cls(dt=dt)
        steps = max(2, round(VEHICLE_HORIZON_S / dt))
        scale = (TICK_S / dt) * (_PAPER.u_max - _PAPER.u_min) / (params.u_max - params.u_min)
        paper = cls()
        return cls(
            horizon=steps,
            attitude_horizon=steps,
            control_horizon=min(paper.control_horizon, steps),
            dt=dt,
            q_attitude=(0.0, 0.0, paper.q_attitude[2]),
            r_input=paper.r_input * scale**2,
            du_max=paper.du_max / scale,
            max_tilt_rad=tilt_limit(params),
            disturbance_tau_s=DISTURBANCE_HOLD_HORIZONS * steps * dt,
            linearisation_spacing_s=VEHICLE_LINEARISATION_SPACING_S,
            linearisation="rti",
        )

    @property
    def linearisation_stride(self) -> int:
        """Steps between two LTV linearisation points: round(``linearisation_spacing_s`` / dt), at least 1."""
        return max(1, round(self.linearisation_spacing_s / self.dt))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def _reference_on_grid(ref: Horizon, dt: float, n_points: int) -> Horizon:
    """The reference at t = k ``dt``, k = 0 .. ``n_points`` - 1 from its stamp, held at its last point past its end.

    A horizon spaced by the MPC's own ``dt`` (or of one point) is used as
    given, padded with its last point; one spaced otherwise is resampled
    linearly in time, as the NMPC does (``NonlinearMPC.reference_states``),
    so a 0.05 s reference is not read as 0.1 s apart. A horizon of several
    points without a spacing (dt <= 0) is its first point, held.
    """
    if len(ref) == 1 or math.isclose(ref.dt, dt, rel_tol=1e-9, abs_tol=0.0):
        if len(ref) >= n_points:
            return ref
        extra = n_points - len(ref)

        def pad(a: FloatArray) -> FloatArray:
            return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])

        return Horizon(ref.stamp_ns, ref.dt, pad(ref.position), pad(ref.velocity), pad(ref.acceleration), pad(ref.yaw))
    if ref.dt <= 0:
        first = np.zeros(n_points, dtype=int)
        return Horizon(
            ref.stamp_ns, dt, ref.position[first], ref.velocity[first], ref.acceleration[first], ref.yaw[first]
        )
    t_need, t_have = dt * np.arange(n_points), ref.dt * np.arange(len(ref))

    def along(a: FloatArray) -> FloatArray:
        return np.stack([np.interp(t_need, t_have, col) for col in np.asarray(a, dtype=float).T], axis=1)

    yaw = np.interp(t_need, t_have, np.unwrap(np.asarray(ref.yaw, dtype=float)))
    return Horizon(ref.stamp_ns, dt, along(ref.position), along(ref.velocity), along(ref.acceleration), yaw)


@dataclass(frozen=True)
class _Prepared:
    """What :meth:`CascadeMPC.prepare` computed from the prediction ``source``: both stages' condensed
    predictions with the initial state and the residual estimate still free (their QPs' Hessians computed),
    the first point's ū, A, B and c (for the estimate's update), and how long it took [ms]; or, when the
    preparation failed, None for both and the error (the tick is then linearised at the measured state)."""

    source: tuple[FloatArray, FloatArray]
    bases: tuple[PredictionBasis, PredictionBasis] | None
    first: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None
    ms: float
    error: str = ""


class CascadeMPC:
    """Linearised cascade MPC on any model with ``f_and_jacobians`` (or ``f`` and ``jacobians``)."""

    def __init__(
        self, model: DynamicsModel, params: QuadParams, config: MPCConfig | None = None, name: str = "nnmpc"
    ) -> None:
        self.model = model
        self.params = params
        self.config = cfg = config or MPCConfig()
        self.name = name
        self.model_id = str(getattr(model, "model_id", "")) or getattr(model, "name", "model")
        n, nu, na = cfg.horizon, cfg.control_horizon, cfg.attitude_horizon
        self._moves = move_steps(cfg)
        self._t, self._t_pinv = virtual_input_map(params)  # T and its left inverse G along the held yaw moment
        self._ps, self._at = np.array(POSITION_STATES), np.array(ATTITUDE_STATES)
        self._ps_held = np.setdiff1d(np.arange(12), self._ps)
        self._at_held = np.setdiff1d(np.arange(12), self._at)
        # Each stage's rows that the model-residual estimate (on v̇ and ω̇: states 6..11) acts on, and which
        # of the estimate's six each of them takes.
        self._d_rows = tuple((np.flatnonzero(s >= 6), s[s >= 6] - 6) for s in (self._ps, self._at))
        # Position stage outputs per step: x y z phi theta vx vy vz p q (rates untracked: weight 0, the attitude stage's plan).
        self._pos_c = np.eye(len(POSITION_STATES))
        q_pos = np.array([*cfg.q_position, cfg.q_attitude[0], cfg.q_attitude[1], *([cfg.q_velocity] * 3), 0.0, 0.0])
        r_w = cfg.r_input * np.diag(self._t.T @ self._t)
        self._pos_qp = CondensedQP(
            n * 10,
            nu,
            3,
            np.tile(q_pos, n),
            np.tile(r_w, nu),
            max_iter=cfg.qp_max_iter,
            eps=cfg.qp_eps,
            polish=False,
            move_steps=self._moves,
        )
        # Attitude stage: augmented state (a, U_k) with U_{k+1} = mean(u_k); outputs phi theta psi U p q.
        self._att_c = np.zeros((6, len(ATTITUDE_STATES) + 1))
        self._att_c[[0, 1, 2, 3, 4, 5], [0, 1, 2, 6, 3, 4]] = 1.0
        q_att = np.array(
            [
                cfg.q_attitude_track,
                cfg.q_attitude_track,
                cfg.q_attitude[2] * cfg.q_attitude_track,
                cfg.q_collective_track,
                cfg.q_rate_track,
                cfg.q_rate_track,
            ]
        )
        self._att_qp = CondensedQP(
            na * 6,
            nu,
            4,
            np.tile(q_att, na),
            np.full(nu * 4, cfg.r_input),
            max_iter=cfg.qp_max_iter,
            eps=cfg.qp_eps,
            polish=False,
            move_steps=self._moves,
        )
        self._ladder = FallbackLadder(params, cfg.dt, cfg.max_shift)
        self.reset()

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        self._u_prev = np.array(self.params.hover_u, dtype=float)
        self._pos_qp.reset()
        self._att_qp.reset()
        self._ladder.reset()
        self._trajectory: tuple[FloatArray, FloatArray] | None = None  # predicted (states (N, 12), inputs (N, 4))
        self._prepared: _Prepared | None = None  # "rti": the next tick's prepared predictions (prepare)
        self.last_prepare_error = ""  # why the last preparation failed ("" when it did not)
        self._reset_disturbance()
        self.last_status = "not run"

    def _reset_disturbance(self) -> None:
        self._disturbance = np.zeros(6)  # estimated model residual on (v̇, ω̇)
        self._last_tick: tuple[FloatArray, FloatArray] | None = None  # (x_k, f(x_k, u_k)) of the last solved tick

    @property
    def fallback_level(self) -> int:
        return self._ladder.level

    def compute(self, state: FloatArray, reference: Horizon) -> ControlOutput:
        start = time.perf_counter()
        state = np.asarray(state, dtype=float)
        info: dict[str, float] = {}
        if state.shape != (12,) or not np.all(np.isfinite(state)):
            return self._fail(state, "non-finite state", info, start)
        try:
            solved = self._solve(state, _reference_on_grid(reference, self.config.dt, self.config.horizon + 1), info)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return self._fail(state, f"error: {exc}", info, start)
        status, plan, positions = solved
        total = (time.perf_counter() - start) * 1e3
        if status == "solved" and total > self.config.time_budget_ms:
            status = f"over time budget ({total:.1f} ms > {self.config.time_budget_ms:g} ms)"
        if status != "solved" or plan is None:
            return self._fail(state, status, info, start)
        u = self._ladder.accept(plan)
        self._u_prev = u
        if self.config.disturbance_gain > 0.0:
            f0, u0, b0 = self._f_now  # f(x_k, u_k) from the model at (x_k, ū_0), to first order in u
            self._last_tick = (state, f0 + b0 @ (u - u0))
        self.last_status = status
        info.update(total_ms=(time.perf_counter() - start) * 1e3, fallback_level=0.0)
        return ControlOutput(u=u, info=info, predicted_positions=positions, status=status)

    # ----------------------------------------------------------------- private
    def _fail(self, state: FloatArray, status: str, info: dict[str, float], start: float) -> ControlOutput:
        self._pos_qp.reset()
        self._att_qp.reset()
        self._trajectory = None
        self._prepared = None
        self._reset_disturbance()
        u, level = self._ladder.fail(state)
        self._u_prev = np.clip(u, self.params.u_min, self.params.u_max)  # the ladder's command is always finite
        self.last_status = status
        info.update(total_ms=(time.perf_counter() - start) * 1e3, fallback_level=float(level))
        return ControlOutput(u=u, info=info, predicted_positions=None, status=status)

    @property
    def prepares(self) -> bool:
        """Whether :meth:`prepare` has work to do: with ``linearisation = "rti"`` only."""
        return self.config.linearisation == "rti"

    def prepare(self) -> None:
        """The next tick's preparation phase with ``linearisation = "rti"`` (real-time iteration): everything
        of the tick that needs no measurement, done while the plant moves.

        Every linearisation point lies on this tick's prediction, shifted by a tick, the first included (the
        state predicted for the next tick, where "ltv" takes the measured one). Computed here: the network's
        Jacobians and both stages' ZOH models at all of them, each stage's condensed prediction with the
        initial state and the residual estimate left free (:func:`prediction_basis`; the estimate's Γ from
        more columns of the same exponentials), and both QPs' Hessians (OSQP gets P with the tick's q). The next
        :meth:`compute` updates the estimate, forms the free responses (matrix-vector products) and solves
        the two QPs. The node calls this after it has sent the command;
        :meth:`compute` calls it itself when it was not called, so the commands are the same either way.
        A no-op in the other modes, without a prediction (the first tick, after a fallback: that tick is
        linearised at the measured state) or when already prepared. It does not raise: a preparation that
        fails (any exception) is recorded, and that tick is linearised at the measured state, as with "ltv".
        The states each stage holds fixed (ψ and r in the position stage, position and velocity in the
        attitude stage) enter the first steps' affine terms at their predicted values, not the measured ones:
        a first-order difference in the one-tick prediction error. The time budget counts a preparation that
        ``compute`` has to do itself, not one done before it.
        """
        trajectory = self._trajectory
        if self.config.linearisation != "rti" or trajectory is None or self._prepared_now() is not None:
            return
        start = time.perf_counter()
        self._prepared = None
        xs, us, idx = self._points(*self._shifted(trajectory, trajectory[0][1]))
        try:
            a, b, c = affine_jacobians(self.model, xs, us)
            pos, att = self._stage_models(a, b, c, xs, us)
            models = (self._zoh_with_gain(*pos, self._d_rows[0][0]), self._zoh_with_gain(*att, self._d_rows[1][0]))
            bases = self._prediction_bases(models, idx)
            self._pos_qp.set_hessian(bases[0].m)
            self._att_qp.set_hessian(bases[1].m)
        except Exception as exc:  # compute() linearises at the measured state instead, and meets the error there
            self.last_prepare_error = f"{type(exc).__name__}: {exc}"
            self._prepared = _Prepared(trajectory, None, None, (time.perf_counter() - start) * 1e3, repr(exc))
            return
        self.last_prepare_error = ""
        first = (us[0], a[0], b[0], c[0])
        self._prepared = _Prepared(trajectory, bases, first, (time.perf_counter() - start) * 1e3)

    def _prediction_bases(
        self, models: tuple[tuple[DiscreteAffine, FloatArray | None], ...], idx: NDArray[np.int64]
    ) -> tuple[PredictionBasis, PredictionBasis]:
        """Both stages' condensed predictions from their models at the points (step k uses point idx[k]),
        with step k's estimate term e^(−k Ts / τ) Γ_j d left free; the attitude stage with the collective."""
        cfg = self.config
        n_steps = (cfg.horizon, cfg.attitude_horizon)
        fade = np.exp(-np.arange(cfg.horizon) * cfg.dt / cfg.disturbance_tau_s)
        u_prevs = (self._t_pinv @ self._u_prev, self._u_prev)
        bases = []
        for stage, ((dyn, gain), steps) in enumerate(zip(models, (idx, idx[: n_steps[1]]), strict=True)):
            step_dyn = DiscreteAffine(dyn.ad[steps], dyn.bd[steps], dyn.cd[steps])
            k = 0 if gain is None else gain.shape[-1]
            d_map = np.zeros((len(steps), dyn.ad.shape[-1], k))
            if gain is not None:
                d_map[:] = fade[: len(steps), None, None] * gain[steps]
            if stage == 1:
                step_dyn = _augment_collective(step_dyn)
                d_map = np.concatenate([d_map, np.zeros((len(steps), 1, k))], axis=1)
            c_out = self._pos_c if stage == 0 else self._att_c
            bases.append(prediction_basis(step_dyn, u_prevs[stage], c_out, cfg.control_horizon, self._moves, d_map))
        return bases[0], bases[1]

    def _rti_feedback(self, state: FloatArray, info: dict[str, float]) -> tuple[PredictionBasis, ...] | None:
        """The prepared predictions of this tick, the residual estimate updated on the measured state (None:
        nothing prepared along this tick's prediction)."""
        early = self._prepared_now() is not None
        self.prepare()
        prep = self._prepared_now()
        if prep is None:
            return None
        info.update(prepare_ms=prep.ms, prepared_early=float(early))
        if prep.bases is None or prep.first is None:
            info["prepare_failed"] = 1.0
            return None
        if self.config.disturbance_gain > 0.0:
            # f at the measured state to first order about the predicted one: x0 = the state in f0 = c + A x0 + B u0
            u0, a0, b0, c0 = prep.first
            self._update_disturbance(state, state, u0, a0, b0, c0)
        return prep.bases

    def _prepared_now(self) -> _Prepared | None:
        """What :meth:`prepare` computed along this tick's prediction (None: nothing, or along an older one)."""
        prep = self._prepared
        return prep if prep is not None and self._trajectory is not None and prep.source is self._trajectory else None

    def _zoh_with_gain(
        self, a: FloatArray, b: FloatArray, c: FloatArray, d_rows: NDArray[np.int64]
    ) -> tuple[DiscreteAffine, FloatArray | None]:
        """ZOH of one stage at each point and, with the residual estimate on, Γ on its rows ``d_rows`` (the
        ZOH input matrix of a constant acceleration there): the unit vectors of those rows are more input
        columns of the same matrix exponential, so any estimate d adds Γ d at the next tick."""
        if self.config.disturbance_gain <= 0.0:
            return discretise_zoh(a, b, c, self.config.dt), None
        m = b.shape[-1]
        unit = np.zeros((*b.shape[:-1], len(d_rows)))
        unit[:, d_rows, np.arange(len(d_rows))] = 1.0
        dyn = discretise_zoh(a, np.concatenate([b, unit], -1), c, self.config.dt)
        return DiscreteAffine(dyn.ad, dyn.bd[..., :m], dyn.cd), dyn.bd[..., m:]

    @staticmethod
    def _shifted(trajectory: tuple[FloatArray, FloatArray], first: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The prediction shifted by one tick as the operating points of N steps, ``first`` at step 0."""
        xs, us = trajectory
        n = len(xs)
        return np.concatenate([first[None], xs[2:], np.repeat(xs[-1:], 2, 0)])[:n], np.concatenate([us[1:], us[-1:]])[
            :n
        ]

    def _points(self, xs: FloatArray, us: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """The linearisation points of the operating points, and the point each step uses.

        One point when every operating point is the same (the "current" case), else every
        ``linearisation_stride``-th step's (step k uses point min(k // stride, last)).
        """
        if np.all(xs == xs[0]) and np.all(us == us[0]):
            return xs[:1], us[:1], np.zeros(self.config.horizon, dtype=np.int64)
        stride = self.config.linearisation_stride
        points = (len(xs) + stride - 1) // stride
        return xs[::stride], us[::stride], np.minimum(np.arange(self.config.horizon) // stride, points - 1)

    def _operating_points(self, state: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(x̄_k, ū_k) for k = 0..N-1: the current point held, or the previous prediction shifted (LTV)."""
        n = self.config.horizon
        if self.config.linearisation != "current" and self._trajectory is not None:
            return self._shifted(self._trajectory, state)
        return np.repeat(state[None], n, 0), np.repeat(self._u_prev[None], n, 0)

    def _linearise(
        self, xs: FloatArray, us: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
        """(A, B, c) at the linearisation points (x̄_j, ū_j) of :meth:`_points`, those points, and the point
        each step uses."""
        xs, us, idx = self._points(xs, us)
        a, b, c = affine_jacobians(self.model, xs, us)
        return a, b, c, xs, us, idx

    def _feedback_models(self, state: FloatArray) -> tuple[DiscreteAffine, DiscreteAffine]:
        """Both stages' models of every step, linearised now: at the measured state and along the prediction."""
        cfg = self.config
        a, b, c, x_op, u_op, idx = self._linearise(*self._operating_points(state))
        d = None
        if cfg.disturbance_gain > 0.0:
            self._update_disturbance(state, x_op[0], u_op[0], a[0], b[0], c[0])
            d = np.concatenate([np.zeros(6), self._disturbance])  # on the rows of v̇ and ω̇
        (a_z, b_z, c_z), (a_a, b_a, c_a) = self._stage_models(a, b, c, x_op, u_op)
        pos_dyn = self._discretise(a_z, b_z, c_z, None if d is None else d[self._ps], idx)
        att_dyn = self._discretise(a_a, b_a, c_a, None if d is None else d[self._at], idx[: cfg.attitude_horizon])
        return pos_dyn, att_dyn

    def _stage_models(
        self, a: FloatArray, b: FloatArray, c: FloatArray, x_op: FloatArray, u_op: FloatArray
    ) -> tuple[tuple[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]:
        """Both stages' continuous (A, B, c) at each linearisation point (x̄_j, ū_j).

        Position stage in (z, w): the affine term absorbs every state held at x̄_j and ū_j's yaw differential.
        """
        ps, at = self._ps, self._at
        w_bar = u_op @ self._t_pinv.T
        b_ps = b[:, ps]
        b_z = b_ps @ self._t
        held = a[:, ps[:, None], self._ps_held] @ x_op[:, self._ps_held, None] + b_ps @ u_op[:, :, None]
        c_z = c[:, ps] + (held - b_z @ w_bar[:, :, None])[:, :, 0]
        c_a = c[:, at] + (a[:, at[:, None], self._at_held] @ x_op[:, self._at_held, None])[:, :, 0]
        return (a[:, ps[:, None], ps], b_z, c_z), (a[:, at[:, None], at], b[:, at], c_a)

    def _discretise(
        self, a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray | None, idx: NDArray[np.int64]
    ) -> DiscreteAffine:
        """The ZOH model of each step: its point's, with the faded residual estimate's effect added.

        ``d`` (n,) is the estimate on this stage's rows (None: off). It is one more input column of the ZOH,
        so each point's matrix exponential also gives Γ_j d, and step k's affine term is
        Γ_j (c_j + e^(−k Ts / τ) d) = cd_j + e^(−k Ts / τ) Γ_j d with j = idx[k].
        """
        cfg = self.config
        if d is None:
            dyn = discretise_zoh(a, b, c, cfg.dt)
            return DiscreteAffine(dyn.ad[idx], dyn.bd[idx], dyn.cd[idx])
        fade = np.exp(-np.arange(len(idx)) * cfg.dt / cfg.disturbance_tau_s)
        if len(a) == len(idx) and np.array_equal(idx, np.arange(len(idx))):  # a point per step: d into each c
            dyn = discretise_zoh(a, b, c + fade[:, None] * d, cfg.dt)
            return DiscreteAffine(dyn.ad[idx], dyn.bd[idx], dyn.cd[idx])
        m = b.shape[-1]
        dyn = discretise_zoh(a, np.concatenate([b, np.broadcast_to(d[:, None], (*b.shape[:-1], 1))], -1), c, cfg.dt)
        return DiscreteAffine(dyn.ad[idx], dyn.bd[idx, :, :m], dyn.cd[idx] + fade[:, None] * dyn.bd[idx, :, m])

    def _solve(
        self, state: FloatArray, ref: Horizon, info: dict[str, float]
    ) -> tuple[str, FloatArray | None, FloatArray | None]:
        cfg, p = self.config, self.params
        n, na = cfg.horizon, cfg.attitude_horizon
        t0 = time.perf_counter()
        ps, at = self._ps, self._at
        bases = self._rti_feedback(state, info) if cfg.linearisation == "rti" else None
        if bases is None:
            pos_dyn, att_dyn = self._feedback_models(state)
        info["lin_ms"] = (time.perf_counter() - t0) * 1e3

        # Both stages' predictions, condensed now or prepared (then only their free responses are formed here).
        t1 = time.perf_counter()
        w_prev = self._t_pinv @ self._u_prev
        x0_att = np.append(state[at], np.mean(self._u_prev))
        if bases is None:
            y0, m = prediction_matrices(pos_dyn, state[ps], w_prev, self._pos_c, cfg.control_horizon, self._moves)
            att_dyn = _augment_collective(att_dyn)
            y0a, ma = prediction_matrices(att_dyn, x0_att, self._u_prev, self._att_c, cfg.control_horizon, self._moves)
        else:
            d = self._disturbance
            y0, m = bases[0].free_response(state[ps], d[self._d_rows[0][1]]), bases[0].m
            y0a, ma = bases[1].free_response(x0_att, d[self._d_rows[1][1]]), bases[1].m

        # Position stage.
        r = np.zeros((n, 10))
        r[:, 0:3] = ref.position[1 : n + 1]
        r[:, 5:8] = ref.velocity[1 : n + 1]
        tilt = cfg.max_tilt_rad
        span = p.u_max - p.u_min
        w_min = np.array([p.u_min + 0.05 * span, -0.5 * span, -0.5 * span])
        w_max = np.array([p.u_max - 0.05 * span, 0.5 * span, 0.5 * span])
        pos = self._pos_qp.solve(
            m, y0, r.reshape(-1), w_prev, w_min, w_max, np.array([cfg.du_max, 2 * cfg.du_max, 2 * cfg.du_max])
        )
        info.update(pos_qp_ms=pos.solve_ms, pos_qp_iterations=float(pos.iterations))
        if not pos.ok:
            info["qp_ms"] = (time.perf_counter() - t1) * 1e3
            return f"position QP: {pos.status}", None, None
        w_plan = _plan(w_prev, pos.du, n, self._moves)
        z_pred = (y0 + m @ pos.du.reshape(-1)).reshape(n, 10)
        att_plan = np.clip(z_pred[:, 3:5], -tilt, tilt)

        # Attitude stage: follow the attitude plan, the reference yaw and the collective plan.
        ra = np.zeros((na, 6))
        ra[:, 0:2] = att_plan[:na]
        ra[:, 4:6] = z_pred[:na, 8:10]
        ra[:, 2] = _unwrap_near(ref.yaw[1 : na + 1], state[5])
        ra[:, 3] = w_plan[:na, 0]
        u_lo, u_hi = np.full(4, p.u_min), np.full(4, p.u_max)
        att = self._att_qp.solve(ma, y0a, ra.reshape(-1), self._u_prev, u_lo, u_hi, np.full(4, cfg.du_max))
        info.update(att_qp_ms=att.solve_ms, att_qp_iterations=float(att.iterations))
        info["qp_ms"] = (time.perf_counter() - t1) * 1e3
        info["qp_iterations"] = float(pos.iterations + att.iterations)
        positions = np.vstack([state[None, 0:3], z_pred[:, 0:3]])
        if not att.ok:
            return f"attitude QP: {att.status}", None, positions
        # OSQP meets its bounds to its tolerance only: make the limits exact before anything is applied.
        u_plan = np.clip(
            _plan(self._u_prev, np.clip(att.du, -cfg.du_max, cfg.du_max), na, self._moves), p.u_min, p.u_max
        )
        if cfg.linearisation != "current":
            self._trajectory = self._predicted_trajectory(
                state, z_pred, (y0a + ma @ att.du.reshape(-1)).reshape(na, 6), u_plan
            )
        return "solved", u_plan, positions

    def _update_disturbance(
        self, state: FloatArray, x0: FloatArray, u0: FloatArray, a0: FloatArray, b0: FloatArray, c0: FloatArray
    ) -> None:
        """Offset-free prediction: the model's residual on the accelerations, estimated from the last tick.

        f(x̄_0, ū_0) is recovered from the affine term (c = f − A x̄ − B ū). The
        residual is the measured mean acceleration over the last tick (Δv / Ts,
        Δω / Ts) minus the model's (trapezoid of f at both ends under the
        applied input), low-pass filtered with ``disturbance_gain`` and bounded.
        :meth:`_discretise` adds it to the velocity and rate rows of c, fading over the horizon
        as exp(−k Ts / disturbance_tau_s) (a model error that depends on the
        state is not constant along the prediction); with "rti" the prepared
        prediction takes it (:meth:`_prediction_bases`, ``PredictionBasis.free_response``).
        """
        cfg = self.config
        f0 = c0 + a0 @ x0 + b0 @ u0
        self._f_now = (f0, u0, b0)
        if self._last_tick is not None:
            x_prev, f_prev = self._last_tick
            f_end = f0 + b0 @ (self._u_prev - u0)
            residual = (state[6:12] - x_prev[6:12]) / cfg.dt - 0.5 * (f_prev[6:12] + f_end[6:12])
            if np.all(np.isfinite(residual)):
                d = self._disturbance + cfg.disturbance_gain * (residual - self._disturbance)
                self._disturbance = np.clip(d, -cfg.disturbance_max, cfg.disturbance_max)

    def _predicted_trajectory(
        self, state: FloatArray, z_pred: FloatArray, att_pred: FloatArray, u_plan: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The full-state prediction (N, 12) from both stages, for next tick's LTV operating points."""
        n, na = self.config.horizon, self.config.attitude_horizon
        xs = np.repeat(state[None], n, 0)
        xs[:, [0, 1, 2]] = z_pred[:, 0:3]
        xs[:, [6, 7, 8]] = z_pred[:, 5:8]
        xs[:, [3, 4]] = z_pred[:, 3:5]
        xs[:, [9, 10]] = z_pred[:, 8:10]
        xs[:na, 5] = att_pred[:, 2]
        xs[na:, 5] = att_pred[-1, 2]
        us = np.vstack([u_plan, np.repeat(u_plan[-1:], n - na, 0)]) if n > na else u_plan[:n]
        return np.vstack([state[None], xs[:-1]]), us


def move_steps(cfg: MPCConfig) -> NDArray[np.int64]:
    """The step at which each of the Nu input moves takes effect (held until the next).

    "none": steps 0 .. Nu-1 (the paper's control horizon). "quadratic": move
    i >= 1 at step 1 + (i - 1)^2, i.e. 0, 1, 2, 5, 10 for Nu = 5; "triangular":
    i (i + 1) / 2, i.e. 0, 1, 3, 6, 10. Fine early and coarse late, so a plan's
    inputs can still change late in the horizon at the same QP size. Kept
    strictly increasing and inside the shorter of the two horizons.
    """
    i = np.arange(cfg.control_horizon)
    if cfg.move_blocking == "none":
        return i
    steps = i * (i + 1) // 2 if cfg.move_blocking == "triangular" else np.where(i == 0, 0, 1 + (i - 1) ** 2)
    last = min(cfg.horizon, cfg.attitude_horizon)
    return np.maximum(i, np.minimum(steps, last - cfg.control_horizon + i))


def _augment_collective(dyn: DiscreteAffine) -> DiscreteAffine:
    """Append the state U_{k+1} = mean(u_k), so the collective is an output of the condensed form."""
    k, n, m = dyn.bd.shape
    ad = np.zeros((k, n + 1, n + 1))
    ad[:, :n, :n] = dyn.ad
    bd = np.zeros((k, n + 1, m))
    bd[:, :n] = dyn.bd
    bd[:, n] = 1.0 / m
    cd = np.zeros((k, n + 1))
    cd[:, :n] = dyn.cd
    return DiscreteAffine(ad, bd, cd)


def _plan(u_prev: FloatArray, du: FloatArray, n: int, moves: NDArray[np.int64]) -> FloatArray:
    """Absolute inputs for n steps from Nu increments, each from its move's step on (held after the last)."""
    u = u_prev + np.cumsum(du, axis=0)
    return np.asarray(u[move_counts(n, len(u), moves) - 1], dtype=np.float64)


def _unwrap_near(yaw: FloatArray, current: float) -> FloatArray:
    """Reference yaw shifted by whole turns to lie near the current yaw."""
    yaw = np.unwrap(np.asarray(yaw, dtype=np.float64))
    return yaw - 2 * math.pi * round((float(yaw[0]) - current) / (2 * math.pi))
