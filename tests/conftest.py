"""Test environment: DDS on loopback, a domain of our own, the venv's ament prefix."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# The suite's shared helpers (capture, numdiff, netwatch, robustness/lockstep_graph) import by bare name
# from every folder of the mirrored tree.
sys.path[:0] = [str(REPO / "tests"), str(REPO / "tests" / "robustness")]
# Before anything imports rclpy: discovery never leaves the machine, and the
# suite's traffic stays in its own domain (override with NNMPC_TEST_DOMAIN_ID).
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_DOMAIN_ID"] = os.environ.get("NNMPC_TEST_DOMAIN_ID", "42")
if sys.prefix not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (sys.prefix, os.environ.get("AMENT_PREFIX_PATH", "")) if p
    )
os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
# The entry points' quick-discovery profile, for the suite's own participants too (unless one is set).
from quad_common.ros_support import apply_ros_env_defaults  # noqa: E402

apply_ros_env_defaults()
# The model loader's layer cache (learning.artifact) in a folder of this session's, for every node it starts.
if "NNMPC_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["NNMPC_CACHE_DIR"] = tempfile.mkdtemp(prefix="nnmpc-test-cache-")


@pytest.fixture(scope="session")
def rclpy_context():
    """One rclpy context for the in-process node tests."""
    import rclpy

    rclpy.init(args=[])
    yield rclpy
    rclpy.try_shutdown()
