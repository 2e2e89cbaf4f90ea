"""Frame codec built from the Swarmlink DBC.

:class:`FrameCodec` loads ``dbc/swarmlink.dbc`` with cantools and
precomputes, for every message of the DBC, the bit position, width, sign
and factor of each signal. Encoding and decoding then work on one Python
integer with shifts and masks (cantools' own ``encode``/``decode`` is kept
for tools and for the test that proves both give bit-identical bytes and
identical values). The codec is stateless: sequence checks live in the
endpoints (:mod:`mavts_swarmlink.integrity`).
"""
from __future__ import annotations

import math
import numbers
from functools import lru_cache
from typing import Callable, NamedTuple, Sequence

import cantools

from mavts_swarmlink.crc import CRC8_TABLE, id_state
from mavts_swarmlink.dbcgen import dbc_path
from mavts_swarmlink.protocol import COUNTER_MODULO, FRAME_SPECS, Kind, parse_can_id
from mavts_swarmlink.reasons import Reason, RejectedFrame

# Raw limits are derived from the physical valid range; this slack absorbs
# the float error of min/scale (e.g. 1/0.00025 = 4000.0000000000005).
_RAW_LIMIT_SLACK = 1e-6


class DecodedFrame(NamedTuple):
    """A frame that passed the stateless checks (id, length, CRC, ranges)."""

    kind: Kind
    node: int
    counter: int
    values: tuple[float | int, ...]
    """Payload signals in layout order (after CRC and CNT), physical units."""


class _Layout:
    """Precomputed layout of one message (one CAN id)."""

    __slots__ = ("arbitration_id", "kind", "node", "dlc", "names", "starts", "masks", "sign_bits",
                 "scales", "integer", "raw_lo", "raw_hi", "crc_state", "encode_fn", "decode_fn")

    def __init__(self, message: cantools.database.Message) -> None:
        parsed = parse_can_id(message.frame_id)
        if parsed is None:
            raise ValueError(f"DBC message {message.name} (0x{message.frame_id:03X}) is not in the id plan")
        self.kind, self.node = parsed
        spec = FRAME_SPECS[self.kind]
        self.arbitration_id = message.frame_id
        self.dlc = message.length
        if self.dlc != spec.dlc:
            raise ValueError(f"DBC message {message.name} has DLC {self.dlc}, protocol says {spec.dlc}")
        by_name = {signal.name: signal for signal in message.signals}
        payload = [by_name[s.name] for s in spec.signals]
        for mandatory, start, length in (("CRC", 0, 8), ("CNT", 8, 4)):
            if (by_name[mandatory].start, by_name[mandatory].length) != (start, length):
                raise ValueError(f"DBC message {message.name}: {mandatory} is not at bits {start}..")
        self.names = tuple(s.name for s in payload)
        self.starts = tuple(s.start for s in payload)
        self.masks = tuple((1 << s.length) - 1 for s in payload)
        self.sign_bits = tuple((1 << (s.length - 1)) if s.is_signed else 0 for s in payload)
        self.scales = tuple(s.scale for s in payload)
        self.integer = tuple(isinstance(s.scale, int) for s in payload)
        self.raw_lo = tuple(math.ceil(s.minimum / s.scale - _RAW_LIMIT_SLACK) for s in payload)
        self.raw_hi = tuple(math.floor(s.maximum / s.scale + _RAW_LIMIT_SLACK) for s in payload)
        self.crc_state = id_state(self.arbitration_id)
        self.encode_fn, self.decode_fn = _compile(self)


class FrameCodec:
    """Encode and decode Swarmlink frames by the shipped DBC.

    Parameters
    ----------
    database
        A cantools database; defaults to the package's ``dbc/swarmlink.dbc``.
    """

    def __init__(self, database: cantools.database.Database | None = None) -> None:
        self.database = database if database is not None else load_database()
        self._layouts = {m.frame_id: _Layout(m) for m in self.database.messages}
        self._by_kind_node = {(lay.kind, lay.node): lay for lay in self._layouts.values()}

    def layout_names(self, kind: Kind) -> tuple[str, ...]:
        """Payload signal names of ``kind`` in the order ``values`` use."""
        return next(lay.names for lay in self._layouts.values() if lay.kind == kind)

    def encode(self, kind: Kind, node: int, counter: int, values: Sequence[float | int]) -> tuple[int, bytes]:
        """(arbitration id, data) of one frame; ValueError naming the signal on bad input.

        ``values`` are the payload signals in layout order, physical units.
        Each must be finite and inside its valid range; it is rounded to the
        nearest raw value (half to even, as cantools does).
        """
        layout = self._by_kind_node.get((kind, node))
        if layout is None:
            raise ValueError(f"node id {node!r} is not valid for {Kind(kind).name}")
        if not (isinstance(counter, numbers.Integral) and 0 <= counter < COUNTER_MODULO):
            raise ValueError(f"{Kind(kind).name}.CNT = {counter!r} is not an integer in [0, {COUNTER_MODULO - 1}]")
        counter = int(counter)  # numpy integers too: the frame's bytes come from Python's int.to_bytes
        if len(values) != len(layout.names):
            raise ValueError(f"{Kind(kind).name} takes {len(layout.names)} values {layout.names}, got {len(values)}")
        try:
            return layout.arbitration_id, layout.encode_fn(values, counter)
        except (TypeError, ValueError, OverflowError, _OutOfRange):
            pass
        for value, name, scale, lo, hi in zip(values, layout.names, layout.scales, layout.raw_lo, layout.raw_hi):
            try:
                raw = round(value / scale)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"{Kind(kind).name}.{name} = {value!r} is not a finite number") from None
            if not lo <= raw <= hi:
                raise ValueError(f"{Kind(kind).name}.{name} = {value!r} outside [{lo * scale:g}, {hi * scale:g}]")
        raise ValueError(f"{Kind(kind).name}: values {values!r} cannot be encoded")  # pragma: no cover

    def decode(self, arbitration_id: int, data: bytes | bytearray, is_extended: bool = False,
               is_remote: bool = False, is_error: bool = False) -> DecodedFrame:
        """Check and decode one frame; raises :class:`RejectedFrame` with the reason.

        Checks, in order: id in the plan (standard data frame), length, CRC,
        valid range of every signal (and TICK's CNT = TICK mod 16).
        """
        layout = None if (is_extended or is_remote or is_error) else self._layouts.get(arbitration_id)
        if layout is None:
            raise RejectedFrame(Reason.UNKNOWN_ID, f"id 0x{arbitration_id:X} is not a Swarmlink frame")
        if len(data) != layout.dlc:
            raise RejectedFrame(Reason.WRONG_LENGTH, f"{layout.kind.name} has {len(data)} bytes, expected {layout.dlc}")
        return layout.decode_fn(data)


class _OutOfRange(Exception):
    """Fast path of encode met a value outside its range (the slow path names it)."""


def _corrupt(kind: Kind, received: int, computed: int) -> RejectedFrame:
    return RejectedFrame(Reason.CORRUPT, f"{kind.name}: CRC 0x{received:02X} != 0x{computed:02X}")


def _out_of_range(layout: _Layout, raws: Sequence[int]) -> RejectedFrame:
    for name, raw, lo, hi in zip(layout.names, raws, layout.raw_lo, layout.raw_hi):
        if not lo <= raw <= hi:
            return RejectedFrame(Reason.OUT_OF_RANGE, f"{layout.kind.name}.{name} raw {raw} outside [{lo}, {hi}]")
    return RejectedFrame(Reason.OUT_OF_RANGE, f"TICK.CNT != TICK mod 16 in {layout.kind.name}")


def _compile(layout: _Layout) -> tuple[Callable, Callable]:
    """Straight-line encode and decode functions for one layout.

    Generated once per message from the DBC's numbers (no loops, no
    lookups per signal): this is what brings a six-vehicle tick under
    100 µs in CPython. The test suite proves the result bit-identical to
    cantools' own encode/decode with the same DBC.
    """
    n = len(layout.names)
    raws = [f"r{i}" for i in range(n)]
    # Encoding checks every signal (a raw value outside its field would wrap into the mask); decoding skips
    # the signals whose valid range is their whole field, which every received bit pattern satisfies.
    encode_checks = [f"{lo} <= r{i} <= {hi}" for i, (lo, hi) in enumerate(zip(layout.raw_lo, layout.raw_hi))]
    checks = [check for check, lo, hi, mask, sign in zip(
        encode_checks, layout.raw_lo, layout.raw_hi, layout.masks, layout.sign_bits) if (lo, hi) != (-sign, mask - sign)]
    crc_expr = f"{layout.crc_state}"
    for index in range(1, layout.dlc):
        crc_expr = f"T[{crc_expr} ^ d[{index}]]"
    lines = ["def encode(values, counter):",
             f"    {', '.join(f'v{i}' for i in range(n))}, = values"]
    lines += [f"    r{i} = round(v{i} / {layout.scales[i]!r})" for i in range(n)]
    if encode_checks:
        lines.append(f"    if not ({' and '.join(encode_checks)}): raise OutOfRange")
    word = " | ".join(["counter << 8"] + [f"(r{i} & {layout.masks[i]}) << {layout.starts[i]}" for i in range(n)])
    lines += [f"    w = {word}",
              f"    d = w.to_bytes({layout.dlc}, 'little')",
              f"    return (w | ({crc_expr} ^ 255)).to_bytes({layout.dlc}, 'little')",
              "",
              "def decode(d):",
              f"    crc = {crc_expr} ^ 255",
              "    if d[0] != crc: raise corrupt(KIND, d[0], crc)",
              "    w = from_bytes(d, 'little')"]
    for i in range(n):
        extract = f"(w >> {layout.starts[i]}) & {layout.masks[i]}"
        sign = layout.sign_bits[i]
        lines.append(f"    r{i} = (({extract}) ^ {sign}) - {sign}" if sign else f"    r{i} = {extract}")
    if checks:
        lines.append(f"    if not ({' and '.join(checks)}): raise out_of_range(LAYOUT, ({', '.join(raws)},))")
    if layout.kind == Kind.TICK:
        lines.append("    if (w >> 8) & 15 != r0 & 15: raise out_of_range(LAYOUT, ())")
    values = ", ".join(f"r{i}" if layout.integer[i] and layout.scales[i] == 1 else f"r{i} * {layout.scales[i]!r}"
                       for i in range(n))
    lines.append(f"    return new(DecodedFrame, (KIND, {layout.node}, (w >> 8) & 15, ({values},)))")
    namespace = {"T": CRC8_TABLE, "OutOfRange": _OutOfRange, "corrupt": _corrupt, "out_of_range": _out_of_range,
                 "KIND": layout.kind, "LAYOUT": layout, "from_bytes": int.from_bytes, "new": tuple.__new__,
                 "DecodedFrame": DecodedFrame}
    exec(compile("\n".join(lines), f"<swarmlink codec 0x{layout.arbitration_id:03X}>", "exec"), namespace)
    return namespace["encode"], namespace["decode"]


@lru_cache(maxsize=1)
def load_database() -> cantools.database.Database:
    """The shipped DBC, parsed once per process."""
    return cantools.database.load_file(str(dbc_path()), strict=True)


@lru_cache(maxsize=1)
def default_codec() -> FrameCodec:
    """A process-wide codec on the shipped DBC."""
    return FrameCodec()
