"""Swarmlink benchmark: ``scripts/mavts bench swarmlink [--json FILE]``.

Figures (each printed next to its target):

- ``tick_codec_median_us``: encode + decode of a full six-vehicle tick
  (TICK + 12 setpoint frames, CRC and range checks included), median over
  ``--repeats`` runs on random valid setpoints (seeded).
- ``bus_load_6_vehicles_percent``: worst-case stuffed bit lengths of the
  budget at 100 Hz ticks, 25 Hz telemetry, 10 Hz heartbeats, 1 Mbit/s.
- ``frames_lost_200hz``: the load link and six vehicle endpoints on one
  virtual bus channel (one loop, or with ``--threaded`` one thread per
  vehicle), at 200 Hz ticks in real time for ``--duration`` s;
  frames sent minus frames accepted (tick, setpoint, telemetry frames and
  heartbeats). Receivers judge age by each frame's receive timestamp
  (:func:`~mavts_swarmlink.endpoint_base.receive_time_s`), as a flight
  controller stamps frames on reception; judged by processing time, a
  starved thread on a loaded machine rejects some as stale.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import threading
import time
from pathlib import Path

import can

from mavts_swarmlink.busload import budget, bus_load, format_budget
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.endpoint_base import receive_time_s
from mavts_swarmlink.frames import Setpoint, encode_setpoint, encode_tick
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import BENCH_TICK_RATE_HZ, BUS_LOAD_TARGET, DEFAULT_MAX_THRUST_N
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleReport

N_VEHICLES = 6
CODEC_TARGET_US = 100.0
DEFAULT_REPEATS = 3000
DEFAULT_DURATION_S = 5.0
DEFAULT_SEED = 20261213
DRAIN_S = 0.3
RECV_TIMEOUT_S = 0.02


def random_setpoint(rng: random.Random, vehicle_id: int) -> Setpoint:
    q = [rng.gauss(0.0, 1.0) for _ in range(4)]
    norm = math.sqrt(sum(c * c for c in q))
    return Setpoint(vehicle_id, tuple(c / norm for c in q),  # type: ignore[arg-type]
                    tuple(rng.uniform(-16.0, 16.0) for _ in range(3)),  # type: ignore[arg-type]
                    rng.uniform(0.0, DEFAULT_MAX_THRUST_N))


def tick_codec_times_us(repeats: int, seed: int) -> list[float]:
    codec = default_codec()
    rng = random.Random(seed)
    ticks = [[random_setpoint(rng, v) for v in range(1, N_VEHICLES + 1)] for _ in range(64)]
    times = []
    for run in range(repeats):
        setpoints = ticks[run % len(ticks)]
        start = time.perf_counter_ns()
        frames = [encode_tick(codec, run)]
        for setpoint in setpoints:
            frames += encode_setpoint(codec, setpoint, run)
        decoded = [codec.decode(frame_id, data) for frame_id, data in frames]
        times.append((time.perf_counter_ns() - start) / 1e3)
        assert len(decoded) == 1 + 2 * N_VEHICLES
    return times


def _vehicle_loop(endpoint: VehicleEndpoint, stop: threading.Event) -> None:
    report = VehicleReport((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0)
    while not stop.is_set():
        message = endpoint.bus.recv(timeout=RECV_TIMEOUT_S)
        now = time.monotonic()
        if message is not None:
            endpoint.handle(message, receive_time_s(message, now))
        endpoint.send_due(now, report)


def frames_lost(duration_s: float, rate_hz: float, seed: int, threaded: bool = False) -> dict[str, float]:
    """Run the link at ``rate_hz`` for ``duration_s`` on a virtual bus; count lost frames.

    By default the load link and the six vehicles share one loop, as the
    composed HIL nodes share one executor; ``threaded`` gives every vehicle
    its own thread (a stress test of the host: with CPython's GIL on a busy
    machine a vehicle thread can be kept off the CPU past the age bounds).
    """
    channel = f"swarmlink-bench-{seed}"
    rng = random.Random(seed)
    buses = [can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
             for _ in range(N_VEHICLES + 1)]
    try:
        start = time.monotonic()
        link = LoadLink(LinkConfig(vehicle_ids=tuple(range(1, N_VEHICLES + 1))), bus=buses[0], start_time_s=start)
        vehicles = [VehicleEndpoint(VehicleConfig(v), bus=buses[v], start_time_s=start)
                    for v in range(1, N_VEHICLES + 1)]
        stop = threading.Event()
        threads = [threading.Thread(target=_vehicle_loop, args=(v, stop), daemon=True) for v in vehicles] \
            if threaded else []
        for thread in threads:
            thread.start()
        report = VehicleReport((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0)
        period = 1.0 / rate_hz
        ticks = 0
        late = 0
        next_time = time.monotonic()
        end = next_time + duration_s
        while next_time < end:
            now = time.monotonic()
            if now < next_time:
                time.sleep(next_time - now)
            elif now - next_time > period:
                late += 1
            now = time.monotonic()
            link.send_tick([random_setpoint(rng, v) for v in range(1, N_VEHICLES + 1)], now)
            link.send_due(now)
            if not threaded:
                for vehicle in vehicles:
                    vehicle.poll(time.monotonic(), rx_timestamps=True)
                    vehicle.send_due(time.monotonic(), report)
            link.poll(time.monotonic(), rx_timestamps=True)
            ticks += 1
            next_time += period
        # Let the vehicles take what is queued, stop them, then take what they sent.
        if threaded:
            time.sleep(DRAIN_S)
        else:
            for vehicle in vehicles:
                vehicle.poll(time.monotonic(), rx_timestamps=True)
        stop.set()
        for thread in threads:
            thread.join(timeout=2.0)
        link.poll(time.monotonic(), rx_timestamps=True)
        # Downlink: each vehicle should accept every TICK and both setpoint frames of every tick.
        lost_down = sum(ticks * 3 - (v.ticks_accepted + 2 * v.setpoints_delivered) for v in vehicles)
        # Uplink: every telemetry frame and heartbeat a vehicle sent should reach the link.
        lost_up = 0
        for vehicle in vehicles:
            health = link.vehicles[vehicle.vehicle_id]
            lost_up += 3 * (vehicle.telemetry_sent - health.telemetry_count)
            lost_up += vehicle.heartbeats_sent - health.heartbeat_count
        rejected = {r.value: sum(e.counters[r.value] for e in [link, *vehicles])
                    for r in Reason if r not in (Reason.DECODED, Reason.IGNORED)}
        return {"ticks": ticks, "late_ticks": late, "lost_downlink": lost_down, "lost_uplink": lost_up,
                "lost": lost_down + lost_up, "rejected": sum(rejected.values()),
                **{f"rejected_{name}": count for name, count in rejected.items() if count}}
    finally:
        for bus in buses:
            bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Swarmlink codec timing, bus load and frame loss.")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS, help="codec runs for the median")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, help="seconds of the 200 Hz run")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--threaded", action="store_true",
                        help="one thread per vehicle for the 200 Hz run (default: one loop, as the HIL executor)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.duration > 0:
        parser.error("--repeats must be >= 1 and --duration > 0")

    times = tick_codec_times_us(args.repeats, args.seed)
    median_us = statistics.median(times)
    rows = budget(N_VEHICLES)
    load_percent = 100.0 * bus_load(rows)
    load_200 = 100.0 * bus_load(budget(N_VEHICLES, tick_rate_hz=BENCH_TICK_RATE_HZ))
    load_average = os.getloadavg()[0]
    loss = frames_lost(args.duration, BENCH_TICK_RATE_HZ, args.seed, args.threaded)

    print(f"Swarmlink benchmark (seed {args.seed})")
    print(f"tick_codec_median_us        {median_us:8.1f} us   target <= {CODEC_TARGET_US:g} us"
          f"   (p95 {sorted(times)[int(0.95 * len(times))]:.1f} us, {args.repeats} runs)")
    print(f"bus_load_6_vehicles_percent {load_percent:8.2f} %    target <= {100 * BUS_LOAD_TARGET:g} %")
    print(format_budget(rows))
    print(f"  (at {BENCH_TICK_RATE_HZ:g} Hz ticks the same budget is {load_200:.1f} % of 1 Mbit/s)")
    print(f"frames_lost_200hz           {loss['lost']:8d}      target 0   ({loss['ticks']} ticks in "
          f"{args.duration:g} s, {loss['late_ticks']} late; down {loss['lost_downlink']}, up {loss['lost_uplink']}, "
          f"rejected {loss['rejected']}; host load average {load_average:.1f} on {os.cpu_count()} CPUs)")
    figures = {
        "tick_codec_median_us": {"value": float(median_us), "unit": "us", "target": f"<= {CODEC_TARGET_US:g}"},
        "bus_load_6_vehicles_percent": {"value": float(load_percent), "unit": "%",
                                        "target": f"<= {100 * BUS_LOAD_TARGET:g}"},
        "frames_lost_200hz": {"value": float(loss["lost"]), "unit": "frames", "target": "0"},
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        details = {**{f"{k}_200hz": v for k, v in loss.items()}, "load_average": load_average,
                   "bus_load_200hz_percent": load_200}
        args.json.write_text(json.dumps({"figures": figures, "seed": args.seed, "details": details}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
