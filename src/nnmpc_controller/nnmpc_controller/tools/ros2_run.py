"""A minimal ``ros2`` command for machines without ros2cli: ``ros2 run PKG EXE [args]``.

It resolves the executable exactly as ros2run does, through the ament index:
``<prefix of PKG>/lib/PKG/EXE``, which must be an executable file. On a stock
ROS 2 install the real ``ros2 run`` finds the same executables.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from nnmpc_controller.errors import LookupFailure
from quad_common.ros_support import apply_ros_env_defaults

__all__ = ["find_executable", "list_executables", "main"]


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


def main(argv: list[str] | None = None) -> int:
    apply_ros_env_defaults()
    parser = argparse.ArgumentParser(
        prog="ros2",
        description="Subset of ros2cli for this project: 'run' and 'pkg executables'.",
        epilog="examples:\n  ros2 run quad_sim node --ros-args -p mode:=lockstep\n  ros2 pkg executables nnmpc_controller",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="verb", required=True)
    run = sub.add_parser("run", help="run an executable of a package")
    run.add_argument("--prefix", help="prefix command, e.g. 'gdb -ex run --args'")
    run.add_argument("package_name")
    run.add_argument("executable_name")
    run.add_argument("argv", nargs=argparse.REMAINDER, help="arguments for the executable")
    pkg = sub.add_parser("pkg", help="package queries")
    pkg_sub = pkg.add_subparsers(dest="pkg_verb", required=True)
    exes = pkg_sub.add_parser("executables", help="list the executables of a package")
    exes.add_argument("package_name")
    args = parser.parse_args(argv)
    try:
        if args.verb == "pkg":
            for name in list_executables(args.package_name):
                print(f"{args.package_name} {name}")
            return 0
        path = find_executable(args.package_name, args.executable_name)
    except LookupFailure as exc:
        print(exc, file=sys.stderr)
        return 1
    command = (shlex.split(args.prefix) if args.prefix else []) + [path, *args.argv]
    sys.stdout.flush()
    os.execvp(command[0], command)
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
