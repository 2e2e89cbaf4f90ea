"""Decode a Swarmlink capture: ``scripts/mavts swarmlink decode LOG``.

Reads candump ``.log`` and Vector ``.asc`` (and python-can's other formats:
``.blf``, ``.csv``, ``.trc``, ...), judges every frame as the endpoints would
(:class:`~mavts_swarmlink.monitor.BusMonitor`), prints each with its decoded
signals (cantools with the Swarmlink DBC) and closes with the count of
frames by outcome. Exit 0 for any capture, however corrupt (a line that
cannot be parsed is counted as ``unreadable_line``); exit 2 only when the
file cannot be read at all.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Iterator, TextIO

import can

from mavts_swarmlink.dbcgen import message_name
from mavts_swarmlink.monitor import BusMonitor
from mavts_swarmlink.protocol import parse_can_id
from mavts_swarmlink.reasons import Reason

TEXT_SUFFIXES = {".log": can.CanutilsLogReader, ".asc": can.ASCReader}
_ASC_EVENT_LINE = re.compile(r"^\s*\d+\.\d+\s")
UNREADABLE = "unreadable_line"
EXIT_UNREADABLE_FILE = 2


class _CountingLines:
    """A text file over a list of lines that remembers how many were consumed."""

    def __init__(self, lines: list[str]) -> None:
        self.lines = lines
        self.consumed = 0

    def __iter__(self) -> "_CountingLines":
        return self

    def __next__(self) -> str:
        if self.consumed >= len(self.lines):
            raise StopIteration
        self.consumed += 1
        return self.lines[self.consumed - 1]

    def readline(self) -> str:
        return next(self, "")

    def close(self) -> None:
        pass


def _text_messages(lines: list[str], reader_type: type) -> Iterator[can.Message | None]:
    """Messages of a text capture; ``None`` for each line the python-can reader rejects.

    On a bad line the reader is restarted after it, with the header (the
    lines before the first event) put in front again, so one corrupt line
    costs one line, not the rest of the file.
    """
    first_event = next((i for i, line in enumerate(lines) if _ASC_EVENT_LINE.match(line)), len(lines))
    header = lines[:first_event] if reader_type is can.ASCReader else []
    start = len(header)
    while True:
        counting = _CountingLines(header + lines[start:])
        try:
            yield from reader_type(counting)  # type: ignore[arg-type]
            return
        except Exception:  # noqa: BLE001 - a parse error of one line, whatever the reader raises
            yield None
            consumed_events = counting.consumed - len(header)
            if consumed_events <= 0:
                return  # the header itself is unreadable: nothing more to get
            start += consumed_events


def read_capture(path: Path) -> Iterator[can.Message | None]:
    """Frames of a capture file (``None`` marks an unreadable line).

    Raises OSError or ValueError (unknown format) when the file cannot be read.
    """
    suffix = path.suffix.lower()
    if suffix in TEXT_SUFFIXES:
        with open(path, encoding="utf-8", errors="replace") as handle:
            lines = handle.read().splitlines(keepends=True)
        return _text_messages(lines, TEXT_SUFFIXES[suffix])
    if not path.is_file():
        raise OSError(f"{path}: not a readable file")
    reader = can.LogReader(str(path))

    def binary() -> Iterator[can.Message | None]:
        try:
            yield from reader
        except Exception:  # noqa: BLE001 - a truncated or corrupt binary log ends here
            yield None
    return binary()


def _describe(message: can.Message) -> str:
    parsed = None if message.is_extended_id else parse_can_id(message.arbitration_id)
    return message_name(*parsed) if parsed else "?"


def _signals(monitor: BusMonitor, message: can.Message) -> str:
    decoded = monitor.codec.database.decode_message(message.arbitration_id, bytes(message.data))
    return " ".join(f"{name}={value:.6g}" if isinstance(value, float) else f"{name}={value}"
                    for name, value in decoded.items() if name not in ("CRC",))


def decode(path: Path, out: TextIO, quiet: bool = False) -> dict[str, int]:
    """Decode ``path`` to ``out``; returns the counts by outcome."""
    monitor = BusMonitor()
    counts = {reason.value: 0 for reason in Reason if reason is not Reason.INCOMPLETE}
    counts[UNREADABLE] = 0
    for message in read_capture(path):
        if message is None:
            counts[UNREADABLE] += 1
            continue
        reason = monitor.handle(message, float(message.timestamp))
        counts[reason.value] += 1
        if quiet:
            continue
        frame_id = f"{message.arbitration_id:08X}" if message.is_extended_id else f"{message.arbitration_id:03X}"
        text = f"{message.timestamp:14.6f}  {frame_id}  [{len(message.data)}] {bytes(message.data).hex(' '):<24}" \
               f"  {_describe(message):<16} {reason.value}"
        if reason is Reason.DECODED:
            text += "  " + _signals(monitor, message)
        print(text, file=out)
    counts["incomplete_groups"] = monitor.incomplete_groups()
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts swarmlink decode",
                                     description="Decode a Swarmlink CAN capture (candump .log, .asc, .blf, ...).")
    parser.add_argument("log", type=Path, help="capture file")
    parser.add_argument("--quiet", action="store_true", help="print only the closing count")
    args = parser.parse_args(argv)
    try:
        counts = decode(args.log, sys.stdout, args.quiet)
    except (OSError, ValueError, UnicodeError) as error:
        print(f"cannot read {args.log}: {error}", file=sys.stderr)
        return EXIT_UNREADABLE_FILE
    frames = sum(v for k, v in counts.items() if k not in (UNREADABLE, "incomplete_groups"))
    print(f"--- {args.log}: {frames} frames")
    for name, value in counts.items():
        print(f"{name:>18}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
