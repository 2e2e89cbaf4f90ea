"""A test-side client of Foxglove's WebSocket protocol, and a decoder of the scene messages.

The client speaks subprotocol ``foxglove.sdk.v1``: it reads the server's ``serverInfo`` and
``advertise`` (JSON text frames), subscribes to channels by topic, and collects the binary
``messageData`` frames (op 1, subscription id u32, log time u64, payload; little endian).

``foxglove.SceneUpdate`` payloads are protobuf; the protobuf runtime is not a dependency, so
:func:`decode_scene` reads the wire format for the fields the tests look at, with the field
numbers of Foxglove's schemas (``test_viz`` checks them on a message encoded by the SDK).
"""
from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 1


@dataclass
class Received:
    """Messages by topic: (log time [ns], payload bytes) in arrival order."""

    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)


def connect_when_up(url: str, timeout_s: float, subprotocol: str = SUBPROTOCOL, keepalive: bool = True):
    """A connection to ``url``, retried until the server accepts it or ``timeout_s`` passes.

    ``keepalive=False``: no pings, so a client that stops reading is not closed by its own library.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return connect(url, subprotocols=[subprotocol], open_timeout=5, max_size=2 ** 24,
                           ping_interval=20 if keepalive else None)
        except (OSError, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def collect(url: str, topics: list[str], connect_timeout_s: float, max_s: float, until_count: int | None = None) -> Received:
    """Subscribe to ``topics`` and collect their messages until the server closes, ``max_s`` passes,
    or every topic has ``until_count`` messages."""
    out = Received()
    subscriptions: dict[int, str] = {}
    with connect_when_up(url, connect_timeout_s) as ws:
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            except TimeoutError:
                break
            except Exception:  # noqa: BLE001 - the server closed at the end of the run
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    for channel in message["channels"]:
                        out.channels[channel["topic"]] = channel
                        if channel["topic"] in topics and channel["topic"] not in subscriptions.values():
                            sub_id = len(subscriptions) + 1
                            subscriptions[sub_id] = channel["topic"]
                            ws.send(json.dumps({"op": "subscribe",
                                                "subscriptions": [{"id": sub_id, "channelId": channel["id"]}]}))
                continue
            if frame[0] != OP_MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            out.messages.setdefault(subscriptions[sub_id], []).append((log_time, bytes(frame[13:])))
            if until_count is not None and all(len(out.messages.get(t, ())) >= until_count for t in topics):
                break
    return out


# ----------------------------------------------------------------------------- protobuf wire format
def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def fields(data: bytes) -> dict[int, list[Any]]:
    """Field number -> values (varints as int, fixed64 as double, length-delimited as bytes)."""
    out: dict[int, list[Any]] = {}
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value = struct.unpack_from("<d", data, i)[0]
            i += 8
        elif wire == 2:
            length, i = _varint(data, i)
            value = data[i:i + length]
            i += length
        elif wire == 5:
            value = struct.unpack_from("<f", data, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire} of field {number}")
        out.setdefault(number, []).append(value)
    return out


def _xyz(data: bytes) -> tuple[float, float, float]:
    f = fields(data)
    return tuple(f.get(n, [0.0])[0] for n in (1, 2, 3))  # Vector3 / Point3: x 1, y 2, z 3 (0 is not sent)


def decode_scene(payload: bytes) -> dict[str, dict[str, Any]]:
    """SceneUpdate -> {entity id: {"t_s", "stamp_ns", "cube_positions", "sphere_*", "line_points"}} (viewer frame).

    SceneUpdate.entities = 2; SceneEntity: timestamp 1, id 3, cubes 8, spheres 9, lines 11;
    Timestamp: sec 1, nsec 2; CubePrimitive/SpherePrimitive: pose 1, size 2; Pose: position 1;
    LinePrimitive: points 5.
    """
    scene = {}
    for raw in fields(payload).get(2, []):
        entity = fields(raw)
        stamp = fields(entity[1][0]) if 1 in entity else {}
        stamp_ns = stamp.get(1, [0])[0] * 1_000_000_000 + stamp.get(2, [0])[0]
        name = entity[3][0].decode()

        def positions(number: int) -> list[tuple[float, float, float]]:
            return [_xyz(fields(fields(c)[1][0]).get(1, [b""])[0]) for c in entity.get(number, [])]
        lines = [[_xyz(p) for p in fields(line).get(5, [])] for line in entity.get(11, [])]
        scene[name] = {"t_s": 1e-9 * stamp_ns, "stamp_ns": stamp_ns, "cube_positions": positions(8), "sphere_positions": positions(9),
                       "sphere_sizes": [_xyz(fields(c).get(2, [b""])[0]) for c in entity.get(9, [])],
                       "line_points": lines}
    return scene
