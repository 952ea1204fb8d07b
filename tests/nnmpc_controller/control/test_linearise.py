"""Linearisation about a moving operating point and its exact zero-order-hold discretisation."""

from __future__ import annotations

import numpy as np

from nnmpc_controller.control.linearise import discretise_zoh, linearise
from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.learning.neural_ode import rollout
from quad_common import QuadParams, hover_state

RNG = np.random.default_rng(8)


class LinearModel:
    def __init__(self, a, b, c):
        self.a, self.b, self.c = a, b, c

    def f(self, x, u):
        return x @ self.a.T + u @ self.b.T + self.c

    def jacobians(self, x, u):
        batch = np.shape(x)[:-1]
        return np.broadcast_to(self.a, (*batch, *self.a.shape)), np.broadcast_to(self.b, (*batch, *self.b.shape))


def fine_step(model, x, u, dt, n=2000):
    return rollout(model.f, x[None], u[None, None], dt, n, lambda xs: xs[-1])[0]


def test_zoh_is_exact_on_an_affine_system() -> None:
    a = RNG.normal(0, 1, (5, 5))
    b = RNG.normal(0, 1, (5, 2))
    c = RNG.normal(0, 1, 5)
    model = LinearModel(a, b, c)
    x, u = RNG.normal(0, 1, 5), RNG.normal(0, 1, 2)
    d = linearise(model, RNG.normal(0, 1, 5), RNG.normal(0, 1, 2), 0.1)  # any operating point: the model is affine
    assert np.abs(d.step(x, u) - fine_step(model, x, u, 0.1)).max() < 1e-10
    # and for a tiny step it is Euler: A_d = I + A dt, B_d = B dt, c_d = c dt to first order
    small = discretise_zoh(a, b, c, 1e-6)
    assert np.allclose(small.ad, np.eye(5) + a * 1e-6, atol=1e-11)
    assert np.allclose(small.bd, b * 1e-6, atol=1e-11) and np.allclose(small.cd, c * 1e-6, atol=1e-11)


def test_the_affine_term_makes_a_moving_point_predict_its_own_next_state() -> None:
    """At a non-equilibrium (x̄, ū) of the quadrotor, the linear model from x̄ lands where the nonlinear one does, to O(dt²)."""
    params = QuadParams()
    model = PhysicsModel(params)
    x_bar = hover_state((1, 2, 3))
    x_bar[3:6] = [0.2, -0.1, 0.3]
    x_bar[6:9] = [2.0, -1.0, 0.5]
    x_bar[9:12] = [0.3, -0.2, 0.1]
    u_bar = np.array([5.5, 4.0, 4.5, 6.0])
    truth = fine_step(model, x_bar, u_bar, 0.1)
    d = linearise(model, x_bar, u_bar, 0.1)
    err = np.abs(d.step(x_bar, u_bar) - truth).max()
    drift = np.abs(truth - x_bar).max()
    assert err < 0.02 * drift, (err, drift)
    no_affine = d.ad @ x_bar + d.bd @ u_bar  # what an equilibrium linearisation would predict
    assert np.abs(no_affine - truth).max() > 10 * err


def test_linearising_along_a_horizon_equals_point_by_point() -> None:
    model = PhysicsModel(QuadParams())
    xs = np.repeat(hover_state((0, 0, 3))[None], 6, 0) + RNG.normal(0, 0.1, (6, 12))
    us = 4.9 + RNG.normal(0, 0.5, (6, 4))
    batch = linearise(model, xs, us, 0.1)
    assert batch.ad.shape == (6, 12, 12) and batch.bd.shape == (6, 12, 4) and batch.cd.shape == (6, 12)
    for k in range(6):
        one = linearise(model, xs[k], us[k], 0.1)
        assert np.allclose(one.ad, batch.ad[k], atol=1e-12) and np.allclose(one.cd, batch.cd[k], atol=1e-12)


def test_batched_expm_agrees_with_scipy() -> None:
    from scipy.linalg import expm

    from nnmpc_controller.control.linearise import expm_batched

    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.3, 3.0, 40.0):  # no squaring up to several squarings
        mats = scale * rng.standard_normal((5, 11, 11))
        got = expm_batched(mats)
        for m, g in zip(mats, got):
            want = expm(m)
            assert np.max(np.abs(g - want)) <= 1e-12 * max(1.0, np.max(np.abs(want))), scale
    assert np.all(np.isnan(expm_batched(np.full((2, 3, 3), np.nan))))
