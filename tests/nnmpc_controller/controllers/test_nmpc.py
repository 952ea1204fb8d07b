"""The nonlinear MPC baselines (controllers/nmpc/): exact models, exact derivatives, real IPOPT solves."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop, horizon_from_trajectory
from nnmpc_controller.analysis.metrics import tracking_rmse
from nnmpc_controller.controllers import MPCConfig
from nnmpc_controller.controllers.nmpc import (
    SUCCESS_STATUSES,
    NeuralTickMap,
    NMPCConfig,
    NonlinearMPC,
    casadi_neural_dynamics,
    casadi_physics_dynamics,
    make_nmpc_node,
    make_nmpc_nominal,
    rk4_function,
)
from nnmpc_controller.learning.artifact import load_artifact
from nnmpc_controller.learning.neural_ode import ModelConfig, NeuralModel, Normalisation
from quad_common import Horizon, QuadParams, hover_state, rk4_step, state_derivative
from traj_gen import make_trajectory

P = QuadParams()
HOVER_REF = horizon_from_trajectory(make_trajectory("hover"), 0.0, 21, 0.1)  # hold (0, 0, 3), yaw 0


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States with attitudes well inside +-pi/2 and speeds/rates of a few units; inputs across the range."""
    x = np.concatenate(
        [
            rng.uniform(-5, 5, (n, 3)),
            rng.uniform(-0.8, 0.8, (n, 3)),
            rng.uniform(-4, 4, (n, 3)),
            rng.uniform(-2, 2, (n, 3)),
        ],
        1,
    )
    return x, rng.uniform(0.0, 9.0, (n, 4))


def _random_network(structure: str, seed: int, hidden: tuple[int, ...] = (8, 8)) -> NeuralModel:
    rng = np.random.default_rng(seed)
    config = ModelConfig(structure=structure, hidden=hidden)
    sizes, n_out = config.layer_sizes, config.n_outputs
    norm = Normalisation(
        tuple(rng.normal(0, 1, 13)),
        tuple(rng.uniform(0.5, 2, 13)),
        tuple(rng.normal(0, 1, n_out)),
        tuple(rng.uniform(0.5, 2, n_out)),
    )
    layers = [
        (rng.normal(0, 1 / math.sqrt(sizes[i]), (sizes[i + 1], sizes[i])), rng.normal(0, 0.3, sizes[i + 1]))
        for i in range(len(sizes) - 1)
    ]
    return NeuralModel(config, norm, layers, model_id=f"random-{structure}")


@pytest.fixture(scope="module")
def shipped() -> NeuralModel:
    return load_artifact().model


@pytest.fixture(scope="module")
def nominal() -> NonlinearMPC:
    return make_nmpc_nominal(P, 0.1)


@pytest.fixture(scope="module")
def node(shipped: NeuralModel) -> NonlinearMPC:
    return make_nmpc_node(P, 0.1, shipped)


# -- the models in the CasADi graph ---------------------------------------------------------------


@pytest.mark.parametrize("params", [P, P.aero_off], ids=["aero", "aero_off"])
def test_casadi_physics_equals_the_simulator_dynamics(params: QuadParams):
    x, u = ca.SX.sym("x", 12), ca.SX.sym("u", 4)
    f = ca.Function("f", [x, u], [casadi_physics_dynamics(params)(x, u)])
    xs, us = _random_states(np.random.default_rng(0), 50)
    for xi, ui in zip(xs, us):
        np.testing.assert_allclose(np.asarray(f(xi, ui)).ravel(), state_derivative(xi, ui, params), rtol=0, atol=1e-12)


@pytest.mark.parametrize("which", ["shipped-graybox", "random-blackbox", "random-graybox"])
def test_casadi_neural_dynamics_equal_the_model(which: str, shipped: NeuralModel):
    model = shipped if which == "shipped-graybox" else _random_network(which.split("-")[1], seed=3)
    x, u = ca.MX.sym("x", 12), ca.MX.sym("u", 4)
    f = ca.Function("f", [x, u], [casadi_neural_dynamics(model)(x, u)])
    xs, us = _random_states(np.random.default_rng(1), 40)
    got = np.asarray(f.map(len(xs))(xs.T, us.T)).T
    np.testing.assert_allclose(got, model.f(xs, us), rtol=0, atol=1e-9)


# -- the numpy tick map: values and exact derivatives against CasADi's AD of the same graph ---------


@pytest.mark.parametrize(
    "which, substeps",
    [("shipped-graybox", 1), ("random-blackbox", 1), ("random-graybox", 2), ("random-blackbox", 2)],
)
def test_tick_map_value_jacobian_and_hessian_match_casadi_ad(which: str, substeps: int, shipped: NeuralModel):
    model = shipped if which == "shipped-graybox" else _random_network(which.split("-")[1], seed=5)
    tick = NeuralTickMap(model, 0.1, substeps)
    x, u, lam = ca.MX.sym("x", 12), ca.MX.sym("u", 4), ca.MX.sym("lam", 12)
    step = rk4_function(casadi_neural_dynamics(model), 0.1, substeps, ca.MX)(x, u)
    zeta = ca.vertcat(x, u)
    ref = ca.Function("ref", [x, u, lam], [step, ca.jacobian(step, zeta), ca.hessian(ca.dot(lam, step), zeta)[0]])
    rng = np.random.default_rng(2)
    xs, us = _random_states(rng, 4)
    lams = rng.normal(0, 1, (4, 12))
    value, jac, hess = tick.step(xs, us), tick.jacobian(xs, us), tick.hessian(xs, us, lams)
    for i in range(len(xs)):
        f_ref, j_ref, h_ref = (np.asarray(v) for v in ref(xs[i], us[i], lams[i]))
        scale = max(1.0, float(np.abs(h_ref).max()))
        np.testing.assert_allclose(value[i], f_ref.ravel(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(jac[i], j_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(hess[i], h_ref, rtol=0, atol=1e-10 * scale)
    # The batched value is the RK4 of NeuralModel.f itself.
    np.testing.assert_allclose(value, model.predict(xs, us[:, None, :], 0.1, substeps)[:, 1], rtol=0, atol=1e-12)


def test_nlp_hessian_of_the_numpy_backend_equals_casadi_ad_of_the_graph():
    # The Hessian of the Lagrangian IPOPT receives: cost part plus sum_k lam_k^T d2 F_k,
    # assembled by the callbacks, against CasADi's own AD of the network-in-graph NLP.
    model = _random_network("graybox", seed=7)
    config = NMPCConfig(horizon=4)
    fast = make_nmpc_node(P, 0.1, model, config)
    graph = make_nmpc_node(P, 0.1, model, config, backend="casadi")
    rng = np.random.default_rng(4)
    nw, npar = 16 * 4, 12 + 4 + 12 * 4
    w, p, lam_g = rng.normal(0, 0.5, nw), rng.normal(0, 0.5, npar), rng.normal(0, 1, nw)
    got, want = (np.asarray(ca.densify(c._solver.get_function("nlp_hess_l")(w, p, 1.3, lam_g))) for c in (fast, graph))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
    assert np.all(np.tril(got, -1) == 0)  # IPOPT's upper-triangle convention
    # And both solve the same problem to the same input.
    state = hover_state((0.3, -0.2, 2.8))
    outs = [c.compute(state, HOVER_REF) for c in (fast, graph)]
    assert all(o.info["solver_ok"] == 1.0 for o in outs)
    np.testing.assert_allclose(outs[0].u, outs[1].u, rtol=0, atol=1e-6)


# -- solves --------------------------------------------------------------------------------------


def test_hover_equilibrium_of_the_nominal_model_gives_exact_hover(nominal: NonlinearMPC):
    nominal.reset()
    out = nominal.compute(hover_state((0, 0, 3)), HOVER_REF)
    assert nominal.last_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    np.testing.assert_allclose(out.u, np.full(4, P.hover_input), rtol=0, atol=1e-4)
    assert set(out.info) == {"solve_ms", "nlp_iterations", "fallback_level", "solver_ok"}
    assert all(isinstance(v, float) for v in out.info.values())
    assert out.info["solver_ok"] == 1.0 and out.info["fallback_level"] == 0.0
    assert out.predicted_positions is not None and out.predicted_positions.shape == (21, 3)
    np.testing.assert_allclose(out.predicted_positions, np.tile([0.0, 0.0, 3.0], (21, 1)), atol=1e-6)


@pytest.mark.parametrize("du_max", [3.0, 0.5])
def test_far_from_the_reference_inputs_respect_bounds_and_rate_limit(du_max: float):
    ctrl = make_nmpc_nominal(P, 0.1, NMPCConfig(du_max=du_max))
    state = hover_state((5.0, -3.0, 1.0))
    state[3:6] = (0.4, -0.3, 0.5)  # tilted and turned
    state[6:9] = (1.0, 0.5, -1.0)
    u_prev = np.full(4, P.hover_input)  # what a reset controller takes as last input
    steps = []
    for _ in range(6):
        out = ctrl.compute(state, HOVER_REF)
        assert out.info["solver_ok"] == 1.0, ctrl.last_status
        assert np.all(out.u >= P.u_min) and np.all(out.u <= P.u_max)
        steps.append(np.max(np.abs(out.u - u_prev)))
        assert steps[-1] <= du_max + 1e-6
        u_prev = out.u
        state = rk4_step(state, out.u, 0.1, P.aero_off)
    if du_max == 0.5:
        assert max(steps) > du_max - 1e-3  # the rate limit was active, so the check above means something


def test_failed_solves_walk_down_the_fallback_ladder():
    # tol = 1e-2: the exact hover equilibrium passes IPOPT's test at iteration 0, so
    # the first tick succeeds even with max_iter = 1; far from it, every solve fails.
    ctrl = make_nmpc_nominal(P, 0.1, NMPCConfig(max_iter=1, tol=1e-2))
    first = ctrl.compute(hover_state((0, 0, 3)), HOVER_REF)
    assert first.info["solver_ok"] == 1.0 and first.info["nlp_iterations"] == 0.0
    displaced = hover_state((1.0, -1.0, 2.0))
    levels = []
    for _ in range(5):
        out = ctrl.compute(displaced, HOVER_REF)
        assert ctrl.last_status == "Maximum_Iterations_Exceeded"
        assert out.info["solver_ok"] == 0.0 and out.predicted_positions is None
        assert np.all(np.isfinite(out.u)) and np.all(out.u >= P.u_min) and np.all(out.u <= P.u_max)
        levels.append(out.info["fallback_level"])
    assert levels == [1.0, 2.0, 3.0, 4.0, 4.0]
    # Levels 1-3 replay the accepted (hover) plan; level 4 is the hover-hold controller.
    nan_state = displaced.copy()
    nan_state[4] = np.nan
    out = ctrl.compute(nan_state, HOVER_REF)
    assert ctrl.last_status == "invalid_state" and out.info["fallback_level"] == 4.0
    assert np.all(np.isfinite(out.u))


def test_every_command_carries_the_solver_status(nominal: NonlinearMPC):
    # A solved tick reports IPOPT's return status; a forced failure (max_iter = 1 far
    # from the hover equilibrium: deterministic) carries its status through the
    # fallback, which the node's diagnostic message prints ("fallback level 1: ...").
    nominal.reset()
    solved = nominal.compute(hover_state((0, 0, 3)), HOVER_REF)
    assert solved.status == "Solve_Succeeded" == nominal.last_status and solved.status in SUCCESS_STATUSES
    ctrl = make_nmpc_nominal(P, 0.1, NMPCConfig(max_iter=1, tol=1e-2))
    assert ctrl.compute(hover_state((0, 0, 3)), HOVER_REF).status == "Solve_Succeeded"
    failed = ctrl.compute(hover_state((1.0, -1.0, 2.0)), HOVER_REF)
    assert failed.info["fallback_level"] == 1.0 and failed.info["solver_ok"] == 0.0
    assert failed.status == "Maximum_Iterations_Exceeded" == ctrl.last_status
    nan_state = hover_state((0, 0, 3))
    nan_state[0] = np.nan
    assert ctrl.compute(nan_state, HOVER_REF).status == "invalid_state"


def test_non_finite_state_on_a_fresh_controller_is_finite(nominal: NonlinearMPC):
    nominal.reset()
    state = hover_state((0, 0, 3))
    state[7] = np.inf
    out = nominal.compute(state, HOVER_REF)
    assert nominal.last_status == "invalid_state"
    assert np.all(np.isfinite(out.u)) and out.info["solver_ok"] == 0.0
    nominal.reset()


def test_yaw_reference_is_taken_on_the_measured_turn(nominal: NonlinearMPC):
    state = hover_state((0, 0, 3), yaw=2 * math.pi + 0.1)
    h = HOVER_REF
    ref = nominal.reference_states(
        state, Horizon(h.stamp_ns, h.dt, h.position, h.velocity, h.acceleration, np.full(21, 0.1))
    )
    np.testing.assert_allclose(ref[:, 5], 2 * math.pi + 0.1)
    np.testing.assert_allclose(ref[:, 0:3], np.tile([0, 0, 3.0], (20, 1)))


def _fly_recording(ctrl: NonlinearMPC, trajectory: str, duration: float, plant: QuadParams):
    """fly_closed_loop, also returning each tick's info."""
    infos: list[dict[str, float]] = []
    compute = ctrl.compute

    def spy(state, ref):
        out = compute(state, ref)
        infos.append(out.info)
        return out

    ctrl.compute = spy  # type: ignore[method-assign]
    try:
        return fly_closed_loop(ctrl, make_trajectory(trajectory), duration, plant), infos
    finally:
        del ctrl.compute


def test_nominal_nmpc_tracks_rd1_on_its_own_model(nominal: NonlinearMPC):
    # On the aero-free plant the prediction model is exact, so what is left is the
    # Q/R trade-off and the start 1 m below the reference. Measured (8 s flight):
    # RMSE after 5 s 0.048 m, largest error after 5 s 0.080 m, all 80 ticks solved.
    # The bound, 0.1 m, leaves a factor of 2 and is a third of the same controller's
    # RMSE on the aerodynamic plant (0.30 m), so it does detect a model mismatch.
    log, infos = _fly_recording(nominal, "rd1", 8.0, P.aero_off)
    assert all(i["solver_ok"] == 1.0 for i in infos)
    assert tracking_rmse(log, after=5.0) < 0.1


def test_nmpc_node_flies_rd1_on_the_true_plant(node: NonlinearMPC, shipped: NeuralModel):
    # The first 3 s of rd1 on the aerodynamic plant, from 1 m below at rest: every
    # tick solved by IPOPT on the learned model. Measured position error: 1.0 m at
    # the start, 1.48 m at 1 s (the reference runs away while the craft climbs),
    # 0.42 m at 2 s, 0.34 m at 3 s. The bound, 0.6 m over the last 0.5 s, leaves a
    # factor of about 1.8 and still fails a controller that has not caught up.
    assert node.model_id == shipped.model_id and node.name == "nmpc-node"
    log, infos = _fly_recording(node, "rd1", 3.0, P)
    assert all(i["solver_ok"] == 1.0 for i in infos)
    assert np.all(np.isfinite(log.commands))
    errors = np.linalg.norm(log.states[:, 0:3] - log.reference, axis=1)
    assert errors[-5:].max() < 0.6


# -- configuration --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"horizon": 0}, "horizon"),
        ({"dt": -0.1}, "'dt'"),
        ({"q_weights": (1.0,) * 11}, "q_weights.*11 values"),
        ({"q_weights": 1.0}, "q_weights.*sequence of 12"),
        ({"r_weights": (0.1, 0.1, -0.1, 0.1)}, "r_weights"),
        ({"du_max": float("nan")}, "du_max"),
        ({"rk4_substeps": 1.5}, "rk4_substeps"),
        ({"max_cpu_time_s": 0.0}, "max_cpu_time_s"),
        ({"hessian": "bfgs"}, "hessian.*known: exact"),
    ],
)
def test_invalid_config_is_named(kwargs: dict, match: str):
    with pytest.raises(ValueError, match=match):
        NMPCConfig(**kwargs)


def test_defaults_shared_with_the_cascade_mpc_come_from_mpc_config():
    shared, cfg = MPCConfig(), NMPCConfig()
    assert (cfg.horizon, cfg.dt, cfg.du_max) == (shared.horizon, shared.dt, shared.du_max) == (20, 0.1, 3.0)
    assert cfg.q_weights == (*shared.q_position, *shared.q_attitude, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert cfg.q_weights == (1.5, 5.0, 5.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # the paper's Q
    assert cfg.r_weights == (shared.r_input,) * 4 == (0.1, 0.1, 0.1, 0.1)


def test_factories_check_their_arguments(shipped: NeuralModel):
    with pytest.raises(ValueError, match="differs from the controller's tick dt"):
        make_nmpc_nominal(P, 0.05, NMPCConfig(dt=0.1))
    with pytest.raises(ValueError, match="backend 'torch'"):
        make_nmpc_node(P, 0.1, shipped, backend="torch")
    with pytest.raises(ValueError, match="NeuralModel"):
        NonlinearMPC("x", 42, P)  # type: ignore[arg-type]
    ctrl = make_nmpc_nominal(P, 0.1)
    assert ctrl.name == "nmpc-nominal" and ctrl.model_id == "physics-nominal-A_k=0"
    assert make_nmpc_node(P, 0.1).model_id == load_artifact().model_id  # None: the shipped default


# -- any vehicle ----------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.1, 0.05])
def test_the_paper_keeps_its_nmpc_defaults_at_any_rate(dt: float):
    assert NMPCConfig.for_vehicle(P, dt) == NMPCConfig(dt=dt)
    assert NMPCConfig.for_vehicle(P, dt, horizon_s=1.0) == NMPCConfig(dt=dt, horizon=round(1.0 / dt))


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_another_vehicle_gets_a_horizon_in_seconds_and_its_input_range_per_second(hummingbird: QuadParams, dt: float):
    cfg = NMPCConfig.for_vehicle(hummingbird, dt)
    span = 5.57e-06 * 1500.0**2  # 12.5325 N per rotor, 0 to full thrust
    scale = (0.1 / dt) * 9.0 / span
    assert cfg.horizon == round(0.5 / dt) and cfg.dt == dt
    assert cfg.du_max == pytest.approx(3.0 / scale, rel=1e-12)  # a third of the range per 0.1 s, as the paper's
    assert cfg.du_max / dt == pytest.approx(3.0 / 0.1 * span / 9.0, rel=1e-12)
    assert cfg.r_weights == pytest.approx((0.1 * scale**2,) * 4, rel=1e-12)
    assert cfg.q_weights == (1.5, 5.0, 5.0, 0.1, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # a tenth of the pull to level
    assert NMPCConfig.for_vehicle(hummingbird, dt, horizon_s=1.0).horizon == round(1.0 / dt)
    with pytest.raises(ValueError, match="horizon_s"):
        NMPCConfig.for_vehicle(hummingbird, dt, horizon_s=0.0)


def test_hover_of_another_vehicle_is_its_own_hover_input(hummingbird: QuadParams, offset):
    """Warm from hover_u (not the mean) at the hover equilibrium, zero input change is optimal, per rotor."""
    ref = horizon_from_trajectory(make_trajectory("hover"), 0.0, 26, 0.02)
    for params in (hummingbird, offset.to_quad_params()):
        ctrl = make_nmpc_nominal(params, 0.02)
        assert ctrl.config == NMPCConfig.for_vehicle(params, 0.02)
        out = ctrl.compute(hover_state((0, 0, 3)), ref)
        assert out.status in SUCCESS_STATUSES
        np.testing.assert_allclose(out.u, params.hover_u, rtol=0, atol=1e-8)


def test_nominal_nmpc_tracks_a_2_m_s_circle_on_the_hummingbird(hummingbird: QuadParams):
    """2 s at 50 Hz (0.5 s horizon) from rest on the circle's start, the builtin plant (its own model, exactly).
    Measured: RMSE 9.3 mm, worst 15.5 mm, every tick solved (the paper's R, carried over per second of input
    change, against the paper's Q with x weighted 1.5 and y, z 5: the error is along x)."""
    ctrl = make_nmpc_nominal(hummingbird, 0.02)
    trajectory = make_trajectory("circle", speed=2.0)
    log = fly_closed_loop(
        ctrl, trajectory, 2.0, hummingbird, dt=0.02, horizon=26, initial_state=trajectory.start_state(drop=0.0)
    )
    assert len(log.t) == 100 and not log.fallback_levels.any()
    assert tracking_rmse(log) < 0.015
    assert np.linalg.norm(log.states[:, 0:3] - log.reference, axis=1).max() < 0.025


def test_nmpc_nominal_s_cold_start_from_1_m_below_converges_on_the_hummingbird_at_100_hz():
    """With no weight at all on roll and pitch the NLP was degenerate: 1000 IPOPT iterations from this start."""
    from nnmpc_controller.analysis.harness import horizon_from_trajectory
    from quad_common import load_vehicle
    from quad_common.params import reference_steps
    from traj_gen import make_trajectory

    params = load_vehicle("hummingbird").to_quad_params()
    ctrl = make_nmpc_nominal(params, 0.01)
    trajectory = make_trajectory("circle", speed=4.0)
    out = ctrl.compute(
        trajectory.start_state(), horizon_from_trajectory(trajectory, 0.0, reference_steps(0.01) + 1, 0.01)
    )
    assert out.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and out.info["nlp_iterations"] <= 20
