"""The shared metrics against exact answers, on flights built by hand."""

from __future__ import annotations

import numpy as np
import pytest

from nnmpc_controller.analysis.metrics import (
    CRASH_DISTANCE_M,
    SETTLE_S,
    attitude_error,
    fallback_ticks,
    percentiles,
    position_error,
    tracking_rmse,
)
from nnmpc_controller.flight import Flight


def offset_flight(k: int = 100) -> Flight:
    """A flight 0.3 m (3-4-0 scaled) off its reference for the first half, 0.1 m for the second."""
    t = np.arange(k) * 0.1
    states = np.zeros((k, 12))
    states[:, 0:3] = np.column_stack([t, np.zeros(k), np.full(k, 2.0)])
    reference = states[:, 0:3].copy()
    reference[: k // 2, 0:2] += (0.18, 0.24)
    reference[k // 2 :, 0:2] += (0.06, 0.08)
    return Flight(t, states, np.zeros((k, 4)), reference=reference, reference_yaw=np.zeros(k))


def test_the_shared_constants() -> None:
    assert SETTLE_S == 5.0 and CRASH_DISTANCE_M == 10.0


def test_position_error_and_rmse_are_exact() -> None:
    fl = offset_flight()
    err = position_error(fl)
    assert np.allclose(err[:50], 0.3, atol=1e-12) and np.allclose(err[50:], 0.1, atol=1e-12)
    assert tracking_rmse(fl) == pytest.approx(np.sqrt((0.09 + 0.01) / 2), abs=1e-12)
    assert tracking_rmse(fl, after=SETTLE_S) == pytest.approx(0.1, abs=1e-12)  # t >= 5 s is ticks 50..99


def test_attitude_error_wraps_yaw_and_counts_tilt() -> None:
    fl = offset_flight(4)
    states = fl.states.copy()
    states[:, 5] = [np.pi - 0.1, 0.0, 0.0, 0.0]
    states[1, 3], states[1, 4] = 0.03, 0.04
    yaw_ref = np.array([-np.pi + 0.1, 0.0, 0.0, 0.5])
    err = attitude_error(Flight(fl.t, states, fl.commands, reference=fl.reference, reference_yaw=yaw_ref))
    assert err == pytest.approx([0.2, 0.05, 0.0, 0.5], abs=1e-12)  # across the ±π seam the error is 0.2, not 2π - 0.2


def test_fallback_ticks_counts_levels_above_zero_and_ignores_nan() -> None:
    t, states, commands = np.arange(5) * 0.1, np.zeros((5, 12)), np.zeros((5, 4))
    assert fallback_ticks(Flight(t, states, commands)) == 0  # no levels recorded
    levels = np.array([0.0, 1.0, np.nan, 4.0, 0.0])
    assert fallback_ticks(Flight(t, states, commands, fallback_levels=levels)) == 2


def test_percentiles_scale_the_samples() -> None:
    out = percentiles([float(v) for v in range(101)], 1e3)
    assert out == {"p50": 50_000.0, "p99": 99_000.0, "max": 100_000.0, "n": 101}
