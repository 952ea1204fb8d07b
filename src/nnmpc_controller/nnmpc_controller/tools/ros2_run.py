"""The ``ros2`` entry point's first home, kept so that installed ``ros2`` scripts and imports keep working.

The command lives in :mod:`nnmpc_controller.tools.ros2cli_compat` now (``run`` and ``pkg`` in its
:mod:`~nnmpc_controller.tools.ros2cli_compat.run`); a ``ros2`` script installed before the move still
imports ``main`` from here.
"""

from __future__ import annotations

from nnmpc_controller.tools.ros2cli_compat import main
from nnmpc_controller.tools.ros2cli_compat.run import find_executable, list_executables

__all__ = ["find_executable", "list_executables", "main"]
