"""Shared pytest fixtures and the markers' meaning.

Every process a test starts inherits localhost-only DDS discovery
(ENVIRONMENT.md: Fast DDS multicast must not leave loopback), and every
ROS test gets a ROS_DOMAIN_ID of its own so concurrent runs never cross-talk.

Markers (``-m "not ros"``, ``-m "not slow"``):

* ``ros`` is set here, never by hand: on every test that requests a ROS fixture
  (:data:`ROS_FIXTURES`, directly or through another fixture) and on every test
  of a module that imports ROS, directly or through a project module or test
  helper (read with ``ast``, see ``support.imports``);
* ``vcan`` is set here on every test that requests the ``vcan0`` fixture;
* ``slow`` is set by hand on the HIL flights, campaigns, long simulations, the
  100 000-frame fuzz and the node and CLI runs (each more than about 2.5 s on a quiet
  machine, measured with ``--durations``), so ``-m "not slow"`` is the quick loop.
"""
from __future__ import annotations

import functools
import itertools
import os
from pathlib import Path
from types import ModuleType

import pytest
from mavts_controller.airframe import Airframe, SystemModel, build_system_model, load_airframe
from mavts_swarmlink.bus import socketcan_available
from support.imports import imports_ros
from support.project import REPO, activated_env

MARKERS = {
    "ros": "needs ROS: starts ROS processes or imports rclpy or messages (set automatically by conftest)",
    "vcan": "needs a SocketCAN vcan0 interface (set automatically by the vcan0 fixture)",
    "slow": "HIL flights, campaigns, long simulations, the long fuzz, node and CLI runs: tests of more than about 2.5 s",
}
pytest_plugins = ["support.mutation_order"]  # under mutmut, a mutant's tests run fastest first
ROS_FIXTURES = frozenset({"ros_env", "rclpy"})
"""Fixtures that give a test ROS; a test requesting one is marked ``ros``."""

# Domain ids 0..101 are valid for Fast DDS on Linux with default ports; the
# base is spread by pid so two pytest runs on one machine rarely collide.
_DOMAIN_ID_SPAN = 100
_domain_counter = itertools.count()


def pytest_configure(config: pytest.Config) -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    for name, meaning in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {meaning}")


@functools.lru_cache(maxsize=None)
def _module_imports_ros(path: Path) -> bool:
    return bool(imports_ros(path))


def needs_ros(item: pytest.Item) -> bool:
    """True when ``item`` requests a ROS fixture or lives in a module that imports ROS."""
    fixtures = set(getattr(item, "fixturenames", ()))
    return bool(fixtures & ROS_FIXTURES) or (item.path.suffix == ".py" and _module_imports_ros(item.path))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if needs_ros(item):
            item.add_marker(pytest.mark.ros)
        if "vcan0" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.vcan)


# ----------------------------------------------------------------------------- ROS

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
    return tuple(activated_env().items())


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for ROS child processes: the MAVTS overlay, loopback-only DDS, a private domain."""
    env = dict(activated_environment())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def rclpy() -> ModuleType:
    """rclpy, for a test that uses it (or imports node modules) in this process; skipped where it is missing."""
    from ros_harness import rclpy as module

    return module


@pytest.fixture
def vcan0() -> str:
    """The SocketCAN channel ``vcan0``; the test is skipped where the interface does not exist."""
    if not socketcan_available("vcan0"):
        pytest.skip("no vcan0: this kernel has no vcan module (ip link add dev vcan0 type vcan fails; "
                    "see scripts/vcan_up.sh)")
    return "vcan0"


# ----------------------------------------------------------------------------- the paper's airframes
# Airframes and system models are frozen (read-only arrays), so one instance serves the whole session.

@pytest.fixture(scope="session")
def paper_airframe() -> Airframe:
    """``paper_6quad``: the six-quadrotor system of the paper's Table 2."""
    return load_airframe("paper_6quad")


@pytest.fixture(scope="session")
def paper_model(paper_airframe: Airframe) -> SystemModel:
    """The system model (masses, inertia, allocation matrix B) of ``paper_6quad``."""
    return build_system_model(paper_airframe)


@pytest.fixture(scope="session")
def prototype_airframe() -> Airframe:
    """``prototype_3quad``: the three-quadrotor prototype."""
    return load_airframe("prototype_3quad")
