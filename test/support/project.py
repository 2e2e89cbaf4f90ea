"""Where the project's sources are, and the environment a child Python needs to import them (no ROS)."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PYTHON_PACKAGES = ("mavts_controller", "mavts_plant", "mavts_swarmlink", "mavts_bringup")
"""The ament_python packages; each is ``REPO/<name>/<name>``."""
ROS_SIDE_PACKAGES = ("mavts_bringup",)
"""Packages that are ROS throughout (the bring-up); the others are ROS only in their ``nodes/`` folders."""


def source_pythonpath() -> str:
    """PYTHONPATH that imports every package straight from the source tree."""
    return os.pathsep.join(str(REPO / package) for package in PYTHON_PACKAGES)


def source_env(**extra: str) -> dict[str, str]:
    """This process's environment with :func:`source_pythonpath` (for ``python -m mavts_...`` children)."""
    return dict(os.environ, PYTHONPATH=source_pythonpath(), **extra)


def package_modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``package`` (subpackages included)."""
    root = REPO / package
    modules = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules
