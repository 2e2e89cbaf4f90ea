"""The offline CAN rig of the fault table: a load link and three vehicle endpoints over faulty virtual buses.

Each endpoint (:class:`~mavts_swarmlink.load_link.LoadLink`, :class:`~mavts_swarmlink.vehicle_endpoint.
VehicleEndpoint`) gets its own python-can ``virtual`` bus on one channel, wrapped in a
:class:`~mavts_bringup.faults.can_bus.FaultyBus` and held by the production
:class:`~mavts_swarmlink.bus.ReopeningBus`, exactly as the nodes hold theirs. The rig is driven at 100 Hz of
simulated time: every step the load sends one tick of setpoints (a different thrust each tick, so the tick a
vehicle applies is known), its heartbeat and, every second, the arm command; each vehicle polls, reports
what its flight controller must track, and sends heartbeat and telemetry; the load polls. Every step records
what the endpoints themselves expose: counters by reason, transmit and receive errors, the bus state, each
vehicle's mode and applied setpoint, and the link's online flags. :meth:`CanRig.check_applied` judges every
applied setpoint against what the load really sent.
"""
from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass

from mavts_swarmlink.bus import ReopeningBus
from mavts_swarmlink.frames import Setpoint
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import (BODY_RATE_SCALE_RAD_S, BROADCAST_NODE_ID, LOAD_NODE_ID, QUATERNION_SCALE,
                                      SETPOINT_TIMEOUT_S, THRUST_SCALE_N, TICK_RATE_HZ, UPLINK_KINDS, FlightMode, Kind,
                                      NodeMode, parse_can_id)
from mavts_swarmlink.reasons import REJECTIONS, Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleReport

from mavts_bringup.faults.can_bus import CanFault, Injector

DT_S = 1.0 / TICK_RATE_HZ
VEHICLES = (1, 2, 3)
COMMAND_PERIOD_S = 1.0
"""The arm command is repeated this often, as the swarmlink node's ``command_period_s``."""
REPORT = VehicleReport((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0)
FRAME_REASONS = tuple(r.value for r in Reason if r is not Reason.INCOMPLETE)
PROBLEM_REASONS = tuple(r.value for r in REJECTIONS) + (Reason.INCOMPLETE.value,)
_channels = itertools.count()


def endpoint_names() -> tuple[str, ...]:
    return ("load", *(f"vehicle{v}" for v in VEHICLES))


def follows(endpoint: str, arbitration_id: int, per_frame: bool = True) -> bool:
    """Whether ``endpoint`` checks the stream of ``arbitration_id`` (else it ignores the frame).

    With ``per_frame``, only the streams whose single lost frame the receiver can see (a setpoint part or
    tick, a telemetry part); without, every stream it checks (heartbeats and commands too).
    """
    parsed = parse_can_id(arbitration_id)
    if parsed is None:
        return False
    kind, node = parsed
    if endpoint == "load":
        return node in VEHICLES and kind in UPLINK_KINDS and (kind != Kind.HEARTBEAT or not per_frame)
    vehicle = int(endpoint.removeprefix("vehicle"))
    if kind == Kind.TICK or (kind in (Kind.SP_ATT, Kind.SP_RATE) and node == vehicle):
        return True
    if per_frame:
        return False
    return (kind in (Kind.COMMAND, Kind.ESTOP) and node in (vehicle, BROADCAST_NODE_ID)) or \
        (kind == Kind.HEARTBEAT and node == LOAD_NODE_ID)


def tick_setpoints(tick: int) -> list[Setpoint]:
    """The setpoints of ``tick``: thrust steps with the tick so an applied setpoint names its tick."""
    yaw = (math.cos(0.3), 0.0, 0.0, math.sin(0.3))
    return [Setpoint(v, yaw, (0.0, 0.0, 0.1 * v), 8.0 + v + 0.01 * (tick % 400)) for v in VEHICLES]


@dataclass(frozen=True)
class Snapshot:
    """What the endpoints exposed after one step."""

    time_s: float
    modes: dict[int, NodeMode]
    online: dict[int, bool]
    bus_up: dict[str, bool]
    problems: dict[str, int]
    """Per endpoint: rejected frames + incomplete groups + transmit and receive errors."""


class CanRig:
    """The load link and :data:`VEHICLES` over faulty virtual buses, stepped at :data:`DT_S`."""

    def __init__(self, faults: dict[str, tuple[CanFault, ...]], seed: int) -> None:
        unknown = set(faults) - set(endpoint_names())
        if unknown:
            raise ValueError(f"faults for unknown endpoints {sorted(unknown)}; valid: {endpoint_names()}")
        self.now = 0.0
        channel = f"mavts-faults-can-{next(_channels)}"
        self.injectors = {name: Injector(name, faults.get(name, ()), self.clock, seed * 16 + index)
                          for index, name in enumerate(endpoint_names())}
        self.buses = {name: ReopeningBus(lambda i=injector: i.open(channel), self.clock)
                      for name, injector in self.injectors.items()}
        self.link = LoadLink(LinkConfig(vehicle_ids=VEHICLES), bus=self.buses["load"], start_time_s=0.0)
        self.link.node_mode = NodeMode.ARMED
        self.vehicles = {v: VehicleEndpoint(VehicleConfig(v), bus=self.buses[f"vehicle{v}"], start_time_s=0.0)
                         for v in VEHICLES}
        self.sent: dict[int, tuple[float, dict[int, Setpoint]]] = {}
        self.timeline: list[Snapshot] = []
        self.violations: list[str] = []
        self.applied = 0
        # Per vehicle: (time it left FAILSAFE [s], the failsafe thrust it left with [N]), for its re-engage ramp.
        self._reengaged: dict[int, tuple[float, float]] = {}
        self._failsafe_thrust_n: dict[int, float] = {}
        self._arm = False
        self._next_command_s = 0.0

    def clock(self) -> float:
        return self.now

    def shutdown(self) -> None:
        for bus in self.buses.values():
            bus.shutdown()

    def __enter__(self) -> "CanRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    def endpoints(self) -> dict[str, LoadLink | VehicleEndpoint]:
        return {"load": self.link, **{f"vehicle{v}": e for v, e in self.vehicles.items()}}

    def arm(self) -> None:
        self._arm = True
        self._next_command_s = self.now

    def step(self) -> Snapshot:
        self.now = round(self.now + DT_S, 9)
        now = self.now
        tick = self.link.next_tick
        setpoints = tick_setpoints(tick)
        self.link.send_tick(setpoints, now)
        self.sent[tick] = (now, {s.vehicle_id: s for s in setpoints})
        self.sent.pop((tick - 200) % 65536, None)
        if now >= self._next_command_s:
            self.link.send_command(self._arm, FlightMode.FLIGHT, now)
            self._next_command_s = now + COMMAND_PERIOD_S
        self.link.send_due(now)
        modes = {}
        for vehicle_id, vehicle in self.vehicles.items():
            vehicle.poll(now)
            output = vehicle.output(now)
            modes[vehicle_id] = output.mode
            self.check_applied(vehicle_id, output.mode, output.setpoint, output.tick)
            vehicle.send_due(now, REPORT)
        self.link.poll(now)
        snapshot = Snapshot(now, modes, self.link.online(now), {n: b.up for n, b in self.buses.items()},
                            {n: problems(e) for n, e in self.endpoints().items()})
        self.timeline.append(snapshot)
        return snapshot

    def run_until(self, end_s: float) -> None:
        while self.now < end_s - 1e-9:
            self.step()

    def check_applied(self, vehicle_id: int, mode: NodeMode, setpoint: Setpoint | None, tick: int | None) -> None:
        """An applied setpoint is the one the load sent for its tick, sent at most the setpoint timeout ago
        (within ``reengage_ramp_s`` of leaving FAILSAFE its thrust may lie between the failsafe's and the sent
        one: the vehicle's stated re-engage ramp); a failsafe one is level, rate-free and within T_m; no other
        mode applies any."""
        now = self.now
        if mode == NodeMode.ARMED:
            if vehicle_id in self._failsafe_thrust_n:
                self._reengaged[vehicle_id] = (now, self._failsafe_thrust_n.pop(vehicle_id))
            self.applied += 1
            sent = self.sent.get(tick) if tick is not None else None
            if sent is None:
                self._violate(f"{now:.2f} s vehicle {vehicle_id}: applies tick {tick}, never sent")
                return
            sent_s, by_vehicle = sent
            expected = by_vehicle[vehicle_id]
            if now - sent_s > SETPOINT_TIMEOUT_S + DT_S + 1e-9:
                self._violate(f"{now:.2f} s vehicle {vehicle_id}: applies tick {tick} sent {now - sent_s:.3f} s ago")
            if (max(abs(a - b) for a, b in zip(setpoint.quaternion_wxyz, expected.quaternion_wxyz))
                    > QUATERNION_SCALE or max(abs(a - b) for a, b in zip(setpoint.body_rate_rad_s,
                                                                          expected.body_rate_rad_s))
                    > BODY_RATE_SCALE_RAD_S or not self._thrust_as_sent(vehicle_id, setpoint.thrust_n,
                                                                         expected.thrust_n)):
                self._violate(f"{now:.2f} s vehicle {vehicle_id}: applies {setpoint}, tick {tick} sent {expected}")
        elif mode == NodeMode.FAILSAFE:
            self._failsafe_thrust_n[vehicle_id] = setpoint.thrust_n
            q = setpoint.quaternion_wxyz
            limit = self.vehicles[vehicle_id].config.max_thrust_n
            if (abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-9 or q[1] != 0.0 or q[2] != 0.0
                    or setpoint.body_rate_rad_s != (0.0, 0.0, 0.0) or not 0.0 <= setpoint.thrust_n <= limit):
                self._violate(f"{now:.2f} s vehicle {vehicle_id}: failsafe setpoint {setpoint} is not level/bounded")
        elif setpoint is not None:
            self._violate(f"{now:.2f} s vehicle {vehicle_id}: {mode.name} applies {setpoint}")

    def _thrust_as_sent(self, vehicle_id: int, applied_n: float, sent_n: float) -> bool:
        if abs(applied_n - sent_n) <= THRUST_SCALE_N:
            return True
        ramp = self._reengaged.get(vehicle_id)
        if ramp is None or self.now - ramp[0] > self.vehicles[vehicle_id].config.reengage_ramp_s + DT_S:
            return False
        low, high = sorted((ramp[1], sent_n))
        return low - THRUST_SCALE_N <= applied_n <= high + THRUST_SCALE_N

    def _violate(self, text: str) -> None:
        if len(self.violations) < 20:
            self.violations.append(text)

    def unaccounted(self) -> list[str]:
        """Endpoints whose counted frames differ from the frames their bus handed them (nothing uncounted)."""
        out = []
        for name, endpoint in self.endpoints().items():
            counted = sum(endpoint.counters[r] for r in FRAME_REASONS)
            if counted != self.injectors[name].delivered:
                out.append(f"{name}: {counted} frames counted, {self.injectors[name].delivered} received")
        return out


def problems(endpoint: LoadLink | VehicleEndpoint) -> int:
    return sum(endpoint.counters[r] for r in PROBLEM_REASONS) + endpoint.tx_errors + endpoint.rx_errors


def reason_totals(rig: CanRig) -> dict[str, Counter[str]]:
    return {name: Counter({k: v for k, v in e.counters.items() if v}) for name, e in rig.endpoints().items()}
