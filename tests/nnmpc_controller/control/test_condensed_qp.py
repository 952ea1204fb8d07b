"""The condensed QP of eqs. (18)-(22): predictions, the closed-form solution, KKT conditions, statuses by name."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.control.condensed_qp import (
    CondensedQP,
    move_counts,
    prediction_basis,
    prediction_matrices,
    shift_matrix,
)
from nnmpc_controller.control.linearise import DiscreteAffine

RNG = np.random.default_rng(21)
N, NU, NX, M, P = 8, 4, 4, 2, 2


def ltv_system() -> tuple[DiscreteAffine, np.ndarray]:
    ad = np.eye(NX) + 0.1 * RNG.normal(0, 1, (N, NX, NX))
    bd = 0.1 * RNG.normal(0, 1, (N, NX, M))
    cd = 0.05 * RNG.normal(0, 1, (N, NX))
    c_out = RNG.normal(0, 1, (P, NX))
    return DiscreteAffine(ad, bd, cd), c_out


def test_prediction_matrices_reproduce_a_simulation_of_the_affine_ltv_model() -> None:
    dyn, c_out = ltv_system()
    x0, u_prev = RNG.normal(0, 1, NX), RNG.normal(0, 1, M)
    du = RNG.normal(0, 1, (NU, M))
    y0, m_mat = prediction_matrices(dyn, x0, u_prev, c_out, NU)
    x, u, ys = x0, u_prev.copy(), []
    for k in range(N):
        if k < NU:
            u = u + du[k]  # then held after the control horizon
        x = dyn.ad[k] @ x + dyn.bd[k] @ u + dyn.cd[k]
        ys.append(c_out @ x)
    assert np.abs(y0 + m_mat @ du.reshape(-1) - np.concatenate(ys)).max() < 1e-12


def test_move_blocking_predictions_hold_each_move_until_the_next() -> None:
    dyn, c_out = ltv_system()
    x0, u_prev = RNG.normal(0, 1, NX), RNG.normal(0, 1, M)
    du = RNG.normal(0, 1, (NU, M))
    steps = np.array([0, 1, 3, 6])
    y0, m_mat = prediction_matrices(dyn, x0, u_prev, c_out, NU, steps)
    x, u, ys = x0, u_prev.copy(), []
    for k in range(N):
        if k in steps:
            u = u + du[list(steps).index(k)]
        x = dyn.ad[k] @ x + dyn.bd[k] @ u + dyn.cd[k]
        ys.append(c_out @ x)
    assert np.abs(y0 + m_mat @ du.reshape(-1) - np.concatenate(ys)).max() < 1e-12


@pytest.mark.parametrize("steps", [None, np.array([0, 1, 3, 6])])
def test_a_prediction_basis_gives_the_prediction_of_any_initial_state_and_disturbance_later(steps) -> None:
    """prediction_basis before x0 and d are known, then Y0 = y_const + y_x x0 + y_d d: equal to
    prediction_matrices with d's effect d_map[k] d in each step's affine term, and the same M; and it
    reproduces a simulation (the real-time iteration's preparation and feedback)."""
    dyn, c_out = ltv_system()
    x0, u_prev, d = RNG.normal(0, 1, NX), RNG.normal(0, 1, M), RNG.normal(0, 1, 3)
    d_map = 0.1 * RNG.normal(0, 1, (N, NX, 3))
    basis = prediction_basis(dyn, u_prev, c_out, NU, steps, d_map)
    folded = DiscreteAffine(dyn.ad, dyn.bd, dyn.cd + d_map @ d)
    y0, m_mat = prediction_matrices(folded, x0, u_prev, c_out, NU, steps)
    np.testing.assert_allclose(basis.free_response(x0, d), y0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(basis.m, m_mat, rtol=0, atol=1e-12)
    x, ys = x0, []
    for k in range(N):
        x = folded.ad[k] @ x + folded.bd[k] @ u_prev + folded.cd[k]  # the free response: u held at u_prev
        ys.append(c_out @ x)
    np.testing.assert_allclose(basis.free_response(x0, d), np.concatenate(ys), rtol=0, atol=1e-12)
    none = prediction_basis(dyn, u_prev, c_out, NU, steps, np.zeros((N, NX, 0)))  # no disturbance
    np.testing.assert_allclose(
        none.free_response(x0, np.zeros(0)), prediction_matrices(dyn, x0, u_prev, c_out, NU, steps)[0], atol=1e-12
    )


@pytest.mark.parametrize("output_bounds", [False, True])
def test_a_hessian_set_before_the_tick_solves_exactly_what_a_plain_solve_does(output_bounds) -> None:
    """set_hessian(M) ahead of solve(M, ...) (the real-time iteration) against solve alone on a twin QP:
    the same OSQP calls, so the same solutions bit for bit over ticks of changing M and Y0."""
    dyn, c_out = ltv_system()
    weights = (np.ones(N * P), np.full(NU * M, 0.1))
    plain, early = (CondensedQP(N * P, NU, M, *weights, polish=False, output_bounds=output_bounds) for _ in range(2))
    u_prev = np.zeros(M)
    y_bounds = (np.full(N * P, -50.0), np.full(N * P, 50.0)) if output_bounds else ()
    bounds = (u_prev, np.full(M, -2.0), np.full(M, 2.0), np.full(M, 0.5), *y_bounds)
    for _ in range(5):
        dyn = DiscreteAffine(dyn.ad + 0.01 * RNG.normal(0, 1, dyn.ad.shape), dyn.bd, dyn.cd)
        y0, m_mat = prediction_matrices(dyn, RNG.normal(0, 1, NX), u_prev, c_out, NU)
        ref = RNG.normal(0, 1, N * P)
        early.set_hessian(m_mat)
        assert early._prepared is not None and early._prepared.m is m_mat
        a, b = plain.solve(m_mat, y0, ref, *bounds), early.solve(m_mat, y0, ref, *bounds)
        assert early._prepared is None  # the prepared one was used (and sent with q and the bounds)
        assert a.status == b.status == "solved"
        np.testing.assert_array_equal(a.du, b.du)
    # A Hessian set for another M is not used: solve computes the one of the M it is given.
    early.set_hessian(m_mat)
    y0, m_new = prediction_matrices(DiscreteAffine(2.0 * dyn.ad, dyn.bd, dyn.cd), np.ones(NX), u_prev, c_out, NU)
    np.testing.assert_array_equal(early.solve(m_new, y0, ref, *bounds).du, plain.solve(m_new, y0, ref, *bounds).du)


@pytest.mark.parametrize("steps", [None, np.array([0, 1, 3, 6]), np.array([0, 1, 2, 5])])
def test_the_warm_start_is_the_plan_shifted_by_one_tick(steps) -> None:
    du = RNG.normal(0, 1, (NU, M))
    counts = move_counts(N + 1, NU, steps)
    plan = np.cumsum(du, 0)[counts - 1]  # inputs (relative to u_prev) at steps 0..N
    shifted = (np.kron(shift_matrix(NU, steps), np.eye(M)) @ du.reshape(-1)).reshape(NU, M)
    relative = plan - plan[0]  # the shifted plan starts from the input applied at step 0
    new_plan = np.cumsum(shifted, 0)[move_counts(N, NU, steps) - 1]
    at = np.arange(N)[np.isin(np.arange(N), steps if steps is not None else np.arange(NU))]
    np.testing.assert_allclose(new_plan[at], relative[at + 1], atol=1e-12)


def problem():
    dyn, c_out = ltv_system()
    x0, u_prev = RNG.normal(0, 1, NX), RNG.normal(0, 0.2, M)
    y0, m_mat = prediction_matrices(dyn, x0, u_prev, c_out, NU)
    ref = RNG.normal(0, 1, N * P)
    q = RNG.uniform(0.5, 2.0, N * P)
    r = np.full(NU * M, 0.1)
    return m_mat, y0, ref, u_prev, q, r


def test_unconstrained_solution_is_the_closed_form_one() -> None:
    m_mat, y0, ref, u_prev, q, r = problem()
    qp = CondensedQP(N * P, NU, M, q, r, eps=1e-9)
    big = np.full(M, 1e6)
    res = qp.solve(m_mat, y0, ref, u_prev, -big, big, big)
    assert res.ok and res.status == "solved"
    exact = np.linalg.solve(m_mat.T @ (q[:, None] * m_mat) + np.diag(r), m_mat.T @ (q * (ref - y0)))
    assert np.abs(res.du.reshape(-1) - exact).max() < 1e-6


def test_constrained_solution_meets_the_kkt_conditions() -> None:
    m_mat, y0, ref, u_prev, q, r = problem()
    ref = ref * 20  # far away: the bounds must bind
    qp = CondensedQP(N * P, NU, M, q, r, eps=1e-9, output_bounds=True)
    u_min, u_max, du_max = np.full(M, -1.0), np.full(M, 1.0), np.full(M, 0.3)
    y_min, y_max = y0 - 0.5, y0 + 0.5  # feasible at du = 0
    res = qp.solve(m_mat, y0, ref, u_prev, u_min, u_max, du_max, y_min, y_max)
    assert res.ok
    p, qv, a, lo, hi = qp.matrices(m_mat, y0, ref, u_prev, u_min, u_max, du_max, y_min, y_max)
    x = res.du.reshape(-1)
    # dual from OSQP is not returned by solve(); recover it by least squares on the active set and check KKT
    ax = a @ x
    tol = 1e-6
    assert np.all(ax >= lo - tol) and np.all(ax <= hi + tol)  # primal feasibility
    active = (ax <= lo + 1e-6) | (ax >= hi - 1e-6)
    assert active.any()  # the bounds do bind
    grad = p @ x + qv
    y_act, *_ = np.linalg.lstsq(a[active].T, -grad, rcond=None)
    assert np.abs(a[active].T @ y_act + grad).max() < 1e-5 * max(1.0, np.abs(grad).max())  # stationarity
    at_upper = ax[active] >= hi[active] - 1e-6
    assert np.all(y_act[at_upper] >= -1e-6) and np.all(y_act[~at_upper] <= 1e-6)  # dual sign: complementarity

    # and it is optimal: no feasible random perturbation does better
    def cost(v):
        return 0.5 * v @ p @ v + qv @ v

    for _ in range(200):
        trial = x + RNG.normal(0, 0.05, x.size)
        if np.all(a @ trial >= lo) and np.all(a @ trial <= hi):
            assert cost(trial) >= cost(x) - 1e-9


def test_input_limits_hold_through_the_cumulative_sum() -> None:
    m_mat, y0, ref, u_prev, q, r = problem()
    qp = CondensedQP(N * P, NU, M, q, r, eps=1e-8)
    res = qp.solve(m_mat, y0, ref * 50, u_prev, np.full(M, -0.5), np.full(M, 0.5), np.full(M, 10.0))
    u = u_prev + np.cumsum(res.du, axis=0)
    assert res.ok and np.all(u >= -0.5 - 1e-5) and np.all(u <= 0.5 + 1e-5)


def test_statuses_are_reported_by_name_and_setup_happens_once() -> None:
    m_mat, y0, ref, u_prev, q, r = problem()
    qp = CondensedQP(N * P, NU, M, q, r, output_bounds=True)
    big = np.full(M, 1e3)
    small = np.full(M, 0.01)
    infeasible = qp.solve(m_mat, y0, ref, u_prev, -big, big, small, y0 + 100.0, y0 + 101.0)  # unreachable outputs
    assert not infeasible.ok and infeasible.status == "primal infeasible"
    crossed = qp.solve(m_mat, y0, ref, u_prev, -big, big, big, np.full(N * P, 1.0), np.full(N * P, -1.0))
    assert crossed.status.startswith("invalid bounds") and np.all(np.isnan(crossed.du))
    nan_ref = qp.solve(m_mat, y0, ref * np.nan, u_prev, -big, big, big, y0 - 1, y0 + 1)
    assert nan_ref.status == "non-finite problem data"
    few = CondensedQP(N * P, NU, M, q, r, max_iter=1, eps=1e-12)
    assert few.solve(m_mat, y0, ref, u_prev, -big, big, big).status == "maximum iterations reached"
    ok = qp.solve(m_mat, y0, ref, u_prev, -big, big, big, np.full(N * P, -1e6), np.full(N * P, 1e6))
    assert ok.ok and qp.setups == 1
    with pytest.raises(ValueError, match="R needs"):
        CondensedQP(N * P, NU, M, q, r[:-1])


def test_a_ctrl_c_that_osqp_caught_while_solving_is_given_back_to_python(monkeypatch) -> None:
    """OSQP takes SIGINT during a solve and returns "interrupted": the solve re-raises it (a node then stops).

    Under Python's own SIGINT handler, set here: in one fresh-clone run of the whole suite (not reproduced in
    the same tests run alone or in order) the signal raised nothing, as it does under another handler."""
    import signal
    from types import SimpleNamespace

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    qp = CondensedQP(6, 2, 1, np.ones(6), np.ones(2))
    interrupted = SimpleNamespace(
        x=np.zeros(2),
        info=SimpleNamespace(status_val=qp._sigint_status, status="interrupted by user", iter=3, obj_val=0.0),
    )
    monkeypatch.setattr(qp._solver, "solve", lambda raise_error=False: interrupted)
    m_mat = np.ones((6, 2))
    try:
        with pytest.raises(KeyboardInterrupt):
            qp.solve(m_mat, np.zeros(6), np.zeros(6), np.zeros(1), np.full(1, -1.0), np.full(1, 1.0), np.full(1, 1.0))
    finally:
        signal.signal(signal.SIGINT, previous)
