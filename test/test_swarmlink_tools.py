"""Swarmlink tools: the capture decoder, the specification's generated blocks, the benchmark, vcan_up.sh."""
from __future__ import annotations

import io
import json
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pytest
from mavts_swarmlink.bus import BusConfig, open_bus, socketcan_available
from mavts_swarmlink.examples import example_frames, render_document
from mavts_swarmlink.frames import Setpoint
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import FlightMode
from mavts_swarmlink.tools import decode_cli
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleReport
from support.project import REPO, run_module

SPEC = REPO / "mavts_swarmlink" / "docs" / "swarmlink.md"
REPORT = VehicleReport((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0)


def record(path: Path, ticks: int = 12) -> None:
    """A capture of a short session (load link logs what it sends and receives)."""
    channel = f"capture-{path.name}"
    with open_bus(BusConfig(channel=channel, log_path=str(path))) as load_bus, \
            open_bus(BusConfig(channel=channel)) as v1_bus, open_bus(BusConfig(channel=channel)) as v2_bus:
        link = LoadLink(LinkConfig(vehicle_ids=(1, 2)), bus=load_bus)
        vehicles = [VehicleEndpoint(VehicleConfig(1), bus=v1_bus), VehicleEndpoint(VehicleConfig(2), bus=v2_bus)]
        for step in range(ticks):
            now = 0.01 * step
            link.send_tick([Setpoint(v, (1, 0, 0, 0), (0, 0, 0.1), 11.0) for v in (1, 2)], now)
            link.send_due(now)
            if step == 3:
                link.send_command(True, FlightMode.TAKEOFF, now)
            for vehicle in vehicles:
                vehicle.poll(now)
                vehicle.send_due(now, REPORT)
            link.poll(now)


def run_decode(path: Path, *args: str) -> tuple[int, str]:
    out = io.StringIO()
    with redirect_stdout(out):
        code = decode_cli.main([str(path), *args])
    return code, out.getvalue()


def closing_counts(text: str) -> dict[str, int]:
    tail = text.split("--- ", 1)[1].splitlines()[1:]
    return {name.strip(): int(value) for name, value in (line.split(":") for line in tail)}


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_decode_clean_capture(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"clean{suffix}"
    record(path)
    code, text = run_decode(path)
    assert code == 0
    counts = closing_counts(text)
    assert counts["decoded"] > 12 * 5 and counts["unreadable_line"] == 0
    assert sum(counts[k] for k in counts if k not in ("decoded", "unreadable_line", "incomplete_groups")) == 0
    assert "SP_RATE_V02" in text and "THRUST=11" in text and "FLIGHT_MODE=TAKEOFF" in text


def test_standard_cantools_cli_decodes_a_candump_log(tmp_path: Path) -> None:
    from mavts_swarmlink.dbcgen import dbc_path
    path = tmp_path / "std.log"
    record(path, ticks=3)
    result = subprocess.run([sys.executable, "-m", "cantools", "decode", str(dbc_path())], input=path.read_text(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "SP_RATE_V01(" in result.stdout and "THRUST: 11.0 N" in result.stdout and "TICK_ALL(" in result.stdout


def test_decode_corrupt_candump_log_counts_every_reason(tmp_path: Path) -> None:
    clean = tmp_path / "clean.log"
    record(clean)
    lines = clean.read_text().splitlines()
    tick_line = next(line for line in lines if " 02F#" in line)
    sp_line = next(line for line in lines if " 041#" in line)
    stamp, channel, frame = sp_line.split()[:3]
    frame_id, data = frame.split("#")
    flipped = f"{int(data[:2], 16) ^ 0x01:02X}" + data[2:]
    hostile = [
        "this is not a candump line",
        "(12.5) vcan0 7FF#0011",                        # unknown id
        f"{stamp} {channel} {frame_id}#{data[:6]}",     # wrong length
        f"{stamp} {channel} {frame_id}#{flipped}",      # corrupt
        f"{stamp} {channel} {frame_id}#ZZ",             # unparseable data: unreadable line
        sp_line,                                        # duplicate
        f"{stamp} {channel} 12345678#00",               # extended id: unknown
    ]
    corrupt = tmp_path / "corrupt.log"
    # lines[39] twice in a row: duplicate; TICK 0 again at the end: out of order.
    corrupt.write_text("\n".join(lines[:40] + [lines[39]] + hostile + lines[40:] + [tick_line]) + "\n")
    code, text = run_decode(corrupt)
    assert code == 0
    counts = closing_counts(text)
    assert counts["unreadable_line"] == 2
    assert counts["unknown_id"] == 2 and counts["wrong_length"] == 1 and counts["corrupt"] == 1
    assert (counts["duplicate"], counts["stale"], counts["out_of_order"]) == (1, 1, 1)
    assert counts["decoded"] == closing_counts(run_decode(clean)[1])["decoded"]


def test_decode_corrupt_asc(tmp_path: Path) -> None:
    clean = tmp_path / "clean.asc"
    record(clean)
    lines = clean.read_text().splitlines()
    index = next(i for i, line in enumerate(lines) if " Tx " in line or " Rx " in line) + 5
    garbage = [" 0.010000 1  31              Tx   d 8 GG HH 00 00 00 00 00 00", "random text", "0.5 1 "]
    corrupt = tmp_path / "corrupt.asc"
    corrupt.write_text("\n".join(lines[:index] + garbage + lines[index:]) + "\n")
    code, text = run_decode(corrupt, "--quiet")
    assert code == 0
    counts = closing_counts(text)
    assert counts["unreadable_line"] >= 1
    assert counts["decoded"] == closing_counts(run_decode(clean)[1])["decoded"]


def test_decode_exit_codes(tmp_path: Path) -> None:
    assert run_decode(tmp_path / "missing.log")[0] == 2
    (tmp_path / "capture.unknown").write_text("x")
    assert run_decode(tmp_path / "capture.unknown")[0] == 2
    empty = tmp_path / "empty.log"
    empty.write_text("")
    code, text = run_decode(empty)
    assert code == 0 and closing_counts(text)["decoded"] == 0
    binary = tmp_path / "noise.log"
    binary.write_bytes(bytes(range(256)) * 4)
    assert run_decode(binary)[0] == 0
    truncated = tmp_path / "cut.blf"
    record(truncated)
    truncated.write_bytes(truncated.read_bytes()[:300])
    assert run_decode(truncated)[0] == 0
    with pytest.raises(SystemExit) as usage:
        decode_cli.main([])
    assert usage.value.code == 2


def test_specification_generated_blocks_are_current() -> None:
    text = SPEC.read_text(encoding="utf-8")
    assert render_document(text) == text, "run python -m mavts_swarmlink.examples --write " + str(SPEC)
    for _, (frame_id, data) in example_frames():
        assert f"`{frame_id:03X}#{data.hex().upper()}`" in text


def test_examples_decode_with_cantools_to_their_description() -> None:
    from mavts_swarmlink.codec import default_codec
    database = default_codec().database
    decoded = {what: database.decode_message(i, d) for what, (i, d) in example_frames()}
    rate = decoded["setpoint v3 tick 1001: w = (0.2, -0.5, 1) rad/s, T = 12.5 N"]
    assert (rate["WX"], rate["WY"], rate["WZ"], rate["THRUST"], rate["CNT"]) == (0.2, -0.5, 1.0, 12.5, 1001 % 16)
    status = decoded["telemetry v3 CNT 5: ARMED + THRUST_SAT, FLIGHT, b_a* 1.234, tick 1001"]
    assert (status["ARMED"], status["THRUST_SAT"], str(status["FLIGHT_MODE"]), status["SP_TICK"]) == (
        1, 1, "FLIGHT", 1001)


def test_bench_writes_its_figures(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = run_module("mavts_swarmlink.tools.bench", "--repeats", "50", "--duration", "0.5", "--json", str(out))
    assert result.returncode == 0, result.stderr
    figures = json.loads(out.read_text())["figures"]
    assert set(figures) == {"tick_codec_median_us", "bus_load_6_vehicles_percent", "frames_lost_200hz"}
    assert figures["bus_load_6_vehicles_percent"]["value"] == pytest.approx(24.1)
    assert figures["tick_codec_median_us"]["value"] > 0
    for name in figures:
        assert name in result.stdout and "target" in result.stdout


def test_vcan_up_script_reports_missing_vcan() -> None:
    script = REPO / "scripts" / "vcan_up.sh"
    result = subprocess.run(["bash", str(script), "--check", "vcan_never_there9"], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 1 and "does not exist" in result.stdout
    if not socketcan_available("vcan0"):
        result = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=60)
        assert result.returncode == 1 and ("vcan" in result.stderr)
