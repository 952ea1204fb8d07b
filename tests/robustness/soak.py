"""`make soak`: a 30-minute simulated flight (18,000 lockstep ticks) with a fault every 60 s.

The in-process graph of ``lockstep_graph`` (the real controller with the
shipped model and traj_gen, real DDS) plus the real recorder node writing
``bags/soak.mcap``. Faults cycle through: odometry lost for 0.5 s, one
non-finite odometry message, traj_gen killed and restarted 3 s later, every
QP failing for 1 s, a malformed reference from a stray publisher. Pass
criteria (printed, exit status 1 if any fails):

- zero crashes (no exception anywhere, every tick answered once odometry flows);
- every fault recovered: within 10 s of its end the diagnostics are OK and
  the position error under 0.3 m, and they stay so for 3 s;
- memory (this process's RSS) grows under 5 % from minute 1 to the end;
- no gap longer than two ticks in the bag's /clock and /quad/rotor_cmd, and
  in /quad/odom outside the injected odometry losses. The bag is read back by
  rosbags.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_DOMAIN_ID"] = os.environ.get("NNMPC_SOAK_DOMAIN_ID", "77")  # its own domain, whatever the shell has

import numpy as np  # noqa: E402

FAULTS = ("odometry loss", "non-finite odometry", "traj_gen killed", "solver failure", "malformed reference")
TICK_S = 0.1
RECOVERY_S = 10.0  # a fault is recovered when, this soon after it ends, diagnostics are OK and the error < 0.3 m ...
STEADY_S = 3.0  # ... and stay so for this long


def rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="simulated minutes (default 30)")
    parser.add_argument("--fault-every", type=float, default=60.0, help="simulated s between faults (default 60)")
    parser.add_argument("--bag", type=Path, default=Path("bags/soak.mcap"))
    args = parser.parse_args(argv)
    if not (args.minutes > 0 and args.fault_every >= 10):
        parser.error("--minutes must be > 0 and --fault-every >= 10 s")

    import rclpy
    from lockstep_graph import LockstepGraph
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from nnmpc_controller.controllers import MPCConfig
    from nnmpc_controller.controllers.cascade_mpc import CascadeMPC
    from nnmpc_controller.nodes.recorder import RecorderNode
    from quad_common.ros_support import apply_ros_env_defaults, graph_qos, single_threaded_blas
    from traj_gen import make_trajectory

    apply_ros_env_defaults()  # loopback discovery, and this venv's ament prefix for the recorder's schemas
    single_threaded_blas()
    args.bag.parent.mkdir(parents=True, exist_ok=True)
    args.bag.unlink(missing_ok=True)
    rclpy.init(args=[])
    g = LockstepGraph(rclpy, trajectory="rd1")
    recorder = RecorderNode(
        parameter_overrides=[Parameter("bag_path", value=str(args.bag)), Parameter("use_sim_time", value=True)]
    )
    g.executor.add_node(recorder)
    topics = ("/clock", "/quad/odom", "/quad/reference", "/quad/rotor_cmd", "/nnmpc/diagnostics")
    if not g.spin_until(lambda: all(t in recorder._recorded for t in topics), timeout=30.0):
        print(f"soak: the recorder did not subscribe to {topics}", file=sys.stderr)
        return 1
    g.spin_until(lambda: False, timeout=1.0)  # let its subscriptions match
    stray = g.plant.node.create_publisher(MultiDOFJointTrajectory, "/quad/reference", graph_qos(latched=True))
    traj = make_trajectory("rd1")
    n_ticks = round(args.minutes * 60 / TICK_S)
    every = round(args.fault_every / TICK_S)
    baseline_tick = min(round(60 / TICK_S), n_ticks // 3)  # memory is compared from minute 1 (or a third in) on
    faults: list[dict] = []
    odom_gaps: list[tuple[int, int]] = []
    rss_start = None
    crashes = 0
    wall0 = time.monotonic()
    mpc: CascadeMPC = g.controller.controller
    good_qps = (mpc._pos_qp, mpc._att_qp)
    weak = CascadeMPC(mpc.model, mpc.params, MPCConfig(qp_max_iter=1, qp_eps=1e-12))
    active: dict | None = None
    try:
        for k in range(n_ticks):
            if k == baseline_tick:
                rss_start = rss_kib()
            if k > 0 and k % every == 0:  # a fault begins
                kind = FAULTS[(k // every - 1) % len(FAULTS)]
                active = {"kind": kind, "start_tick": k, "end_tick": k + 1}
                if kind == "odometry loss":
                    g.odometry_on = False
                    active["end_tick"] = k + 5
                elif kind == "non-finite odometry":
                    g.corrupt_next_odometry = lambda msg: setattr(msg.pose.pose.position, "x", math.nan)
                elif kind == "traj_gen killed":
                    g.kill_traj_gen()
                    active["end_tick"] = k + 30
                elif kind == "solver failure":
                    mpc._pos_qp, mpc._att_qp = weak._pos_qp, weak._att_qp
                    active["end_tick"] = k + 10
                elif kind == "malformed reference":
                    bad = MultiDOFJointTrajectory()
                    bad.header.stamp.sec = int(g.t_ns // 10**9)
                    stray.publish(bad)  # empty horizon
                faults.append(active)
            if active is not None and k == active["end_tick"]:  # ... and ends
                if active["kind"] == "odometry loss":
                    g.odometry_on = True
                    odom_gaps.append((active["start_tick"], k))
                elif active["kind"] == "traj_gen killed":
                    g.restart_traj_gen()
                elif active["kind"] == "solver failure":
                    mpc._pos_qp, mpc._att_qp = good_qps
            tick = g.step(lost_odometry_wait=0.3)
            if k % 100 == 0:
                # Judge the faults whose recovery window has closed, then drop the harness's own records
                # older than 30 s: memory growth is the graph's, not this script's bookkeeping.
                for f in faults:
                    if "recovery_s" not in f and k > f["end_tick"] + round((RECOVERY_S + STEADY_S) / TICK_S) + 5:
                        _evaluate(f, g, traj)
                _trim(g, tick.t_ns - 30 * 10**9)
            if g.odometry_on and tick.command is None:
                crashes += 1
            if k % 600 == 0:
                print(
                    f"\rsoak: {k * TICK_S / 60:5.1f}/{args.minutes:g} min simulated, {time.monotonic() - wall0:6.0f} s wall",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    except Exception as exc:
        crashes += 1
        print(f"\nsoak: crashed at tick {g.tick_index}: {exc!r}", file=sys.stderr)
    rss_end = rss_kib()
    wall = time.monotonic() - wall0
    ticks_run = g.tick_index
    g.spin_until(lambda: False, timeout=1.0)
    for f in faults:
        if "recovery_s" not in f:
            _evaluate(f, g, traj)
    recorder.drain()
    g.executor.remove_node(recorder)
    recorder.close()
    counts = dict(g.controller.counts)
    g.close()
    rclpy.try_shutdown()

    log_times = bag_log_times(args.bag)
    gaps = {}
    for topic in ("/clock", "/quad/rotor_cmd", "/quad/odom"):
        times = np.array(sorted(log_times.get(topic, [])), dtype=np.int64)
        if topic == "/quad/odom":
            lost = {round(t * TICK_S * 1e9) for a, b in odom_gaps for t in range(a, b)}
            times = np.array(sorted(set(times.tolist()) | lost), dtype=np.int64)
        gaps[topic] = float(np.diff(times).max() * 1e-9) if times.size > 1 else math.inf
    print()
    print(
        f"soak: {ticks_run} ticks ({ticks_run * TICK_S / 60:.1f} min simulated) in {wall:.0f} s wall, {crashes} crashes"
    )
    print("| fault | at (s) | recovered after (s) |")
    print("|---|---|---|")
    for f in faults:
        print(
            f"| {f['kind']} | {f['start_tick'] * TICK_S:.0f} | {'NOT RECOVERED' if f['recovery_s'] is None else f['recovery_s']} |"
        )
    growth = (rss_end - rss_start) / rss_start if rss_start else math.nan
    print(
        f"memory (RSS): {rss_start} KiB at {baseline_tick * TICK_S:.0f} s, {rss_end} KiB at the end: {100 * growth:+.2f} %"
    )
    print("largest gap in the bag: " + ", ".join(f"{t} {v:.2f} s" for t, v in gaps.items()))
    print(f"controller counts: {counts}")
    failed = []
    if crashes:
        failed.append(f"{crashes} crashes")
    if any(f["recovery_s"] is None for f in faults):
        failed.append("a fault was not recovered")
    if not (growth < 0.05):
        failed.append(f"memory grew {100 * growth:.1f} %")
    if any(v > 2 * TICK_S + 1e-9 for v in gaps.values()):
        failed.append("a gap longer than two ticks")
    print("soak: PASS" if not failed else f"soak: FAIL ({'; '.join(failed)})")
    return 0 if not failed else 1


def _evaluate(fault: dict, g, traj) -> None:
    """Recovered: from this tick after the fault's end on, diagnostics OK and position error < 0.3 m for STEADY_S."""
    end_ns = fault["end_tick"] * round(TICK_S * 1e9)
    level = {d.stamp_ns: d.level for d in g.plant.diagnostics if d.stamp_ns >= end_ns}
    good = [
        (
            t.t_ns,
            level.get(t.t_ns) == b"\x00" and float(np.linalg.norm(t.state[0:3] - traj(t.t_ns * 1e-9).position)) < 0.3,
        )
        for t in g.ticks
        if end_ns <= t.t_ns <= end_ns + (RECOVERY_S + STEADY_S) * 1e9
    ]
    steady = round(STEADY_S / TICK_S)
    for i, (t_ns, _ok) in enumerate(good):
        if t_ns > end_ns + RECOVERY_S * 1e9:
            break
        window = good[i : i + steady]
        if len(window) == steady and all(ok for _, ok in window):
            fault["recovery_s"] = round((t_ns - end_ns) * 1e-9, 1)
            return
    fault["recovery_s"] = None


def _trim(g, before_ns: int) -> None:
    g.ticks[:] = [t for t in g.ticks if t.t_ns >= before_ns]
    g.plant.diagnostics[:] = [d for d in g.plant.diagnostics if d.stamp_ns >= before_ns]
    for stamp in [s for s in g.plant.commands if s < before_ns]:
        del g.plant.commands[stamp]


def bag_log_times(path: Path) -> dict[str, list[int]]:
    """Log times per topic, read by rosbags (the independent reader)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[int]] = {}
    with AnyReader([path]) as reader:
        for connection, log_time, _raw in reader.messages():
            out.setdefault(connection.topic, []).append(log_time)
    return out


if __name__ == "__main__":
    sys.exit(main())
