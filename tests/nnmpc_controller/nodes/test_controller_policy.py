"""The controller node's per-tick decisions without rclpy: which reference, the hold, the watchdog, the diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nnmpc_controller.controllers import ControlOutput, braking_horizon
from nnmpc_controller.nodes.controller_policy import (
    HOLD_SETTLE_S,
    OdometryWatch,
    PositionHold,
    diagnostic_values,
    path_points,
    reference_case,
    run_controller,
    tick_horizon,
)
from quad_common import Horizon, QuadParams, hover_state

P = QuadParams()
DT = 0.1
DT_NS = round(DT * 1e9)


def _horizon(stamp_ns: int, n: int = 3) -> Horizon:
    z = np.zeros((n, 3))
    return Horizon(stamp_ns, DT, np.tile([1.0, 2.0, 3.0], (n, 1)), z, z, np.zeros(n))


@pytest.mark.parametrize(
    "t_ns,stamp_ns,force,case",
    [
        (0, 0, False, "fresh"),
        (DT_NS, 2 * DT_NS, False, "fresh"),  # a reference from the future is the tick's own
        (DT_NS, 0, False, None),  # wait for the tick's own
        (DT_NS, 0, True, "late"),
        (1_000_000_001, 0, False, "stale"),  # older than the 1 s timeout, forced or not
        (1_000_000_000, 0, True, "late"),  # exactly the timeout: not yet stale
    ],
)
def test_reference_case(t_ns, stamp_ns, force, case):
    assert reference_case(t_ns, _horizon(stamp_ns), 1.0, force) == case


def test_without_any_reference_a_forced_tick_holds():
    assert reference_case(0, None, 1.0, force=False) is None
    assert reference_case(0, None, 1.0, force=True) == "missing"


def test_the_hold_brakes_from_the_moving_vehicle_then_latches_once_slow():
    hold = PositionHold(DT, 2.0)
    moving = hover_state((1.0, 2.0, 3.0))
    moving[6] = 1.0
    h = hold.horizon(moving, 0, 5)
    np.testing.assert_array_equal(h.position, braking_horizon(moving, 0, 0, DT, 5, 2.0).position)
    moved = hover_state((1.1, 2.0, 3.0))
    moved[6] = 0.8  # still fast: braking starts afresh from here
    hold.horizon(moved, DT_NS, 5)
    np.testing.assert_array_equal(hold.state, moved)
    slow = hover_state((1.2, 2.0, 3.0))
    hold.horizon(slow, 2 * DT_NS, 5)  # at rest: latched here ...
    h = hold.horizon(hover_state((1.5, 2.0, 3.0)), 3 * DT_NS, 5)  # ... and held, not following the vehicle
    np.testing.assert_array_equal(h.position, np.repeat([[1.2, 2.0, 3.0]], 5, 0))
    hold.release()
    assert hold.state is None


def test_the_hold_latches_after_the_settle_time_even_when_still_moving():
    hold = PositionHold(DT, 2.0)
    fast = hover_state((0.0, 0.0, 3.0))
    fast[6] = 5.0
    hold.horizon(fast, 0, 3)
    late = round(HOLD_SETTLE_S * 1e9)
    at_settle = fast.copy()
    at_settle[0] = 7.0
    hold.horizon(at_settle, late, 3)
    hold.horizon(hover_state((9.0, 0.0, 3.0)), late + DT_NS, 3)
    np.testing.assert_array_equal(hold.state, at_settle)


def test_tick_horizon_for_each_case():
    hold = PositionHold(DT, 2.0)
    ref, state = _horizon(0, n=21), hover_state((0.0, 0.0, 3.0))
    assert tick_horizon("fresh", ref, 0, state, hold, 21) is ref
    assert tick_horizon("late", ref, 3 * DT_NS, state, hold, 21).stamp_ns == 3 * DT_NS
    assert len(tick_horizon("stale", _horizon(0, n=7), 0, state, hold, 21)) == 7  # as many points as the stale one
    assert hold.state is not None
    assert len(tick_horizon("missing", None, 0, state, hold, 16)) == 16  # the configured horizon's N + 1
    tick_horizon("fresh", ref, 0, state, hold, 21)
    assert hold.state is None  # the tick's own reference ends the hold


def test_odometry_watch_recovery_and_period():
    watch = OdometryWatch(DT)
    assert watch.good(0) == ("ok", None) and watch.age_ns(DT_NS // 2) == DT_NS // 2
    assert watch.good(DT_NS) == ("ok", DT_NS)
    assert watch.good(DT_NS + DT_NS // 2) == ("period_mismatch", DT_NS // 2)
    watch.fault(3)
    assert [watch.good(k * DT_NS)[0] for k in (5, 6, 7)] == ["recovering", "recovering", "resumed"]
    assert watch.good(8 * DT_NS) == ("ok", DT_NS)


def test_resuming_after_a_fault_is_not_a_period_mismatch():
    """Before the split, the message that ended a recovery was compared with itself and counted as a period mismatch."""
    watch = OdometryWatch(DT)
    watch.good(0)
    watch.fault(1)
    assert watch.good(DT_NS)[0] == "resumed"
    assert watch.good(2 * DT_NS)[0] == "ok"


def test_diagnostic_values_in_order_and_format():
    values = diagnostic_values(7, "", "m1", {"qp_ms": 1.0 / 3.0, "qp_status": "solved"}, np.array([1.0, 2.0, 3.0, 4.5]))
    assert values == [
        ("tick_stamp_ns", "7"),
        ("guard", "none"),
        ("model_id", "m1"),
        ("qp_ms", "0.333333333"),
        ("qp_status", "solved"),
        ("u1", "1"),
        ("u2", "2"),
        ("u3", "3"),
        ("u4", "4.5"),
    ]
    assert [k for k, _ in diagnostic_values(0, "clipped", "", {}, np.zeros(4))][:2] == ["tick_stamp_ns", "guard"]
    assert ("guard", "clipped") in diagnostic_values(0, "clipped", "", {}, np.zeros(4))


def test_path_points_are_one_dt_apart_and_refuse_bad_arrays():
    assert path_points(10, [[0.0, 0.0, 1.0], [1.0, 2.0, 3.0]], 0.05) == [
        (10, (0.0, 0.0, 1.0)),
        (50_000_010, (1.0, 2.0, 3.0)),
    ]
    assert path_points(0, [[0.0, 0.0]], DT) is None
    assert path_points(0, [[math.nan, 0.0, 0.0]], DT) is None


class _Fixed:
    name = "fixed"

    def __init__(self, out: ControlOutput | Exception) -> None:
        self.out = out

    def reset(self) -> None: ...

    def compute(self, state, reference):
        if isinstance(self.out, Exception):
            raise self.out
        return self.out


def test_run_controller_reports_fallbacks_and_survives_a_broken_controller():
    ref, state = _horizon(0), hover_state((0.0, 0.0, 3.0))
    kwargs = {"tick": 0, "dither_std": 0.0, "dither_seed": 0}
    ok = run_controller(_Fixed(ControlOutput(u=np.full(4, 5.0), status="solved")), state, ref, **kwargs)
    assert ok.level is None and ok.message is None and ok.info["qp_status"] == "solved" and ok.info["compute_ms"] >= 0
    fell = ControlOutput(u=np.full(4, 5.0), info={"fallback_level": 2.0}, status="position QP: max iterations")
    out = run_controller(_Fixed(fell), state, ref, **kwargs)
    assert (out.level, out.message) == ("WARN", "fallback level 2: position QP: max iterations")
    broken = run_controller(_Fixed(KeyError("bug")), state, ref, **kwargs)
    assert broken.level == "ERROR" and broken.message == "controller failed: 'bug'" and np.all(np.isnan(broken.u))
    dithered = run_controller(
        _Fixed(ControlOutput(u=np.full(4, 5.0))), state, ref, tick=3, dither_std=0.1, dither_seed=1
    )
    np.testing.assert_array_equal(dithered.u, 5.0 + 0.1 * np.random.default_rng([1, 3]).standard_normal(4))
