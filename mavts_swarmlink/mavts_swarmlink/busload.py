"""Bit length of classic CAN frames (with bit stuffing) and the Swarmlink bus-load budget.

A classic base-format (11-bit id) data frame with ``n`` data bytes has
``34 + 8n`` bits subject to stuffing (SOF, id, RTR, IDE, r0, DLC, data,
15-bit CRC) and 13 that are not (CRC delimiter, ACK slot and delimiter,
7-bit EOF, 3-bit intermission). A stuff bit follows every 5 equal bits,
so the worst case adds ``floor((34 + 8n - 1) / 4)`` bits (Davis, Burns,
Bril, Lukkien 2007, eq. (1)): 135 bits for 8 bytes. :func:`stuffed_length`
builds the real bit stream of a given frame (including its CRC-15) and
counts the stuff bits exactly, so the bound can be checked.
"""
from __future__ import annotations

from dataclasses import dataclass

from mavts_swarmlink.protocol import (BITRATE_BIT_S, FRAME_SPECS, HEARTBEAT_PERIOD_S, TELEMETRY_PARTS,
                                      TELEMETRY_RATE_HZ, TICK_RATE_HZ, Kind)

STUFFED_OVERHEAD_BITS = 34
"""SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + CRC 15 (base format)."""
UNSTUFFED_TAIL_BITS = 13
"""CRC delimiter 1 + ACK 2 + EOF 7 + intermission 3."""
CRC15_POLY = 0x4599
EVENT_FRAMES_PER_S = 10.0
"""Budget for event frames (COMMAND, ESTOP): at most 10 of each per second."""


def worst_case_bits(dlc: int) -> int:
    """Bits on the wire of a base-format data frame with ``dlc`` bytes, worst-case stuffing."""
    stuffed = STUFFED_OVERHEAD_BITS + 8 * dlc
    return stuffed + UNSTUFFED_TAIL_BITS + (stuffed - 1) // 4


def _crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC15_POLY
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> list[int]:
    """Unstuffed bits SOF..CRC of a base-format data frame (MSB first, 0 = dominant)."""
    bits = [0]  # SOF
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR (data frame), IDE (base format), r0
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    return bits


def stuff_bit_count(bits: list[int]) -> int:
    """Stuff bits a transmitter inserts into ``bits`` (a stuff bit counts in the next run)."""
    count, run, previous = 0, 0, None
    for bit in bits:
        if bit == previous:
            run += 1
        else:
            run, previous = 1, bit
        if run == 5:
            count += 1
            previous, run = 1 - bit, 1  # the complement bit starts a new run
    return count


def stuffed_length(arbitration_id: int, data: bytes) -> int:
    """Exact bits on the wire of this frame, stuffing included."""
    bits = frame_bits(arbitration_id, data)
    return len(bits) + stuff_bit_count(bits) + UNSTUFFED_TAIL_BITS


@dataclass(frozen=True)
class LoadRow:
    """One traffic class of the budget."""

    name: str
    frames_per_s: float
    bits_per_frame: int
    """Worst-case stuffed bits of one frame."""

    @property
    def bits_per_s(self) -> float:
        return self.frames_per_s * self.bits_per_frame


def budget(n_vehicles: int = 6, tick_rate_hz: float = TICK_RATE_HZ, telemetry_rate_hz: float = TELEMETRY_RATE_HZ,
           heartbeat_period_s: float = HEARTBEAT_PERIOD_S) -> list[LoadRow]:
    """Traffic classes of a bus with ``n_vehicles`` and the load computer."""
    if n_vehicles < 1:
        raise ValueError(f"n_vehicles = {n_vehicles} must be >= 1")
    bits = {kind: worst_case_bits(spec.dlc) for kind, spec in FRAME_SPECS.items()}
    rows = [LoadRow("TICK", tick_rate_hz, bits[Kind.TICK]),
            LoadRow("SP_ATT", n_vehicles * tick_rate_hz, bits[Kind.SP_ATT]),
            LoadRow("SP_RATE", n_vehicles * tick_rate_hz, bits[Kind.SP_RATE])]
    rows += [LoadRow(kind.name, n_vehicles * telemetry_rate_hz, bits[kind]) for kind in TELEMETRY_PARTS]
    rows += [LoadRow("HEARTBEAT", (n_vehicles + 1) / heartbeat_period_s, bits[Kind.HEARTBEAT]),
             LoadRow("COMMAND (budget)", EVENT_FRAMES_PER_S, bits[Kind.COMMAND]),
             LoadRow("ESTOP (budget)", EVENT_FRAMES_PER_S, bits[Kind.ESTOP])]
    return rows


def bus_load(rows: list[LoadRow], bitrate_bit_s: float = BITRATE_BIT_S) -> float:
    """Fraction of the bus time the rows use."""
    return sum(row.bits_per_s for row in rows) / bitrate_bit_s


def format_budget(rows: list[LoadRow], bitrate_bit_s: float = BITRATE_BIT_S) -> str:
    lines = [f"{'frame':<18}{'frames/s':>10}{'bits/frame':>12}{'bit/s':>12}{'load %':>9}"]
    for row in rows:
        lines.append(f"{row.name:<18}{row.frames_per_s:>10.0f}{row.bits_per_frame:>12d}{row.bits_per_s:>12.0f}"
                     f"{100 * row.bits_per_s / bitrate_bit_s:>9.2f}")
    total = sum(row.bits_per_s for row in rows)
    lines.append(f"{'total':<18}{'':>10}{'':>12}{total:>12.0f}{100 * total / bitrate_bit_s:>9.2f}")
    return "\n".join(lines)
