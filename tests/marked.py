"""The processes of one test's run: each inherits ``NNMPC_TEST_MARK=<mark>`` from the command the test started, so
they can be found (and counted as left behind) however they were started: Ray's, a launcher's, a graph's."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path


def marked_pids(mark: str) -> list[int]:
    """The processes whose environment holds ``NNMPC_TEST_MARK=mark``."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if f"NNMPC_TEST_MARK={mark}".encode() in Path(f"/proc/{entry}/environ").read_bytes():
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def cmdline(pid: int) -> bytes:
    """A process's command line ('' once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return b""


def left_running(mark: str, wait_s: float = 10.0) -> list[str]:
    """The command lines of the processes that inherited ``mark`` and still run ``wait_s`` after its end."""
    deadline = time.monotonic() + wait_s
    while marked_pids(mark) and time.monotonic() < deadline:
        time.sleep(0.2)
    return [cmdline(p)[:120].decode(errors="replace") for p in marked_pids(mark)]


def ctrl_c_when(
    proc: subprocess.Popen,
    ready: Callable[[], bool],
    what: str,
    settle_s: float,
    check: Callable[[], None] | None = None,
    timeout_s: float = 120.0,
) -> str:
    """Wait until ``ready()`` (``proc``, started in a session of its own, still running), ``settle_s`` more, run
    ``check``, then Ctrl-C its process group as a terminal does; its standard error once it ended. Killed if not."""
    try:
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            assert time.monotonic() < deadline, f"the {what} did not start"
            time.sleep(0.2)
        time.sleep(settle_s)
        if check is not None:
            check()
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        return str(proc.communicate(timeout=90)[1])
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
