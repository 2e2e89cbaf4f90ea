"""Where the project's sources are, and the environments a child process needs to import them."""
from __future__ import annotations

import contextlib
import importlib
import io
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TEST_DIR = REPO / "test"
PYTHON_PACKAGES = ("mavts_controller", "mavts_plant", "mavts_swarmlink", "mavts_bringup")
"""The ament_python packages; each is ``REPO/<name>/<name>``."""
ROS_SIDE_PACKAGES = ("mavts_bringup",)
"""Packages that are ROS throughout (the bring-up); the others are ROS only in their ``nodes/`` folders."""
FALLBACK_PACKAGE = "mavts_ros2_fallback"
"""The fallback ``ros2`` command's package, ``REPO/tools/ros2_fallback/<name>``."""
ACTIVATE_TIMEOUT_S = 60.0
CHILD_TIMEOUT_S = 120.0


def source_pythonpath() -> str:
    """PYTHONPATH that imports every package straight from the source tree."""
    return os.pathsep.join(str(REPO / package) for package in PYTHON_PACKAGES)


def source_env(**extra: str) -> dict[str, str]:
    """This process's environment with :func:`source_pythonpath` (for ``python -m mavts_...`` children)."""
    return dict(os.environ, PYTHONPATH=source_pythonpath(), **extra)


def run_module(module: str, *args: str, timeout_s: float = CHILD_TIMEOUT_S,
               env: Mapping[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m module args`` from the repository root (``env`` default: :func:`source_env`), output captured."""
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=REPO,
                          env=dict(source_env() if env is None else env), timeout=timeout_s)


UNKNOWN_NAMES = [(["--config", "no_such_airframe"], "no_such_airframe"),
                 (["--scenario", "no_such_scenario"], "no_such_scenario")]
"""(arguments, what stderr must name) for the airframe and scenario options every run command takes."""


def call_main(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``module.main(args)`` in this process, its exit status and output captured as :func:`run_module` does.

    For the checks of bad input, which end before a command starts anything: a child process would
    spend seconds importing what this one has imported already. ``argparse``'s exit is caught.
    """
    main = importlib.import_module(module).main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(list(args))
        except SystemExit as stop:
            status = stop.code if isinstance(stop.code, int) else 1
    return subprocess.CompletedProcess([module, *args], status, out.getvalue(), err.getvalue())


def assert_refused_before_writing(module: str, *args: str, out: Path, message: str) -> None:
    """``module.main(args --out out)`` returns 2 naming ``message`` on stderr, and nothing exists at ``out``.

    In this process (:func:`call_main`); that ``python -m module`` runs ``main`` is each command's own test.
    """
    result = call_main(module, *args, "--out", str(out))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr, result.stderr
    assert not out.exists(), "nothing may be written (or started) on bad input"


def activated_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) after ``source scripts/activate`` without set-up."""
    script = REPO / "scripts" / "activate"
    dump = subprocess.run(["bash", "-c", f"MAVTS_ACTIVATE_NO_SETUP=1 source '{script}' >/dev/null && env -0"],
                          env=None if base is None else dict(base), check=True, capture_output=True,
                          timeout=ACTIVATE_TIMEOUT_S).stdout.decode()
    return dict(item.split("=", 1) for item in dump.split("\0") if "=" in item)


def package_modules(package: str, root: Path | None = None) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``package`` in ``root/package`` (default ``REPO/package``)."""
    root = REPO / package if root is None else root
    modules = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules
