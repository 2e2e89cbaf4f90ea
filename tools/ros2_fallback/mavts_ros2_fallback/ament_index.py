"""Read the ament resource index over ``AMENT_PREFIX_PATH``.

A prefix is a directory holding ``share/ament_index/resource_index/<type>/<name>``
marker files (a ``/opt/ros/jazzy``, a colcon ``install/<pkg>``, or the venv of
the ROS 2 wheels). This module is the few lines of ``ament_index_python`` the
fallback needs, kept here so that ``ros2 run`` and ``ros2 interface`` work
without importing any ROS package.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

RESOURCE_INDEX_SUBDIR = Path("share") / "ament_index" / "resource_index"
PACKAGES_RESOURCE = "packages"
INTERFACES_RESOURCE = "rosidl_interfaces"


def prefixes() -> list[Path]:
    """The ament prefixes to search, first one wins.

    Returns
    -------
    list of Path
        The entries of ``AMENT_PREFIX_PATH`` in order, followed by this
        interpreter's own prefix (``sys.prefix``) when it holds a resource
        index and is not listed yet. The ROS 2 wheels install std_msgs and
        friends in the venv, which is then the underlay of everything this
        interpreter can import; a shell that sourced only a workspace's
        ``install/setup.bash`` still finds ``std_msgs/msg/Header``.
    """
    raw = os.environ.get("AMENT_PREFIX_PATH", "")
    entries = [Path(p) for p in raw.split(os.pathsep) if p]
    own = Path(sys.prefix)
    if (own / RESOURCE_INDEX_SUBDIR).is_dir() and own.resolve() not in {p.resolve() for p in entries}:
        entries.append(own)
    return entries


def package_prefix(package: str) -> Path | None:
    """Prefix that registers ``package``, or None when no prefix does."""
    for prefix in prefixes():
        if (prefix / RESOURCE_INDEX_SUBDIR / PACKAGES_RESOURCE / package).is_file():
            return prefix
    return None


def resources(resource_type: str) -> dict[str, Path]:
    """All resources of one type: name -> prefix (first prefix wins)."""
    found: dict[str, Path] = {}
    for prefix in prefixes():
        directory = prefix / RESOURCE_INDEX_SUBDIR / resource_type
        if not directory.is_dir():
            continue
        for marker in sorted(directory.iterdir()):
            if marker.is_file() and not marker.name.startswith("."):
                found.setdefault(marker.name, prefix)
    return found


def resource_content(resource_type: str, name: str) -> str | None:
    """Text of the marker file ``<type>/<name>`` in the first prefix holding it."""
    for prefix in prefixes():
        marker = prefix / RESOURCE_INDEX_SUBDIR / resource_type / name
        if marker.is_file():
            return marker.read_text(encoding="utf-8")
    return None
