"""The executor of every MAVTS executable (``MAVTS_EXECUTOR``): both kinds stop cleanly, a bad name is refused,
and the default events executor leaves the GIL to the node's other threads while it waits."""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from support.busy_publisher import BURSTS_REPORTED
from support.processes import wait_for_line
from support.project import TEST_DIR
from test_node_shutdown import helper_process, stop_with

TIMEOUT_S = 30.0


@pytest.mark.parametrize("kind", ["events", "single_threaded"])
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_each_executor_stops_a_busy_node_with_exit_0(ros_env: dict[str, str], tmp_path: Path, kind: str,
                                                     stop_signal: int) -> None:
    env = {**ros_env, "MAVTS_EXECUTOR": kind}
    with helper_process(env, tmp_path, "busy_publisher.py") as (process, log):
        wait_for_line(process, log, f"bursts {BURSTS_REPORTED}")
        output = stop_with(process, log, stop_signal)
    assert process.returncode == 0, output
    assert "Traceback" not in output, output


def test_an_unknown_executor_is_refused_naming_the_variable(ros_env: dict[str, str]) -> None:
    result = subprocess.run([sys.executable, str(TEST_DIR / "support" / "busy_publisher.py")],
                            env={**ros_env, "MAVTS_EXECUTOR": "multi"}, capture_output=True, text=True,
                            timeout=TIMEOUT_S)
    assert result.returncode == 2, result.stderr
    assert "MAVTS_EXECUTOR='multi' must be one of events, single_threaded" in result.stderr, result.stderr


GIL_PROBE = textwrap.dedent("""\
    import threading, time
    import rclpy
    from mavts_controller.nodes.executor import make_executor

    rclpy.init()
    node = rclpy.create_node("gil_probe")
    executor, _ = make_executor("events")
    executor.add_node(node)
    count, stop = [0], threading.Event()

    def count_while_waiting():
        while not stop.is_set():
            count[0] += 1
            time.sleep(0.001)

    thread = threading.Thread(target=count_while_waiting)
    thread.start()
    for _ in range(10):  # nothing to dispatch: each call waits its whole timeout
        executor.spin_once(timeout_sec=0.1)
    stop.set()
    thread.join()
    print("iterations", count[0])
    executor.shutdown(timeout_sec=0.0)
    node.destroy_node()
    rclpy.shutdown()
    """)


def test_the_events_executor_releases_the_gil_while_it_waits(ros_env: dict[str, str], tmp_path: Path) -> None:
    script = tmp_path / "gil_probe.py"
    script.write_text(GIL_PROBE)
    result = subprocess.run([sys.executable, str(script)], env=ros_env, capture_output=True, text=True,
                            timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    iterations = int(result.stdout.split("iterations")[1])
    # ~1000 in the 1 s of waits (1 ms sleeps); a wait that held the GIL would leave the thread 0-2.
    assert iterations > 100, result.stdout
