"""``mavts_tcp``: the CAN bus over TCP on the loopback (wire format, hub, python-can interface).

Every hub here listens on 127.0.0.1 with a port the kernel chose; traffic is bounded in count and time.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import can
import pytest
from support.processes import wait_for
from mavts_swarmlink.bus import BusConfig, ReopeningBus, open_device
from mavts_swarmlink.tcp_hub import CanHub
from mavts_swarmlink.tcp_wire import (HEADER_BYTES, INTERFACE_NAME, WireError, decode, encode, parse_address,
                                      record_length, split_records)

HUB_START_TIMEOUT_S = 20.0
RECV_TIMEOUT_S = 5.0


def tcp_bus(port: int, **options: object) -> can.BusABC:
    """A client bus opened through python-can's interface registry, as a node opens it."""
    return can.Bus(interface=INTERFACE_NAME, channel=f"127.0.0.1:{port}", **options)


@contextmanager
def hub_process(port: int = 0, *extra: str) -> Iterator[tuple[subprocess.Popen, int]]:
    """``python -m mavts_swarmlink.tcp_hub`` in its own process; (process, port) once it listens."""
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "hub.log"
        with open(log, "w") as out:
            process = subprocess.Popen([sys.executable, "-m", "mavts_swarmlink.tcp_hub", "--port", str(port), *extra],
                                       stdout=out, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
        try:
            wait_for(lambda: "can hub listening on 127.0.0.1:" in log.read_text(), HUB_START_TIMEOUT_S,
                     "the hub to listen", process, log)
            line = next(li for li in log.read_text().splitlines() if "can hub listening on 127.0.0.1:" in li)
            yield process, int(line.split("127.0.0.1:", 1)[1].split()[0])
        finally:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
            process.wait(timeout=HUB_START_TIMEOUT_S)


def receive(bus: can.BusABC, count: int) -> list[can.Message]:
    got = []
    deadline = time.monotonic() + RECV_TIMEOUT_S + count * 1e-3
    while len(got) < count and time.monotonic() < deadline:
        message = bus.recv(0.2)
        if message is not None:
            got.append(message)
    return got


# ----------------------------------------------------------------------------- wire format
@pytest.mark.parametrize("message", [
    can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
    can.Message(arbitration_id=0x1ABCDE01, data=bytes(range(8)), is_extended_id=True),
    can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=6, is_extended_id=False),
    can.Message(arbitration_id=0x10, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x42, data=bytes(range(64)), is_fd=True, bitrate_switch=True, is_extended_id=False),
])
def test_a_frame_round_trips_through_the_wire_format(message: can.Message) -> None:
    record = encode(message, 1234.5)
    assert record_length(record) == len(record)
    decoded = decode(record, "127.0.0.1:1")
    assert decoded.timestamp == 1234.5 and decoded.is_rx and decoded.channel == "127.0.0.1:1"
    assert decoded.equals(message, timestamp_delta=None, check_channel=False, check_direction=False)


@pytest.mark.parametrize("message, field", [
    (can.Message(arbitration_id=0x800, data=b"", is_extended_id=False), "id"),
    (can.Message(arbitration_id=0x20000000, data=b"", is_extended_id=True), "id"),
    (can.Message(arbitration_id=0x1, data=bytes(9), is_extended_id=False, check=False), "dlc"),
    (can.Message(arbitration_id=0x1, data=bytes(9), is_fd=True, is_extended_id=False, check=False), "dlc"),
])
def test_a_frame_the_format_cannot_carry_is_refused_naming_the_field(message: can.Message, field: str) -> None:
    with pytest.raises(WireError, match=f"^{field} ="):
        encode(message, 0.0)


def test_records_are_split_off_a_stream_and_a_broken_stream_is_named() -> None:
    frames = [encode(can.Message(arbitration_id=i, data=bytes([i] * (i % 9)), is_extended_id=False), float(i))
              for i in range(20)]
    stream = bytearray(b"".join(frames))
    partial = stream[:-3]
    assert split_records(partial) == frames[:-1] and len(partial) == len(frames[-1]) - 3
    out_of_step = bytearray(b"\x00" + b"".join(frames))
    with pytest.raises(WireError, match="magic"):
        split_records(out_of_step)
    bad_version = bytearray(frames[0])
    bad_version[1] = 9
    with pytest.raises(WireError, match="version"):
        record_length(bad_version)
    assert len(frames[0]) == HEADER_BYTES


@pytest.mark.parametrize("channel", ["10.1.2.3:29536", "0.0.0.0:29536", "[2001:db8::1]:29536", "example.com:1"])
def test_a_host_that_is_not_loopback_is_refused(channel: str) -> None:
    with pytest.raises(ValueError, match="channel host: .* (loopback|not an IP)"):
        can.Bus(interface=INTERFACE_NAME, channel=channel)
    with pytest.raises(ValueError, match="^host: '0.0.0.0' is not a loopback"):
        CanHub(host="0.0.0.0", port=0)


def test_addresses_parse_with_their_bounds() -> None:
    assert parse_address("127.0.0.1:29536") == ("127.0.0.1", 29536)
    assert parse_address("localhost:7") == ("127.0.0.1", 7)
    assert parse_address("[::1]:7") == ("::1", 7)
    assert parse_address("4000") == ("127.0.0.1", 4000)
    with pytest.raises(ValueError, match="port 0 must be in \\[1, 65535\\]"):
        parse_address("127.0.0.1:0")
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_address("127.0.0.1:http")
    assert "mavts_tcp" in can.interfaces.VALID_INTERFACES, "the can.interface entry point is installed"
    assert BusConfig(interface="mavts_tcp", channel="127.0.0.1:1").interface == "mavts_tcp"


def test_without_a_hub_the_bus_does_not_open_and_says_where_it_looked() -> None:
    with CanHub(port=0) as hub:
        port = hub.address[1]
    with pytest.raises(can.CanInitializationError, match=f"no CAN hub at 127.0.0.1:{port}"):
        tcp_bus(port)


# ----------------------------------------------------------------------------- across processes
ECHO_CLIENT = """
import sys, can
bus = can.Bus(interface="mavts_tcp", channel=sys.argv[1])
bus.send(can.Message(arbitration_id=0x700, data=b"ready", is_extended_id=False))
while True:
    m = bus.recv(10.0)
    if m is None or m.arbitration_id == 0x7FF:
        break
    bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=bytes(reversed(m.data)),
                         is_extended_id=m.is_extended_id))
bus.shutdown()
"""


def test_frames_round_trip_between_two_processes_in_order() -> None:
    with hub_process() as (_hub, port), tcp_bus(port) as bus:
        echo = subprocess.Popen([sys.executable, "-c", ECHO_CLIENT, f"127.0.0.1:{port}"], env=dict(os.environ))
        try:
            ready = receive(bus, 1)
            assert ready and ready[0].data == b"ready"
            sent = [can.Message(arbitration_id=(0x100 + i) if i % 2 else (0x1000000 + i),
                                data=i.to_bytes(4, "big") + b"\xAA", is_extended_id=not i % 2) for i in range(500)]
            before_s = time.time()
            for message in sent:
                bus.send(message)
            echoes = receive(bus, len(sent))
            bus.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
            assert echo.wait(timeout=20.0) == 0
        finally:
            if echo.poll() is None:
                echo.kill()
    assert len(echoes) == len(sent)
    for original, back in zip(sent, echoes):  # the other process's answers, in the order we sent
        assert back.arbitration_id == original.arbitration_id + 1
        assert back.is_extended_id == original.is_extended_id and back.data == bytes(reversed(original.data))
    stamps = [m.timestamp for m in echoes]
    assert stamps == sorted(stamps) and stamps[0] >= before_s - 1.0


def test_own_frames_come_back_only_when_asked() -> None:
    with CanHub(port=0) as hub, tcp_bus(hub.address[1], receive_own_messages=True) as own, \
            tcp_bus(hub.address[1]) as other:
        own.send(can.Message(arbitration_id=0x55, data=b"\x01", is_extended_id=False))
        mine, theirs = own.recv(RECV_TIMEOUT_S), other.recv(RECV_TIMEOUT_S)
        assert mine is not None and not mine.is_rx and mine.arbitration_id == 0x55
        assert theirs is not None and theirs.is_rx and theirs.data == b"\x01"
        other.send(can.Message(arbitration_id=0x56, data=b"", is_extended_id=False))
        assert own.recv(RECV_TIMEOUT_S).arbitration_id == 0x56
        assert other.recv(0.2) is None, "a bus does not hear itself unless receive_own_messages"


def test_a_slow_client_loses_frames_counted_and_never_blocks_the_others() -> None:
    frames, chunk = 20000, 20
    with CanHub(port=0, queue_frames=32) as hub:
        slow = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # connects, then never reads
        slow.connect(hub.address)
        try:
            with tcp_bus(hub.address[1]) as sender, tcp_bus(hub.address[1]) as reader:
                got: list[can.Message] = []
                for start in range(0, frames, chunk):  # the reader keeps up; the slow client never reads
                    for i in range(start, start + chunk):
                        sender.send(can.Message(arbitration_id=i % 0x800, data=i.to_bytes(4, "big"),
                                                is_extended_id=False))
                    part = receive(reader, chunk)
                    got += part
                    if len(part) < chunk:
                        break
                slow_stats = next(c for c in hub.clients().values() if c["received"] == 0 and c["dropped"])
        finally:
            slow.close()
    assert [int.from_bytes(m.data, "big") for m in got] == list(range(frames)), "every frame, in order"
    assert slow_stats["queued"] == 32 and slow_stats["dropped"] > 0
    assert slow_stats["delivered"] + slow_stats["queued"] + slow_stats["dropped"] == frames, "each frame counted"
    assert hub.totals["dropped"] == slow_stats["dropped"]


def test_a_client_that_breaks_the_format_is_cut_off_and_the_bus_carries_on() -> None:
    with CanHub(port=0) as hub, tcp_bus(hub.address[1]) as sender, tcp_bus(hub.address[1]) as reader:
        with socket.create_connection(hub.address, timeout=RECV_TIMEOUT_S) as rogue:
            rogue.sendall(b"\x00" * HEADER_BYTES)  # no magic: the stream cannot be read
            assert rogue.recv(1) == b"", "the hub closed the rogue connection"
        sender.send(can.Message(arbitration_id=0x7, data=b"ok", is_extended_id=False))
        heard = reader.recv(RECV_TIMEOUT_S)
        with pytest.raises(ValueError, match="is_fd"):
            sender.send(can.Message(arbitration_id=0x7, data=bytes(12), is_fd=True, is_extended_id=False))
    assert heard is not None and heard.data == b"ok"
    assert hub.totals["corrupt_streams"] == 1 and hub.totals["frames"] == 1


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGKILL])
def test_a_hub_that_goes_away_is_a_bus_that_went_away_and_the_client_reopens(stop: int) -> None:
    changes: list[tuple[bool, str]] = []
    with hub_process() as (hub, port):
        config = BusConfig(interface=INTERFACE_NAME, channel=f"127.0.0.1:{port}")
        bus = ReopeningBus(lambda: open_device(config), on_change=lambda up, why: changes.append((up, why)))
        os.kill(hub.pid, stop)
        hub.wait(timeout=HUB_START_TIMEOUT_S)
        assert bus.recv(1.0) is None and not bus.up
        assert changes[0][0] is False and "CanOperationError" in changes[0][1]
        with pytest.raises(can.CanOperationError, match="bus is down"):
            bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
        reopen_deadline = time.monotonic() + 10.0
        while bus.failures < 2 and time.monotonic() < reopen_deadline:
            assert bus.recv(0.05) is None
        assert bus.failures >= 2 and not bus.up, "reopening with no hub fails and backs off"
    with hub_process(port) as (_hub, again), tcp_bus(again) as other:
        deadline = time.monotonic() + 10.0
        while not bus.up and time.monotonic() < deadline:
            bus.recv(0.05)
        assert bus.up and bus.reopens == 1 and changes[-1][0] is True
        other.send(can.Message(arbitration_id=0x321, data=b"back", is_extended_id=False))
        heard = bus.recv(RECV_TIMEOUT_S)
        bus.shutdown()
    assert heard is not None and heard.data == b"back"


def test_a_reopened_capture_is_appended_to_not_erased(tmp_path) -> None:
    """A node restarted in a run logs to the same can.log: what it logged before stays."""
    from mavts_swarmlink.bus import open_bus
    config = BusConfig(interface="virtual", channel="test-can-tcp-append", log_path=str(tmp_path / "can.log"))
    for run in range(2):
        with open_bus(config) as bus:
            bus.send(can.Message(arbitration_id=0x10 + run, data=b"\x01", is_extended_id=False))
    lines = (tmp_path / "can.log").read_text().splitlines()
    assert [line.split()[2].split("#")[0] for line in lines] == ["010", "011"], lines
