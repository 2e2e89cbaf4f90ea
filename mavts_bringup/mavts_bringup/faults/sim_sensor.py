"""Fault rows of the load-state sensor: the controller node fed by a message injector.

The controller node runs as its own process (the ``controller`` executable, its NMPC worker included);
this module's client publishes ``load/state`` at 100 Hz, stamped now, flies a take-off reference and,
in a window, corrupts, delays or stops the samples. The verdict comes from what the node published:
``controller/status`` (rejection counters and reason, fallback) and ``controller/setpoints``, whose
``load_state_stamp`` names the sample each tick was computed from, so a setpoint computed from a
corrupt sample would be seen.
"""
from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable

from mavts_bringup.faults.hil_support import child_env, client_node, executable, node_process, spin_until
from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult
from mavts_bringup.node_processes import claim_domain_id

PERIOD_S = 0.01
START_TIMEOUT_S = 300.0
FLY_BEFORE_S = 1.0
AFTER_S = 1.5
WINDOW_SAMPLES = 20
"""Corrupt samples in a row (0.2 s at 100 Hz; fewer when the injector's timer is starved): past
``max_consecutive_rejections`` (3) for longer than a status period
(0.1 s), so the loss is in at least one published status."""
LOSS_REJECTIONS = 3
"""``StateCheckLimits.max_consecutive_rejections``: the rejections that make the state count as lost."""
DETECTION_BOUND_S = 0.15
"""The rejection is in the next ``controller/status`` (10 Hz): one status period plus transport."""
RECOVERY_BOUND_S = 0.1
"""The first good sample after the fault gives setpoints again: the next sample (10 ms) plus transport and, on a
loaded machine, scheduling; within ``state_timeout_s`` (0.1 s), before the vehicles' setpoint timeout."""
STOP_DETECTION_BOUND_S = 0.25
"""A stopped stream is ``state_timeout_s`` (0.1 s) without a sample, reported by the next status (0.1 s)."""


def _stamp_ns(stamp) -> int:
    """A stamp as integer nanoseconds: the identity of a sample (as a float of seconds since the epoch a stamp
    has a resolution of about 0.24 us, so two samples a few hundred ns apart would compare equal)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def drive(ctx: FaultContext, inject: Callable[[int, object], object | None] | None, window_s: float,
          on_window: Callable[[subprocess.Popen], None] | None = None) -> dict:
    """Run the node, fly, and pass sample k of the window through ``inject(k, msg)`` (None: not sent);
    ``on_window(process)`` is called once as the window opens (e.g. to signal one of the node's processes)."""
    from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS
    from mavts_msgs.msg import ControllerStatus, FlightMode, LoadReference, LoadState, VehicleSetpointArray

    domain = claim_domain_id()  # the caller's private domain (the tests give one), else one this process holds
    env = child_env(domain)
    command = [executable("mavts_controller", "controller", env), "--ros-args", "-p", "tilt_cos_min:=0.95",
               "-p", "tilt_cos_max:=1.0"]
    seen: dict = {"status": [], "setpoints": [], "sent": [], "corrupt_stamps": set(), "good_stamps": set(),
                  "window": None}
    with node_process(command, env, ctx.out_dir / "controller.log") as process, \
            client_node("fault_sensor_injector", domain) as (node, executor):
        now = lambda: time.monotonic()  # noqa: E731 - the rows' one time base
        node.create_subscription(ControllerStatus, "controller/status", lambda m: seen["status"].append((now(), m)),
                                 DIAGNOSTIC_QOS)
        node.create_subscription(VehicleSetpointArray, "controller/setpoints",
                                 lambda m: seen["setpoints"].append((now(), _stamp_ns(m.load_state_stamp))),
                                 CONTROL_QOS)
        state_pub = node.create_publisher(LoadState, "load/state", CONTROL_QOS)
        ref_pub = node.create_publisher(LoadReference, "reference", COMMAND_QOS)

        def publish() -> None:
            message = LoadState()
            message.header.frame_id = "world"
            message.header.stamp = node.get_clock().now().to_msg()
            message.pose.orientation.w = 1.0
            window = seen["window"]
            if inject is not None and window is not None and window[0] <= now() < window[0] + window_s:
                k = window[1]
                window[1] += 1
                message = inject(k, message)
                if message is None:
                    return
                seen["corrupt_stamps"].add(_stamp_ns(message.header.stamp))
                seen["sent"].append(now())
            else:
                seen["good_stamps"].add(_stamp_ns(message.header.stamp))
            state_pub.publish(message)

        node.create_timer(PERIOD_S, publish)
        if not spin_until(executor, lambda: bool(seen["status"]) or process.poll() is not None, START_TIMEOUT_S) \
                or process.poll() is not None:
            raise RuntimeError(f"the controller node did not start (log {ctx.out_dir / 'controller.log'})")
        reference = LoadReference(mode=FlightMode(mode=FlightMode.TAKEOFF))
        reference.header.frame_id = "world"
        reference.target_pose.position.z = -2.0
        reference.target_pose.orientation.w = 1.0
        ref_pub.publish(reference)
        spin_until(executor, lambda: any(m.solve_success for _, m in seen["status"]), 20.0)
        spin_until(executor, lambda: False, FLY_BEFORE_S)
        seen["window"] = [now(), 0]
        if on_window is not None:
            on_window(process)
        spin_until(executor, lambda: False, window_s + AFTER_S)
    seen["window"] = (seen["window"][0], seen["window"][0] + window_s) if seen["window"] else None
    return seen


def _judge(name: str, ctx: FaultContext, seen: dict, reasons: tuple[str, ...], stopped: bool = False) -> FaultResult:
    from mavts_msgs.msg import ControllerStatus

    if seen["window"] is None:
        raise RuntimeError("the injection window never opened")
    t0, t1 = seen["window"]
    status = [(t, m) for t, m in seen["status"] if t >= t0]
    before = [m for t, m in seen["status"] if t < t0]
    rejections0 = before[-1].state_rejections if before else 0
    if stopped:
        report = next(((t, m) for t, m in status if m.fallback == ControllerStatus.FALLBACK_HOLD
                       and "no fresh load/state" in m.fallback_reason), None)
        bound = STOP_DETECTION_BOUND_S
    else:
        report = next(((t, m) for t, m in status if m.state_rejections > rejections0
                       and m.state_rejection_reason in reasons), None)
        bound = DETECTION_BOUND_S
    detection = None if report is None else report[0] - (seen["sent"][0] if seen["sent"] and not stopped else t0)
    # a delayed sample's stamp may equal a good sample's to the nanosecond: such a setpoint proves nothing
    corrupt = seen["corrupt_stamps"] - seen["good_stamps"]
    used_corrupt = sum(1 for _, stamp in seen["setpoints"] if stamp in corrupt)
    during = [t for t, _ in seen["setpoints"] if t0 + 0.03 <= t < t1]  # after a transport time's grace
    hold = stopped or any(m.fallback == ControllerStatus.FALLBACK_HOLD and "in a row" in m.fallback_reason
                          for _, m in status if t0 <= _ < t1 + 0.2)
    after = [t for t, stamp in seen["setpoints"] if t >= t1 and stamp not in seen["corrupt_stamps"] and stamp > 0]
    recovery = after[0] - t1 if after else None
    final = status[-1][1] if status else None
    # the status left hold after the fault (a later status may report hold again for a reason of its own,
    # e.g. a sample the loaded machine delivered late)
    back_to_normal = any(m.fallback != ControllerStatus.FALLBACK_HOLD for t, m in status if t >= t1)
    # At least enough rejections for the loss to count; not one per sample sent: the state topic keeps
    # only the newest sample (depth 1), so a loaded machine drops some before the node reads them.
    counted = final is not None and (stopped or final.state_rejections - rejections0 >= LOSS_REJECTIONS)
    held = used_corrupt == 0 and hold and counted
    detail = (f"{len(seen['sent'])} corrupt samples sent, {used_corrupt} used by a setpoint, "
              f"{len(during)} setpoints inside the window; status: "
              f"{'-' if final is None else final.state_rejections - rejections0} rejections "
              f"({', '.join(sorted({m.state_rejection_reason for _, m in status if m.state_rejection_reason}))}), "
              f"hold {'reported' if hold else 'NOT reported'}; setpoints again "
              f"{'-' if recovery is None else f'{recovery * 1e3:.0f} ms'} after, status "
              f"{'left hold' if back_to_normal else 'never left hold'} after the fault, "
              f"{'hold' if final is not None and final.fallback == ControllerStatus.FALLBACK_HOLD else 'normal'} at the end")
    return FaultResult(name=name, category="sensor", injected=bool(seen["sent"]) or stopped,
                       detected=detection is not None and detection <= bound, detection_time_s=detection,
                       behaviour_held=held, recovered=recovery is not None and recovery <= RECOVERY_BOUND_S
                       and back_to_normal, lost=used_corrupt, detail=detail, seed=ctx.seed)


def _corrupting(change: Callable[[object], None]) -> Callable[[int, object], object]:
    def inject(_k: int, message: object) -> object:
        change(message)
        return message
    return inject


def _nan(message) -> None:
    message.pose.position.x = math.nan


def _step(message) -> None:
    message.pose.position.z += 10.0


def _flip(message) -> None:  # R0 turned by pi about the load's x axis: q = (0, 1, 0, 0)
    message.pose.orientation.w, message.pose.orientation.x = 0.0, 1.0


def run_nan(ctx: FaultContext) -> FaultResult:
    return _judge("sensor_nan", ctx, drive(ctx, _corrupting(_nan), WINDOW_SAMPLES * PERIOD_S), ("non_finite",))


def run_step(ctx: FaultContext) -> FaultResult:
    return _judge("sensor_step_10m", ctx, drive(ctx, _corrupting(_step), WINDOW_SAMPLES * PERIOD_S),
                  ("position_step",))


def run_flip(ctx: FaultContext) -> FaultResult:
    return _judge("sensor_attitude_flip", ctx, drive(ctx, _corrupting(_flip), WINDOW_SAMPLES * PERIOD_S),
                  ("attitude_step",))


STALE_DELAY_S, STALE_WINDOW_S = 0.2, 0.5


def run_stale(ctx: FaultContext) -> FaultResult:
    def delayed(_k: int, message):
        stamp = _stamp_s(message.header.stamp) - STALE_DELAY_S
        message.header.stamp.sec, message.header.stamp.nanosec = int(stamp), int(round((stamp % 1.0) * 1e9)) % 10**9
        return message
    return _judge("sensor_stale", ctx, drive(ctx, delayed, STALE_WINDOW_S), ("not_monotonic", "stale"))


STOP_WINDOW_S = 0.5


def run_stopped(ctx: FaultContext) -> FaultResult:
    return _judge("sensor_stopped", ctx, drive(ctx, lambda _k, _m: None, STOP_WINDOW_S), (), stopped=True)


_REACTION = ("the sample is rejected (LoadStateCheck) before the MPC and the feedback see it: no tick, no setpoint "
             "from it (setpoints' load_state_stamp); counted and named in ControllerStatus (state_rejections, "
             "state_rejection_reason); 3 in a row: status hold, no setpoints, so the vehicles' failsafe takes over")
_RECOVERY = "the next good sample gives setpoints again (within 0.1 s), the status leaves hold"
_TEST = "test/test_faults_sensor.py::test_sensor_faults_are_rejected_and_reported"

CASES: tuple[FaultCase, ...] = (
    FaultCase(name="sensor_nan", category="sensor",
              fault="0.2 s of load/state samples (20 at 100 Hz) with NaN in the position",
              detection="rejected as non_finite on arrival; in controller/status within 0.15 s", reaction=_REACTION,
              recovery=_RECOVERY, test=_TEST, run=run_nan, where="hil"),
    FaultCase(name="sensor_step_10m", category="sensor",
              fault="0.2 s of load/state samples (20 at 100 Hz) 10 m lower than the load",
              detection="rejected as position_step (step > ‖v‖dt + a_max dt²/2 + 0.05 m) on arrival; in "
                        "controller/status within 0.15 s", reaction=_REACTION, recovery=_RECOVERY, test=_TEST,
              run=run_step, where="hil"),
    FaultCase(name="sensor_attitude_flip", category="sensor",
              fault="0.2 s of load/state samples (20 at 100 Hz) with the attitude turned by pi about the load's x axis",
              detection="rejected as attitude_step (turn > ‖ω‖dt + α_max dt²/2 + 0.05 rad); in "
                        "controller/status within 0.15 s", reaction=_REACTION, recovery=_RECOVERY, test=_TEST,
              run=run_flip, where="hil"),
    FaultCase(name="sensor_stale", category="sensor",
              fault="the load/state stream delayed by 0.2 s for 0.5 s (stamps 0.2 s old)",
              detection="rejected as not_monotonic while the stamps are older than the last accepted one, then as "
                        "stale (age > 0.1 s); in controller/status within 0.15 s", reaction=_REACTION,
              recovery=_RECOVERY, test=_TEST, run=run_stale, where="hil"),
    FaultCase(name="sensor_stopped", category="sensor", fault="the load/state stream stops for 0.5 s",
              detection="state_timeout_s (0.1 s) without a sample: status hold (no fresh load/state) within 0.25 s",
              reaction="no setpoints while no sample arrives (the vehicles' failsafe takes over); status hold",
              recovery=_RECOVERY, test=_TEST, run=run_stopped, where="hil"),
)
