"""The soak of `make soak`, shortened to 90 simulated seconds with a fault every 15 s (all five kinds)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph  # flies through the ROS 2 graph (processes and DDS); `make test-fast` leaves it out

HERE = Path(__file__).resolve().parent


def test_a_short_soak_recovers_from_every_kind_of_fault(tmp_path):
    bag = tmp_path / "soak.mcap"
    env = dict(os.environ, NNMPC_SOAK_DOMAIN_ID=str(int(os.environ["ROS_DOMAIN_ID"]) + 1))
    proc = subprocess.run(
        [sys.executable, str(HERE / "soak.py"), "--minutes", "1.5", "--fault-every", "15", "--bag", str(bag)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    out = proc.stdout
    assert proc.returncode == 0, out + proc.stderr[-3000:]
    assert "soak: PASS" in out and "0 crashes" in out
    for kind in ("odometry loss", "non-finite odometry", "traj_gen killed", "solver failure", "malformed reference"):
        row = next(line for line in out.splitlines() if line.startswith(f"| {kind} |"))
        assert "NOT RECOVERED" not in row, row
    assert bag.stat().st_size > 0
