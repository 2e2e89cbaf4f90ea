"""The HIL node graph for a real ROS 2 install: ``ros2 launch mavts_plant hil.launch.py``.

The same processes and parameters as ``scripts/mavts hil`` (both come from
:func:`mavts_bringup.hil_graph.graph_nodes`), as launch_ros ``Node`` actions:
recorder, plant, swarmlink (composed ``swarmlink_hil`` on the virtual bus,
``swarmlink`` + ``vehicle_bridge`` on any other interface), controller, decision
and the scripted operator. On ``can:=mavts_tcp[:PORT]`` the CAN hub
(``mavts_swarmlink/can_hub``, no ROS node: an ``ExecuteProcess``) starts first
and the nodes once it says it listens. Any node that exits ends the launch (the operator's exit
after landing is the normal end). Metrics and plots of the run afterwards:
``python -m mavts_bringup.hil_postprocess OUT --config ... --scenario ... --seed ... --plots``.

Arguments: config, scenario, can (virtual | socketcan:vcan0 | mavts_tcp[:PORT] |
<interface>:<channel>), seed, out,
namespace, takeoff_height, duration (0 = the scenario's), realtime_priority
(SCHED_FIFO priority of plant, controller and swarmlink through a
``chrt -f P`` prefix, as ``scripts/mavts hil``; 0 = default scheduler, the
launch default, since ``chrt`` fails without CAP_SYS_NICE; ``auto`` = 20 where
permitted).
"""
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from mavts_bringup.hil_graph import (DEFAULT_CONFIG, DEFAULT_NAMESPACE, DEFAULT_SCENARIO, DEFAULT_TAKEOFF_HEIGHT_M,
                                     HUB_READY_LINE, build_settings, check_namespace, graph_nodes)
from mavts_bringup.realtime import Scheduling, choose_scheduling, parse_priority

ARGUMENTS = (
    ("config", DEFAULT_CONFIG, "airframe name or YAML path"),
    ("scenario", DEFAULT_SCENARIO, "scenario name or YAML path"),
    ("can", "virtual", "virtual, socketcan:<channel> (e.g. socketcan:vcan0), mavts_tcp[:PORT] (loopback TCP bus "
                       "with its hub) or any python-can <interface>:<channel> (udp_multicast refused)"),
    ("seed", "0", "seed of the scenario draw and the disturbances"),
    ("out", "runs/hil", "output directory (the bag recording/, can.log)"),
    ("namespace", DEFAULT_NAMESPACE, "ROS namespace of every node"),
    ("takeoff_height", str(DEFAULT_TAKEOFF_HEIGHT_M), "take-off climb [m]"),
    ("duration", "0", "limit for reaching and holding the goal [s]; 0 = the scenario's duration_s"),
    ("realtime_priority", "0", "SCHED_FIFO priority of the control path (1-99, needs CAP_SYS_NICE); "
                               "auto = 20 where permitted; 0 or off = default scheduler"),
)


def _nodes(context, *_args, **_kwargs):
    value = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    out = Path(value["out"]).resolve()
    out.mkdir(parents=True, exist_ok=True)
    duration = float(value["duration"])
    settings, _airframe, _realised = build_settings(value["config"], value["scenario"], value["can"],
                                                    int(value["seed"]), out, float(value["takeoff_height"]),
                                                    duration if duration > 0.0 else None)
    namespace = check_namespace(value["namespace"])
    text = value["realtime_priority"]
    priority = parse_priority("off" if text == "0" else text)  # ValueError naming the option and the bound
    # auto: probe, as scripts/mavts hil does; an explicit priority goes to chrt as given
    scheduling = choose_scheduling(None) if priority is None else Scheduling(priority)

    def prefix(executable: str):
        priority = scheduling.for_executable(executable)
        return f"chrt -f {priority}" if priority > 0 else None

    specs = graph_nodes(settings)
    nodes = [Node(package=spec.package, executable=spec.executable, name=None if spec.name == "swarmlink_hil"
                  else spec.name, namespace=namespace, parameters=[spec.parameters], output="screen",
                  prefix=prefix(spec.executable), on_exit=Shutdown(reason=f"{spec.name} exited"))
             for spec in specs if spec.role != "bus"]
    hubs = [spec for spec in specs if spec.role == "bus"]
    if not hubs:
        return nodes
    return _after_the_hub(hubs[0], nodes, prefix(hubs[0].executable))


def _after_the_hub(spec, nodes, prefix):
    """The ``mavts_tcp`` hub as a process, and the nodes started once it prints that it listens."""
    from launch.actions import ExecuteProcess, RegisterEventHandler
    from launch.event_handlers import OnProcessIO
    from launch_ros.substitutions import ExecutableInPackage

    hub = ExecuteProcess(cmd=[ExecutableInPackage(spec.executable, spec.package), *spec.arguments], name=spec.name,
                         output="screen", prefix=prefix, on_exit=Shutdown(reason=f"{spec.name} exited"))
    started = []

    def on_output(event):
        if started or HUB_READY_LINE.encode() not in event.text:
            return None
        started.append(True)  # once: the hub prints more lines as clients come and go
        return nodes

    return [hub, RegisterEventHandler(OnProcessIO(target_action=hub, on_stdout=on_output))]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, default, text in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
