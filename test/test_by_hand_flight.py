"""The by-hand flight of docs/by_hand.md, run as its shell steps: ``ros2 run`` per node, service calls, a goal.

Every step is the documented command line (checked against the doc), run as
a process with the fallback ``ros2`` (or the real one, the same command) on a
private ROS_DOMAIN_ID, loopback only. What a user watches with ``ros2 topic
echo`` decides when to take the next step; every wait is bounded. The verdict
comes from the bag that ``ros2 bag record`` wrote: the load reached the goal
and landed.
"""
from __future__ import annotations

import math
import shlex
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_harness import rclpy  # noqa: F401  - first: fails this module, saying why, where rclpy is missing
from mavts_bringup.bag import iter_decoded, read_info
from support.processes import stop_process_group, wait_for
from support.project import REPO
from test_ros2_fallback import CLI, with_fallback

DOC = REPO / "docs" / "by_hand.md"
NODES = (
    "ros2 run mavts_plant plant --ros-args -r __ns:=/mavts",
    "ros2 run mavts_swarmlink swarmlink_hil --ros-args -r __ns:=/mavts",
    "ros2 run mavts_controller controller --ros-args -r __ns:=/mavts "
    "-p tilt_cos_min:=0.95 -p tilt_cos_max:=1.0 -p obstacles:='[1.5, 0.5, -2.5, 0.4]'",
    "ros2 run mavts_controller decision --ros-args -r __ns:=/mavts "
    "-p tilt_cos_min:=0.95 -p tilt_cos_max:=1.0 -p obstacles:='[1.5, 0.5, -2.5, 0.4]'",
)
RECORD = "ros2 bag record -a -o flight"
WATCH_EVENTS = "ros2 topic echo /mavts/decision/events"
STATUS = "ros2 topic echo --once /mavts/controller/status --field solve_success"
LINK = "ros2 topic echo --once /mavts/swarmlink/link_health --field nodes --no-str"
MODE = "ros2 topic echo --once /mavts/reference --field mode.mode"
POSITION = "ros2 topic echo --once /mavts/load/state --field pose.position"
TAKEOFF = "ros2 service call /mavts/set_mode mavts_msgs/srv/SetMode '{mode: {mode: 1}}'"
GOAL = ("ros2 topic pub --once -w 2 /mavts/goal_pose geometry_msgs/msg/PoseStamped "
        "'{header: {frame_id: world}, pose: {position: {x: 1.0, y: 0.0, z: -2.0}, orientation: {w: 1.0}}}'")
FLIGHT = "ros2 service call /mavts/set_mode mavts_msgs/srv/SetMode '{mode: {mode: 2}}'"
HOLD = "ros2 service call /mavts/set_mode mavts_msgs/srv/SetMode '{mode: {mode: 3}}'"
LAND = "ros2 service call /mavts/set_mode mavts_msgs/srv/SetMode '{mode: {mode: 4}}'"
INFO = "ros2 bag info flight"
STEPS = (*NODES, RECORD, WATCH_EVENTS, STATUS, LINK, MODE, POSITION, TAKEOFF, GOAL, FLIGHT, HOLD, LAND, INFO)

GOAL_M = np.array([1.0, 0.0, -2.0])
GROUND_Z_M = 0.0
TOLERANCE_M = 0.15        # the decision's position_tolerance_m default
LANDED_TOLERANCE_M = 0.1
MODE_IDLE, MODE_HOLD, MODE_FLIGHT, MODE_LANDING = 0, 3, 2, 4
# The controller's first start builds (or loads from the cache) its NMPC.
GRAPH_TIMEOUT_S = 300.0
STEP_TIMEOUT_S = 90.0
CALL_TIMEOUT_S = 60.0


def command(step: str) -> list[str]:
    """The process of a documented step: ``ros2 ...`` is the fallback CLI here (the real one takes the same)."""
    words = shlex.split(step)
    assert words[0] == "ros2", step
    return [*CLI, *words[1:]]


def test_the_doc_shows_every_step() -> None:
    text = DOC.read_text(encoding="utf-8")
    missing = [step for step in STEPS if step not in text]
    assert not missing, f"docs/by_hand.md lacks: {missing}"


def run(step: str, env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command(step), env=env, cwd=cwd, capture_output=True, text=True, timeout=CALL_TIMEOUT_S)


@contextmanager
def shell(step: str, env: dict[str, str], cwd: Path, log: Path) -> Iterator[subprocess.Popen]:
    """A long-running step in its own "shell" (session) with working directory ``cwd``; Ctrl-C'd at the end."""
    with open(log, "w", encoding="utf-8") as stream:
        process = subprocess.Popen(command(step), env=env, cwd=cwd, stdout=stream, stderr=subprocess.STDOUT,
                                   start_new_session=True)
    try:
        yield process
    finally:
        stop_process_group(process)


def poll(step: str, env: dict[str, str], cwd: Path, done: Callable[[str], bool], timeout_s: float,
         what: str) -> str:
    """Repeat an ``echo --once`` step until ``done(stdout)``; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    last = ""
    while time.monotonic() < deadline:
        try:
            result = run(step, env, cwd)
        except subprocess.TimeoutExpired as expired:  # no message within the call's limit: look again
            last = f"{expired}"
            continue
        last = result.stdout + result.stderr
        if result.returncode == 0 and done(result.stdout):
            return result.stdout
        time.sleep(0.5)
    pytest.fail(f"{what} not seen within {timeout_s} s; last output:\n{last}")


def mode_is(mode: int) -> Callable[[str], bool]:
    return lambda out: out.split("\n---")[0].strip() == str(mode)


def position_m(out: str) -> np.ndarray:
    document = yaml.safe_load(out.split("\n---")[0])
    return np.array([document["x"], document["y"], document["z"]], dtype=float)


def vehicles_online(out: str) -> bool:
    """Every vehicle (node id >= 1) of a ``link_health`` echo is online."""
    nodes = yaml.safe_load(out.split("\n---")[0]) or []
    vehicles = [n for n in nodes if n["node_id"] >= 1]
    return bool(vehicles) and all(n["online"] for n in vehicles)


def call(step: str, env: dict[str, str], cwd: Path) -> str:
    result = run(step, env, cwd)
    assert result.returncode == 0 and "success=True" in result.stdout, (step, result.stdout, result.stderr)
    return result.stdout


@pytest.mark.slow
def test_by_hand_flight_reaches_the_goal_and_lands(ros_env: dict[str, str], tmp_path: Path) -> None:
    env = with_fallback(ros_env)
    logs = tmp_path / "logs"
    logs.mkdir()
    with ExitStack() as stack:
        for k, step in enumerate(NODES):
            stack.enter_context(shell(step, env, tmp_path, logs / f"node_{k}.log"))
        recorder = stack.enter_context(shell(RECORD, env, tmp_path, logs / "record.log"))
        # Ready: the controller publishes its status (NMPC built) and the decision reports IDLE.
        poll(STATUS, env, tmp_path, lambda out: "---" in out, GRAPH_TIMEOUT_S, "a controller status")
        poll(LINK, env, tmp_path, vehicles_online, STEP_TIMEOUT_S, "every vehicle online")
        poll(MODE, env, tmp_path, mode_is(MODE_IDLE), STEP_TIMEOUT_S, "mode IDLE")
        # only now: an echo of a topic not yet advertised exits at once ("does not appear to be published yet")
        stack.enter_context(shell(WATCH_EVENTS, env, tmp_path, logs / "events.log"))
        call(TAKEOFF, env, tmp_path)
        poll(MODE, env, tmp_path, mode_is(MODE_HOLD), STEP_TIMEOUT_S, "the automatic TAKEOFF -> HOLD")
        published = run(GOAL, env, tmp_path)
        assert published.returncode == 0, published.stderr
        wait_for(lambda: "goal_pose: accepted" in (logs / "events.log").read_text(), STEP_TIMEOUT_S,
                 "decision/events to show the goal accepted", log_path=logs / "events.log")
        call(FLIGHT, env, tmp_path)
        poll(POSITION, env, tmp_path, lambda out: np.linalg.norm(position_m(out) - GOAL_M) <= TOLERANCE_M,
             STEP_TIMEOUT_S, f"the load within {TOLERANCE_M} m of the goal")
        call(HOLD, env, tmp_path)
        poll(MODE, env, tmp_path, mode_is(MODE_HOLD), STEP_TIMEOUT_S, "FLIGHT -> HOLD")
        call(LAND, env, tmp_path)
        poll(MODE, env, tmp_path, mode_is(MODE_IDLE), STEP_TIMEOUT_S, "the automatic LANDING -> IDLE")
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(timeout=CALL_TIMEOUT_S) == 0, (logs / "record.log").read_text()
    events = (logs / "events.log").read_text()
    assert "goal_pose" in events and "accepted" in events, events

    info = run(INFO, env, tmp_path)
    assert info.returncode == 0 and "Topic: /mavts/load/state | Type: mavts_msgs/msg/LoadState" in info.stdout
    assert read_info(tmp_path / "flight").message_count > 0
    states, modes = [], []
    for topic, log_ns, _publish_ns, message in iter_decoded(tmp_path / "flight",
                                                            ["/mavts/load/state", "/mavts/reference"]):
        if topic == "/mavts/load/state":
            p = message.pose.position
            states.append((log_ns, np.array([p.x, p.y, p.z])))
        else:
            modes.append((log_ns, int(message.mode.mode)))
    flight_ns = next(t for t, m in modes if m == MODE_FLIGHT)
    landing_ns = next(t for t, m in modes if m == MODE_LANDING)
    errors = [np.linalg.norm(p - GOAL_M) for t, p in states if flight_ns <= t <= landing_ns]
    assert errors and min(errors) <= TOLERANCE_M, f"closest to the goal: {min(errors, default=math.inf):.3f} m"
    idle_after_ns = next(t for t, m in modes if t > landing_ns and m == MODE_IDLE)
    final = [p for t, p in states if t >= idle_after_ns]
    assert final, "no load state after the landing"
    assert abs(final[-1][2] - GROUND_Z_M) <= LANDED_TOLERANCE_M, f"final height z = {final[-1][2]:.3f} m"
