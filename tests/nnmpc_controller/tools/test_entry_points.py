"""Entry points: `ros2 run` through the ament index, colcon's install tree, start-up errors."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
BIN = Path(sys.executable).parent


def run(args, timeout=60, env=None):
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)


def test_ros2_pkg_executables_lists_every_node():
    out = run([str(BIN / "ros2"), "pkg", "executables", "nnmpc_controller"])
    assert out.returncode == 0
    names = ("composed", "node", "recorder", "viz")
    assert out.stdout.splitlines() == [f"nnmpc_controller {name}" for name in names]
    for pkg in ("quad_sim", "traj_gen"):
        assert run([str(BIN / "ros2"), "pkg", "executables", pkg]).stdout.strip() == f"{pkg} node"


def test_ros2_run_resolves_through_the_ament_index_and_sets_loopback_discovery():
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    # --prefix runs a shell instead of the node: it shows the environment the node would get.
    out = run(
        [str(BIN / "ros2"), "run", "--prefix", "sh -c 'echo $ROS_AUTOMATIC_DISCOVERY_RANGE $0' ", "quad_sim", "node"],
        env=env,
    )
    assert out.returncode == 0, out.stderr
    discovery, path = out.stdout.split()
    assert discovery == "LOCALHOST"
    assert path == str(Path(sys.prefix) / "lib" / "quad_sim" / "node")


def test_user_choice_of_discovery_range_is_kept():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF")
    out = run(
        [str(BIN / "ros2"), "run", "--prefix", "sh -c 'echo $ROS_AUTOMATIC_DISCOVERY_RANGE' ", "quad_sim", "node"],
        env=env,
    )
    assert out.stdout.strip() == "OFF"


@pytest.mark.parametrize(
    "args, message",
    [(["nope", "node"], "Package 'nope' not found"), (["quad_sim", "nope"], "No executable found")],
)
def test_ros2_run_reports_what_is_missing(args, message):
    out = run([str(BIN / "ros2"), "run", *args])
    assert out.returncode == 1 and message in out.stderr


@pytest.mark.parametrize(
    "pkg, params, parameter",
    [
        ("quad_sim", ["m:=-1.0"], "'m'"),
        ("quad_sim", ["m:=20.0"], "'m'"),  # in range alone, but hover would need u_i > 9
        ("quad_sim", ["mode:=fast"], "'mode'"),
        ("quad_sim", ["initial_state:=[0.0,0.0]"], "'initial_state'"),
        ("traj_gen", ["trajectory:=nope"], "'trajectory'"),
        ("traj_gen", ["horizon:=0"], "'horizon'"),
        ("nnmpc_controller", ["controller:=nope"], "'controller'"),
        ("nnmpc_controller", ["Ixx:=-3.0"], "'Ixx'"),
        ("quad_sim", ["vehicle:=nope"], "unknown vehicle 'nope'"),
        ("quad_sim", ["plant:=gazebo"], "'plant'"),
        ("quad_sim", ["rate_hz:=400.0"], "'rate_hz'"),  # 2.5 ms: not a whole number of 1 ms steps
        ("quad_sim", ["vehicle:=hummingbird", "k:=2.0"], "'k'"),  # its own mixer: k would change nothing
        ("nnmpc_controller", ["vehicle:=nope"], "'vehicle'"),
        ("nnmpc_controller", ["plant:=gazebo"], "'plant'"),
    ],
)
def test_bad_parameters_stop_the_node_at_start_naming_the_parameter(pkg, params, parameter):
    args = [str(BIN / "ros2"), "run", pkg, "node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    out = run(args)
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert parameter in out.stderr


def test_launcher_rejects_unknown_trajectory_and_controller():
    for flag, value in (("--trajectory", "nope"), ("--controller", "nope")):
        out = run([str(BIN / "nnmpc"), "fly", flag, value, "--duration", "1", "--quiet"])
        assert out.returncode == 2 and f"'{value}'" in out.stderr  # a bad option: usage error


@pytest.mark.parametrize(
    "args, words",
    [
        (["--vehicle", "nope"], "unknown vehicle 'nope'"),
        (["--plant", "gazebo"], "--plant 'gazebo': unknown plant"),
        (["--rate-hz", "30"], "--rate-hz 30.0"),
        (["--plant", "rotorpy"], "rotorpy.motor_lag:=false"),
    ],
)
def test_launcher_refuses_a_vehicle_plant_or_rate_it_cannot_fly_with_exit_2(args, words):
    out = run([str(BIN / "nnmpc"), "fly", *args, "--duration", "1", "--quiet"])
    assert out.returncode == 2 and words in out.stderr, out.stderr


def test_a_bad_vehicle_file_is_named_with_its_field_and_exit_2(tmp_path):
    from importlib import resources

    import yaml

    data = yaml.safe_load((resources.files("quad_common") / "vehicles" / "hummingbird.yaml").read_text())
    data["mass"] = -0.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    for command in (["fly"], ["collect", "--out", str(tmp_path / "c")], ["report", str(bad), "--out", str(tmp_path)]):
        out = run([str(BIN / "nnmpc"), *command, "--vehicle", str(bad), "--quiet"])
        assert out.returncode == 2, (command, out.stderr)
        assert str(bad) in out.stderr and "'mass'" in out.stderr, (command, out.stderr)


@pytest.mark.graph
def test_launcher_names_the_node_that_failed(tmp_path):
    out = run(
        [
            str(BIN / "nnmpc"),
            "fly",
            "--duration",
            "2",
            "--bag",
            str(tmp_path / "x.mcap"),
            "--quiet",
            "--param",
            "quad_sim:m:=-1.0",
        ],
        timeout=120,
    )
    assert out.returncode == 1
    assert "node 'quad_sim'" in out.stderr and "'m'" in out.stderr


@pytest.mark.slow
def test_colcon_builds_the_workspace_with_ament_executables(tmp_path):
    ws = tmp_path / "ws"
    ws.mkdir()
    out = subprocess.run(
        [str(BIN / "colcon"), "build", "--base-paths", str(REPO / "src")],
        cwd=ws,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    for pkg, exes in {
        "quad_common": [],
        "quad_sim": ["node"],
        "traj_gen": ["node"],
        "nnmpc_controller": ["node", "recorder"],
    }.items():
        for exe in exes:
            path = ws / "install" / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), path
        assert (ws / "install" / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()
    # The colcon-built executable runs from its own install tree (bad value: exits 2 at once).
    site = next((ws / "install" / "quad_sim" / "lib").glob("python3*/site-packages"))
    common = next((ws / "install" / "quad_common" / "lib").glob("python3*/site-packages"))
    env = dict(
        os.environ,
        PYTHONPATH=f"{site}:{common}",
        AMENT_PREFIX_PATH=str(ws / "install" / "quad_sim"),
        PATH=f"{BIN}:{os.environ['PATH']}",
    )
    out = run([str(ws / "install" / "quad_sim" / "lib" / "quad_sim" / "node"), "--ros-args", "-p", "m:=-1.0"], env=env)
    assert out.returncode == 2 and "'m'" in out.stderr
    assert str(site) in run([sys.executable, "-c", "import quad_sim; print(quad_sim.__file__)"], env=env).stdout
    shutil.rmtree(ws)


@pytest.mark.graph
def test_lockstep_sim_without_a_controller_gives_up_naming_the_cause():
    out = run(
        [
            str(BIN / "ros2"),
            "run",
            "quad_sim",
            "node",
            "--ros-args",
            "-p",
            "lockstep_timeout_s:=0.05",
            "-p",
            "max_missed_ticks:=2",
            "-p",
            "initial_state:=[0.0,0.0,3.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0]",
        ]
    )
    assert out.returncode == 1
    assert "no rotor command for 3 ticks in a row" in out.stderr and "missed=3" in out.stderr
