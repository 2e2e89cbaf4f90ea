"""End-to-end HIL: ``scripts/mavts hil`` flies, records, measures and always cleans up.

* bad input exits 2 before anything starts;
* the launch file names the same executables as the orchestrator's table;
* with stand-ins for plant, controller and swarmlink (test/support/hil_standin.py,
  the real decision, operator and recorder): a full take-off / flight / landing
  with metrics, recording, CAN log and plots; a killed node stops the whole
  graph with no process left; Ctrl-C does the same;
* the real graph (plant, swarmlink_hil, controller, decision): a short flight
  that reaches the goal with every constraint held (skipped until the
  controller is installed); the same over ``socketcan:vcan0`` where vcan exists.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import pytest
from mavts_bringup.hil_graph import (VIRTUAL, VIRTUAL_CHANNEL, CanChoice, GraphSettings, executables, graph_nodes,
                                     parse_can)
from mavts_bringup.realtime import CONTROL_PATH_EXECUTABLES, choose_scheduling
from support.imports import imported_names, is_ros_import
from support.processes import group_alive, installed_executable, wait_for
from support.project import REPO, TEST_DIR, UNKNOWN_NAMES, assert_refused_before_writing

STANDIN = TEST_DIR / "support" / "hil_standin.py"
LAUNCH_FILE = REPO / "mavts_bringup" / "launch" / "hil.launch.py"
STANDIN_EXECUTABLES = (("mavts_plant", "plant"), ("mavts_controller", "controller"),
                       ("mavts_swarmlink", "swarmlink_hil"))
STANDIN_RUN_TIMEOUT_S = 90.0
# Start and goal tilt (cos 0.2 = 0.980, cos 0.15 = 0.989) lie inside the band [0.95, 1] *tightened by
# the controller's attitude tube* (about [0.96, 0.99] for prototype_3quad), not on its edge.
REAL_RUN_TIMEOUT_S = 150.0
HOP_SCENARIO = """\
name: {name}
duration_s: {duration}
initial: {{position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [0.2, 0.0, 0.0]}}
goal: {{position_m: [{gx}, 0.0, {gz}], rotation_vector_rad: [0.15, 0.0, 0.0]}}
obstacles:
  - {{center_m: [0.3, 1.2, -0.8], radius_m: 0.3}}
constraints: {{load_tilt_cos: [0.95, 1.0], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}}
disturbance: {{vehicle_rad_s2: 0.2, load_m_s2: 0.2, load_rad_s2: 0.2}}
randomize: {{position_m: [0.0, 0.0, 0.0], yaw_rad: 0.0}}
tolerances: {{position_m: 0.15, attitude_rad: 0.1, settle_window_s: {settle}}}
"""


def hop_scenario(tmp_path: Path, name: str = "hop", gx: float = 0.5, gz: float = -0.8, duration: float = 20.0,
                 settle: float = 1.0) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(HOP_SCENARIO.format(name=name, gx=gx, gz=gz, duration=duration, settle=settle))
    return path


def standin_prefix(tmp_path: Path) -> Path:
    """An ament-like prefix whose lib/<pkg>/<exe> run the stand-ins instead of the real nodes."""
    prefix = tmp_path / "standin_prefix"
    for package, executable in STANDIN_EXECUTABLES:
        path = prefix / "lib" / package / executable
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(f"#!/bin/sh\nexec '{sys.executable}' '{STANDIN}' {executable} \"$@\"\n")
        path.chmod(0o755)
    return prefix


def with_prefix(env: dict[str, str], prefix: Path) -> dict[str, str]:
    env = dict(env)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), env.get("AMENT_PREFIX_PATH", "")])
    return env


def hil_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "mavts_bringup.hil_cli", *args]


def run_hil(args: list[str], env: dict[str, str], timeout_s: float) -> subprocess.CompletedProcess:
    """Run the HIL command; on a timeout Ctrl-C it (so it stops its graph) instead of killing it."""
    process = subprocess.Popen(hil_command(*args), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
        raise AssertionError(f"the HIL run took more than {timeout_s} s:\n{stderr[-4000:]}") from None
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def groups_alive(processes_file: Path) -> list[str]:
    """The nodes of a run's ``processes.json`` whose process group still has a member."""
    return [name for name, row in json.loads(processes_file.read_text()).items() if group_alive(row["pgid"])]


def assert_no_process_left(processes_file: Path) -> None:
    assert json.loads(processes_file.read_text()), "no processes recorded"
    left = groups_alive(processes_file)
    assert not left, f"process groups still alive after the run: {left}"


# ----------------------------------------------------------------------------- no ROS needed
@pytest.mark.parametrize("args, message", [
    *UNKNOWN_NAMES,
    (["--can", "udp_multicast"], "--can"),
    (["--can", "socketcan:"], "channel"),
    (["--seed", "-1"], "--seed"),
    (["--duration", "0"], "--duration"),
    (["--namespace", "mavts"], "--namespace"),
    (["--step-timeout", "0.5"], "--step-timeout"),
    (["--realtime-priority", "0"], "--realtime-priority"),
    (["--realtime-priority", "100"], "--realtime-priority"),
    (["--realtime-priority", "fast"], "--realtime-priority"),
    (["--config", "paper_6quad", "--scenario", "short"],
     "scenario short: its tilt band [0.8, 0.85] (constraints.load_tilt_cos, or controller_tilt_cos) excludes the "
     "level load on the ground"),
])
def test_bad_input_exits_2_before_starting(tmp_path: Path, args: list[str], message: str) -> None:
    assert_refused_before_writing("mavts_bringup.hil_cli", *args, out=tmp_path / "run", message=message)


def test_can_choice_parsing() -> None:
    assert parse_can("virtual") == CanChoice(VIRTUAL, VIRTUAL_CHANNEL)
    assert parse_can("socketcan:vcan0") == CanChoice("socketcan", "vcan0")
    virtual = [e for _, e in executables(parse_can("virtual"))]
    socketcan = [e for _, e in executables(parse_can("socketcan:can0"))]
    assert "swarmlink_hil" in virtual and "swarmlink" not in virtual
    assert {"swarmlink", "vehicle_bridge"} <= set(socketcan) and "swarmlink_hil" not in socketcan
    roles = [n.role for n in graph_nodes(GraphSettings())]
    assert roles[0] == "recorder" and roles[-1] == "operator"


def fake_action(kind: str) -> type:
    """A stand-in launch action (or substitution) that records its kind and arguments."""
    class Action:
        def __init__(self, *args, **kwargs):
            self.kind, self.args, self.kwargs = kind, args, kwargs
    return Action


def fake_launch_modules() -> dict[str, types.ModuleType]:
    """Minimal stand-ins of launch / launch_ros (not installable here) that record what the file builds."""
    recorder = fake_action
    launch = types.ModuleType("launch")
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType("launch.actions")
    for name in ("DeclareLaunchArgument", "OpaqueFunction", "Shutdown"):
        setattr(actions, name, recorder(name))
    substitutions = types.ModuleType("launch.substitutions")

    class LaunchConfiguration:
        def __init__(self, name: str) -> None:
            self.name = name

        def perform(self, context: dict) -> str:
            return context[self.name]
    substitutions.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType("launch_ros")
    launch_ros_actions = types.ModuleType("launch_ros.actions")
    launch_ros_actions.Node = recorder("Node")
    return {"launch": launch, "launch.actions": actions, "launch.substitutions": substitutions,
            "launch_ros": launch_ros, "launch_ros.actions": launch_ros_actions}


def launch_description(monkeypatch: pytest.MonkeyPatch, modules: dict[str, types.ModuleType]) -> tuple[dict, Any]:
    """The launch file run against ``modules``: (its arguments' defaults, its one OpaqueFunction)."""
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    namespace: dict = {"__name__": "hil_launch"}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec"), namespace)
    description = namespace["generate_launch_description"]()
    arguments = {a.kwargs["name"] if "name" in a.kwargs else a.args[0]: a.kwargs["default_value"]
                 for a in description if a.kind == "DeclareLaunchArgument"}
    opaque = [a for a in description if a.kind == "OpaqueFunction"]
    assert len(opaque) == 1
    return arguments, opaque[0]


@pytest.mark.parametrize("can", ["virtual", "socketcan:vcan0"])
def test_launch_file_builds_the_same_graph(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, can: str) -> None:
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec")  # py_compile without writing __pycache__
    arguments, opaque = launch_description(monkeypatch, fake_launch_modules())
    context = {**arguments, "can": can, "out": str(tmp_path / "launch_out")}
    nodes = opaque.kwargs["function"](context)
    launched = tuple((n.kwargs["package"], n.kwargs["executable"]) for n in nodes)
    assert launched == executables(parse_can(can))
    assert all(n.kwargs["namespace"] == "/mavts" for n in nodes)
    assert all(n.kwargs["on_exit"].kind == "Shutdown" for n in nodes), "any exit must end the launch"
    assert all(n.kwargs["prefix"] is None for n in nodes), "default: no real-time prefix (chrt needs CAP_SYS_NICE)"
    realtime = opaque.kwargs["function"]({**context, "realtime_priority": "30"})
    assert {n.kwargs["executable"]: n.kwargs["prefix"] for n in realtime if n.kwargs["prefix"]} == {
        e: "chrt -f 30" for _, e in executables(parse_can(can)) if e in CONTROL_PATH_EXECUTABLES}
    auto = choose_scheduling(None).priority  # as scripts/mavts hil: 20 where permitted, else none
    prefixes = {n.kwargs["prefix"] for n in opaque.kwargs["function"]({**context, "realtime_priority": "auto"})}
    assert prefixes == ({None, f"chrt -f {auto}"} if auto else {None})
    with pytest.raises(ValueError, match="--realtime-priority"):
        opaque.kwargs["function"]({**context, "realtime_priority": "fast"})
    # No ROS or launch import sneaks into the orchestrator.
    hil_cli = REPO / "mavts_bringup" / "mavts_bringup" / "hil_cli.py"
    assert [name for name in imported_names(hil_cli, "mavts_bringup.hil_cli") if is_ros_import(name)] == []


NODE_PARAMETER_TABLES = {  # executable -> modules whose PARAMETERS the process declares
    "recorder": ("mavts_bringup.nodes.recorder_node",), "operator": ("mavts_bringup.nodes.operator_node",),
    "plant": ("mavts_plant.nodes.plant_node",), "controller": ("mavts_controller.nodes.controller_node",),
    "decision": ("mavts_controller.nodes.decision_node",), "swarmlink": ("mavts_swarmlink.nodes.swarmlink_node",),
    "vehicle_bridge": ("mavts_swarmlink.nodes.vehicle_bridge_node",),
    "swarmlink_hil": ("mavts_swarmlink.nodes.swarmlink_node", "mavts_swarmlink.nodes.vehicle_bridge_node"),
}


@pytest.mark.parametrize("can", ["virtual", "socketcan:vcan0"])
def test_every_parameter_the_graph_passes_is_declared_by_its_node(rclpy: types.ModuleType, tmp_path: Path,
                                                                  can: str) -> None:
    """rclpy ignores an undeclared ``-p``: a renamed parameter would silently lose the scenario's limits."""
    import importlib  # the node modules import rclpy

    from mavts_bringup.hil_graph import build_settings
    settings, _, _ = build_settings("prototype_3quad", str(hop_scenario(tmp_path)), can, 0, tmp_path)
    for spec in graph_nodes(settings):
        specs = [p for module in NODE_PARAMETER_TABLES[spec.executable]
                 for p in importlib.import_module(module).PARAMETERS]
        declared = {p.name: p for p in specs}
        assert set(spec.parameters) <= set(declared), (spec.executable, set(spec.parameters) - set(declared))
        for name, value in spec.parameters.items():
            declared[name].check(value)  # in range, as the node will check it


@pytest.mark.parametrize("config", ["prototype_3quad", "paper_6quad"])
def test_the_vehicle_side_gets_the_airframes_joints(tmp_path: Path, config: str) -> None:
    """The simulated vehicles' failsafe descent uses each joint's place on the load: the airframe's, not a default."""
    from mavts_bringup.hil_graph import build_settings
    from mavts_controller.airframe import load_airframe
    joints = [float(v) for v in load_airframe(config).vehicle_positions_m.ravel().tolist()]
    for can in ("virtual", "socketcan:vcan0"):
        settings, _, _ = build_settings(config, str(hop_scenario(tmp_path)), can, 0, tmp_path)
        vehicle_side = [n for n in graph_nodes(settings) if n.executable in ("swarmlink_hil", "vehicle_bridge")]
        assert len(vehicle_side) == 1 and vehicle_side[0].parameters["vehicle_positions_m"] == joints


# ----------------------------------------------------------------------------- stand-in graph
@pytest.mark.slow
def test_standin_flight_writes_every_result(ros_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = with_prefix(ros_env, standin_prefix(tmp_path))
    result = run_hil(["--scenario", str(hop_scenario(tmp_path)), "--takeoff-height", "0.5", "--seed", "4",
                      "--out", str(out)], env, STANDIN_RUN_TIMEOUT_S)
    assert result.returncode == 0, result.stderr + result.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert (metrics["seed"], metrics["can"], metrics["scenario"]) == (4, "virtual", "hop")
    assert metrics["domain_id"] == int(ros_env["ROS_DOMAIN_ID"])
    assert metrics["outcome"] == "completed" and metrics["goal_reached"] and metrics["landed"]
    assert metrics["final_position_error_m"] <= 0.15 and metrics["constraints_fulfilled"]
    assert set(metrics["constraints"]) == {"load_tilt", "joint_range", "thrust", "angular_rate"}
    phases = metrics["phases_s"]
    assert phases["takeoff"] < phases["flight"] < phases["landing"] < phases["idle"]
    assert metrics["link"]["vehicles"] == 3 and metrics["link"]["vehicles_online_min"] == 3
    assert metrics["latency_ms"]["samples"] > 50 and metrics["latency_ms"]["median"] > 0.0
    assert metrics["setpoints"]["rate_hz"] > 20.0
    assert set(metrics["processes"]) == {"recorder", "plant", "swarmlink_hil", "controller", "decision", "operator"}
    scheduling = metrics["scheduling"]  # auto: real-time control path where permitted, else said why
    assert (scheduling["policy"], scheduling["priority"] > 0) in (("SCHED_FIFO", True), ("SCHED_OTHER", False))
    assert scheduling["policy"] == "SCHED_FIFO" or scheduling["reason"]
    failed = {name: p["exit_code"] for name, p in metrics["processes"].items() if p["exit_code"] != 0}
    assert not failed, (failed, {name: (out / "logs" / f"{name}.log").read_text()[-2000:] for name in failed})
    for figure in ("hil_path.png", "hil_position.png", "hil_tilt.png", "hil_joint.png", "hil_thrust.png",
                   "hil_solve_time.png", "hil_link.png"):
        assert (out / figure).stat().st_size > 1000
    assert (out / "can.log").stat().st_size > 0
    assert {p.name for p in (out / "logs").iterdir()} >= {f"{n}.log" for n in metrics["processes"]}
    assert_no_process_left(out / "processes.json")
    # Post-processing a run directory (as after `ros2 launch`) gives the same figures.
    again = out / "again"
    again.mkdir()
    shutil.copytree(out / "recording", again / "recording")
    (again / "can.log").write_bytes((out / "can.log").read_bytes())
    subprocess.run([sys.executable, "-m", "mavts_bringup.hil_postprocess", str(again), "--scenario",
                    str(tmp_path / "hop.yaml"), "--seed", "4"], env=env, check=True, capture_output=True, timeout=60)
    post = json.loads((again / "metrics.json").read_text())
    for key in ("final_position_error_m", "final_attitude_error_rad", "constraints", "latency_ms", "setpoints", "link"):
        assert post[key] == metrics[key], key


@pytest.mark.slow
def test_operator_step_timeout_lands_and_fails_the_run(ros_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = with_prefix(ros_env, standin_prefix(tmp_path))
    # 5 m at the stand-in's 1 m/s cannot be flown and held within 2 s.
    result = run_hil(["--scenario", str(hop_scenario(tmp_path, gx=5.0)), "--takeoff-height", "0.5",
                      "--duration", "2", "--no-plots", "--out", str(out)], env, STANDIN_RUN_TIMEOUT_S)
    assert result.returncode == 1, result.stderr
    assert "operator failed (exit 1)" in result.stderr
    assert "goal not reached within flight_timeout_s = 2.0 s" in result.stderr  # the reason, not just a tail
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["outcome"] == "operator_failed" and metrics["operator_exit_code"] == 1
    assert not metrics["goal_reached"] and metrics["landed"], "a failed flight still lands"
    assert_no_process_left(out / "processes.json")


def start_and_wait_for_graph(env: dict[str, str], tmp_path: Path, out: Path, *extra: str) -> subprocess.Popen:
    # A goal far away keeps the operator busy while the test interferes.
    process = subprocess.Popen(hil_command("--scenario", str(hop_scenario(tmp_path, gx=5.0, duration=60.0)),
                                           "--takeoff-height", "0.5", "--out", str(out), "--no-plots", *extra),
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / "processes.json").is_file() and "operator" in (out / "processes.json").read_text(),
                 STANDIN_RUN_TIMEOUT_S, "the whole graph to start")
        wait_for(lambda: "step: wait_graph -> takeoff" in (out / "logs" / "operator.log").read_text(),
                 STANDIN_RUN_TIMEOUT_S, "the take-off")
    except BaseException:
        process.send_signal(signal.SIGINT)  # the orchestrator stops its graph
        process.communicate(timeout=60)
        raise
    return process


@pytest.mark.slow
def test_a_crashed_node_stops_the_whole_graph(ros_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "run"
    # --quiet silences the progress, not the reason a run failed
    process = start_and_wait_for_graph(with_prefix(ros_env, standin_prefix(tmp_path)), tmp_path, out, "--quiet")
    table = json.loads((out / "processes.json").read_text())
    os.kill(table["plant"]["pid"], signal.SIGKILL)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 3, stderr
    assert "node 'plant' died" in stderr and "plant.log" in stderr
    assert "graph up" not in stderr, "--quiet prints no progress"
    assert not (out / "metrics.json").exists(), "a crashed run writes no metrics that could pass for a result"
    assert_no_process_left(out / "processes.json")
    from mavts_bringup.bag import read_info
    from mcap.reader import make_reader
    info = read_info(out / "recording")  # the recorder still closes its bag: metadata.yaml written
    with open(info.files[0], "rb") as stream:
        assert make_reader(stream).get_summary() is not None, "the recorder must still finish its file"


@pytest.mark.slow
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGKILL], ids=["ctrl_c", "orchestrator_killed"])
def test_stopping_the_orchestrator_stops_the_whole_graph(ros_env: dict[str, str], tmp_path: Path,
                                                         stop_signal: int) -> None:
    out = tmp_path / "run"
    process = start_and_wait_for_graph(with_prefix(ros_env, standin_prefix(tmp_path)), tmp_path, out)
    process.send_signal(stop_signal)
    _, stderr = process.communicate(timeout=60)
    if stop_signal == signal.SIGINT:
        assert process.returncode == 130, stderr
        assert_no_process_left(out / "processes.json")
    else:
        # Killed outright it cannot clean up: its children get SIGTERM from the kernel (PR_SET_PDEATHSIG).
        assert process.returncode == -signal.SIGKILL
        wait_for(lambda: not groups_alive(out / "processes.json"), 30.0, "the orphaned nodes to stop")


# ----------------------------------------------------------------------------- the real graph
def real_flight(ros_env: dict[str, str], tmp_path: Path, can: str) -> tuple[dict, Path]:
    for package, executable in (("mavts_plant", "plant"), ("mavts_controller", "controller"),
                                ("mavts_controller", "decision")) + \
            ((("mavts_swarmlink", "swarmlink_hil"),) if can == "virtual" else
             (("mavts_swarmlink", "swarmlink"), ("mavts_swarmlink", "vehicle_bridge"))):
        installed_executable(ros_env, package, executable)  # a missing one fails, saying how to install it
    out = tmp_path / "run"
    result = run_hil(["--scenario", str(hop_scenario(tmp_path, gx=0.5, gz=-1.2, duration=20.0)),
                      "--takeoff-height", "1.0", "--step-timeout", "25", "--can", can, "--seed", "1",
                      "--out", str(out)], ros_env,
                     REAL_RUN_TIMEOUT_S)
    assert (out / "metrics.json").is_file(), result.stderr[-4000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert result.returncode == 0, result.stderr[-4000:] + json.dumps(metrics, indent=1)[:3000]
    return metrics, out


def check_real_flight(metrics: dict, out: Path) -> None:
    assert metrics["goal_reached"] and metrics["landed"]
    assert metrics["final_position_error_m"] <= metrics["goal_tolerances"]["position_m"]
    assert metrics["final_attitude_error_rad"] <= metrics["goal_tolerances"]["attitude_rad"]
    for name, entry in metrics["constraints"].items():
        assert not entry["violated"], (name, entry)
    assert metrics["min_obstacle_clearance_m"] > 0.0
    link = metrics["link"]
    assert link["vehicles_online_end"] == link["vehicles"] == 3
    if link["vehicles_online_min"] < 3:
        # Offline is right only where the load side heard no frame for the offline timeout: a stall of
        # the whole machine (every process of the graph frozen at once), which this test cannot
        # prevent; a link that drops vehicles while frames flow fails.
        import numpy as np
        from mavts_bringup.hil_graph import CAN_LOG_FILE
        from mavts_bringup.hil_metrics import read_can_log
        from mavts_swarmlink.protocol import OFFLINE_TIMEOUT_S
        silence_s = float(np.diff(read_can_log(out / CAN_LOG_FILE).t_s).max())
        assert silence_s >= 0.9 * OFFLINE_TIMEOUT_S, (link, f"longest silence on the bus {silence_s:.3f} s")
    assert metrics["latency_ms"]["samples"] > 100
    assert metrics["mpc"]["solves"] > 10
    # The recording holds the flight itself, not only what the metrics used.
    from mavts_bringup.hil_metrics import read_recording
    series = read_recording(out / "recording", metrics["namespace"])
    assert series.state_t_s.size > 100 and series.setpoint_t_s.size > 100 and series.nominal_t_s.size > 10
    assert_no_process_left(out / "processes.json")


@pytest.mark.slow
def test_real_graph_flies_to_the_goal_and_lands(ros_env: dict[str, str], tmp_path: Path) -> None:
    metrics, out = real_flight(ros_env, tmp_path, "virtual")
    check_real_flight(metrics, out)


@pytest.mark.slow
def test_real_graph_flies_over_vcan0(ros_env: dict[str, str], vcan0: str, tmp_path: Path) -> None:
    metrics, out = real_flight(ros_env, tmp_path, f"socketcan:{vcan0}")
    assert metrics["can"] == f"socketcan:{vcan0}"
    check_real_flight(metrics, out)
