"""``node --help`` without the simulator or the trajectory generator: the controller needs neither."""

from __future__ import annotations

import os
import subprocess
import sys

from nnmpc_controller.nodes.controller_config import NODE_PARAMETERS

# Exactly the check: both packages made unimportable, then the node's module run as `node --help`.
HELP = (
    "import sys; sys.modules['quad_sim']=None; sys.modules['traj_gen']=None; import runpy, sys; "
    "sys.argv=['node','--help']; runpy.run_module('nnmpc_controller.nodes.controller', run_name='__main__')"
)
# The same import path with nothing blocked: what did it load? (An import that failed quietly above shows here.)
IMPORTS = (
    "import sys; from nnmpc_controller.nodes import controller\n"
    "try:\n    controller.main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
    "print('LOADED', sorted(m for m in sys.modules if m.split('.')[0] in ('quad_sim', 'traj_gen')))"
)


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=dict(os.environ)
    )


def test_node_help_runs_without_quad_sim_and_traj_gen():
    done = _run(HELP)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: node [-h]")
    for spec in NODE_PARAMETERS:
        assert f"  {spec.name} = " in done.stdout, spec.name
    assert "mpc.q_velocity = 3.0" in done.stdout and "controller = 'nnmpc'" in done.stdout


def test_the_node_s_imports_load_neither_quad_sim_nor_traj_gen():
    done = _run(IMPORTS)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "LOADED []"
