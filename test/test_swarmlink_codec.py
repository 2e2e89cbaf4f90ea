"""Swarmlink codec: DBC, bit-identity with cantools, round trips, bad input, CRC, quantisation."""
from __future__ import annotations

import itertools
import math
import random

import cantools
import pytest
from mavts_swarmlink.codec import FrameCodec, default_codec, load_database
from mavts_swarmlink.crc import crc8, frame_crc
from mavts_swarmlink.dbcgen import dbc_path, generate_dbc, message_name
from mavts_swarmlink.frames import (Command, EStop, Heartbeat, Setpoint, Telemetry, encode_command, encode_estop,
                                    encode_heartbeat, encode_setpoint, encode_telemetry, encode_tick)
from mavts_swarmlink.protocol import (ATTITUDE_QUANTISATION_BOUND_RAD, BROADCAST_NODE_ID, DEFAULT_MAX_THRUST_N,
                                      FRAME_SPECS, LOAD_NODE_ID, PAPER_ATTITUDE_TUBE, VALID_NODES, FlightMode, Health,
                                      Kind, NodeMode, StatusFlag, can_id, parse_can_id)
from mavts_swarmlink.reasons import Reason, RejectedFrame
from support.scopes import shared_scope

SEED = 5


@pytest.fixture(scope=shared_scope)
def codec() -> FrameCodec:
    """A codec built here, not the process-wide one: building it (the DBC compiled to code) is under test too."""
    built = FrameCodec()
    assert built is not default_codec()
    return built


def all_messages() -> list[tuple[Kind, int]]:
    return [(kind, node) for kind in FRAME_SPECS for node in VALID_NODES[kind]]


def test_shipped_dbc_equals_protocol_tables() -> None:
    assert dbc_path().read_text(encoding="ascii") == generate_dbc()


def test_dbc_covers_the_id_plan_exactly() -> None:
    database = load_database()
    ids = {m.frame_id for m in database.messages}
    assert ids == {can_id(kind, node) for kind, node in all_messages()}
    for message in database.messages:
        kind, node = parse_can_id(message.frame_id)
        assert message.name == message_name(kind, node)
        assert message.length == FRAME_SPECS[kind].dlc
        assert not message.is_extended_frame
    # Room for at least 8 vehicles, the emergency stop wins arbitration over everything.
    assert len(VALID_NODES[Kind.SP_ATT]) >= 8
    assert max(can_id(Kind.ESTOP, n) for n in VALID_NODES[Kind.ESTOP]) < min(
        can_id(k, n) for k, n in all_messages() if k != Kind.ESTOP)


def test_id_plan_rejects_invalid_nodes() -> None:
    with pytest.raises(ValueError, match="node id"):
        can_id(Kind.SP_ATT, BROADCAST_NODE_ID)
    with pytest.raises(ValueError, match="node id"):
        can_id(Kind.TM_ATT, LOAD_NODE_ID)
    assert parse_can_id(0x7FF) is None
    assert parse_can_id(0x030) is None  # SP_ATT for node 0
    assert parse_can_id(0x800) is None


def _random_raw_values(rng: random.Random, message: cantools.database.Message) -> dict[str, float | int]:
    """Physical values on the raw grid inside each signal's valid range."""
    values = {}
    for signal in message.signals:
        lo = math.ceil(signal.minimum / signal.scale - 1e-6)
        hi = math.floor(signal.maximum / signal.scale + 1e-6)
        raw = rng.choice([lo, hi, 0 if lo <= 0 <= hi else lo, rng.randint(lo, hi)])
        values[signal.name] = raw if isinstance(signal.scale, int) else raw * signal.scale
    return values


def test_fast_codec_is_bit_identical_to_cantools(codec: FrameCodec) -> None:
    """The precomputed codec and cantools+DBC give the same bytes and the same values."""
    rng = random.Random(SEED)
    database = codec.database
    checked = 0
    for message in database.messages:
        kind, node = parse_can_id(message.frame_id)
        names = codec.layout_names(kind)
        for _ in range(150):
            values = _random_raw_values(rng, message)
            # Off-grid physical values too: both must round them the same way.
            for name in names:
                signal = message.get_signal_by_name(name)
                if not isinstance(signal.scale, int) and rng.random() < 0.5:
                    jitter = rng.uniform(-0.5, 0.5) * signal.scale
                    values[name] = min(max(values[name] + jitter, signal.minimum), signal.maximum)
            if kind == Kind.TICK:
                values["CNT"] = values["TICK"] % 16  # else the receiver rejects it (out_of_range)
            frame_id, data = codec.encode(kind, node, values["CNT"], [values[n] for n in names])
            values["CRC"] = data[0]
            assert frame_id == message.frame_id
            assert data == message.encode(values, scaling=True, strict=True), message.name
            decoded = codec.decode(frame_id, data)
            reference = database.decode_message(frame_id, data, decode_choices=False)
            assert decoded.counter == reference["CNT"]
            assert list(decoded.values) == [reference[n] for n in names], message.name
            assert [type(v) for v in decoded.values] == [type(reference[n]) for n in names]
            checked += 1
    assert checked == 150 * len(database.messages)


def _extreme_setpoints() -> list[Setpoint]:
    s = 1.0 / math.sqrt(2.0)
    return [Setpoint(1, (1.0, 0.0, 0.0, 0.0), (16.0, -16.0, 0.0), DEFAULT_MAX_THRUST_N),
            Setpoint(14, (-1.0, 0.0, 0.0, 0.0), (-16.0, 16.0, -16.0), 0.0),
            Setpoint(7, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 16.0), 1e-9),
            Setpoint(2, (0.0, -s, s, 0.0), (1e-4, -1e-4, 0.0), 16.5),
            Setpoint(3, (0.5, -0.5, 0.5, -0.5), (0.0, 0.0, 0.0), DEFAULT_MAX_THRUST_N / 2)]


@pytest.mark.parametrize("setpoint", _extreme_setpoints(), ids=lambda s: f"v{s.vehicle_id}")
def test_setpoint_round_trip_at_extremes(codec: FrameCodec, setpoint: Setpoint) -> None:
    frames = encode_setpoint(codec, setpoint, 65535)
    assert [codec.decode(i, d).kind for i, d in frames] == [Kind.SP_ATT, Kind.SP_RATE]
    att, rate = (codec.decode(i, d) for i, d in frames)
    assert att.counter == rate.counter == 15
    assert att.node == rate.node == setpoint.vehicle_id
    for got, want in zip(att.values, setpoint.quaternion_wxyz):
        assert abs(got - want) <= 0.5 * 0.00025 + 1e-12
    for got, want in zip(rate.values[:3], setpoint.body_rate_rad_s):
        assert abs(got - want) <= 0.5 * 0.004 + 1e-12
    assert abs(rate.values[3] - setpoint.thrust_n) <= 0.5 * 0.005 + 1e-12


@pytest.mark.parametrize("b_a_hat, tick, status", [(-32.0, 0, StatusFlag(0)), (32.0, 65535, StatusFlag(63)),
                                                    (0.0005, 1, StatusFlag.ESTOPPED | StatusFlag.JOINT_LIMIT)])
def test_telemetry_round_trip_at_extremes(codec: FrameCodec, b_a_hat: float, tick: int, status: StatusFlag) -> None:
    telemetry = Telemetry(14, (0.0, 1.0, 0.0, 0.0), (-16.0, 16.0, 0.0), 40.0, status, FlightMode.LANDING, b_a_hat, tick)
    att, rate, stat = (codec.decode(i, d) for i, d in encode_telemetry(codec, telemetry, 15))
    assert att.values == (0.0, 1.0, 0.0, 0.0)
    assert rate.values == (-16.0, 16.0, 0.0, 40.0)
    assert stat.counter == 15 and stat.values[-1] == tick and stat.values[6] == FlightMode.LANDING
    assert abs(stat.values[7] - b_a_hat) <= 0.0005 + 1e-12
    assert sum(bit << i for i, bit in enumerate(stat.values[:6])) == int(status)


@pytest.mark.parametrize("uptime, health, mode", [(0, Health.NOMINAL, NodeMode.INITIALIZATION),
                                                  (2**32 - 1, Health.WARNING, NodeMode.ESTOPPED)])
def test_heartbeat_command_estop_tick_round_trip(codec: FrameCodec, uptime: int, health: Health,
                                                mode: NodeMode) -> None:
    for node in (LOAD_NODE_ID, 1, 14):
        decoded = codec.decode(*encode_heartbeat(codec, Heartbeat(node, health, mode, uptime), 15))
        assert (decoded.node, decoded.values) == (node, (health, mode, uptime))
    for target, arm, flight_mode in itertools.product((1, 14, BROADCAST_NODE_ID), (True, False), FlightMode):
        decoded = codec.decode(*encode_command(codec, Command(target, arm, flight_mode), 0))
        assert (decoded.kind, decoded.node, decoded.values) == (Kind.COMMAND, target, (int(arm), flight_mode))
    for code in (0, 15):
        decoded = codec.decode(*encode_estop(codec, EStop(BROADCAST_NODE_ID, code), 9))
        assert (decoded.kind, decoded.counter, decoded.values) == (Kind.ESTOP, 9, (code,))
    for tick in (0, 1, 15, 16, 65535):
        decoded = codec.decode(*encode_tick(codec, tick))
        assert decoded.values == (tick,) and decoded.counter == tick % 16


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("setpoint, signal", [
    (Setpoint(1, (NAN, 0, 0, 0), (0, 0, 0), 1.0), "quaternion"),
    (Setpoint(1, (1, 0, 0, INF), (0, 0, 0), 1.0), "quaternion"),
    (Setpoint(1, (1, 0, 0, 0.1), (0, 0, 0), 1.0), "quaternion"),
    (Setpoint(1, (0.99, 0, 0, 0), (0, 0, 0), 1.0), "quaternion"),
    (Setpoint(1, (1, 0, 0, 0), (NAN, 0, 0), 1.0), "WX"),
    (Setpoint(1, (1, 0, 0, 0), (0, -INF, 0), 1.0), "WY"),
    (Setpoint(1, (1, 0, 0, 0), (0, 0, 16.01), 1.0), "WZ"),
    (Setpoint(1, (1, 0, 0, 0), (0, 0, 0), NAN), "THRUST"),
    (Setpoint(1, (1, 0, 0, 0), (0, 0, 0), INF), "THRUST"),
    (Setpoint(1, (1, 0, 0, 0), (0, 0, 0), DEFAULT_MAX_THRUST_N + 0.01), "THRUST"),
    (Setpoint(1, (1, 0, 0, 0), (0, 0, 0), -0.001), "THRUST"),
    (Setpoint(0, (1, 0, 0, 0), (0, 0, 0), 1.0), "vehicle_id"),
    (Setpoint(15, (1, 0, 0, 0), (0, 0, 0), 1.0), "vehicle_id"),
])
def test_bad_setpoint_raises_value_error_naming_the_signal(codec: FrameCodec, setpoint: Setpoint, signal: str) -> None:
    with pytest.raises(ValueError, match=signal):
        encode_setpoint(codec, setpoint, 0)


def test_numpy_inputs_are_accepted(codec: FrameCodec) -> None:
    import numpy as np
    setpoint = Setpoint(np.int64(4), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.1, 0.2, 0.3]), np.float64(5.0))
    frames = encode_setpoint(codec, setpoint, 0)
    assert [codec.decode(i, d).node for i, d in frames] == [4, 4]
    with pytest.raises(ValueError, match="vehicle_id"):
        encode_setpoint(codec, Setpoint(True, (1, 0, 0, 0), (0, 0, 0), 1.0), 0)


def test_thrust_limit_is_configurable(codec: FrameCodec) -> None:
    setpoint = Setpoint(1, (1, 0, 0, 0), (0, 0, 0), 20.0)
    encode_setpoint(codec, setpoint, 0, max_thrust_n=20.0)
    with pytest.raises(ValueError, match="THRUST.*T_m = 19"):
        encode_setpoint(codec, setpoint, 0, max_thrust_n=19.0)


def test_codec_rejects_counter_and_arity(codec: FrameCodec) -> None:
    with pytest.raises(ValueError, match="CNT"):
        codec.encode(Kind.TICK, BROADCAST_NODE_ID, 16, (0,))
    with pytest.raises(ValueError, match="takes 4 values"):
        codec.encode(Kind.SP_ATT, 1, 0, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="BA_HAT"):
        codec.encode(Kind.TM_STATUS, 1, 0, (0, 0, 0, 0, 0, 0, 0, 40.0, 0))


def test_decoder_rejections_are_named(codec: FrameCodec) -> None:
    frame_id, data = encode_tick(codec, 3)
    cases = [((0x7FF, data, False), Reason.UNKNOWN_ID), ((frame_id, data, True), Reason.UNKNOWN_ID),
             ((frame_id, data[:3], False), Reason.WRONG_LENGTH), ((frame_id, data + b"\0", False), Reason.WRONG_LENGTH),
             ((frame_id, bytes([data[0] ^ 1]) + data[1:], False), Reason.CORRUPT)]
    for (i, d, ext), reason in cases:
        with pytest.raises(RejectedFrame) as caught:
            codec.decode(i, d, is_extended=ext)
        assert caught.value.reason is reason
    with pytest.raises(RejectedFrame) as caught:
        codec.decode(frame_id, data, is_remote=True)
    assert caught.value.reason is Reason.UNKNOWN_ID


def test_crc8_autosar_check_value() -> None:
    assert crc8(b"123456789") == 0xDF
    assert crc8(b"") == 0x00  # init 0xFF, xor-out 0xFF


def test_crc_detects_all_1_to_3_bit_errors(codec: FrameCodec) -> None:
    """Hamming distance 4: every 1-, 2- and 3-bit error of a frame's data is caught."""
    rng = random.Random(SEED)
    samples = {Kind.SP_RATE: 8, Kind.TM_STATUS: 7, Kind.TICK: 4, Kind.ESTOP: 2}
    for kind, dlc in samples.items():
        node = VALID_NODES[kind][0]
        message = codec.database.get_message_by_frame_id(can_id(kind, node))
        values = _random_raw_values(rng, message)
        names = codec.layout_names(kind)
        frame_id, data = codec.encode(kind, node, values["CNT"], [values[n] for n in names])
        word = int.from_bytes(data, "little")
        bits = 8 * dlc
        for n_errors in (1, 2, 3):
            for positions in itertools.combinations(range(bits), n_errors):
                mask = sum(1 << p for p in positions)
                flipped = (word ^ mask).to_bytes(dlc, "little")
                assert frame_crc(frame_id, flipped) != flipped[0], (kind, positions)


def test_attitude_quantisation_bound_far_below_the_tube(codec: FrameCodec) -> None:
    rng = random.Random(SEED)
    worst = 0.0
    for _ in range(20_000):
        q = [rng.gauss(0, 1) for _ in range(4)]
        norm = math.sqrt(sum(c * c for c in q))
        q = [c / norm for c in q]
        (_, data), _ = encode_setpoint(codec, Setpoint(1, tuple(q), (0, 0, 0), 0.0), 0)
        from mavts_swarmlink.frames import received_quaternion
        received = received_quaternion(codec.decode(0x031, data).values, Kind.SP_ATT)
        dot = min(1.0, abs(sum(a * b for a, b in zip(q, received))))
        worst = max(worst, 2.0 * math.acos(dot))
    assert worst <= ATTITUDE_QUANTISATION_BOUND_RAD
    assert ATTITUDE_QUANTISATION_BOUND_RAD < 1e-3
    assert PAPER_ATTITUDE_TUBE / ATTITUDE_QUANTISATION_BOUND_RAD > 100
