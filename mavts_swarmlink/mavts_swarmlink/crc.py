"""CRC-8/AUTOSAR ("CRC8H2F") of a Swarmlink frame, as AUTOSAR E2E profile 2 uses.

Polynomial 0x2F, initial value 0xFF, final XOR 0xFF, no reflection; check
value of b"123456789" is 0xDF. (The older SAE-J1850 polynomial 0x1D misses
some 3-bit errors at this length; 0x2F does not, a test shows it.) The CRC covers the 11-bit CAN id (two bytes,
little-endian) and data bytes 1..DLC-1, so a frame copied under another id
is detected too. Its Hamming distance is 4 for the ≤ 72 covered bits: every
1-, 2- and 3-bit error in a frame is detected.
"""
from __future__ import annotations

CRC8_POLY = 0x2F
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC8_TABLE = _make_table()


def crc8(data: bytes | bytearray, state: int = CRC8_INIT) -> int:
    """CRC-8/AUTOSAR of ``data`` (``state`` continues a running register)."""
    table = CRC8_TABLE
    for byte in data:
        state = table[state ^ byte]
    return state ^ CRC8_XOR_OUT


def id_state(arbitration_id: int) -> int:
    """CRC register after the two id bytes (precomputed per id by the codec)."""
    table = CRC8_TABLE
    state = table[CRC8_INIT ^ (arbitration_id & 0xFF)]
    return table[state ^ ((arbitration_id >> 8) & 0xFF)]


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """The CRC byte of a frame: over the id and ``data[1:]`` (byte 0 holds the CRC)."""
    return crc8(memoryview(data)[1:], id_state(arbitration_id))
