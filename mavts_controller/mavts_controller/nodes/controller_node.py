"""The *Controller* node (paper 5.3.2, Fig. 23): Algorithm 1 on the measured load.

Subscribes ``load/state`` (mavts_msgs/LoadState), ``reference``
(mavts_msgs/LoadReference) and ``vehicles/telemetry``
(mavts_msgs/VehicleTelemetryArray). Each load-state sample (at most
``feedback_rate_hz`` of them) triggers the ancillary feedback (32)-(34), the
allocation and (45)-(46), and ``controller/setpoints``
(mavts_msgs/VehicleSetpointArray) goes out at once, so the latency from a
sensor sample to its setpoints is compute and transport only (a timer would
add up to a period of waiting); at each MPC sample t_k (every 0.1 s by default) it hands the state to
the NMPC in its own process (:mod:`mavts_controller.mpc.worker`), so a slow
solve never delays a tick, and adopts each plan when it comes back. It
publishes ``controller/nominal`` (mavts_msgs/NominalTrajectory, per plan) and
``controller/status`` (mavts_msgs/ControllerStatus, at ``status_rate_hz``).

Modes: IDLE sends motors-off setpoints (level, zero thrust) and forgets the
nominal; any other mode flies the reference (the next flight starts again
from ζ̄ = ζ, Algorithm 1's initialisation, which ``controller/status.nominal_initialised``
and the log report). Before its first reference it sends nothing: it cannot tell a load on
the ground from one in the air, and motors-off setpoints to vehicles bridging a restart in
flight in their failsafe would re-engage them on zero thrust once ``recovery_ticks`` of them
arrived. A flight whose take-off it did not see from IDLE (a restart in flight) gets no
setpoints until its first plan, so the vehicles stay in their failsafe meanwhile. While ``vehicles/telemetry``
reports every vehicle in its failsafe (none tracks the setpoints: a restart, a stalled link), each MPC sample
starts the nominal again from the measured state, and the first sample after they take the setpoints back
does too, so the tube starts where the load is. A reference the NMPC refuses (not
admissible) is reported and the last valid one stays in force. Without a
fresh load state no setpoints are sent, so the vehicles enter their own
failsafe (mavts_swarmlink.vehicle_endpoint). Each load-state sample passes
:class:`mavts_controller.state_check.LoadStateCheck` first (finite, a rotation,
fresh and monotonic stamp, a step the load can make): a rejected one triggers no
tick, reaches neither the MPC nor the feedback and is counted in the status;
``max_consecutive_rejections`` in a row or ``state_timeout_s`` without an
accepted one is the same loss of the state. A dead NMPC worker is restarted (at
most ``mpc.worker.MAX_RESTARTS`` times, the feedback following the last plan
meanwhile); once the restarts are used up the status says hold.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node

from mavts_controller.controller_setup import ControllerSpec, build_tube_mpc
from mavts_controller.decision import FlightMode
from mavts_controller.mpc.worker import MpcRequest, MpcWorker
from mavts_controller.nodes.conversions import (every_vehicle_in_failsafe, load_sample_from_msg, load_state_from_msg,
                                                nominal_to_msg, reference_from_msg, seconds_to_time, setpoints_to_msg,
                                                status_to_msg, telemetry_from_msg)
from mavts_controller.nodes.mission_params import MISSION_PARAMETERS
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, ParameterError, ParamSpec,
                                                declare_parameters, run_nodes)
from mavts_controller.so3 import exp_so3
from mavts_controller.state import LoadReference, LoadState, VehicleCommand
from mavts_controller.state_check import LoadStateCheck
from mavts_msgs.msg import ControllerStatus, NominalTrajectory, VehicleSetpointArray, VehicleTelemetryArray
from mavts_msgs.msg import LoadReference as LoadReferenceMsg
from mavts_msgs.msg import LoadState as LoadStateMsg

PARAMETERS = (
    ParamSpec("airframe", "prototype_3quad", "", "airframe name or YAML path (mavts_controller/airframes)"),
    *MISSION_PARAMETERS,
    ParamSpec("angular_rate_max_rad_s", 1.0, "rad/s", "bound on ||omega0|| (paper 1 rad/s)", 0.01, 10.0),
    ParamSpec("joint_cos_min", 0.7, "1", "joint range L_c: e3'R0'R_i e3 >= L_c (14)", 0.01, 0.99),
    ParamSpec("feedback_rate_hz", 100.0, "Hz",
              "highest rate of feedback ticks: one per load/state sample, samples closer than half a period skipped",
              20.0, 1000.0, runtime=True),
    ParamSpec("status_rate_hz", 10.0, "Hz", "rate of controller/status", 0.5, 100.0, runtime=True),
    ParamSpec("state_timeout_s", 0.1, "s", "a load state older than this is lost: no setpoints (vehicle failsafe)",
              0.01, 5.0, runtime=True),
    ParamSpec("mpc_start_timeout_s", 300.0, "s", "time allowed to build the NMPC (first build compiles it)",
              1.0, 3600.0),
)


def spec_from_parameters(values: dict) -> ControllerSpec:
    flat = [float(v) for v in values["obstacles"]]
    flat = [] if flat == [0.0] else flat
    if len(flat) % 4:
        raise ParameterError(f"parameter 'obstacles' needs groups of 4 numbers [x, y, z, radius], got {len(flat)}")
    try:
        return ControllerSpec(airframe=values["airframe"], tilt_cos_band=(values["tilt_cos_min"], values["tilt_cos_max"]),
                              angular_rate_max_rad_s=values["angular_rate_max_rad_s"],
                              joint_cos_min=values["joint_cos_min"],
                              obstacles=tuple(tuple(flat[i:i + 4]) for i in range(0, len(flat), 4)))
    except ValueError as error:
        raise ParameterError(str(error)) from error


def same_target(a: LoadReference | None, b: LoadReference | None) -> bool:
    """Same goal pose (references cross a process boundary, so compare values, not identity)."""
    if a is None or b is None:
        return a is b
    return bool(np.array_equal(a.position_m, b.position_m) and np.array_equal(a.rotation, b.rotation))


def idle_commands(n: int, load_rotation: np.ndarray) -> list[VehicleCommand]:
    """Motors off: zero thrust, level attitude at the load's heading."""
    yaw = float(np.arctan2(load_rotation[1, 0], load_rotation[0, 0]))
    level = exp_so3(np.array([0.0, 0.0, yaw]))
    return [VehicleCommand(rotation_cmd=level, body_rate_cmd_rad_s=np.zeros(3), thrust_N=0.0)] * n


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__("controller")
        values = declare_parameters(self, PARAMETERS, apply=self._apply_parameters)
        spec = spec_from_parameters(values)
        # The worker first: its interpreter start and NMPC build (seconds) overlap this process's own
        # build, which matters most when the node is respawned with the load in the air.
        self.get_logger().info(f"building the NMPC worker for {spec.airframe} (first build compiles; cached after)")
        self._worker = MpcWorker(spec)
        self._worker.launch()
        try:
            self._controller = build_tube_mpc(spec)
            self._worker.wait_ready(values["mpc_start_timeout_s"])
        except (ValueError, OSError, RuntimeError) as error:
            self._worker.stop()
            raise ParameterError(str(error)) from error
        self._n = self._controller.model.n
        self._state_timeout_s = values["state_timeout_s"]
        self._state_check = LoadStateCheck()
        self._rejection = ""  # reason and detail of the last rejected load/state sample
        self._t0 = time.monotonic()
        self._state: LoadState | None = None
        self._state_stamp = None
        self._state_time_s = -np.inf
        self._vehicle_states: dict = {}
        self._vehicles_in_failsafe = False           # the last telemetry had every vehicle in its failsafe
        self._mode = FlightMode.IDLE                 # reported as IDLE until a reference says otherwise
        self._have_reference = False                 # no setpoints of any kind before the first reference
        self._reference: LoadReference | None = None       # last one the NMPC accepted
        self._pending: LoadReference | None = None         # newest one asked for
        self._needs_reset = True
        self._restarting = False                     # a reset went out: the next plan starts from ζ
        self._initialised = (0.0, 0)                 # (wall time [s], count) of nominals started from ζ
        self._seen_idle = False                      # a reference in IDLE came: flights start on the ground
        self._next_sample_s = 0.0
        self._tick = 0
        self._nominal_to_publish: tuple[float, object] | None = None  # (t_k [s], NominalPlan) adopted, not yet published
        self._solves = self._failures = 0
        self._fallback, self._fallback_reason = "none", ""
        self._diagnostics = None
        self._feedback_time_s = 0.0
        self._feedback_period_s = 1.0 / values["feedback_rate_hz"]
        self._last_feedback_s = -np.inf
        self._setpoints_pub = self.create_publisher(VehicleSetpointArray, "controller/setpoints", CONTROL_QOS)
        self._nominal_pub = self.create_publisher(NominalTrajectory, "controller/nominal", DIAGNOSTIC_QOS)
        self._status_pub = self.create_publisher(ControllerStatus, "controller/status", DIAGNOSTIC_QOS)
        self.create_subscription(LoadStateMsg, "load/state", self._on_state, CONTROL_QOS)
        self.create_subscription(LoadReferenceMsg, "reference", self._on_reference, COMMAND_QOS)
        self.create_subscription(VehicleTelemetryArray, "vehicles/telemetry", self._on_telemetry, CONTROL_QOS)
        self._status_timer = self.create_timer(1.0 / values["status_rate_hz"], self._publish_status)
        tube = self._controller.tube
        self.get_logger().info(
            f"controller ready: n = {self._n}, MPC every {self._controller.sample_s} s, feedback on each "
            f"load/state sample (at most {values['feedback_rate_hz']} Hz), tube: position {tube.position_m:.3f} m, attitude {tube.attitude_error:.4f}")

    def _apply_parameters(self, changes: dict) -> None:
        """Run-time parameter changes (rates and the state timeout; the NMPC and its sets are start-up only)."""
        if "state_timeout_s" in changes:
            self._state_timeout_s = float(changes["state_timeout_s"])
        if "feedback_rate_hz" in changes:
            self._feedback_period_s = 1.0 / float(changes["feedback_rate_hz"])
        if "status_rate_hz" in changes:
            self.destroy_timer(self._status_timer)
            self._status_timer = self.create_timer(1.0 / float(changes["status_rate_hz"]), self._publish_status)

    # ------------------------------------------------------------------ inputs
    def _now_s(self) -> float:
        return time.monotonic() - self._t0

    def _on_state(self, message: LoadStateMsg) -> None:
        now_s = self.get_clock().now().nanoseconds * 1e-9  # the clock the plant stamps its samples with
        verdict = self._state_check.check(*load_sample_from_msg(message), now_s=now_s)
        if not verdict.accepted:
            self._rejection = f"{verdict.reason}: {verdict.detail}"
            self.get_logger().warning(f"load/state rejected: {self._rejection}", throttle_duration_sec=1.0)
            return
        try:
            self._state = load_state_from_msg(message)
        except ValueError as error:
            self.get_logger().warning(f"load/state dropped: {error}", throttle_duration_sec=1.0)
            return
        self._state_stamp = message.header.stamp
        self._state_time_s = self._now_s()
        if self._state_time_s - self._last_feedback_s >= 0.5 * self._feedback_period_s:
            self._last_feedback_s = self._state_time_s
            self._on_feedback()

    def _on_telemetry(self, message: VehicleTelemetryArray) -> None:
        try:
            self._vehicle_states.update(telemetry_from_msg(message))
        except ValueError as error:
            self.get_logger().warning(f"vehicles/telemetry dropped: {error}", throttle_duration_sec=1.0)
            return
        # While every vehicle flies its own failsafe none of the setpoints act, and the load moves away from
        # any nominal: each MPC sample starts the nominal again from the measured state, and so does the
        # first one after the vehicles take the setpoints back, so the tube starts where the load is.
        failsafe = every_vehicle_in_failsafe(message, self._n)
        if failsafe or self._vehicles_in_failsafe:
            self._needs_reset = True
        self._vehicles_in_failsafe = failsafe

    def _on_reference(self, message: LoadReferenceMsg) -> None:
        try:
            reference, mode = reference_from_msg(message)
        except ValueError as error:
            self.get_logger().warning(f"reference dropped, the last valid one stays: {error}")
            return
        self._have_reference = True
        if mode == FlightMode.IDLE:
            self._seen_idle = True
            if self._mode != FlightMode.IDLE:
                self.get_logger().info("IDLE: motors off, nominal forgotten")
            self._mode, self._reference, self._pending, self._needs_reset = mode, None, None, True
            self._controller.reset()
            return
        self._mode = mode
        if not same_target(reference, self._pending):
            self._pending = reference

    # ----------------------------------------------------------------- control
    def _on_feedback(self) -> None:
        self._feedback_tick()
        # After the setpoints: building the NominalTrajectory message takes
        # 1.0 ms median, 2.3 ms max (measured in a HIL run); published before
        # them, it delayed every tenth setpoint tick by that much.
        self._publish_adopted_nominal()

    def _feedback_tick(self) -> None:
        now = self._now_s()
        self._adopt_results()
        if self._state is None or now - self._state_time_s > self._state_timeout_s:
            self._fallback, self._fallback_reason = "hold", "no fresh load/state: no setpoints (vehicle failsafe)"
            return
        if not self._have_reference:
            self._fallback, self._fallback_reason = "hold", "no reference yet: no setpoints (vehicle failsafe)"
            return
        if self._mode == FlightMode.IDLE:
            self._publish(idle_commands(self._n, self._state.rotation))
            return
        if self._pending is not None and now >= self._next_sample_s - 1e-9:
            submitted = self._worker.submit(MpcRequest(self._state, self._pending, now, reset=self._needs_reset))
            if submitted and self._needs_reset:
                self._restarting = True
            if submitted:
                self._needs_reset = False
            self._next_sample_s = (self._next_sample_s if self._next_sample_s > 0 else now) + self._controller.sample_s
            while self._next_sample_s <= now:  # keep the grid: no burst after a stall
                self._next_sample_s += self._controller.sample_s
        if self._controller.plan is None:
            # The first plan is on its way. A flight this process saw start from IDLE is on the
            # ground: keep the vehicles fed with motors-off setpoints rather than silence. A process
            # (re)started with the load airborne sends nothing: the vehicles keep their failsafe.
            if self._seen_idle:
                self._publish(idle_commands(self._n, self._state.rotation))
            else:
                self._fallback, self._fallback_reason = "hold", "started in flight: no setpoints until the first plan"
            return
        started = time.perf_counter()
        try:
            vehicles = [self._vehicle_states[i + 1] for i in range(self._n)] if len(self._vehicle_states) >= self._n else []
            output = self._controller.feedback(self._state, vehicles, now)
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as error:
            self._fallback, self._fallback_reason = "hold", f"feedback failed, last command held: {error}"
            self.get_logger().error(self._fallback_reason, throttle_duration_sec=1.0)
            return
        self._feedback_time_s = time.perf_counter() - started
        self._diagnostics = output.diagnostics
        self._publish(output.commands)

    def _adopt_results(self) -> None:
        while (result := self._worker.poll()) is not None:
            self._solves += 1
            if result.plan is None:
                self._failures += 1
                if same_target(result.reference, self._pending) and not same_target(self._pending, self._reference):
                    self.get_logger().error(f"reference refused by the NMPC, keeping the last valid one: {result.error}")
                    self._pending = self._reference
                else:
                    self.get_logger().error(f"NMPC sample failed: {result.error}", throttle_duration_sec=1.0)
                self._fallback, self._fallback_reason = "shifted_previous", result.error
                continue
            if self._mode == FlightMode.IDLE:
                continue  # a plan solved before IDLE arrived
            self._controller.adopt_plan(result.plan, result.reference)
            if self._restarting:  # the first plan after a reset (an earlier refused one leaves no nominal)
                self._restarting = False
                self._initialised = (time.time(), self._initialised[1] + 1)
                self.get_logger().info(f"nominal started from the measured state (Algorithm 1), t_k = "
                                       f"{result.t_s:.2f} s: p0 = {np.round(result.plan.states[0][:3], 3).tolist()} m",
                                       throttle_duration_sec=1.0)  # every sample while the vehicles fly failsafe
            self._reference = result.reference
            solution = result.plan.solution
            if not solution.success:
                self._failures += 1
            self._fallback = solution.fallback
            self._fallback_reason = "" if solution.fallback == "none" else solution.status
            self._nominal_to_publish = (result.t_s, result.plan)

    def _publish_adopted_nominal(self) -> None:
        if self._nominal_to_publish is None:
            return
        (t_s, plan), self._nominal_to_publish = self._nominal_to_publish, None
        self._nominal_pub.publish(nominal_to_msg(
            seconds_to_time(time.time() - (self._now_s() - t_s)), self._controller.sample_s,
            plan.states, plan.inputs, self._controller.tube))

    def _publish(self, commands: list[VehicleCommand]) -> None:
        self._tick += 1
        self._setpoints_pub.publish(setpoints_to_msg(commands, self._tick, self.get_clock().now().to_msg(),
                                                     self._state_stamp))

    def _publish_status(self) -> None:
        if self._now_s() - self._state_time_s > self._state_timeout_s:
            self._fallback, self._fallback_reason = "hold", "no fresh load/state: no setpoints (vehicle failsafe)"
        in_row = self._state_check.consecutive_rejections
        if in_row >= self._state_check.limits.max_consecutive_rejections:
            self._fallback, self._fallback_reason = "hold", (
                f"load/state rejected {in_row} times in a row ({self._rejection}): no setpoints (vehicle failsafe)")
        if not self._worker.alive:
            if self._worker.restart():
                self._needs_reset = True  # the new worker starts again from the measured state
                self.get_logger().error(f"the NMPC worker process died: restart {self._worker.restarts} of "
                                        f"{self._worker.max_restarts}, the feedback follows the last plan")
            else:
                why = f" ({self._worker.build_error})" if self._worker.build_error else ""
                self._fallback, self._fallback_reason = "hold", f"the NMPC worker process died; restarts used up{why}"
        elif not self._worker.ready and self._fallback != "hold":
            self._fallback, self._fallback_reason = "shifted_previous", (
                f"the NMPC worker died and is being rebuilt (restart {self._worker.restarts} of "
                f"{self._worker.max_restarts}): following the last plan")
        message = status_to_msg(self.get_clock().now().to_msg(), self._mode, self._diagnostics, self._fallback,
                                self._fallback_reason, self._solves, self._failures + self._worker.overruns,
                                self._feedback_time_s, self._state_check, self._rejection.split(":")[0],
                                self._worker.restarts)
        message.nominal_initialised = seconds_to_time(self._initialised[0])
        message.nominal_initialisations = self._initialised[1]
        self._status_pub.publish(message)

    def destroy_node(self) -> None:
        try:
            self._worker.stop()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([ControllerNode], "controller", args)


if __name__ == "__main__":
    sys.exit(main())
