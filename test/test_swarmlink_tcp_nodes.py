"""The ``swarmlink`` node as its own process on a ``mavts_tcp`` bus, heard by a bus in this process.

A Swarmlink node (re)started while the vehicles fly must not disarm them before it knows the flight mode:
it sends no COMMAND until the first ``reference``, then arms the vehicles with that reference's mode.
"""
from __future__ import annotations

import time
from pathlib import Path

import can
import pytest
from ros_harness import node_under_test, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_controller.nodes.node_params import COMMAND_QOS
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.protocol import Kind, parse_can_id
from mavts_swarmlink.tcp_hub import CanHub

from mavts_msgs.msg import FlightMode, LoadReference

TIMEOUT_S = 20.0
QUIET_S = 1.5
"""Longer than the node's command period (1 s): an unconditional command would have gone out by then."""


@pytest.mark.slow
def test_a_started_swarmlink_node_commands_nothing_before_the_reference(ros_env: dict[str, str],
                                                                        tmp_path: Path) -> None:
    codec = default_codec()
    with CanHub(port=0) as hub, can.Bus(interface="mavts_tcp", channel=f"127.0.0.1:{hub.address[1]}") as bus:
        parameters = {"can_interface": "mavts_tcp", "can_channel": f"127.0.0.1:{hub.address[1]}"}
        with node_under_test(ros_env, tmp_path, "mavts_swarmlink", "swarmlink", "/t",
                             parameters) as (process, log, node, executor):
            kinds: list[tuple[float, Kind, tuple]] = []

            def hear() -> None:
                message = bus.recv(0.0)
                while message is not None:
                    parsed = parse_can_id(message.arbitration_id)
                    if parsed is not None:
                        kinds.append((time.monotonic(), parsed[0],
                                      codec.decode(message.arbitration_id, message.data).values))
                    message = bus.recv(0.0)

            def heard(kind: Kind) -> bool:
                hear()
                assert process.poll() is None, log.read_text()[-3000:]
                return any(k == kind for _, k, _ in kinds)

            assert spin_until(executor, lambda: heard(Kind.HEARTBEAT), TIMEOUT_S), log.read_text()[-3000:]
            first_s = kinds[0][0]
            spin_until(executor, lambda: heard(Kind.COMMAND) or time.monotonic() - first_s > QUIET_S, QUIET_S + 1)
            assert not any(k == Kind.COMMAND for _, k, _ in kinds), "no command before the first reference"
            reference = node.create_publisher(LoadReference, "/t/reference", COMMAND_QOS)
            assert spin_until(executor, lambda: (reference.publish(LoadReference(mode=FlightMode(
                mode=FlightMode.FLIGHT))), heard(Kind.COMMAND))[1], TIMEOUT_S), log.read_text()[-3000:]
    command = next(values for _, k, values in kinds if k == Kind.COMMAND)
    assert dict(zip(codec.layout_names(Kind.COMMAND), command)) == {"ARM": 1, "FLIGHT_MODE": FlightMode.FLIGHT}
