"""The NNMPC (cascade MPC on the linearised neural ODE) in process: exact answers, limits, the fallback ladder.

Real OSQP and the shipped model throughout. The graph-level checks (DDS,
watchdog, parameters) are in ``test_nnmpc_node.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import fallback_ticks, tracking_rmse
from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.controllers import ControllerOptions, MPCConfig, make_controller
from nnmpc_controller.controllers.cascade_mpc import CascadeMPC
from nnmpc_controller.controllers.fallback import hold_position_horizon
from nnmpc_controller.learning.artifact import load_artifact
from quad_common import Horizon, QuadParams, hover_state
from traj_gen import make_trajectory

P = QuadParams()
NO_BUDGET_MS = 1e5  # comparisons of two controllers' commands: no tick of either may fall back for its time


@pytest.fixture(scope="module")
def shipped():
    return load_artifact().model


def _hold(position=(0.0, 0.0, 3.0), n=21):
    return hold_position_horizon(hover_state(position), 0, 0.1, n)


@pytest.mark.parametrize("linearisation", ["current", "ltv", "rti"])
def test_oracle_at_its_equilibrium_commands_exactly_hover(linearisation):
    """At the true model's hover equilibrium with a hold reference, Δu = 0 is optimal: u = m g / 4 k."""
    mpc = CascadeMPC(PhysicsModel(P), P, MPCConfig(linearisation=linearisation, qp_eps=1e-8, qp_max_iter=20000))
    state = hover_state((1.0, -2.0, 3.0))
    for _ in range(5):
        out = mpc.compute(state, _hold((1.0, -2.0, 3.0)))
        assert out.status == "solved"
        np.testing.assert_allclose(out.u, P.hover_input, atol=1e-6)
    np.testing.assert_allclose(out.predicted_positions, np.tile([1.0, -2.0, 3.0], (21, 1)), atol=1e-6)


def test_hover_holds_with_the_shipped_model(shipped):
    """20 s at hover, starting 1 m below: after 5 s within 5 cm (measured 0.020 m RMSE; the model's own
    hover bias is what is left), every command finite and in [0, 9], never a fallback."""
    # The wall-clock budget off: a tick over 50 ms on a busy machine would be a fallback (seen once in CI, at
    # tick 1), and this test is about the control, not the machine's speed.
    mpc = CascadeMPC(shipped, P, MPCConfig(time_budget_ms=1e5))
    levels = []
    compute = mpc.compute
    mpc.compute = lambda s, r: (out := compute(s, r), levels.append(out.info["fallback_level"]))[0]
    log = fly_closed_loop(mpc, make_trajectory("hover"), 20.0, P)
    assert tracking_rmse(log, after=5.0) < 0.05
    assert np.all(np.isfinite(log.commands)) and log.commands.min() >= 0.0 and log.commands.max() <= 9.0
    assert max(levels) == 0


def test_rd1_with_the_shipped_model_beats_the_nominal_linear_mpc(shipped):
    """rd1, aerodynamics on, 30 s. Measured RMSE after 5 s: NNMPC 0.069 m, the same MPC on the true model
    0.074 m, on the nominal model 0.44 m. Bound: 0.12 m, under a third of the nominal MPC's error."""
    log = fly_closed_loop(CascadeMPC(shipped, P), make_trajectory("rd1"), 30.0, P)
    rmse = tracking_rmse(log, after=5.0)
    nominal = tracking_rmse(
        fly_closed_loop(CascadeMPC(PhysicsModel(P.aero_off), P), make_trajectory("rd1"), 30.0, P), after=5.0
    )
    assert rmse < 0.12 and rmse < nominal / 3, (rmse, nominal)


def test_commands_respect_the_input_and_rate_limits_far_from_the_reference(shipped):
    mpc = CascadeMPC(shipped, P)
    state = np.r_[5.0, -4.0, 1.0, 0.4, -0.3, 0.5, 2.0, -1.0, 0.5, 0.3, -0.2, 0.1]
    u_prev = np.full(4, P.hover_input)
    for _ in range(10):
        out = mpc.compute(state, _hold())
        assert out.status == "solved"
        assert np.all(out.u >= P.u_min - 1e-9) and np.all(out.u <= P.u_max + 1e-9)
        assert np.all(np.abs(out.u - u_prev) <= mpc.config.du_max + 1e-4)
        u_prev = out.u


def _force_failures(mpc: CascadeMPC) -> None:
    """Swap in the same QPs with one OSQP iteration: a real 'maximum iterations reached' every tick."""
    weak = CascadeMPC(mpc.model, mpc.params, MPCConfig(qp_max_iter=1, qp_eps=1e-12))
    mpc._pos_qp, mpc._att_qp = weak._pos_qp, weak._att_qp


def test_forced_qp_failure_walks_down_every_fallback_level(shipped):
    mpc = CascadeMPC(shipped, P)
    traj = make_trajectory("rd1")
    state = traj.start_state()
    first = mpc.compute(state, horizon_from_trajectory(traj, 0.0, 21, 0.1))
    assert first.status == "solved" and first.info["fallback_level"] == 0
    plan = mpc._ladder._plan.copy()
    _force_failures(mpc)
    for level in (1, 2, 3):
        out = mpc.compute(state, horizon_from_trajectory(traj, 0.1 * level, 21, 0.1))
        assert "maximum iterations" in out.status and out.info["fallback_level"] == level
        np.testing.assert_array_equal(out.u, plan[level])  # the last good plan, shifted; never the raw solver vector
    from nnmpc_controller.controllers import braking_horizon

    hold = make_controller("geometric", P)
    moving = state.copy()
    moving[6:9] = (1.5, 0.5, 0.0)
    for tick in range(3):  # then hover-hold, for as long as it takes
        out = mpc.compute(moving, horizon_from_trajectory(traj, 0.4 + 0.1 * tick, 21, 0.1))
        assert out.info["fallback_level"] == 4 and np.all(np.isfinite(out.u))
        assert np.all(out.u >= P.u_min) and np.all(out.u <= P.u_max)
        # hover-hold is the geometric controller braking at 2 m/s^2 from where the vehicle was when the
        # ladder got there, then holding where it stops
        expected = hold.compute(moving, braking_horizon(moving, 0, tick * 100_000_000, 0.1, 21, 2.0)).u
        np.testing.assert_allclose(out.u, expected, atol=1e-9)
    fresh = CascadeMPC(shipped, P)
    mpc._pos_qp, mpc._att_qp = fresh._pos_qp, fresh._att_qp
    assert mpc.compute(state, _hold(tuple(state[0:3]))).info["fallback_level"] == 0  # a good solve clears the ladder


def test_a_tick_over_its_time_budget_is_a_failure(shipped):
    mpc = CascadeMPC(shipped, P, MPCConfig(time_budget_ms=1e-3))  # no tick takes under a microsecond
    out = mpc.compute(hover_state((0, 0, 3)), _hold())
    assert out.status.startswith("over time budget") and out.info["fallback_level"] == 4  # no plan yet: hover-hold


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_gives_a_finite_command(shipped, bad):
    mpc = CascadeMPC(shipped, P)
    mpc.compute(hover_state((0, 0, 3)), _hold())
    state = hover_state((0, 0, 3))
    state[4] = bad
    out = mpc.compute(state, _hold())
    assert out.status == "non-finite state" and out.info["fallback_level"] == 1
    assert np.all(np.isfinite(out.u))


def test_a_short_reference_is_held_at_its_last_point(shipped):
    mpc = CascadeMPC(shipped, P)
    out = mpc.compute(hover_state((0, 0, 3)), _hold(n=3))
    assert out.status == "solved" and out.predicted_positions.shape == (21, 3)


@pytest.mark.parametrize(
    "field,value,word",
    [
        ("horizon", 0, "horizon"),
        ("control_horizon", 30, "control_horizon"),
        ("q_position", (1.0, 2.0), "q_position"),
        ("r_input", 0.0, "r_input"),
        ("du_max", float("nan"), "du_max"),
        ("linearisation", "exact", "linearisation"),
        ("max_tilt_rad", 2.0, "max_tilt_rad"),
        ("horizon", 2.5, "horizon"),
        ("move_blocking", "sparse", "move_blocking"),
        ("disturbance_gain", 1.5, "disturbance_gain"),
        ("q_rate_track", -1.0, "q_rate_track"),
        ("horizon", 10, "attitude_horizon"),
    ],  # the default attitude horizon 20 would outrun the position plan
)
def test_invalid_mpc_settings_are_refused_by_name(field, value, word):
    with pytest.raises(ValueError, match=word):
        MPCConfig(**{field: value})


def test_registry_builds_every_mpc_from_options(shipped):
    opts = ControllerOptions(model=shipped, mpc=MPCConfig(horizon=12, attitude_horizon=12))
    nn = make_controller("nnmpc", P, 0.1, opts)
    oracle = make_controller("mpc-oracle", P, 0.1, opts)
    assert nn.name == "nnmpc" and nn.model_id == shipped.model_id and nn.config.horizon == 12
    assert oracle.name == "mpc-oracle" and "physics-true" in oracle.model_id
    assert make_controller("nnmpc", P).model_id == load_artifact().model_id  # None: the shipped default


def test_braking_horizon_is_constant_deceleration_to_rest_then_holds():
    from nnmpc_controller.controllers import braking_horizon

    state = hover_state((1.0, 2.0, 3.0))
    state[5], state[6:9] = 0.3, (3.0, -4.0, 0.0)  # 5 m/s; at 2 m/s^2 it stops after 2.5 s and 6.25 m
    h = braking_horizon(state, 0, 0, 0.1, 41, 2.0)
    direction = np.array([0.6, -0.8, 0.0])
    t = 0.1 * np.arange(41)
    tau = np.minimum(t, 2.5)
    np.testing.assert_allclose(h.position, state[0:3] + (5.0 * tau - tau**2)[:, None] * direction, atol=1e-12)
    np.testing.assert_allclose(h.velocity, (5.0 - 2.0 * tau)[:, None] * direction, atol=1e-12)
    np.testing.assert_allclose(h.position[-1], state[0:3] + 6.25 * direction, atol=1e-12)  # v0|v0| / 2a
    np.testing.assert_allclose(h.acceleration[t < 2.4] @ direction, -2.0, atol=1e-12)
    assert np.all(h.acceleration[t > 2.6] == 0.0)
    np.testing.assert_allclose(
        np.diff(h.position, axis=0), 0.05 * (h.velocity[1:] + h.velocity[:-1]), atol=1e-12
    )  # consistent
    assert np.all(h.yaw == 0.3)
    later = braking_horizon(state, 0, 1_000_000_000, 0.1, 11, 2.0)  # the same profile, seen 1 s later
    np.testing.assert_allclose(later.position, h.position[10:21], atol=1e-12)
    rest = braking_horizon(hover_state((1.0, 2.0, 3.0)), 0, 0, 0.1, 5, 2.0)
    np.testing.assert_array_equal(rest.position, np.repeat([[1.0, 2.0, 3.0]], 5, 0))
    with pytest.raises(ValueError, match="deceleration"):
        braking_horizon(state, 0, 0, 0.1, 5, 0.0)


@pytest.mark.parametrize("fault_tick", [88, 95, 137])
def test_one_second_of_solver_failure_at_speed_does_not_lose_the_vehicle(shipped, fault_tick):
    """Every tick over budget for 1 s on R_d1 (1.9 m/s): the ladder, then the MPC again; the vehicle comes back.

    With hover-hold as a step to the latched point, the geometric controller saturated the rotors and
    these three fault times lost the vehicle (final error 14 to 22 m); with the braking hold all 15
    fault times tried came back (final error <= 0.11 m). The excursion after the MPC resumes is still
    4 to 10 m (README, Known limitations), so the bound is on coming back, 10 s later.
    """
    from dataclasses import replace

    mpc = CascadeMPC(shipped, P)
    normal = mpc.config
    ticks = iter(range(10**6))
    compute = mpc.compute

    def faulty(state, ref):
        k = next(ticks)
        mpc.config = replace(normal, time_budget_ms=1e-3) if fault_tick <= k < fault_tick + 10 else normal
        return compute(state, ref)

    mpc.compute = faulty
    traj = make_trajectory("rd1")
    log = fly_closed_loop(mpc, traj, (fault_tick + 10) * 0.1 + 15.0, P)
    error = np.linalg.norm(log.states[-1, 0:3] - traj(log.t[-1]).position)
    assert error < 0.3, error
    # The log records the ladder tick by tick: the shifted plans (1, 2, 3), then hover-hold, and fresh solutions before.
    assert log.fallback_levels[fault_tick : fault_tick + 10].tolist() == [1, 2, 3, 4, 4, 4, 4, 4, 4, 4]
    assert not log.fallback_levels[:fault_tick].any() and fallback_ticks(log) >= 10


def _first_commands(reference, ticks=3):
    """The oracle MPC's commands over a few ticks from the same state, with the same reference each tick."""
    mpc = CascadeMPC(PhysicsModel(P), P, MPCConfig(time_budget_ms=1e5))
    state = hover_state((0.2, -0.1, 2.9))
    outs = [mpc.compute(state, reference) for _ in range(ticks)]
    assert all(out.status == "solved" for out in outs)
    return np.array([out.u for out in outs]), outs[-1].predicted_positions


def test_a_reference_at_half_the_tick_gives_the_same_command_as_at_the_tick():
    """The horizon's dt is read, as the NMPC reads it: 41 points 0.05 s apart are the 21 points 0.1 s apart."""
    traj = make_trajectory("rd1")
    at_tick = horizon_from_trajectory(traj, 1.0, 21, 0.1)
    at_half = horizon_from_trajectory(traj, 1.0, 41, 0.05)
    u_tick, path_tick = _first_commands(at_tick)
    u_half, path_half = _first_commands(at_half)
    np.testing.assert_allclose(u_half, u_tick, rtol=0, atol=1e-9)
    np.testing.assert_allclose(path_half, path_tick, rtol=0, atol=1e-9)


def _ramp(dt, n, v=(1.0, -0.5, 0.2), stamp_ns=0):
    """Constant-velocity motion from (0, 0, 3), sampled n times dt apart (linear: resampling it is exact)."""
    t = dt * np.arange(n)[:, None]
    return Horizon(stamp_ns, dt, np.array([0.0, 0.0, 3.0]) + t * v, np.tile(v, (n, 1)), np.zeros((n, 3)), np.zeros(n))


def test_a_reference_at_another_dt_is_not_read_as_one_tick_apart():
    coarse = _ramp(0.2, 11)  # 2 s at 0.2 s spacing
    u_coarse, _ = _first_commands(coarse)
    u_tick, _ = _first_commands(_ramp(0.1, 21))  # the same 2 s at the tick
    np.testing.assert_allclose(u_coarse, u_tick, rtol=0, atol=1e-9)
    as_if_tick = _ramp(0.1, 11, v=(2.0, -1.0, 0.4))  # the same points read as 0.1 s apart: twice as fast
    np.testing.assert_array_equal(as_if_tick.position, coarse.position)
    misread, _ = _first_commands(as_if_tick)
    assert np.max(np.abs(misread - u_tick)) > 1e-2


def test_oracle_starts_from_each_rotors_hover_input(offset):
    """A vehicle whose hover is uneven: reset to hover_u, at its hover equilibrium Δu = 0 stays optimal."""
    params = offset.to_quad_params()
    mpc = make_controller("mpc-oracle", params, 0.02)
    out = mpc.compute(hover_state((0.0, 0.0, 3.0)), hold_position_horizon(hover_state((0.0, 0.0, 3.0)), 0, 0.02, 21))
    assert out.status == "solved"
    np.testing.assert_allclose(out.u, params.hover_u, rtol=0.0, atol=1e-9)


def test_the_horizon_in_seconds_sets_both_step_counts_at_any_tick():
    from nnmpc_controller.controllers.cascade_mpc import MPCConfig, MPCConfigError

    at_100_hz = MPCConfig(dt=0.01, horizon_s=0.5)
    assert (at_100_hz.horizon, at_100_hz.attitude_horizon, at_100_hz.control_horizon) == (50, 50, 5)
    at_10_hz = MPCConfig(dt=0.1, horizon_s=2.0)
    assert (at_10_hz.horizon, at_10_hz.attitude_horizon) == (20, 20)
    assert MPCConfig(dt=0.1, horizon_s=0.1).control_horizon == 2  # two steps at least, the moves within them
    assert MPCConfig().horizon_s == 0.0 and MPCConfig().horizon == 20  # 0: the step counts as given
    with pytest.raises(MPCConfigError) as info:
        MPCConfig(horizon_s=-1.0)
    assert info.value.name == "horizon_s"


@pytest.mark.parametrize("rate_hz", [50.0, 100.0])
def test_another_vehicle_s_model_error_estimate_fades_over_six_horizons_the_paper_s_over_0_3_s(rate_hz) -> None:
    """MPCConfig.for_vehicle: the paper's vehicle keeps every paper setting; any other holds its residual estimate
    over its 0.5 s horizon (time constant 6 horizons: e^(-1/6) of it left at the horizon's end)."""
    from nnmpc_controller.controllers.cascade_mpc import DISTURBANCE_HOLD_HORIZONS
    from quad_common import load_vehicle

    dt = 1.0 / rate_hz
    assert MPCConfig.for_vehicle(P, dt) == MPCConfig(dt=dt)
    assert MPCConfig(dt=dt).disturbance_tau_s == 0.3
    cfg = MPCConfig.for_vehicle(load_vehicle("hummingbird").to_quad_params(), dt)
    assert cfg.horizon * dt == pytest.approx(0.5, abs=1e-12)
    assert cfg.disturbance_tau_s == pytest.approx(DISTURBANCE_HOLD_HORIZONS * 0.5, abs=1e-12) == 3.0
    assert np.exp(-cfg.horizon * dt / cfg.disturbance_tau_s) == pytest.approx(np.exp(-1 / 6), rel=1e-12)


@pytest.mark.parametrize(("rate_hz", "stride"), [(50.0, 2), (100.0, 5)])
def test_another_vehicle_is_linearised_every_0_05_s_the_paper_s_at_every_step(rate_hz, stride) -> None:
    from nnmpc_controller.controllers.cascade_mpc import VEHICLE_LINEARISATION_SPACING_S, MPCConfigError
    from quad_common import load_vehicle

    dt = 1.0 / rate_hz
    assert MPCConfig.for_vehicle(P, dt).linearisation_spacing_s == 0.0
    assert MPCConfig.for_vehicle(P, dt).linearisation_stride == 1
    assert MPCConfig.for_vehicle(P, dt).linearisation == "ltv"  # the paper's, and its recorded experiments'
    cfg = MPCConfig.for_vehicle(load_vehicle("hummingbird").to_quad_params(), dt)
    assert cfg.linearisation_spacing_s == VEHICLE_LINEARISATION_SPACING_S == 0.05
    assert cfg.linearisation_stride == stride  # round(0.05 / dt): 2.5 rounds to 2 at 50 Hz
    assert cfg.linearisation == "rti"  # prepared after the command
    assert MPCConfig(dt=0.1, linearisation_spacing_s=0.01).linearisation_stride == 1  # below a tick: every step
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(MPCConfigError) as info:
            MPCConfig(linearisation_spacing_s=bad)
        assert info.value.name == "linearisation_spacing_s"


def test_a_point_held_over_its_block_is_that_point_s_zoh_with_the_faded_estimate_in_each_step_s_c() -> None:
    """CascadeMPC._discretise on 3 points for 7 steps (stride 3) against the exact ZOH of each step's own
    affine model: point idx[k]'s A and B, its c plus e^(-k Ts / tau) d (the estimate on the velocity rows)."""
    from nnmpc_controller.control.linearise import discretise_zoh

    cfg = MPCConfig(dt=0.01, horizon=7, attitude_horizon=7, linearisation_spacing_s=0.03, disturbance_tau_s=0.02)
    mpc = CascadeMPC(PhysicsModel(P.aero_off), P, cfg)
    rng = np.random.default_rng(5)
    a, b, c = rng.normal(size=(3, 10, 10)), rng.normal(size=(3, 10, 3)), rng.normal(size=(3, 10))
    d = np.concatenate([np.zeros(5), rng.normal(size=5)])
    idx = np.array([0, 0, 0, 1, 1, 1, 2])
    fade = np.exp(-np.arange(7) * 0.01 / 0.02)
    want = discretise_zoh(a[idx], b[idx], c[idx] + fade[:, None] * d, 0.01)
    got = mpc._discretise(a, b, c, d, idx)
    for name in ("ad", "bd", "cd"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-12)
    without = mpc._discretise(a, b, c, None, idx)
    np.testing.assert_allclose(without.cd, discretise_zoh(a[idx], b[idx], c[idx], 0.01).cd, rtol=0, atol=1e-12)
    assert np.max(np.abs(got.cd - without.cd)) > 1e-4  # the estimate does enter


class _AffineModel:
    """ẋ = A x + B u + c, constant: its linearisation at any point is the model itself."""

    name = model_id = "affine"

    def __init__(self, model: PhysicsModel, x: np.ndarray, u: np.ndarray) -> None:
        a, b = model.jacobians(x, u)
        self._a, self._b, self._c = a, b, model.f(x, u) - a @ x - b @ u

    def f(self, x, u):
        return np.asarray(x) @ self._a.T + np.asarray(u) @ self._b.T + self._c

    def jacobians(self, x, u):
        batch = np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1])
        return np.broadcast_to(self._a, (*batch, 12, 12)).copy(), np.broadcast_to(self._b, (*batch, 12, 4)).copy()


def test_on_an_affine_model_linearising_every_5th_step_commands_what_every_step_does() -> None:
    """Held linearisation points change nothing where the Jacobians do not change: 20 ticks at 100 Hz on the
    true plant, with the model-error estimate at work (the model is the nominal one's hover linearisation)."""
    model = _AffineModel(PhysicsModel(P.aero_off), hover_state((0.0, 0.0, 2.0)), np.array(P.hover_u))
    flights = {}
    for spacing in (0.0, 0.05):
        cfg = MPCConfig(dt=0.01, horizon_s=0.5, linearisation_spacing_s=spacing)
        mpc = CascadeMPC(model, P, cfg)
        assert mpc.config.linearisation_stride == (5 if spacing else 1)
        flights[spacing] = fly_closed_loop(mpc, make_trajectory("rd1"), 0.2, P, dt=0.01, horizon=51)
        assert np.max(np.abs(mpc._disturbance)) > 1e-3  # the estimate is not zero
    np.testing.assert_allclose(flights[0.05].commands, flights[0.0].commands, rtol=0, atol=1e-6)


def test_every_5th_step_of_the_prediction_is_linearised_and_each_step_uses_its_block_s_point() -> None:
    model = PhysicsModel(P.aero_off)
    mpc = CascadeMPC(model, P, MPCConfig(dt=0.01, horizon_s=0.48, linearisation_spacing_s=0.05))
    xs = np.repeat(hover_state((0.0, 0.0, 2.0))[None], 48, 0)
    xs[:, 6] = np.linspace(0.0, 4.0, 48)  # a different operating point at every step
    us = np.repeat(np.array(P.hover_u)[None], 48, 0) + np.linspace(0.0, 1.0, 48)[:, None]
    a, b, c, x_op, u_op, idx = mpc._linearise(xs, us)
    np.testing.assert_array_equal(x_op, xs[::5])
    np.testing.assert_array_equal(u_op, us[::5])
    np.testing.assert_array_equal(idx, np.minimum(np.arange(48) // 5, 9))  # 10 points: 0, 5, ..., 45
    a_want, b_want = model.jacobians(xs[::5], us[::5])
    np.testing.assert_array_equal(a, a_want)
    np.testing.assert_array_equal(b, b_want)
    np.testing.assert_allclose(
        c,
        model.f(xs[::5], us[::5]) - np.einsum("kij,kj->ki", a, xs[::5]) - np.einsum("kij,kj->ki", b, us[::5]),
        atol=1e-12,
    )
    held = mpc._linearise(np.repeat(xs[:1], 48, 0), np.repeat(us[:1], 48, 0))
    assert len(held[0]) == 1 and np.all(held[5] == 0)  # one operating point: linearised once, used at every step


def _rti_pair(dt: float, vehicle: str | None, **settings):
    """An "ltv" and an "rti" NNMPC with the shipped model of the paper's vehicle (10 Hz, every step
    linearised) or of another vehicle (its defaults: a point every 5th step at 100 Hz), with ``settings``."""
    from dataclasses import replace

    from quad_common import load_vehicle

    v = load_vehicle(vehicle) if vehicle else None
    params = v.to_quad_params() if v else P
    # No time budget in these comparisons: under load, a tick over it is a fallback in one and not the other.
    base = replace(MPCConfig.for_vehicle(params, dt), time_budget_ms=NO_BUDGET_MS, **settings)
    options = ControllerOptions(vehicle=v, plant="rotorpy" if v else "builtin")
    return params, [
        make_controller("nnmpc", params, dt, replace(options, mpc=replace(base, linearisation=m)))
        for m in ("ltv", "rti")
    ]


@pytest.mark.parametrize(
    ("dt", "vehicle", "stride", "settings"),
    [
        (0.1, None, 1, {}),
        (0.01, "hummingbird", 5, {}),
        # 7 points for 20 steps and a 7-step attitude stage: as many points as that stage's steps, by chance
        (0.1, None, 3, {"linearisation_spacing_s": 0.3, "attitude_horizon": 7}),
    ],
)
def test_rti_commands_what_ltv_does_when_the_measured_state_is_the_predicted_one(dt, vehicle, stride, settings) -> None:
    """ "rti" linearises at the state the last tick predicted, "ltv" at the measured one. Measured = predicted
    (fed back here), both take the same points, and the commands agree to rounding: the residual estimate's
    Γ d added after the ZOH equals the ZOH with d inside the affine term. A state off the prediction does
    change the command (the two modes differ where they should)."""
    params, (ltv, rti) = _rti_pair(dt, vehicle, **settings)
    assert ltv.config.linearisation_stride == rti.config.linearisation_stride == stride
    traj = make_trajectory("rd1" if vehicle is None else "circle", **({} if vehicle is None else {"speed": 4.0}))
    state = traj.start_state()
    for k in range(8):
        ref = horizon_from_trajectory(traj, k * dt, ltv.config.horizon + 1, dt)
        a, b = ltv.compute(state, ref), rti.compute(state, ref)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9 * (params.u_max - params.u_min))
        assert ("prepare_ms" in b.info) == (k > 0)  # the first tick has no prediction to prepare along
        np.testing.assert_allclose(rti._trajectory[0][1], ltv._trajectory[0][1], rtol=0, atol=1e-9)
        state = ltv._trajectory[0][1].copy()  # next tick's measurement: what both predicted (to rounding)
    assert np.max(np.abs(ltv._disturbance)) > 1e-4  # the estimate is at work
    off = state + np.r_[np.zeros(6), 0.3, -0.2, 0.1, 0.2, -0.2, 0.1]  # velocity and rates off the prediction
    ref = horizon_from_trajectory(traj, 8 * dt, ltv.config.horizon + 1, dt)
    assert np.max(np.abs(ltv.compute(off, ref).u - rti.compute(off, ref).u)) > 1e-6


class _WithoutPrepare:
    """A controller shown without its prepare(): the harness then leaves the preparation to compute()."""

    def __init__(self, mpc: CascadeMPC) -> None:
        self.mpc = mpc

    def reset(self) -> None:
        self.mpc.reset()

    def compute(self, state, ref):
        return self.mpc.compute(state, ref)


def test_rti_commands_are_the_same_whether_or_not_prepare_ran_before_the_tick(shipped) -> None:
    """The node and the harness call prepare() after each command; without it compute() prepares itself.
    30 closed-loop ticks on rd1: the same commands bit for bit, and the node's way reports its preparation
    as done before the tick, the harness its time apart from the tick's."""
    cfg = MPCConfig(linearisation="rti", time_budget_ms=NO_BUDGET_MS)  # the lazy one's ticks are longer
    early, lazy = CascadeMPC(shipped, P, cfg), CascadeMPC(shipped, P, cfg)
    traj = make_trajectory("rd1")
    flags: list[float | None] = []
    compute = early.compute

    def compute_and_note(state, ref):
        out = compute(state, ref)
        flags.append(out.info.get("prepared_early"))
        return out

    early.compute = compute_and_note  # type: ignore[method-assign]
    flights = {
        name: fly_closed_loop(mpc, traj, 3.0, P) for name, mpc in (("early", early), ("lazy", _WithoutPrepare(lazy)))
    }
    np.testing.assert_array_equal(flights["early"].commands, flights["lazy"].commands)
    assert flags[0] is None and all(f == 1.0 for f in flags[1:])
    prepared = flights["early"].diagnostics["prepare_ms"]
    assert len(prepared) == 30 and np.all(prepared > 0.0) and "prepare_ms" not in flights["lazy"].diagnostics
    assert fallback_ticks(flights["lazy"]) == 0
    # Tracking as "ltv"'s: 3e-5 apart here (1.41058 against 1.41054 m, the 1 m climb from below included;
    # 30 s on rd1 and rd2 agree to 4 digits, rd3 1.3423 against 1.3400 m). 1e-3 is far below what matters.
    ltv = fly_closed_loop(CascadeMPC(shipped, P, MPCConfig(time_budget_ms=NO_BUDGET_MS)), traj, 3.0, P)
    assert tracking_rmse(flights["lazy"]) == pytest.approx(tracking_rmse(ltv), rel=1e-3)


def test_rti_after_a_fallback_or_a_reset_linearises_at_the_measured_state_again(shipped) -> None:
    mpc = CascadeMPC(shipped, P, MPCConfig(linearisation="rti"))
    state, ref = hover_state((0.0, 0.0, 3.0)), _hold()
    assert "prepare_ms" not in mpc.compute(state, ref).info
    assert "prepare_ms" in mpc.compute(state, ref).info
    mpc.prepare()
    assert mpc._prepared is not None
    mpc.reset()
    assert mpc._prepared is None and "prepare_ms" not in mpc.compute(state, ref).info
    _force_failures(mpc)
    assert mpc.compute(state, ref).info["fallback_level"] > 0
    mpc.prepare()  # nothing to prepare along: the failed tick left no prediction
    assert mpc._prepared is None


def test_rti_whose_preparation_fails_linearises_at_the_measured_state_as_ltv_does(shipped) -> None:
    """Any exception in prepare() is kept, not raised, and not retried for the same prediction: the tick is
    linearised at the measured state, exactly as "ltv" does it, and says so."""
    ltv = CascadeMPC(shipped, P, MPCConfig(time_budget_ms=NO_BUDGET_MS))
    rti = CascadeMPC(shipped, P, MPCConfig(linearisation="rti", time_budget_ms=NO_BUDGET_MS))
    traj = make_trajectory("rd1")
    state, calls = traj.start_state(), []
    for k in range(2):
        ref = horizon_from_trajectory(traj, 0.1 * k, 21, 0.1)
        np.testing.assert_array_equal(ltv.compute(state, ref).u, rti.compute(state, ref).u)  # tick 0: no prediction

        def failing(*args, **kwargs):
            calls.append(1)
            raise RuntimeError("a model that fails")

        rti._prediction_bases = failing  # type: ignore[method-assign]
        state = state + 0.01
    assert len(calls) == 1  # tick 1 prepared (lazily) along tick 0's prediction, and failed
    rti.prepare()  # as the node does after tick 1's command: along tick 1's prediction, and fails
    rti.prepare()  # already failed for this prediction: not tried again
    assert len(calls) == 2 and "RuntimeError" in rti._prepared.error and "a model that fails" in rti.last_prepare_error
    ref = horizon_from_trajectory(traj, 0.2, 21, 0.1)
    a, b = ltv.compute(state, ref), rti.compute(state, ref)
    assert b.status == "solved" and b.info["prepare_failed"] == 1.0
    np.testing.assert_array_equal(a.u, b.u)
