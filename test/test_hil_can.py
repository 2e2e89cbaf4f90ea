"""``--can`` of the HIL graph: which interfaces it takes, and the ``mavts_tcp`` hub as part of the graph.

* parsing: any python-can ``<interface>:<channel>``, ``mavts_tcp[:PORT|:HOST:PORT]`` on the loopback only,
  ``udp_multicast`` refused with its reason;
* the graph table on ``mavts_tcp``: the hub first (no ROS arguments), swarmlink and vehicle_bridge as two
  processes on the hub's address;
* the orchestrator starts the real hub before the nodes, waits until it listens, stops it after the nodes
  and leaves no process behind;
* the launch file starts the hub as a process and the nodes once it listens;
* the real graph flies over ``mavts_tcp``.
"""
from __future__ import annotations

import os
import sys
import types
from pathlib import Path

import can
import pytest
from mavts_bringup.hil_cli import RECORDED_BEFORE_FLIGHT, Graph, run_graph
from mavts_bringup.hil_graph import (HUB_READY_LINE, TCP, CanChoice, GraphSettings, NodeSpec, executables,
                                     graph_nodes, parse_can)
from mavts_bringup.node_processes import child_environment
from mavts_swarmlink.tcp_hub import free_port
from mavts_swarmlink.tcp_wire import DEFAULT_PORT
from support.processes import group_alive


@pytest.mark.parametrize("value, choice", [
    ("mavts_tcp", CanChoice(TCP, f"127.0.0.1:{DEFAULT_PORT}")),
    ("mavts_tcp:4000", CanChoice(TCP, "127.0.0.1:4000")),
    ("mavts_tcp:localhost:4001", CanChoice(TCP, "127.0.0.1:4001")),
    ("mavts_tcp:[::1]:4002", CanChoice(TCP, "[::1]:4002")),
    ("pcan:PCAN_USBBUS1", CanChoice("pcan", "PCAN_USBBUS1")),
    ("socketcan:vcan0", CanChoice("socketcan", "vcan0")),
])
def test_can_takes_any_python_can_interface(value: str, choice: CanChoice) -> None:
    assert parse_can(value) == choice
    assert choice.label == value or choice.interface == TCP


@pytest.mark.parametrize("value, message", [
    ("udp_multicast:239.0.0.1", "udp_multicast.*multicast off the loopback.*use mavts_tcp"),
    ("mavts_tcp:10.0.0.2:4000", "channel host: '10.0.0.2' is not a loopback address"),
    ("mavts_tcp:0", "port 0 must be in"),
    ("no_such_bus:x", "'no_such_bus' is not a python-can interface \\(valid: [^)]*\\]\\)$"),
    ("pcan", "must be 'virtual', 'mavts_tcp\\[:PORT\\]' or '<interface>:<channel>'"),
])
def test_can_refuses_what_it_cannot_use_naming_the_value(value: str, message: str) -> None:
    with pytest.raises(ValueError, match=f"^--can '{value.replace('[', '.')}': .*{message}"):
        parse_can(value)


def test_on_mavts_tcp_the_hub_comes_first_and_the_ends_of_the_bus_are_two_processes() -> None:
    specs = graph_nodes(GraphSettings(can=parse_can("mavts_tcp:4100")))
    assert [s.role for s in specs][:2] == ["bus", "recorder"] and specs[-1].role == "operator"
    hub = specs[0]
    assert (hub.package, hub.executable) == ("mavts_swarmlink", "can_hub")
    assert hub.command_arguments("/mavts") == ["--host", "127.0.0.1", "--port", "4100"], "not a ROS node"
    ends = {s.executable: s.parameters for s in specs if s.executable in ("swarmlink", "vehicle_bridge")}
    assert set(ends) == {"swarmlink", "vehicle_bridge"}
    assert all(p["can_interface"] == TCP and p["can_channel"] == "127.0.0.1:4100" for p in ends.values())
    assert "swarmlink_hil" not in [e for _, e in executables(parse_can("mavts_tcp"))]
    assert all(s.role != "bus" for s in graph_nodes(GraphSettings(can=parse_can("socketcan:vcan0"))))


class _Progress:
    def show(self, _text: str) -> None:
        pass

    def say(self, _text: str) -> None:
        pass


class _Interrupt:
    signal = None


STANDINS = {  # executable: body after opening the bus (it fails there without a hub listening)
    "recorder": "print('recorder ready', flush=True)\n"
                "for topic in TOPICS: print(f'recording /mavts/{topic} ', flush=True)\ntime.sleep(60)\n",
    "bus_user": "print('on the bus', flush=True)\ntime.sleep(60)\n",
    "pilot": "print('on the bus', flush=True)\ntime.sleep(0.5)\n",
}


@pytest.mark.slow
def test_the_orchestrator_starts_the_hub_before_the_nodes_and_stops_it_after_them(tmp_path: Path) -> None:
    """The real hub; stand-ins for the recorder, a node and the operator, each a process on the hub's bus."""
    port = free_port()
    hub = graph_nodes(GraphSettings(can=parse_can(f"mavts_tcp:{port}")))[0]
    bin_dir = tmp_path / "prefix" / "lib" / "standin"
    bin_dir.mkdir(parents=True)
    for name, body in STANDINS.items():
        (bin_dir / name).write_text(f"#!{sys.executable}\nimport time, can\nTOPICS = {RECORDED_BEFORE_FLIGHT!r}\n"
                                    f"bus = can.Bus(interface='mavts_tcp', channel='127.0.0.1:{port}')\n{body}")
        (bin_dir / name).chmod(0o755)
    env = child_environment(1)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(tmp_path / "prefix"), env.get("AMENT_PREFIX_PATH", "")])
    specs = (hub, NodeSpec("recorder", "standin", "recorder", role="recorder"),
             NodeSpec("bus_user", "standin", "bus_user"), NodeSpec("operator", "standin", "pilot", role="operator"))
    logs = tmp_path / "logs"
    logs.mkdir()
    graph = Graph(env=env, logs_dir=logs, namespace="/mavts")
    stopped: list[list[str]] = []
    real_stop = graph.stop
    graph.stop = lambda children: (stopped.append([c.spec.role for c in children]), real_stop(children))[1]
    try:
        outcome = run_graph(graph, specs, 60.0, _Progress(), _Interrupt(), tmp_path / "processes.json")
    finally:
        graph.stop_all()
    assert outcome.code == 0, outcome.reason
    assert [c.spec.role for c in graph.children] == ["bus", "recorder", "node", "operator"], "start order"
    assert all("on the bus" in (logs / f"{n}.log").read_text() for n in ("bus_user", "operator"))
    assert stopped == [["node", "operator"], ["bus"], ["recorder"]], stopped
    assert all(not group_alive(c.popen.pid) for c in graph.children), "no process outlives the run"
    hub_log = (logs / "can_hub.log").read_text()
    assert HUB_READY_LINE in hub_log and "can hub stopped" in hub_log
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface=TCP, channel=f"127.0.0.1:{port}")


def test_the_launch_file_starts_the_hub_then_the_nodes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from test_hil import fake_action, fake_launch_modules, launch_description

    modules = fake_launch_modules()
    for name in ("ExecuteProcess", "RegisterEventHandler"):
        setattr(modules["launch.actions"], name, fake_action(name))
    modules["launch.event_handlers"] = types.ModuleType("launch.event_handlers")
    modules["launch.event_handlers"].OnProcessIO = fake_action("OnProcessIO")
    modules["launch_ros.substitutions"] = types.ModuleType("launch_ros.substitutions")
    modules["launch_ros.substitutions"].ExecutableInPackage = fake_action("ExecutableInPackage")
    arguments, opaque = launch_description(monkeypatch, modules)
    actions = opaque.kwargs["function"]({**arguments, "can": "mavts_tcp:4200", "out": str(tmp_path / "out")})
    assert [a.kind for a in actions] == ["ExecuteProcess", "RegisterEventHandler"]
    hub, handler = actions
    assert hub.kwargs["cmd"][0].args == ("can_hub", "mavts_swarmlink")
    assert hub.kwargs["cmd"][1:] == ["--host", "127.0.0.1", "--port", "4200"]
    assert hub.kwargs["on_exit"].kind == "Shutdown"
    io = handler.args[0]
    assert io.kwargs["target_action"] is hub
    on_stdout = io.kwargs["on_stdout"]
    assert on_stdout(types.SimpleNamespace(text=b"starting\n")) is None
    nodes = on_stdout(types.SimpleNamespace(text=f"{HUB_READY_LINE} on 127.0.0.1:4200\n".encode()))
    assert tuple((n.kwargs["package"], n.kwargs["executable"]) for n in nodes) == \
        executables(parse_can("mavts_tcp:4200"))[1:]
    assert on_stdout(types.SimpleNamespace(text=f"{HUB_READY_LINE}\n".encode())) is None, "the nodes start once"


@pytest.mark.slow
def test_real_graph_flies_over_mavts_tcp(ros_env: dict[str, str], tmp_path: Path) -> None:
    """``scripts/mavts hil --can mavts_tcp:PORT``: the real graph, swarmlink and vehicle_bridge on the hub."""
    from test_hil import check_real_flight, real_flight

    port = free_port()
    metrics, out = real_flight(ros_env, tmp_path, f"mavts_tcp:{port}")
    assert metrics["can"] == f"mavts_tcp:127.0.0.1:{port}"
    assert {"can_hub", "swarmlink", "vehicle_bridge"} <= set(metrics["processes"])
    assert metrics["processes"]["can_hub"]["exit_code"] == 0, "the hub stopped on SIGINT, after the nodes"
    check_real_flight(metrics, out)  # no process left, the hub's included
    assert "dropped 0," in (out / "logs" / "can_hub.log").read_text()
