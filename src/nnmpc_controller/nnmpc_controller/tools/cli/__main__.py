"""``python -m nnmpc_controller.tools.cli``: the same as the ``nnmpc`` command."""

from __future__ import annotations

import sys

from nnmpc_controller.tools.cli import main

__all__: list[str] = []

sys.exit(main())
