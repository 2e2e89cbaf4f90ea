"""Swarmlink framing at its edges: bytes packed by hand, the receiver's reasons and details, error messages.

Expected frames are built here from the layout of ``mavts_swarmlink/docs/swarmlink.md`` section 3
(little-endian bit ``b`` = bit ``b % 8`` of byte ``b // 8``; signed fields two's complement) with a
bitwise CRC-8/AUTOSAR written out below, not with the codec's tables. Error messages are matched in
full where they name a signal and its bound (users read them to find the bad field).
"""
from __future__ import annotations

import math
import re

import cantools
import pytest
from mavts_swarmlink.codec import FrameCodec, load_database
from mavts_swarmlink.frames import (Setpoint, Telemetry, check_max_thrust, check_vehicle_id, encode_setpoint,
                                    encode_telemetry, normalised_quaternion, received_quaternion, received_thrust,
                                    status_from_values)
from mavts_swarmlink.protocol import FlightMode, Kind, StatusFlag
from mavts_swarmlink.reasons import Reason, RejectedFrame
from support.scopes import shared_scope

TICK_ID = 0x02F
"""TICK goes to all vehicles: kind 2 << 4 | node 15."""
SP_ATT_V03_ID = 0x033
"""SP_ATT (kind 3) for vehicle 3."""


@pytest.fixture(scope=shared_scope)
def codec() -> FrameCodec:
    """A codec built here (building it compiles the DBC to code, which is under test)."""
    return FrameCodec()


def crc8_autosar_bitwise(data: bytes) -> int:
    """CRC-8/AUTOSAR bit by bit: poly 0x2F, init 0xFF, no reflection, xor-out 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frame_bytes(arbitration_id: int, dlc: int, fields: list[tuple[int, int, int]]) -> bytes:
    """Data of one frame from (start bit, width, raw value) fields, with its CRC in byte 0.

    The CRC covers the id as two bytes little-endian, then data bytes 1..dlc-1.
    """
    word = 0
    for start, width, raw in fields:
        assert -(1 << width) < raw < (1 << width)
        word |= (raw & ((1 << width) - 1)) << start
    data = word.to_bytes(dlc, "little")
    crc = crc8_autosar_bitwise(arbitration_id.to_bytes(2, "little") + data[1:])
    return bytes([crc]) + data[1:]


def sp_att_fields(counter: int, qw: int, qx: int, qy: int, qz: int) -> list[tuple[int, int, int]]:
    """SP_ATT: CNT bits 8-11, QW 12-24, QX 25-37, QY 38-50, QZ 51-63 (int13, 0.00025 per LSB)."""
    return [(8, 4, counter), (12, 13, qw), (25, 13, qx), (38, 13, qy), (51, 13, qz)]


def rejected(codec: FrameCodec, arbitration_id: int, data: bytes) -> RejectedFrame:
    with pytest.raises(RejectedFrame) as caught:
        codec.decode(arbitration_id, data)
    return caught.value


def full(message: str) -> str:
    """Regex matching exactly ``message``."""
    return "^" + re.escape(message) + "$"


# --------------------------------------------------------------------------- bytes by hand
def test_hand_packed_frames_match_the_codec_and_cantools(codec: FrameCodec) -> None:
    """TICK 3 and an SP_ATT packed by hand equal the codec's bytes and cantools' on the shipped DBC."""
    assert crc8_autosar_bitwise(b"123456789") == 0xDF
    tick = frame_bytes(TICK_ID, 4, [(8, 4, 3), (12, 16, 3)])
    assert tick[1:] == bytes([0x33, 0x00, 0x00])
    assert codec.encode(Kind.TICK, 15, 3, (3,)) == (TICK_ID, tick)
    att = frame_bytes(SP_ATT_V03_ID, 8, sp_att_fields(5, 4000, -4000, 1, -1))
    assert codec.encode(Kind.SP_ATT, 3, 5, (1.0, -1.0, 0.00025, -0.00025)) == (SP_ATT_V03_ID, att)
    message = load_database().get_message_by_frame_id(SP_ATT_V03_ID)
    assert message.encode({"CRC": att[0], "CNT": 5, "QW": 1.0, "QX": -1.0, "QY": 0.00025, "QZ": -0.00025},
                          strict=True) == att


# --------------------------------------------------------------------------- receiver reasons and details
def test_an_out_of_range_raw_value_is_rejected_naming_that_signal(codec: FrameCodec) -> None:
    """Good CRC, QX raw beyond +-4000 (1.0): OUT_OF_RANGE names QX even when QW sits exactly on a bound."""
    for qw, qx in ((-4000, 4095), (4000, -4096), (0, 4001)):
        data = frame_bytes(SP_ATT_V03_ID, 8, sp_att_fields(2, qw, qx, 0, 0))
        error = rejected(codec, SP_ATT_V03_ID, data)
        assert error.reason is Reason.OUT_OF_RANGE
        assert error.detail == f"SP_ATT.QX raw {qx} outside [-4000, 4000]"
    data = frame_bytes(SP_ATT_V03_ID, 8, sp_att_fields(2, 0, 0, 0, -4001))
    assert rejected(codec, SP_ATT_V03_ID, data).detail == "SP_ATT.QZ raw -4001 outside [-4000, 4000]"


def test_a_tick_whose_counter_is_not_its_tick_mod_16_is_out_of_range(codec: FrameCodec) -> None:
    """TICK 3 sent with CNT 4 and a good CRC: OUT_OF_RANGE, the detail says which rule."""
    error = rejected(codec, TICK_ID, frame_bytes(TICK_ID, 4, [(8, 4, 4), (12, 16, 3)]))
    assert error.reason is Reason.OUT_OF_RANGE
    assert error.detail == "TICK.CNT != TICK mod 16 in TICK"
    assert codec.decode(TICK_ID, frame_bytes(TICK_ID, 4, [(8, 4, 3), (12, 16, 19)])).values == (19,)


def test_corrupt_unknown_and_short_frames_carry_their_details(codec: FrameCodec) -> None:
    """The CRC detail gives received and computed CRC; unknown id and wrong length name id, kind and DLC."""
    good = frame_bytes(TICK_ID, 4, [(8, 4, 3), (12, 16, 3)])
    bad = bytes([good[0] ^ 0x01]) + good[1:]
    error = rejected(codec, TICK_ID, bad)
    assert error.reason is Reason.CORRUPT
    assert error.detail == f"TICK: CRC 0x{bad[0]:02X} != 0x{good[0]:02X}"
    error = rejected(codec, 0x7FF, good)
    assert (error.reason, error.detail) == (Reason.UNKNOWN_ID, "id 0x7FF is not a Swarmlink frame")
    error = rejected(codec, TICK_ID, good[:3])
    assert (error.reason, error.detail) == (Reason.WRONG_LENGTH, "TICK has 3 bytes, expected 4")


# --------------------------------------------------------------------------- encoder messages
def test_encoder_messages_name_node_counter_and_the_first_bad_signal(codec: FrameCodec) -> None:
    """Bad node, counter 16, and WY = 17 rad/s next to WX exactly at +16 rad/s: each message names the culprit."""
    with pytest.raises(ValueError, match=full("node id 0 is not valid for SP_ATT")):
        codec.encode(Kind.SP_ATT, 0, 0, (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=full("TICK.CNT = 16 is not an integer in [0, 15]")):
        codec.encode(Kind.TICK, 15, 16, (16,))
    with pytest.raises(ValueError, match=full("SP_RATE.WY = 17.0 outside [-16, 16]")):
        codec.encode(Kind.SP_RATE, 1, 0, (16.0, 17.0, 0.0, 1.0))
    with pytest.raises(ValueError, match=full("SP_RATE.THRUST = 40.01 outside [0, 40]")):
        codec.encode(Kind.SP_RATE, 1, 0, (-16.0, 0.0, 0.0, 40.01))


def test_a_counter_that_is_not_an_integer_is_refused_naming_the_counter(codec: FrameCodec) -> None:
    """CNT 3.0 is inside [0, 15] but not a bit field value: ValueError naming TICK.CNT; a numpy integer is a counter."""
    with pytest.raises(ValueError, match=full("TICK.CNT = 3.0 is not an integer in [0, 15]")):
        codec.encode(Kind.TICK, 15, 3.0, (3,))
    import numpy as np

    assert codec.encode(Kind.TICK, 15, np.int64(3), (3,)) == codec.encode(Kind.TICK, 15, 3, (3,))


@pytest.mark.parametrize("kind, node, values, message", [
    (Kind.ESTOP, 1, (16,), "ESTOP.CODE = 16 outside [0, 15]"),
    (Kind.ESTOP, 1, (-1,), "ESTOP.CODE = -1 outside [0, 15]"),
    (Kind.TICK, 15, (65536,), "TICK.TICK = 65536 outside [0, 65535]"),
])
def test_a_value_outside_a_full_width_field_is_refused_not_wrapped(codec: FrameCodec, kind: Kind, node: int,
                                                                  values: tuple, message: str) -> None:
    """A signal whose valid range is its whole bit field: one past either end would wrap into the mask
    (ESTOP CODE 16 encoding as 0, TICK 65536 as 0); the encoder names the signal and its range instead."""
    with pytest.raises(ValueError, match=full(message)):
        codec.encode(kind, node, 0, values)


# --------------------------------------------------------------------------- custom databases
_DBC_HEAD = 'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: LOAD\n\n'


def tick_dbc(frame_id: int = 47, name: str = "TICK_ALL", dlc: int = 4, cnt_start: int = 8) -> str:
    """A one-message DBC written here: TICK's layout from the specification, parameters to break it."""
    return (_DBC_HEAD + f"BO_ {frame_id} {name}: {dlc} LOAD\n"
            ' SG_ CRC : 0|8@1+ (1,0) [0|255] "" Vector__XXX\n'
            f' SG_ CNT : {cnt_start}|4@1+ (1,0) [0|15] "" Vector__XXX\n'
            ' SG_ TICK : 12|16@1+ (1,0) [0|65535] "" Vector__XXX\n\n')


def test_the_codec_uses_the_database_it_is_given() -> None:
    """A TICK-only DBC: TICK frames as by the specification, an SP_ATT id is unknown to this codec."""
    database = cantools.database.load_string(tick_dbc(), strict=True)
    only_tick = FrameCodec(database)
    assert only_tick.database is database
    data = frame_bytes(TICK_ID, 4, [(8, 4, 7), (12, 16, 1000 * 16 + 7)])
    assert only_tick.encode(Kind.TICK, 15, 7, (16007,)) == (TICK_ID, data)
    assert only_tick.decode(TICK_ID, data).values == (16007,)
    att = frame_bytes(SP_ATT_V03_ID, 8, sp_att_fields(0, 4000, 0, 0, 0))
    assert rejected(only_tick, SP_ATT_V03_ID, att).reason is Reason.UNKNOWN_ID
    with pytest.raises(ValueError, match="node id 3 is not valid for SP_ATT"):
        only_tick.encode(Kind.SP_ATT, 3, 0, (1.0, 0.0, 0.0, 0.0))


def test_an_integer_factor_other_than_one_scales_the_decoded_value() -> None:
    """TICK with factor 2 (physical 16006 = raw 8003, CNT = 8003 mod 16 = 3): the frame holds 8003 and decodes to
    16006, an int, as cantools decodes it."""
    dbc = tick_dbc().replace("(1,0) [0|65535]", "(2,0) [0|131070]")
    database = cantools.database.load_string(dbc, strict=True)
    doubled = FrameCodec(database)
    arbitration_id, data = doubled.encode(Kind.TICK, 15, 3, (16006,))
    assert data == frame_bytes(TICK_ID, 4, [(8, 4, 3), (12, 16, 8003)])
    decoded = doubled.decode(arbitration_id, data).values
    assert decoded == (16006,) and type(decoded[0]) is int
    assert database.decode_message(arbitration_id, data)["TICK"] == 16006


@pytest.mark.parametrize("dbc, message", [
    (tick_dbc(frame_id=48, name="SP_ATT_V00"), "DBC message SP_ATT_V00 (0x030) is not in the id plan"),
    (tick_dbc(dlc=5), "DBC message TICK_ALL has DLC 5, protocol says 4"),
    (tick_dbc(cnt_start=28), "DBC message TICK_ALL: CNT is not at bits 8.."),
], ids=["id-not-in-plan", "dlc", "cnt-position"])
def test_a_dbc_that_disagrees_with_the_protocol_is_refused_by_name(dbc: str, message: str) -> None:
    """Id outside the plan (0x030 = SP_ATT for node 0), a DLC other than 4, CNT away from bit 8."""
    database = cantools.database.load_string(dbc, strict=True)
    with pytest.raises(ValueError, match=full(message)):
        FrameCodec(database)


# --------------------------------------------------------------------------- frames.py checks
def test_max_thrust_must_lie_in_zero_to_full_scale_40_n() -> None:
    """(0, 40] N: 40 N and 0.5 N pass (as floats), 0 N, 40.01 N, 41 N and non-finite values raise."""
    assert check_max_thrust(40.0) == 40.0
    assert check_max_thrust(0.5) == 0.5
    assert check_max_thrust(20) == 20.0 and type(check_max_thrust(20)) is float
    for bad in (0.0, -1.0, 40.01, 41.0, 1e9, math.inf, math.nan):
        with pytest.raises(ValueError, match="max_thrust_n"):
            check_max_thrust(bad)
    with pytest.raises(ValueError, match=full("max_thrust_n = 41.0 outside (0, 40.0] N (protocol full scale)")):
        check_max_thrust(41.0)


def test_vehicle_id_messages_state_the_valid_range() -> None:
    """Ids 1..14; 15 (all) only where a broadcast is allowed, and the message says so; non-integers are ValueError."""
    assert check_vehicle_id(15, allow_broadcast=True) == 15 and check_vehicle_id(14) == 14
    with pytest.raises(ValueError, match=full("vehicle_id = 0 outside [1, 14]")):
        check_vehicle_id(0)
    with pytest.raises(ValueError, match=full("vehicle_id = 15 outside [1, 14]")):
        check_vehicle_id(15)
    with pytest.raises(ValueError, match=full("vehicle_id = 16 outside [1, 14] or 15 (all)")):
        check_vehicle_id(16, allow_broadcast=True)
    for not_an_integer in (2.0, "3", None):
        with pytest.raises(ValueError, match=full(f"vehicle_id = {not_an_integer!r} outside [1, 14]")):
            check_vehicle_id(not_an_integer)


def test_a_nearly_unit_quaternion_is_divided_by_its_norm() -> None:
    """q = 1.0009 * u with unit u = (0.1, 0.7, -0.5, 0.5): the encoder sends u (to 1e-12), not 1.0009^2 u."""
    unit = (0.1, 0.7, -0.5, 0.5)
    for scale in (1.0009, 0.9991):
        got = normalised_quaternion(tuple(scale * c for c in unit), "q")
        assert all(abs(g - u) < 1e-12 for g, u in zip(got, unit)), (scale, got)


def test_quaternion_messages_tell_length_non_finite_and_norm_apart() -> None:
    with pytest.raises(ValueError, match=full("q must have 4 components (w, x, y, z), got 3")):
        normalised_quaternion((1.0, 0.0, 0.0), "q")
    with pytest.raises(ValueError, match=full("q = (nan, 0.0, 0.0, 0.0) is not finite")):
        normalised_quaternion((math.nan, 0.0, 0.0, 0.0), "q")
    with pytest.raises(ValueError, match=full("q = (1.0, 0.0, 0.0, inf) is not finite")):
        normalised_quaternion((1.0, 0.0, 0.0, math.inf), "q")
    with pytest.raises(ValueError, match=full("q norm 1.00499 differs from 1 by more than 0.001")):
        normalised_quaternion((1.0, 0.0, 0.0, 0.1), "q")


def test_setpoint_and_telemetry_errors_name_frame_and_signal(codec: FrameCodec) -> None:
    """A bad attitude names the *_ATT frame, a body rate of 2 components the *_RATE frame, with the payload."""
    cases = [
        (lambda q, w: encode_setpoint(codec, Setpoint(1, q, w, 1.0), 0), "SP", "setpoint"),
        (lambda q, w: encode_telemetry(codec, Telemetry(1, q, w, 1.0, StatusFlag(0), FlightMode.IDLE, 0.0, 0), 0),
         "TM", "telemetry"),
    ]
    for encode, kind, payload in cases:
        with pytest.raises(ValueError, match=full(
                f"{kind}_ATT.quaternion ({payload} attitude) norm 1.00499 differs from 1 by more than 0.001")):
            encode((1.0, 0.0, 0.0, 0.1), (0.0, 0.0, 0.0))
        with pytest.raises(ValueError, match=full(f"{kind}_RATE.body_rate ({payload} body rate) must have 3 "
                                                  "components, got 2")):
            encode((1.0, 0.0, 0.0, 0.0), (0.0, 0.0))


def test_a_received_quaternion_off_unit_is_rejected_with_its_norm() -> None:
    """Norm 0.99 (off by 1e-2 > 2e-3): OUT_OF_RANGE with the norm; 0.999 is normalised to (1, 0, 0, 0)."""
    with pytest.raises(RejectedFrame) as caught:
        received_quaternion((0.99, 0.0, 0.0, 0.0), Kind.SP_ATT)
    assert (caught.value.reason, caught.value.detail) == (Reason.OUT_OF_RANGE, "SP_ATT quaternion norm 0.990000")
    assert received_quaternion((0.0, 0.0, -0.999, 0.0), Kind.TM_ATT) == (0.0, 0.0, -1.0, 0.0)


def test_received_thrust_allows_half_an_lsb_above_t_m_and_no_more() -> None:
    """T_m = 10 N, LSB 0.005 N: 10 N and 10.0025 N pass; the next float above, one LSB above, 10.01 N are rejected."""
    assert received_thrust(10.0, 10.0, Kind.SP_RATE) == 10.0
    assert received_thrust(10.0025, 10.0, Kind.SP_RATE) == 10.0025
    for above in (math.nextafter(10.0025, math.inf), 10.005, 10.01):
        with pytest.raises(RejectedFrame) as caught:
            received_thrust(above, 10.0, Kind.SP_RATE)
        assert caught.value.reason is Reason.OUT_OF_RANGE
    with pytest.raises(RejectedFrame) as caught:
        received_thrust(10.01, 10.0, Kind.TM_RATE)
    assert caught.value.detail == "TM_RATE.THRUST 10.01 N > T_m 10 N"


def test_status_flags_are_the_or_of_the_set_bits_in_layout_order() -> None:
    """Bits ARMED, FAILSAFE, THRUST_SAT, JOINT_LIMIT, SP_STALE, ESTOPPED = flag values 1, 2, 4, 8, 16, 32."""
    assert status_from_values((0, 0, 0, 0, 0, 0)) == StatusFlag(0)
    assert status_from_values((1, 0, 0, 0, 0, 1)) == StatusFlag.ARMED | StatusFlag.ESTOPPED
    assert status_from_values((0, 1, 1, 0, 1, 0)) == 2 + 4 + 16
    assert status_from_values((1, 1, 1, 1, 1, 1)) == 63
