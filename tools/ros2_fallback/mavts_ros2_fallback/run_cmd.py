"""``ros2 run <package> <executable> [args...]``.

The executable is ``<prefix>/lib/<package>/<executable>`` where ``<prefix>``
is the first entry of ``AMENT_PREFIX_PATH`` whose resource index registers
``<package>`` (``share/ament_index/resource_index/packages/<package>``); that
is where ament_python's ``setup.cfg`` (``install_scripts=$base/lib/<pkg>``)
and ament_cmake put them. The process image is replaced (``os.execv``), so
signals, exit status and stdio belong to the executable, with no wrapper in
between.
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from mavts_ros2_fallback import ament_index

EXIT_NOT_FOUND = 1


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``run`` command."""
    parser = subparsers.add_parser(
        "run", help="Run an executable of a package",
        description="Run <prefix>/lib/<package>/<executable> found through AMENT_PREFIX_PATH.")
    parser.add_argument(
        "--prefix", metavar="PREFIX", default=None,
        help="Prefix command, split like a shell would, e.g. 'gdb -ex run --args'")
    parser.add_argument("package_name", help="Name of the ROS package")
    parser.add_argument("executable_name", help="Name of the executable")
    parser.add_argument("argv", nargs=argparse.REMAINDER, help="Arguments passed to the executable")
    parser.set_defaults(handler=main_run)


def find_executable(package: str, executable: str) -> Path:
    """Path of ``executable`` of ``package``.

    Raises
    ------
    LookupError
        With the user-facing message when the package or the executable is
        not found (or not executable).
    """
    prefix = ament_index.package_prefix(package)
    if prefix is None:
        raise LookupError(f"Package '{package}' not found "
                          f"(searched AMENT_PREFIX_PATH: {_searched()})")
    candidate = prefix / "lib" / package / executable
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return candidate
    available = executables(package)
    hint = f"; executables: {', '.join(available)}" if available else ""
    raise LookupError(f"No executable '{executable}' found in package '{package}' "
                      f"under {prefix / 'lib' / package}{hint}")


def executables(package: str) -> list[str]:
    """Names of the executable files in ``<prefix>/lib/<package>``."""
    prefix = ament_index.package_prefix(package)
    if prefix is None:
        return []
    directory = prefix / "lib" / package
    if not directory.is_dir():
        return []
    return sorted(p.name for p in directory.iterdir() if p.is_file() and os.access(p, os.X_OK))


def _searched() -> str:
    return os.pathsep.join(str(p) for p in ament_index.prefixes()) or "<empty>"


def main_run(args: argparse.Namespace) -> int:
    """Replace this process by the executable; returns only on failure."""
    try:
        path = find_executable(args.package_name, args.executable_name)
    except LookupError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_NOT_FOUND
    command = [str(path), *args.argv]
    if args.prefix:
        command = [*shlex.split(args.prefix), *command]
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvp(command[0], command)
    except OSError as exc:
        print(f"Failed to execute {command[0]}: {exc}", file=sys.stderr)
        return EXIT_NOT_FOUND
    return EXIT_NOT_FOUND  # not reached: execvp does not return on success
