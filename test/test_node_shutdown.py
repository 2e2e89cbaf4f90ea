"""Ctrl-C and SIGTERM stop a node cleanly (exit 0) even in the middle of a callback.

rclpy's signal handler shuts the context down from its own thread; a callback
running at that moment fails in ``publish`` ("publisher's context is invalid").
Before ``spin_until_stopped`` such a stop exited 1, and the HIL run reported a
node failure after a good flight.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SUPPORT = Path(__file__).resolve().parent / "support"
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 20.0


@pytest.mark.ros
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_publishing_callback_exits_0(ros_env: dict[str, str], stop_signal: int) -> None:
    process = subprocess.Popen([sys.executable, str(SUPPORT / "busy_publisher.py")], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        first_line = process.stdout.readline()
        assert first_line.strip() == "ready" and time.monotonic() < deadline, first_line
        time.sleep(0.3)  # several bursts in: the signal lands inside one of them
        process.send_signal(stop_signal)
        output, _ = process.communicate(timeout=STOP_TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, output
    assert "Traceback" not in output, output


def test_an_error_while_the_context_is_alive_still_propagates() -> None:
    rclpy = pytest.importorskip("rclpy", reason="needs rclpy (scripts/mavts test)")
    from rclpy.context import Context

    from mavts_controller.node_params import spin_until_stopped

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
