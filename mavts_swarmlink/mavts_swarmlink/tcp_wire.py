"""The wire format and addresses of ``mavts_tcp``, a CAN bus over TCP on the loopback.

One CAN frame is one record on the TCP stream: a 16-byte header, then the data bytes.

==========  ======  ===================================================================
field       type    meaning
==========  ======  ===================================================================
magic       u8      ``0xCA``: a reader that meets anything else has lost the stream
version     u8      ``1``
flags       u8      bit 0 extended id, 1 remote, 2 error, 3 CAN FD, 4 bit-rate switch,
                    5 error-state indicator; bits 6 and 7 must be 0
dlc         u8      data length [bytes]: 0..8 (classic), an FD length (FD); for a remote
                    frame the requested length (no data bytes follow)
id          u32     arbitration id: <= 0x7FF standard, <= 0x1FFFFFFF extended
timestamp   f64     when the sender put the frame on the bus [s, epoch, ``time.time()``]
data        bytes   ``dlc`` bytes (none for a remote frame)
==========  ======  ===================================================================

All integers and the float are big-endian (network order). The header says how long the record is, so the
hub relays records without decoding them and a reader never needs a delimiter. ROS-free.
"""
from __future__ import annotations

import ipaddress
import struct

import can

INTERFACE_NAME = "mavts_tcp"
"""The python-can interface name (entry point group ``can.interface`` in mavts_swarmlink's setup.cfg)."""
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 29536
"""The hub's TCP port when none is given (``--can mavts_tcp``)."""
MAGIC, VERSION = 0xCA, 1
HEADER = struct.Struct("!BBBBId")
HEADER_BYTES = HEADER.size
EXTENDED, REMOTE, ERROR, FD, BRS, ESI = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20
KNOWN_FLAGS = EXTENDED | REMOTE | ERROR | FD | BRS | ESI
MAX_STANDARD_ID, MAX_EXTENDED_ID = 0x7FF, 0x1FFFFFFF
CLASSIC_MAX_DLC = 8
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
MAX_RECORD_BYTES = HEADER_BYTES + 64


class WireError(ValueError):
    """A frame that cannot be put on the wire, or a record that breaks the format (names the field)."""


def _check(flags: int, dlc: int, arbitration_id: int) -> None:
    if flags & ~KNOWN_FLAGS:
        raise WireError(f"flags = {flags:#04x}: bits {flags & ~KNOWN_FLAGS:#04x} are not defined")
    limit = MAX_EXTENDED_ID if flags & EXTENDED else MAX_STANDARD_ID
    if not 0 <= arbitration_id <= limit:
        raise WireError(f"id = {arbitration_id:#x} exceeds {limit:#x} "
                        f"({'extended' if flags & EXTENDED else 'standard'} id)")
    if flags & FD:
        if flags & REMOTE:
            raise WireError("flags: a CAN FD frame cannot be a remote frame")
        if dlc not in FD_LENGTHS:
            raise WireError(f"dlc = {dlc} is not a CAN FD length ({sorted(FD_LENGTHS)})")
    elif not 0 <= dlc <= CLASSIC_MAX_DLC:
        raise WireError(f"dlc = {dlc} exceeds {CLASSIC_MAX_DLC} (classic CAN)")
    elif flags & (BRS | ESI):
        raise WireError(f"flags = {flags:#04x}: bit-rate switch and error-state indicator need CAN FD")


def encode(message: can.Message, timestamp_s: float) -> bytes:
    """The record of ``message``, stamped ``timestamp_s`` [s, epoch]; WireError naming the bad field."""
    flags = ((EXTENDED if message.is_extended_id else 0) | (REMOTE if message.is_remote_frame else 0)
             | (ERROR if message.is_error_frame else 0) | (FD if message.is_fd else 0)
             | (BRS if message.bitrate_switch else 0) | (ESI if message.error_state_indicator else 0))
    data = b"" if message.is_remote_frame else bytes(message.data or b"")
    dlc = message.dlc if message.is_remote_frame else len(data)
    _check(flags, dlc, message.arbitration_id)
    return HEADER.pack(MAGIC, VERSION, flags, dlc, message.arbitration_id, timestamp_s) + data


def record_length(buffer: bytes | bytearray, offset: int = 0) -> int:
    """Length [bytes] of the record whose header starts at ``offset`` (a whole header must be there).

    Raises WireError when the header breaks the format: the stream cannot be read past it.
    """
    magic, version, flags, dlc, arbitration_id, _stamp = HEADER.unpack_from(buffer, offset)
    if magic != MAGIC:
        raise WireError(f"magic = {magic:#04x}, expected {MAGIC:#04x}: the stream is out of step")
    if version != VERSION:
        raise WireError(f"version = {version}, expected {VERSION}")
    _check(flags, dlc, arbitration_id)
    return HEADER_BYTES + (0 if flags & REMOTE else dlc)


def split_records(buffer: bytearray) -> list[bytes]:
    """Take every complete record off the front of ``buffer`` (a partial one stays); WireError as above."""
    records, offset = [], 0
    while len(buffer) - offset >= HEADER_BYTES:
        length = record_length(buffer, offset)
        if len(buffer) - offset < length:
            break
        records.append(bytes(buffer[offset:offset + length]))
        offset += length
    del buffer[:offset]
    return records


def decode(record: bytes, channel: str | None = None) -> can.Message:
    """The python-can message of one complete record (as :func:`split_records` returns it)."""
    _magic, _version, flags, dlc, arbitration_id, stamp = HEADER.unpack_from(record)
    return can.Message(timestamp=stamp, arbitration_id=arbitration_id, is_extended_id=bool(flags & EXTENDED),
                       is_remote_frame=bool(flags & REMOTE), is_error_frame=bool(flags & ERROR),
                       is_fd=bool(flags & FD), bitrate_switch=bool(flags & BRS),
                       error_state_indicator=bool(flags & ESI), dlc=dlc,
                       data=None if flags & REMOTE else record[HEADER_BYTES:HEADER_BYTES + dlc],
                       is_rx=True, channel=channel)


def loopback_host(host: str, field: str) -> str:
    """``host`` if it is a loopback address (127.0.0.0/8, ::1; ``localhost`` = 127.0.0.1), else ValueError."""
    if host == "localhost":
        return DEFAULT_HOST
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"{field}: {host!r} is not an IP address; {INTERFACE_NAME} serves the loopback "
                         f"only (127.0.0.1, ::1, localhost)") from None
    if not address.is_loopback:
        raise ValueError(f"{field}: {host!r} is not a loopback address (127.0.0.0/8 or ::1): "
                         f"{INTERFACE_NAME} never leaves this machine")
    return str(address)


def parse_address(text: str, field: str = "channel", allow_any_port: bool = False) -> tuple[str, int]:
    """``HOST:PORT``, ``[::1]:PORT`` or ``PORT`` (host 127.0.0.1) -> (host, port); ValueError naming ``field``.

    ``allow_any_port``: port 0 (the hub then binds a free one) is accepted.
    """
    text = str(text).strip()
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        port_text = rest[1:] if rest.startswith(":") else ""
    elif ":" in text:
        host, _, port_text = text.rpartition(":")
    else:
        host, port_text = DEFAULT_HOST, text
    if not port_text.isdigit():
        raise ValueError(f"{field} = {text!r} must be HOST:PORT or PORT (e.g. 127.0.0.1:{DEFAULT_PORT})")
    port = int(port_text)
    if not (0 if allow_any_port else 1) <= port <= 65535:
        raise ValueError(f"{field} = {text!r}: port {port} must be in [{0 if allow_any_port else 1}, 65535]")
    return loopback_host(host, f"{field} host"), port
