"""`nnmpc report` against synthetic bags whose errors are known exactly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message

from nnmpc_controller.analysis.report import flight_metrics, write_report
from nnmpc_controller.bags.reader import read_flight
from nnmpc_controller.bags.recorder import McapRecorder
from quad_common import QuadParams, horizon_to_msg
from quad_common.conversions import command_to_msg, ns_to_stamp, state_to_odometry
from traj_gen import make_trajectory, sample_horizon

TICKS = 100
TOPICS = {
    "/quad/odom": "nav_msgs/msg/Odometry",
    "/quad/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/quad/rotor_cmd": "std_msgs/msg/Float64MultiArray",
    "/nnmpc/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def synthetic_bag(
    path: Path, offset: tuple[float, float, float], saturated_ticks: int = 10, fallback: bool = False
) -> Path:
    """rd1 flown with a constant position offset; rotor 1 at its 9.0 limit for ``saturated_ticks``;
    with ``fallback``, the diagnostics report fallback level k % 3 at tick k."""
    traj = make_trajectory("rd1")
    hover = QuadParams().hover_input
    with McapRecorder(path) as rec:
        for topic, msg_type in TOPICS.items():
            rec.add_topic(topic, msg_type)
        for k in range(TICKS):
            t_ns = k * 100_000_000
            point = traj(k * 0.1)
            state = np.zeros(12)
            state[0:3] = point.position + np.asarray(offset)
            state[6:9] = point.velocity
            u = [9.0 if k < saturated_ticks else hover, hover, hover, hover]
            diag = DiagnosticArray()
            ns_to_stamp(t_ns, diag.header.stamp)
            values = [KeyValue(key="compute_ms", value=str(float(k)))]
            if fallback:
                values.append(KeyValue(key="fallback_level", value=str(float(k % 3))))
            diag.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name="c", values=values)]
            for topic, msg in (
                ("/quad/odom", state_to_odometry(state, t_ns)),
                ("/quad/reference", horizon_to_msg(sample_horizon(traj, k * 0.1, 21, 0.1), t_ns, 0.1)),
                ("/quad/rotor_cmd", command_to_msg(u, t_ns)),
                ("/nnmpc/diagnostics", diag),
            ):
                rec.write(topic, t_ns, serialize_message(msg))
    return path


def test_metrics_are_exact_on_a_known_offset(tmp_path):
    m = flight_metrics(read_flight(synthetic_bag(tmp_path / "a.mcap", (0.06, 0.08, 0.0))))
    assert m["ticks"] == TICKS and m["duration_s"] == pytest.approx(10.0)
    for key in ("position_rmse_m", "position_max_error_m", "position_rmse_after_5s_m"):
        assert m[key] == pytest.approx(0.1, abs=1e-12)
    assert m["attitude_rmse_rad"] == pytest.approx(0.0, abs=1e-12)
    assert m["saturation_time_s"] == pytest.approx(1.0)  # 10 ticks of 0.1 s
    hover = QuadParams().hover_input
    assert m["control_effort_rms"] == pytest.approx(np.sqrt(10 * (9.0 - hover) ** 2 / (4 * TICKS)))
    assert m["tick_ms_p50"] == pytest.approx(np.percentile(np.arange(TICKS), 50))
    assert m["tick_ms_max"] == pytest.approx(TICKS - 1)
    assert m["ticks_without_command"] == 0 and m["error_ticks"] == 0


def test_the_bag_flight_is_named_by_its_path_and_carries_the_fallback_levels(tmp_path):
    plain = read_flight(synthetic_bag(tmp_path / "plain.mcap", (0.0, 0.0, 0.0)))
    assert plain.name == str(tmp_path / "plain.mcap")
    assert (
        plain.fallback_levels is None and plain.tick_seconds is None and "fallback_ticks" not in flight_metrics(plain)
    )
    fl = read_flight(synthetic_bag(tmp_path / "fallback.mcap", (0.0, 0.0, 0.0), fallback=True))
    assert np.array_equal(fl.fallback_levels, np.arange(TICKS) % 3)
    assert flight_metrics(fl)["fallback_ticks"] == np.count_nonzero(np.arange(TICKS) % 3)  # 66


def test_report_compares_several_bags_and_writes_non_empty_figures(tmp_path):
    bags = [
        synthetic_bag(tmp_path / "small.mcap", (0.1, 0.0, 0.0)),
        synthetic_bag(tmp_path / "large.mcap", (0.0, 0.0, 0.2)),
    ]
    result = write_report(bags, tmp_path / "out")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(metrics) == {"small", "large"}
    assert metrics["small"]["position_rmse_m"] == pytest.approx(0.1) and metrics["large"][
        "position_rmse_m"
    ] == pytest.approx(0.2)
    names = {p.name for p in result.figures}
    assert {"error_norms.png", "small_path3d.png", "large_states.png", "large_inputs.png"} <= names
    for fig in result.figures:
        data = fig.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    text = result.report.read_text()
    assert "| metric | small | large |" in text
    assert all(f"]({p.name})" in text for p in result.figures)


def test_report_command_fails_clearly_on_bad_files(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    out = subprocess.run(
        [str(Path(sys.executable).parent / "nnmpc"), "report", str(empty), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1 and "empty.mcap" in out.stderr and "FAILED" in out.stderr


def test_saturation_and_effort_are_judged_by_the_flight_s_own_vehicle():
    from nnmpc_controller.analysis.report import flight_metrics
    from nnmpc_controller.flight import Flight
    from quad_common import load_vehicle

    hb = load_vehicle("hummingbird")
    p = hb.to_quad_params()
    n = 10
    commands = np.tile(np.array(p.hover_u), (n, 1))
    commands[2:5, 0] = p.u_max  # 3 ticks with one rotor at its 12.53 N limit
    commands[7, 1] = 10.0  # above the paper's 9 but within the Hummingbird's range: not saturated
    meta = {"vehicle": "hummingbird", "vehicle_name": "hummingbird", "vehicle_hash": hb.content_hash()}
    flight = Flight(t=np.arange(n) * 0.01, states=np.zeros((n, 12)), commands=commands, meta=meta)
    m = flight_metrics(flight)
    assert m["saturation_time_s"] == pytest.approx(3 * 0.01, abs=1e-15)
    deviations = (commands - np.array(p.hover_u)).reshape(-1)
    assert m["control_effort_rms"] == pytest.approx(float(np.sqrt(np.mean(deviations**2))), rel=1e-14)
    as_paper = flight_metrics(flight, QuadParams())  # the same commands judged by the paper's 0..9: 4 ticks
    assert as_paper["saturation_time_s"] == pytest.approx(4 * 0.01, abs=1e-15)


def test_the_report_gives_the_sims_late_and_missed_ticks_from_its_last_status(tmp_path):
    """The last /quad/sim_status is the whole flight's account; an older bag without one has no such metric."""
    bag = synthetic_bag(tmp_path / "rt.mcap", (0.0, 0.0, 0.0))
    assert "late_ticks" not in flight_metrics(read_flight(bag))
    with McapRecorder(tmp_path / "status.mcap") as rec:
        rec.add_topic("/quad/odom", "nav_msgs/msg/Odometry")
        rec.add_topic("/quad/sim_status", "diagnostic_msgs/msg/DiagnosticArray")
        for k in range(20):
            rec.write(
                "/quad/odom", k * 100_000_000, serialize_message(state_to_odometry(np.zeros(12), k * 100_000_000))
            )
        for second, (late, missed) in enumerate(((1, 0), (4, 2)), start=1):
            status = DiagnosticArray()
            ns_to_stamp(second * 1_000_000_000, status.header.stamp)
            values = [("ticks", str(10 * second)), ("late_ticks", str(late)), ("missed_ticks", str(missed))]
            status.status = [DiagnosticStatus(name="quad_sim", values=[KeyValue(key=k, value=v) for k, v in values])]
            rec.write("/quad/sim_status", second * 1_000_000_000, serialize_message(status))
    m = flight_metrics(read_flight(tmp_path / "status.mcap"))
    assert (m["late_ticks"], m["missed_ticks"]) == (4, 2)
