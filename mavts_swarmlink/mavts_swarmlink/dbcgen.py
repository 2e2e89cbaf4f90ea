"""Generate the Swarmlink DBC from the protocol tables.

``python -m mavts_swarmlink.dbcgen [--check]`` writes (or checks) the
package's ``dbc/swarmlink.dbc``. The DBC is what standard tools (cantools,
SavvyCAN, Vector tools) read; a test keeps the file equal to this output so
the tables in :mod:`mavts_swarmlink.protocol` and the DBC never drift.
"""
from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

from mavts_swarmlink.protocol import (BROADCAST_NODE_ID, FRAME_SPECS, LOAD_NODE_ID, VALID_NODES, VEHICLE_IDS,
                                      FlightMode, Health, Kind, NodeMode, SignalSpec, can_id)

DBC_RESOURCE = "dbc/swarmlink.dbc"
LOAD_ECU = "LOAD"
_ENUM_SIGNALS = {"HEALTH": Health, "MODE": NodeMode, "FLIGHT_MODE": FlightMode}


def node_suffix(node: int) -> str:
    """Name part of a node in message names: ALL, LOAD or V01..V14."""
    if node == BROADCAST_NODE_ID:
        return "ALL"
    if node == LOAD_NODE_ID:
        return LOAD_ECU
    return f"V{node:02d}"


def message_name(kind: Kind, node: int) -> str:
    return f"{kind.name}_{node_suffix(node)}"


def _number(value: float) -> str:
    # repr is the shortest text that parses back to the same float, so the
    # DBC's factor is bit-for-bit the protocol's.
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def _signal_line(signal: SignalSpec, receivers: str) -> str:
    sign = "-" if signal.signed else "+"
    return (f' SG_ {signal.name} : {signal.start}|{signal.length}@1{sign} '
            f'({_number(signal.scale)},0) [{_number(signal.minimum)}|{_number(signal.maximum)}] '
            f'"{signal.unit}" {receivers}')


def _endpoints(kind: Kind, node: int) -> tuple[str, str]:
    vehicles = ",".join(node_suffix(v) for v in VEHICLE_IDS)
    if kind in (Kind.TM_ATT, Kind.TM_RATE, Kind.TM_STATUS):
        return node_suffix(node), LOAD_ECU
    if kind == Kind.HEARTBEAT:
        others = [LOAD_ECU] + [node_suffix(v) for v in VEHICLE_IDS]
        return node_suffix(node), ",".join(n for n in others if n != node_suffix(node))
    return LOAD_ECU, vehicles if node == BROADCAST_NODE_ID else node_suffix(node)


def generate_dbc() -> str:
    """DBC text for every (kind, node) pair of the id plan."""
    lines = ['VERSION "swarmlink 1"', "", "NS_ :", "", "BS_:", "",
             "BU_: " + " ".join([LOAD_ECU] + [node_suffix(v) for v in VEHICLE_IDS]), ""]
    comments: list[str] = []
    values: list[str] = []
    for kind, spec in FRAME_SPECS.items():
        for node in VALID_NODES[kind]:
            frame_id = can_id(kind, node)
            sender, receivers = _endpoints(kind, node)
            lines.append(f"BO_ {frame_id} {message_name(kind, node)}: {spec.dlc} {sender}")
            lines += [_signal_line(signal, receivers) for signal in spec.all_signals]
            lines.append("")
            comments.append(f'CM_ BO_ {frame_id} "{spec.comment}";')
            for signal in spec.all_signals:
                if signal.comment:
                    comments.append(f'CM_ SG_ {frame_id} {signal.name} "{signal.comment}";')
                enum_type = _ENUM_SIGNALS.get(signal.name)
                if enum_type is not None:
                    pairs = " ".join(f'{member.value} "{member.name}"' for member in enum_type)
                    values.append(f"VAL_ {frame_id} {signal.name} {pairs} ;")
    return "\n".join(lines + comments + [""] + values) + "\n"


def dbc_path() -> Path:
    """Path of the shipped DBC (package data)."""
    return Path(str(resources.files("mavts_swarmlink").joinpath(DBC_RESOURCE)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Write or check the Swarmlink DBC file.")
    parser.add_argument("--check", action="store_true", help="exit 1 if the shipped DBC differs")
    parser.add_argument("--out", type=Path, default=None, help="write here instead of the package file")
    args = parser.parse_args(argv)
    text = generate_dbc()
    target = args.out or dbc_path()
    if args.check:
        same = target.is_file() and target.read_text(encoding="ascii") == text
        print(f"{target}: {'up to date' if same else 'DIFFERS from the protocol tables'}")
        return 0 if same else 1
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="ascii")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
