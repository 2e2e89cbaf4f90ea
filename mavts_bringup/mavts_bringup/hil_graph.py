"""The HIL node graph as data: which executables run, with which parameters.

One table serves both ways of starting the graph: :mod:`mavts_bringup.hil_cli`
(separate processes, no ``launch`` needed) and ``mavts_bringup/launch/hil.launch.py``
(launch_ros ``Node`` actions on a real ROS install). ROS-free on purpose: the
orchestrator must not import rclpy, and the launch file must not need our cores.

With the python-can ``virtual`` interface the bus exists inside one process
only, so the load side (``swarmlink``) and the vehicles' side (``vehicle_bridge``)
run composed in one executable, ``swarmlink_hil``; on any other interface
(SocketCAN ``vcan0`` or ``can0``, ``mavts_tcp``, ...) they run as two processes,
as on the real system. ``mavts_tcp`` (a CAN bus over TCP on the loopback,
:mod:`mavts_swarmlink.tcp_bus`) needs its hub: the graph then starts
``mavts_swarmlink/can_hub`` first (role ``bus``) and stops it after the nodes.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_NAMESPACE = "/mavts"
DEFAULT_TAKEOFF_HEIGHT_M = 2.0
RECORDING_DIR, CAN_LOG_FILE = "recording", "can.log"  # the bag directory, the candump log
DEFAULT_CONFIG = "prototype_3quad"
DEFAULT_SCENARIO = "hil_demo"
VIRTUAL = "virtual"
SOCKETCAN_PREFIX = "socketcan:"
TCP = "mavts_tcp"
IN_PROCESS_INTERFACES = frozenset({VIRTUAL, "mavts_faulty"})
"""python-can interfaces whose buses meet inside one process only: the two ends of the bus are composed."""
HUB_READY_LINE = "can hub listening"
# python-can's virtual bus only needs a channel name shared inside the process.
VIRTUAL_CHANNEL = "mavts_hil"
_CHANNEL_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,14}$")  # Linux IFNAMSIZ is 16 incl. NUL
_NAMESPACE_PATTERN = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)+$")

@dataclass(frozen=True)
class CanChoice:
    """The CAN interface of a run: a python-can interface name and its channel (``vcan0``, ``127.0.0.1:29536``)."""

    interface: str
    channel: str

    @property
    def label(self) -> str:
        return VIRTUAL if self.interface == VIRTUAL else f"{self.interface}:{self.channel}"


def parse_can(value: str) -> CanChoice:
    """``--can``: ``virtual``, ``socketcan:<channel>``, ``mavts_tcp[:PORT|:HOST:PORT]`` or any python-can
    ``<interface>:<channel>``; ValueError naming the value otherwise (``udp_multicast`` is refused)."""
    from mavts_swarmlink.bus import FORBIDDEN_INTERFACES, BusConfig
    from mavts_swarmlink.tcp_wire import DEFAULT_HOST, DEFAULT_PORT, parse_address

    if value == VIRTUAL:
        return CanChoice(VIRTUAL, VIRTUAL_CHANNEL)
    if value.startswith(SOCKETCAN_PREFIX):
        channel = value[len(SOCKETCAN_PREFIX):]
        if _CHANNEL_PATTERN.match(channel):
            return CanChoice("socketcan", channel)
        raise ValueError(f"--can {value!r}: channel {channel!r} is not an interface name (e.g. vcan0, can0)")
    interface, _, channel = value.partition(":")
    try:
        if interface == TCP:
            host, port = parse_address(channel or str(DEFAULT_PORT), "channel")
            return CanChoice(TCP, f"[{host}]:{port}" if ":" in host else f"{host}:{port}")
        if not channel:
            raise ValueError(f"must be 'virtual', '{TCP}[:PORT]' or '<interface>:<channel>' "
                             f"(e.g. socketcan:vcan0, {TCP}:{DEFAULT_PORT} = {DEFAULT_HOST}:{DEFAULT_PORT})")
        BusConfig(interface=interface, channel=channel)  # names a python-can interface; udp_multicast refused
    except ValueError as error:
        hint = f" (for processes on this machine use {TCP})" if interface in FORBIDDEN_INTERFACES else ""
        raise ValueError(f"--can {value!r}: {error}{hint}") from None
    return CanChoice(interface, channel)


def check_namespace(namespace: str) -> str:
    """An absolute ROS namespace such as ``/mavts``; ValueError otherwise."""
    if not _NAMESPACE_PATTERN.match(namespace):
        raise ValueError(f"--namespace {namespace!r} must be absolute, e.g. /mavts (letters, digits, _)")
    return namespace


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph: ``ros2 run <package> <executable>`` with ROS parameters.

    ``role`` tells the orchestrator how to treat the process: ``node`` (must
    keep running; its exit is a crash), ``recorder`` (stopped last so it sees
    everything), ``operator`` (the scripted pilot: its exit ends the run),
    ``bus`` (the ``mavts_tcp`` hub: started first, stopped after the nodes).
    """

    name: str
    package: str
    executable: str
    parameters: dict[str, Any] = field(default_factory=dict)
    role: str = "node"
    arguments: tuple[str, ...] = ()
    """Command-line arguments of a process that is no ROS node (role ``bus``: the CAN hub)."""

    def command_arguments(self, namespace: str) -> list[str]:
        """What follows the executable: ``arguments`` for the hub, :meth:`ros_arguments` for a node."""
        return list(self.arguments) if self.role == "bus" else self.ros_arguments(namespace)

    def ros_arguments(self, namespace: str) -> list[str]:
        """``--ros-args`` of the process: namespace and ``-p name:=value`` per parameter."""
        args = ["--ros-args", "-r", f"__ns:={namespace}"]
        for name, value in self.parameters.items():
            args += ["-p", f"{name}:={format_parameter(value)}"]
        return args


def format_parameter(value: Any) -> str:
    """A parameter value as the ``-p name:=value`` YAML text rclpy parses."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_parameter(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return str(value)


@dataclass(frozen=True)
class GraphSettings:
    """Everything that varies between HIL runs (validated by the caller, hil_cli)."""

    config: str = DEFAULT_CONFIG
    scenario: str = DEFAULT_SCENARIO
    can: CanChoice = CanChoice(VIRTUAL, VIRTUAL_CHANNEL)
    seed: int = 0
    recording_path: str = RECORDING_DIR
    can_log_path: str = "can.log"
    goal_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal_rotation_vector_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vehicle_count: int = 3          # build_settings takes it and T_m from the airframe
    max_thrust_N: float = 32.99     # T_m = 3 m_i g of the paper's vehicle (Table 2)
    vehicle_positions_m: tuple[float, ...] = ()  # joints w_i [m; {F_l}], x y z per vehicle; () = bridge default
    tilt_cos_band: tuple[float, float] = (0.8, 0.85)  # the band the controller and the decision are built for
    joint_cos_min: float = 0.7
    angular_rate_max_rad_s: float = 1.0
    obstacles_flat_m: tuple[float, ...] = ()
    takeoff_height_m: float = DEFAULT_TAKEOFF_HEIGHT_M
    flight_timeout_s: float = 30.0
    graph_timeout_s: float = 300.0  # the controller's first start compiles its NMPC (cached afterwards)
    step_timeout_s: float = 60.0    # take-off and landing limits of the operator
    raw_frames: bool = False        # swarmlink/can_frames on (every frame: heavy, for debugging)
    settle_s: float = 2.0
    position_tolerance_m: float = 0.15
    attitude_tolerance_rad: float = 0.1
    viz_port: int | None = None     # the viz node's WebSocket port (None: no viz node)
    viz_host: str = "127.0.0.1"


def graph_nodes(settings: GraphSettings) -> tuple[NodeSpec, ...]:
    """The processes of a HIL run, in start order (the CAN hub if any, the recorder, ..., operator last)."""
    s = settings
    bus_params = {"can_interface": s.can.interface, "can_channel": s.can.channel, "can_log_path": s.can_log_path,
                  "vehicle_ids": list(range(1, s.vehicle_count + 1)), "max_thrust_n": float(s.max_thrust_N)}
    load_side = {**bus_params, "publish_raw_frames": s.raw_frames}  # raw frames: the swarmlink node only
    # The simulated flight controllers fly their failsafe descent on the vertical velocity at their own joint.
    vehicle_side = {**bus_params, **({"vehicle_positions_m": [float(v) for v in s.vehicle_positions_m]}
                                     if s.vehicle_positions_m else {})}
    if s.can.interface in IN_PROCESS_INTERFACES:
        link: tuple[NodeSpec, ...] = (NodeSpec("swarmlink_hil", "mavts_swarmlink", "swarmlink_hil",
                                               {**load_side, **vehicle_side}),)
    else:
        link = (NodeSpec("swarmlink", "mavts_swarmlink", "swarmlink", load_side),
                NodeSpec("vehicle_bridge", "mavts_swarmlink", "vehicle_bridge", vehicle_side))
    obstacles = list(s.obstacles_flat_m) or [0.0]  # decision's "none" (ROS cannot declare an empty array)
    return (
        *hub_nodes(s.can),
        NodeSpec("recorder", "mavts_bringup", "recorder", {"output_path": s.recording_path}, role="recorder"),
        NodeSpec("plant", "mavts_plant", "plant", {"airframe": s.config, "scenario": s.scenario, "seed": s.seed}),
        *link,
        NodeSpec("controller", "mavts_controller", "controller", {
            "airframe": s.config, "tilt_cos_min": s.tilt_cos_band[0], "tilt_cos_max": s.tilt_cos_band[1],
            "obstacles": [float(v) for v in obstacles], "joint_cos_min": s.joint_cos_min,
            "angular_rate_max_rad_s": s.angular_rate_max_rad_s}),
        NodeSpec("decision", "mavts_controller", "decision", {
            "tilt_cos_min": s.tilt_cos_band[0], "tilt_cos_max": s.tilt_cos_band[1],
            "obstacles": [float(v) for v in obstacles], "takeoff_height_m": s.takeoff_height_m,
            "position_tolerance_m": s.position_tolerance_m, "attitude_tolerance_rad": s.attitude_tolerance_rad}),
        NodeSpec("operator", "mavts_bringup", "operator", {
            "goal_position_m": [float(v) for v in s.goal_position_m],
            "goal_rotation_vector_rad": [float(v) for v in s.goal_rotation_vector_rad],
            "flight_timeout_s": s.flight_timeout_s, "settle_s": s.settle_s, "graph_timeout_s": s.graph_timeout_s,
            "takeoff_timeout_s": s.step_timeout_s, "landing_timeout_s": s.step_timeout_s,
            "position_tolerance_m": s.position_tolerance_m, "attitude_tolerance_rad": s.attitude_tolerance_rad},
            role="operator"),
    ) + viz_nodes(s, obstacles)


def viz_nodes(s: GraphSettings, obstacles: list[float]) -> tuple[NodeSpec, ...]:
    """The viz node when the run is viewed (``--viz``): started before the operator, off the control path."""
    if s.viz_port is None:
        return ()
    return (NodeSpec("viz", "mavts_bringup", "viz", {
        "airframe": s.config, "tilt_cos_min": s.tilt_cos_band[0], "tilt_cos_max": s.tilt_cos_band[1],
        "obstacles": [float(v) for v in obstacles], "joint_cos_min": s.joint_cos_min, "host": s.viz_host,
        "port": int(s.viz_port)}),)


def hub_nodes(can: CanChoice) -> tuple[NodeSpec, ...]:
    """The ``mavts_tcp`` hub of ``can`` (the process the bus is), or nothing for every other interface."""
    if can.interface != TCP:
        return ()
    host, _, port = can.channel.rpartition(":")
    return (NodeSpec("can_hub", "mavts_swarmlink", "can_hub", role="bus",
                     arguments=("--host", host.strip("[]"), "--port", port)),)


def executables(can: CanChoice) -> tuple[tuple[str, str], ...]:
    """(package, executable) of every process for ``can``: what the launch file must name too."""
    return tuple((n.package, n.executable) for n in graph_nodes(GraphSettings(can=can)))


def build_settings(config: str, scenario: str, can: str, seed: int, out_dir: str | Path,
                   takeoff_height_m: float = DEFAULT_TAKEOFF_HEIGHT_M,
                   duration_s: float | None = None,
                   step_timeout_s: float = GraphSettings.step_timeout_s,
                   raw_frames: bool = False) -> tuple[GraphSettings, Any, Any]:
    """(settings, airframe, realised scenario) of a run; ValueError naming the bad input.

    The goal, tilt band and obstacles handed to the decision and operator
    nodes come from the scenario realised for ``seed`` (the plant realises
    the same one), so every node agrees on them.
    """
    from mavts_controller.airframe import load_airframe
    from mavts_plant.scenario import load_scenario

    choice = parse_can(can)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"--seed {seed!r} must be an integer >= 0")
    if not 0.0 < takeoff_height_m <= 100.0:
        raise ValueError(f"--takeoff-height {takeoff_height_m} must be in (0, 100] m")
    airframe = load_airframe(config)
    sc = load_scenario(scenario)
    realised = sc.realise(seed)
    duration = sc.duration_s if duration_s is None else float(duration_s)
    if not 0.0 < duration < 1e5:
        raise ValueError(f"--duration {duration} must be in (0, 1e5) s")
    if not 1.0 <= step_timeout_s <= 3600.0:
        raise ValueError(f"--step-timeout {step_timeout_s} must be in [1, 3600] s")
    band_lo, band_hi = sc.constraints.controlled_tilt_cos
    if not band_lo <= 1.0 <= band_hi:
        # The run takes off from the ground, where the load rests level (e3'R0e3 = 1): the controller
        # refuses every reference outside its band, the level take-off reference included.
        raise ValueError(f"scenario {sc.name}: its tilt band [{band_lo}, {band_hi}] (constraints.load_tilt_cos, "
                         f"or controller_tilt_cos) excludes the level load on the ground (tilt cos 1.0), and a "
                         f"HIL run takes off from the ground; use a band that contains 1.0 (hil_demo: "
                         f"[0.95, 1.0]) or fly the scenario offline (scripts/mavts sim)")
    out = Path(out_dir)
    obstacles = tuple(float(x) for c, r in zip(realised.obstacle_centres_m, realised.obstacle_radii_m)
                      for x in (*c, r))
    settings = GraphSettings(
        config=config, scenario=str(Path(scenario).resolve()) if Path(scenario).is_file() else scenario,
        can=choice, seed=seed, recording_path=str(out / RECORDING_DIR), can_log_path=str(out / CAN_LOG_FILE),
        goal_position_m=tuple(realised.goal_position_m.tolist()),
        goal_rotation_vector_rad=tuple(sc.goal_rotation_vector_rad.tolist()),
        vehicle_count=int(airframe.vehicle_positions_m.shape[0]), max_thrust_N=float(airframe.vehicle.max_thrust_N),
        vehicle_positions_m=tuple(float(v) for v in airframe.vehicle_positions_m.ravel().tolist()),
        tilt_cos_band=sc.constraints.controlled_tilt_cos, joint_cos_min=sc.constraints.joint_cos_min,
        angular_rate_max_rad_s=sc.constraints.angular_rate_max_rad_s, obstacles_flat_m=obstacles,
        takeoff_height_m=takeoff_height_m, flight_timeout_s=duration, step_timeout_s=step_timeout_s,
        raw_frames=raw_frames,
        settle_s=sc.settle_window_s, position_tolerance_m=sc.position_tolerance_m,
        attitude_tolerance_rad=sc.attitude_tolerance_rad)
    return settings, airframe, realised
