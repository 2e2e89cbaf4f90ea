"""Shared pytest fixtures.

Every process a test starts inherits localhost-only DDS discovery
(ENVIRONMENT.md: Fast DDS multicast must not leave loopback), and every
ROS test gets a ROS_DOMAIN_ID of its own so concurrent runs never cross-talk.
"""
from __future__ import annotations

import functools
import itertools
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# Domain ids 0..101 are valid for Fast DDS on Linux with default ports; the
# base is spread by pid so two pytest runs on one machine rarely collide.
_DOMAIN_ID_SPAN = 100
_domain_counter = itertools.count()


def pytest_configure(config: pytest.Config) -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID in [1, 100] not used before by this pytest process."""
    base = os.getpid() % _DOMAIN_ID_SPAN
    return 1 + (base + next(_domain_counter)) % _DOMAIN_ID_SPAN


@functools.lru_cache(maxsize=1)
def activated_environment() -> tuple[tuple[str, str], ...]:
    """The environment of ``source scripts/activate`` (without re-running set-up).

    Lets ROS tests run the same whether pytest was started by
    ``scripts/mavts test`` or by hand from the venv.
    """
    if not (REPO / "ros2_ws" / "install" / "setup.bash").is_file():
        pytest.fail("ros2_ws is not built: run the tests with `scripts/mavts test` (it sets itself up)")
    dump = subprocess.run(
        ["bash", "-c", f"MAVTS_ACTIVATE_NO_SETUP=1 source '{REPO / 'scripts' / 'activate'}' >/dev/null && env -0"],
        check=True, capture_output=True, timeout=60).stdout.decode()
    return tuple(tuple(item.split("=", 1)) for item in dump.split("\0") if "=" in item)  # type: ignore[misc]


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for ROS child processes: the MAVTS overlay, loopback-only DDS, a private domain."""
    env = dict(activated_environment())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["PYTHONUNBUFFERED"] = "1"
    return env
