"""Ctrl-C and SIGTERM stop a node cleanly (exit 0) even in the middle of a callback.

rclpy's signal handler shuts the context down from its own thread; a callback
running at that moment fails in ``publish`` ("publisher's context is invalid").
Before ``spin_until_stopped`` such a stop exited 1, and the HIL run reported a
node failure after a good flight.

Ctrl-C must not cut a callback short either: Python's own SIGINT handler
raised KeyboardInterrupt wherever the main thread was; inside the
recorder's mcap ``add_message`` that leaves the file unreadable (one HIL
benchmark run ended without metrics so). A first Ctrl-C now only stops the executor between
callbacks; a second one still interrupts a stuck node.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

import pytest
from support.busy_publisher import BURSTS_REPORTED
from support.processes import logged_process, wait_for, wait_for_line
from support.project import TEST_DIR

STOP_TIMEOUT_S = 20.0
RECORDS_TIMEOUT_S = 30.0


@contextmanager
def helper_process(ros_env: dict[str, str], tmp_path: Path, script: str,
                   *args: str) -> Iterator[tuple[subprocess.Popen, Path]]:
    """Run a test/support script, output in ``tmp_path/<script>.log``, once it printed ``ready``."""
    log = tmp_path / f"{script}.log"
    with logged_process([sys.executable, str(TEST_DIR / "support" / script), *args], ros_env, log,
                        ready=True) as process:
        yield process, log


def stop_with(process: subprocess.Popen, log: Path, stop_signal: int) -> str:
    """Send ``stop_signal`` to the helper process alone; its whole output once it has exited."""
    process.send_signal(stop_signal)
    process.wait(timeout=STOP_TIMEOUT_S)
    return log.read_text()


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_publishing_callback_exits_0(ros_env: dict[str, str], tmp_path: Path,
                                                       stop_signal: int) -> None:
    with helper_process(ros_env, tmp_path, "busy_publisher.py") as (process, log):
        wait_for_line(process, log, f"bursts {BURSTS_REPORTED}")  # several bursts in: the signal lands in one
        output = stop_with(process, log, stop_signal)
    assert process.returncode == 0, output
    assert "Traceback" not in output, output


def records_written(path: Path) -> int:
    """Whole records (``begin end`` lines) in the record writer's file so far."""
    return path.read_text().count(" end\n") if path.exists() else 0


@pytest.mark.parametrize("records", [5, 10, 16])
def test_ctrl_c_lets_the_running_callback_finish_its_record(ros_env: dict[str, str], tmp_path: Path,
                                                            records: int) -> None:
    out = tmp_path / "records.txt"
    with helper_process(ros_env, tmp_path, "record_writer.py", str(out)) as (process, log):
        # the callback computes ~100 % of the time: the signal lands inside one, a different one each case
        wait_for(lambda: records_written(out) >= records, RECORDS_TIMEOUT_S, f"{records} records", process, log)
        output = stop_with(process, log, signal.SIGINT)
    assert process.returncode == 0, output
    lines = out.read_text().splitlines()
    assert lines[-1] == "closed", lines[-3:]
    assert len(lines) >= 2 and set(lines[:-1]) == {"begin end"}, [line for line in lines if line != "begin end"]


def test_a_second_ctrl_c_stops_a_stuck_callback(ros_env: dict[str, str], tmp_path: Path) -> None:
    records = tmp_path / "records.txt"
    with helper_process(ros_env, tmp_path, "record_writer.py", str(records), "--hang") as (process, log):
        # the hanging callback has begun its record (``begin`` with no `` end``)
        wait_for(lambda: records.read_text().endswith("begin"), RECORDS_TIMEOUT_S, "the stuck callback", process, log)
        process.send_signal(signal.SIGINT)
        with pytest.raises(subprocess.TimeoutExpired):
            process.wait(timeout=1.0)  # the first one waits for the callback, which never returns
        output = stop_with(process, log, signal.SIGINT)
    assert process.returncode == 0, output


CTRL_C_IN_SPIN = textwrap.dedent("""\
    import sys
    from mavts_ros2_fallback import graph

    spins = [0]

    def interrupt_on_third_spin():
        spins[0] += 1
        if spins[0] == 3:
            raise KeyboardInterrupt
        return False

    executors = []
    try:
        with graph.cli_node("ctrl_c_test") as node:
            for _ in range(2):
                graph.spin_for(node, 0.02)
                executors.append(node.executor)
            graph.spin_for(node, 10.0, until=interrupt_on_third_spin)
    except KeyboardInterrupt as interrupted:
        # Keep the traceback (and the interrupted frames) alive until exit,
        # as an uncaught Ctrl-C would.
        sys.last_exc = interrupted
    print("same executor:", executors[0] is executors[1])
    print("sigint guard released:", executors[0]._sigint_gc is None)
    """)


def test_ctrl_c_inside_spin_releases_the_executor_before_exit(ros_env: dict[str, str], tmp_path: Path) -> None:
    """One executor per CLI node, shut down on the way out: nothing for Executor.__del__ to destroy twice.

    (CI once printed an InvalidHandle traceback from Executor.__del__ after
    Ctrl-C in ``topic hz``: the interrupted executor outlived the context.)
    """
    script = tmp_path / "ctrl_c_in_spin.py"
    script.write_text(CTRL_C_IN_SPIN)
    result = subprocess.run([sys.executable, str(script)], env=ros_env, capture_output=True, text=True,
                            timeout=STOP_TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    assert "same executor: True" in result.stdout, result.stdout
    assert "sigint guard released: True" in result.stdout, result.stdout
    assert "Traceback" not in result.stderr and "Exception ignored" not in result.stderr, result.stderr


def test_an_error_while_the_context_is_alive_still_propagates(rclpy: ModuleType) -> None:
    from mavts_controller.nodes.node_params import spin_until_stopped
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=0)
    messages: list[str] = []

    class Logger:
        def info(self, text: str) -> None:
            messages.append(text)

    def faulty_spin() -> None:
        raise ValueError("a real bug in a callback")

    def spin_then_context_gone() -> None:
        rclpy.shutdown(context=context)
        raise RuntimeError("publisher's context is invalid")

    try:
        with pytest.raises(ValueError, match="a real bug"):
            spin_until_stopped(faulty_spin, Logger(), context)
        assert spin_until_stopped(lambda: None, Logger(), context) is False
        assert spin_until_stopped(spin_then_context_gone, Logger(), context) is True
        assert messages and "context is invalid" in messages[0]
    finally:
        rclpy.try_shutdown(context=context)
