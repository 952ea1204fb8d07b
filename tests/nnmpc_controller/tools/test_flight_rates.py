"""Another vehicle at another rate through the real graph: one rate for every node, lockstep deterministic.

The Hummingbird flies a 2 m/s circle at 100 Hz with the geometric controller, twice with the same seed (and
odometry noise on, so the seed matters): both bags hold the same messages, one per 10 ms tick, and the graph
reproduces the in-process loop at that rate.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnmpc_controller.analysis.harness import fly_closed_loop
from nnmpc_controller.bags.reader import read_flight, read_messages, read_raw_messages
from nnmpc_controller.controllers import ControllerOptions, make_controller
from quad_common import load_vehicle
from quad_sim import SimConfig
from traj_gen import make_trajectory

pytestmark = pytest.mark.graph

NNMPC = str(Path(sys.executable).parent / "nnmpc")
RATE_HZ = 100.0
DURATION = 1.0  # the geometric pair: 100 ticks
TICKS = 100
ROTORPY_DURATION = 2.0  # RotorPy's plant and controller: long enough to climb onto the circle
ROTORPY_TICKS = 200
NOISE = 0.002  # m of odometry position noise, seeded by the sim's seed
SHAPE = {"radius": 2.0, "speed": 2.0}


def _fly(bag: Path, seed: int) -> subprocess.CompletedProcess:
    args = [NNMPC, "fly", "--vehicle", "hummingbird", "--rate-hz", str(RATE_HZ), "--controller", "geometric"]
    args += ["--trajectory", "circle", "--duration", str(DURATION), "--bag", str(bag), "--quiet"]
    for name, value in SHAPE.items():
        args += ["--param", f"traj_gen:{name}:={value}"]
    args += ["--param", f"quad_sim:seed:={seed}", "--param", f"quad_sim:noise_std_position:={NOISE}"]
    return subprocess.run(args, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    out = tmp_path_factory.mktemp("rates")
    paths = [out / "a.mcap", out / "b.mcap"]
    for path in paths:
        proc = _fly(path, seed=7)
        assert proc.returncode == 0, proc.stderr[-3000:]
    return paths


def _contents(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, _type, t_ns, data in read_raw_messages(bag):
        out.setdefault(topic, []).append((t_ns, data))
    return out


def test_every_node_ticks_at_the_one_rate(bags):
    contents = _contents(bags[0])
    for topic in ("/clock", "/quad/odom", "/quad/reference", "/quad/rotor_cmd", "/nnmpc/diagnostics"):
        assert len(contents[topic]) == TICKS, (topic, len(contents[topic]))
    times = [t for t, _ in contents["/quad/odom"]]
    assert times == [k * 10_000_000 for k in range(TICKS)]
    assert [t for t, _ in contents["/quad/rotor_cmd"]] == times  # each command answers its own tick
    flight = read_flight(bags[0])
    assert flight.meta["rate_hz"] == "100.0" and flight.meta["vehicle"] == "hummingbird"
    first = next(msg for topic, _, msg in read_messages(bags[0], {"/quad/rotor_cmd"}))
    assert first.layout.dim[0].label == "rotor_thrust_n;tick_stamp_ns=0"  # the Hummingbird is commanded in N


def _decoded(bag: Path) -> dict[str, list[tuple[int, tuple[float, ...]]]]:
    """Every number of every odometry, reference and command message, by topic (the CDR bytes themselves may
    differ in their alignment padding, which the serializer leaves uninitialised)."""
    from quad_common import msg_to_horizon

    out: dict[str, list[tuple[int, tuple[float, ...]]]] = {}
    for topic, t_ns, msg in read_messages(bag, {"/quad/odom", "/quad/reference", "/quad/rotor_cmd"}):
        if topic == "/quad/odom":
            p, q, v, w = (
                msg.pose.pose.position,
                msg.pose.pose.orientation,
                msg.twist.twist.linear,
                msg.twist.twist.angular,
            )
            values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z)
        elif topic == "/quad/reference":
            h = msg_to_horizon(msg)
            values = (h.stamp_ns, h.dt, *h.position.ravel(), *h.velocity.ravel(), *h.yaw)
        else:
            values = tuple(msg.data)
        out.setdefault(topic, []).append((t_ns, tuple(float(x) for x in values)))
    return out


def test_the_same_seed_gives_the_same_bag_contents(bags):
    a, b = _decoded(bags[0]), _decoded(bags[1])
    for topic in ("/quad/odom", "/quad/reference", "/quad/rotor_cmd"):
        assert len(a[topic]) == TICKS and a[topic] == b[topic], topic  # every number equal, message by message


def test_the_graph_reproduces_the_in_process_loop_at_that_rate(bags):
    vehicle = load_vehicle("hummingbird")
    params = vehicle.to_quad_params()
    trajectory = make_trajectory("circle", **SHAPE)
    controller = make_controller("geometric", params, 1.0 / RATE_HZ, ControllerOptions(vehicle=vehicle))
    log = fly_closed_loop(
        controller,
        trajectory,
        DURATION,
        params,
        sim_config=SimConfig(seed=7, noise_std_position=NOISE),
        dt=1.0 / RATE_HZ,
    )
    flight = read_flight(bags[0])
    assert flight.commands.shape == log.commands.shape == (TICKS, 4)
    # The commands answer the noisy odometry: equal commands mean the same measured states, tick by tick.
    np.testing.assert_allclose(flight.commands, log.commands, rtol=0, atol=1e-9)
    assert np.abs(flight.states[:, 0:3] - log.states[:, 0:3]).max() < 6 * NOISE  # measured = true + the noise


# --- RotorPy's plant through the graph, flown by RotorPy's own controller -------------------------------------------

WIND = {
    "rotorpy.wind": "dryden",
    "rotorpy.dryden_avg_wind": "[1.0,0.0,0.0]",
    "rotorpy.dryden_sig_wind": "[0.5,0.5,0.2]",
}


@pytest.fixture(scope="module")
def rotorpy_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("rotorpy")
    bag = out / "se3.mcap"
    args = [NNMPC, "fly", "--plant", "rotorpy", "--vehicle", "hummingbird", "--rate-hz", str(RATE_HZ)]
    args += ["--controller", "rotorpy-se3", "--trajectory", "circle", "--duration", str(ROTORPY_DURATION)]
    args += ["--bag", str(bag)]
    args += ["--quiet", "--param", "quad_sim:seed:=3"]
    for name, value in {**SHAPE, **{k: v for k, v in WIND.items()}}.items():
        node = "traj_gen" if name in SHAPE else "quad_sim"
        args += ["--param", f"{node}:{name}:={value}"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = subprocess.run([NNMPC, "report", str(bag), "--out", str(out / "report")], capture_output=True, text=True)
    assert report.returncode == 0, report.stderr[-3000:]
    return bag, out / "report"


def test_rotorpy_s_controller_flies_rotorpy_s_plant_through_the_graph_and_the_report_reads_it(rotorpy_bag):
    import json

    bag, report = rotorpy_bag
    flight = read_flight(bag)
    assert len(flight.t) == ROTORPY_TICKS and flight.meta["plant"] == "rotorpy"
    assert flight.meta["controller"] == "rotorpy-se3"
    metrics = json.loads((report / "metrics.json").read_text())
    (m,) = metrics.values()
    assert m["ticks"] == ROTORPY_TICKS and m["position_rmse_m"] < 1.0  # from 1 m below, 2 s: it climbs onto the circle
    assert (report / "report.md").is_file()


def test_the_rotorpy_graph_flight_with_dryden_wind_is_the_in_process_one(rotorpy_bag):
    """Same seed, same wind, same commands: the graph adds nothing and loses nothing, wind included."""
    from quad_sim.rotorpy_plant import RotorPyConfig
    from quad_sim.simulator import make_plant

    vehicle = load_vehicle("hummingbird")
    params = vehicle.to_quad_params()
    trajectory = make_trajectory("circle", **SHAPE)
    wind = RotorPyConfig(wind="dryden", dryden_avg_wind=(1.0, 0.0, 0.0), dryden_sig_wind=(0.5, 0.5, 0.2))
    plant = make_plant("rotorpy", "hummingbird", params, SimConfig(seed=3), trajectory.start_state(), wind)
    controller = make_controller("rotorpy-se3", params, 1.0 / RATE_HZ, ControllerOptions(vehicle=vehicle))
    log = fly_closed_loop(controller, trajectory, ROTORPY_DURATION, params, dt=1.0 / RATE_HZ, plant=plant)
    flight = read_flight(rotorpy_bag[0])
    np.testing.assert_allclose(flight.commands, log.commands, rtol=0, atol=1e-9)
    np.testing.assert_allclose(flight.states, log.states, rtol=0, atol=1e-9)


NNMPC_DURATION = 7.0  # the 6 m/s circle from 1 m below: the RMSE after 5 s is over 2 s of flight at speed


def test_the_nnmpc_flies_the_hummingbird_s_shipped_model_through_the_graph_as_in_process(tmp_path):
    """The Quickstart's Hummingbird flight, shortened: no --model, so the controller node finds the shipped
    model of the Hummingbird on RotorPy's plant. Its RMSE after 5 s is the in-process loop's from the same
    start within 5 % (the issue's bound; the README's 12 s flight gave 0.0264 m both ways), with no
    fallback tick."""
    from nnmpc_controller.analysis.metrics import fallback_ticks, tracking_rmse
    from quad_common.params import reference_steps
    from quad_sim.simulator import make_plant

    bag = tmp_path / "nnmpc.mcap"
    args = [NNMPC, "fly", "--plant", "rotorpy", "--vehicle", "hummingbird", "--rate-hz", str(RATE_HZ)]
    args += ["--trajectory", "circle", "--param", "traj_gen:speed:=6.0", "--duration", str(NNMPC_DURATION)]
    args += ["--bag", str(bag), "--quiet"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    flight = read_flight(bag)
    assert len(flight.t) == round(NNMPC_DURATION * RATE_HZ) and flight.meta["controller"] == "nnmpc"

    vehicle = load_vehicle("hummingbird")
    params = vehicle.to_quad_params()
    trajectory = make_trajectory("circle", speed=6.0)
    start = trajectory.start_state(drop=1.0)  # the launcher's start: at rest 1 m below the first point
    options = ControllerOptions(vehicle=vehicle, plant="rotorpy")
    log = fly_closed_loop(
        make_controller("nnmpc", params, 1.0 / RATE_HZ, options),
        trajectory,
        NNMPC_DURATION,
        params,
        dt=1.0 / RATE_HZ,
        horizon=reference_steps(1.0 / RATE_HZ),
        plant=make_plant("rotorpy", "hummingbird", params, SimConfig(), start),
    )
    graph, harness = tracking_rmse(flight, after=5.0), tracking_rmse(log, after=5.0)
    assert abs(graph - harness) <= 0.05 * harness, (graph, harness)
    assert graph < 0.2 and fallback_ticks(log) == 0
    assert flight.fallback_levels is None or np.nanmax(flight.fallback_levels) == 0
