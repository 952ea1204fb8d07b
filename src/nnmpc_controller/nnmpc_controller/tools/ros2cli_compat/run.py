"""``ros2 run PKG EXE [args]`` and ``ros2 pkg executables PKG`` for machines without ros2cli.

``run`` resolves the executable exactly as ros2run does, through the ament index:
``<prefix of PKG>/lib/PKG/EXE``, which must be an executable file. On a stock
ROS 2 install the real ``ros2 run`` finds the same executables.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from nnmpc_controller.errors import LookupFailure

__all__ = ["add_parser", "find_executable", "list_executables"]


def _package_libexec(package: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return os.path.join(get_package_prefix(package), "lib", package)
    except PackageNotFoundError as exc:
        raise LookupFailure(f"Package '{package}' not found") from exc


def list_executables(package: str) -> list[str]:
    """Names of the executables of ``package`` (sorted)."""
    libexec = _package_libexec(package)
    if not os.path.isdir(libexec):
        return []
    return sorted(
        name
        for name in os.listdir(libexec)
        if os.path.isfile(os.path.join(libexec, name)) and os.access(os.path.join(libexec, name), os.X_OK)
    )


def find_executable(package: str, executable: str) -> str:
    """Absolute path of ``executable`` of ``package``. Raises LookupFailure."""
    if executable not in list_executables(package):
        raise LookupFailure(f"No executable found: '{executable}' in package '{package}'")
    return os.path.join(_package_libexec(package), executable)


def _run(args: argparse.Namespace) -> int:
    path = find_executable(args.package_name, args.executable_name)
    command = (shlex.split(args.prefix) if args.prefix else []) + [path, *args.argv]
    sys.stdout.flush()
    os.execvp(command[0], command)
    return 0  # not reached


def _executables(args: argparse.Namespace) -> int:
    for name in list_executables(args.package_name):
        print(f"{args.package_name} {name}")
    return 0


def add_parser(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run`` and ``pkg executables`` (no graph: they read the ament index)."""
    run = verbs.add_parser("run", help="run an executable of a package")
    run.add_argument("--prefix", help="prefix command, e.g. 'gdb -ex run --args'")
    run.add_argument("package_name")
    run.add_argument("executable_name")
    run.add_argument("argv", nargs=argparse.REMAINDER, help="arguments for the executable")
    run.set_defaults(func=_run)
    pkg = verbs.add_parser("pkg", help="package queries")
    pkg_sub = pkg.add_subparsers(dest="pkg_verb", required=True)
    exes = pkg_sub.add_parser("executables", help="list the executables of a package")
    exes.add_argument("package_name")
    exes.set_defaults(func=_executables)
