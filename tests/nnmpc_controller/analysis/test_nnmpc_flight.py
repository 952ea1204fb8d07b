"""An rd1 flight of the NNMPC with the shipped model through the whole graph (processes, DDS, MCAP), read back by rosbags."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.analysis.metrics import tracking_rmse
from nnmpc_controller.controllers import make_controller
from nnmpc_controller.learning.artifact import load_artifact
from quad_common import QuadParams
from traj_gen import make_trajectory

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

DURATION = 30.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("nnmpc_flight")
    bag = out / "rd1_nnmpc.mcap"
    proc = subprocess.run(
        [
            str(Path(sys.executable).parent / "nnmpc"),
            "fly",
            "--trajectory",
            "rd1",
            "--controller",
            "nnmpc",
            "--duration",
            str(DURATION),
            "--bag",
            str(bag),
            "--metrics",
            str(out / "metrics.json"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    topics: dict[str, list[object]] = {}
    kept = ("/nnmpc/diagnostics", "/quad/rotor_cmd", "/nnmpc/predicted_path", "/quad/odom", "/quad/reference")
    with AnyReader([bag]) as reader:
        recorded = {conn.topic for conn in reader.connections}
        for conn, _, raw in reader.messages():
            if conn.topic in kept:
                topics.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return {"metrics": json.loads((out / "metrics.json").read_text()), "topics": topics, "recorded": recorded}


def test_rd1_tracking_through_the_graph_meets_its_bound(flight):
    """In process the NNMPC gives 0.069 m RMSE after 5 s on rd1 (mpc-oracle 0.074, geometric 0.297).
    The bound, 0.12 m, leaves room for fallbacks on a loaded CI machine and is still 2.5x better than the baseline."""
    metrics = flight["metrics"]
    assert metrics["ticks"] == round(DURATION / 0.1)
    assert metrics["position_rmse_after_5s_m"] < 0.12, metrics


def test_graph_flight_matches_the_in_process_nnmpc(flight):
    params = QuadParams()
    log = fly_closed_loop(make_controller("nnmpc", params), make_trajectory("rd1"), DURATION, params)
    assert abs(flight["metrics"]["position_rmse_after_5s_m"] - tracking_rmse(log, after=5.0)) < 0.02


def test_every_tick_reports_the_solver_and_the_model(flight):
    diags = flight["topics"]["/nnmpc/diagnostics"]
    assert len(diags) == round(DURATION / 0.1)
    values = [{kv.key: kv.value for kv in d.status[0].values} for d in diags]
    model_id = load_artifact().model_id
    assert all(v["model_id"] == model_id for v in values)
    statuses = [v["qp_status"] for v in values]
    assert sum(s == "solved" for s in statuses) >= 0.95 * len(statuses), {s: statuses.count(s) for s in set(statuses)}
    assert all(float(v["fallback_level"]) == 0.0 or v["qp_status"] != "solved" for v in values)
    commands = [list(m.data) for m in flight["topics"]["/quad/rotor_cmd"]]
    assert all(math.isfinite(u) and 0.0 <= u <= 9.0 for cmd in commands for u in cmd)


def test_the_predicted_path_is_recorded(flight):
    paths = flight["topics"].get("/nnmpc/predicted_path", [])
    assert len(paths) >= 0.9 * round(DURATION / 0.1)  # the recorder may join the topic a few ticks late
    ends = np.array(
        [[p.poses[-1].pose.position.x, p.poses[-1].pose.position.y, p.poses[-1].pose.position.z] for p in paths]
    )
    assert np.all(np.isfinite(ends)) and np.all(np.abs(ends[:, 2] - 3.0) < 1.0)  # rd1 flies at z = 3


def test_the_tracking_error_diagnostic_is_the_distance_from_the_reference_now(flight):
    def stamp(msg):
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    odom = {stamp(m): m.pose.pose.position for m in flight["topics"]["/quad/odom"]}
    refs = {stamp(m): m.points[0].transforms[0].translation for m in flight["topics"]["/quad/reference"]}
    checked = 0
    for diag in flight["topics"]["/nnmpc/diagnostics"]:
        values = {kv.key: kv.value for kv in diag.status[0].values}
        t, p = stamp(diag), odom[stamp(diag)]
        r = refs.get(t)  # the horizon the tick flew: this tick's when it came in time (it does in lockstep)
        if r is None:
            continue
        want = math.dist((p.x, p.y, p.z), (r.x, r.y, r.z))
        assert float(values["tracking_error_m"]) == pytest.approx(want, rel=1e-8, abs=1e-12), t
        checked += 1
    assert checked >= 0.9 * round(DURATION / 0.1)


def test_the_shipped_foxglove_layout_names_only_topics_this_bag_carries(flight):
    from nnmpc_controller.viz.layout import layout_topics

    layout = json.loads((Path(__file__).parents[3] / "docs" / "foxglove" / "nnmpc.json").read_text())
    assert layout_topics(layout) <= flight["recorded"], layout_topics(layout) - flight["recorded"]
