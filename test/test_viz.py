"""The live 3D view and its MCAP files: scene builder, Foxglove channels, ``sim --viz/--mcap``, ``hil --viz``.

* the scene builder rotates {E} (z down) into the viewer's z-up frame, points the thrust up and grows
  obstacles by the position tube; the rate gate decimates 100 Hz to exactly 25 Hz;
* the test's protobuf reader agrees with the SDK's encoder (so the decoded poses below mean something);
* a port in use is refused naming the port and the flag;
* ``sim --viz --mcap``: a Foxglove client receives the scene and a plot channel, the load pose in every
  scene message is the simulator's sample at that time, a wrong-protocol client is refused and the run
  goes on; the MCAP holds every scene channel with the expected message count; so does
  :func:`write_trial_mcap` for a finished run;
* ``hil --viz`` (slow): the same client on the real graph; every scene's load pose is a recorded
  ``load/state`` sample; a client that subscribes and never reads does not stop the run.
"""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mavts_plant.study import viz_plots
from mavts_plant.study.scene import VIEW_FROM_WORLD, Snapshot, build_scene, geometry_from_airframe
from mavts_plant.study.viz_sink import PLOT_TOPIC_PREFIX, SCENE_TOPIC, RateGate, scene_update
from support.foxglove_client import collect, connect_when_up, decode_scene
from support.project import REPO, source_env

SIM_SCENE_STRIDE = 4  # 100 Hz control ticks, 25 Hz scene
SIM_PLOT_STRIDE = 2   # 50 Hz plots
TILT_TOPIC = PLOT_TOPIC_PREFIX + "tilt"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mcap_counts(path: Path) -> tuple[dict[str, int], dict[str, str]]:
    """Messages per topic and schema name per topic of an MCAP file."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0) for i, c in summary.channels.items()}
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values() if c.schema_id}
    return counts, schemas


def load_origin_m(scene: dict) -> np.ndarray:
    """p0 [m; {E}] from the load's frame triad (its first point) in the viewer frame."""
    return VIEW_FROM_WORLD.T @ np.array(scene["load"]["line_points"][0][0])


# ----------------------------------------------------------------------------- the builder
def test_rate_gate_passes_every_fourth_100_hz_tick_at_25_hz() -> None:
    gate = RateGate(25.0)
    passed = [k for k in range(401) if gate.ready(k * 0.01)]
    assert passed == list(range(0, 401, 4))
    late = RateGate(25.0)
    assert [late.ready(t) for t in (0.0, 0.01, 0.5, 0.52, 0.54)] == [True, False, True, False, True]


def test_scene_is_z_up_with_thrust_up_and_obstacles_grown_by_the_tube(prototype_airframe) -> None:
    geometry = geometry_from_airframe(prototype_airframe, [[1.0, 0.0, -2.0]], [0.5])
    n = geometry.n
    level = np.eye(3)
    snapshot = Snapshot(t_s=1.25, position_m=np.array([1.0, 2.0, -3.0]), rotation=level,
                        vehicle_rotation=np.array([level] * n), thrust_N=np.full(n, 12.0),
                        vehicle_rotation_cmd=np.array([level] * n), thrust_cmd_N=np.full(n, 12.0),
                        nominal_positions_m=np.array([[1.0, 2.0, -3.0], [1.1, 2.0, -3.1]]), tube_position_m=0.2,
                        goal_position_m=np.array([2.0, 0.0, -3.0]), goal_rotation=level)
    entities = {e.id: e for e in build_scene(geometry, snapshot)}
    assert entities["load"].shapes[1].points_m[0] == pytest.approx((1.0, -2.0, 3.0))  # 3 m up in the view
    arrow = next(s for s in entities["vehicle_1"].shapes if s.kind == "arrow")
    w, x, y, z = arrow.orientation_wxyz
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    assert R[:, 0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)  # -T R e3 with z down is up in the view
    obstacle, grown = entities["obstacles"].shapes[0], entities["obstacles_grown"].shapes[0]
    assert obstacle.position_m == pytest.approx((1.0, 0.0, 2.0))
    assert obstacle.size_m[0] == pytest.approx(1.0) and grown.size_m[0] == pytest.approx(2 * 0.7)
    tube_spheres = [s for s in entities["nominal"].shapes if s.kind == "sphere"]
    assert len(tube_spheres) == 2 and tube_spheres[0].size_m[0] == pytest.approx(0.4)
    plots = viz_plots.state_plots(geometry, snapshot)
    assert plots["tilt"]["tilt_cos"] == 1.0 and plots["joints"]["angle_deg"] == [0.0] * n
    assert plots["position_error"]["error_goal_m"] == pytest.approx(math.hypot(1.0, 2.0))


def test_the_layout_file_is_generated_and_names_fields_the_channels_have(prototype_airframe) -> None:
    from mavts_plant.study.viz_layout import LAYOUT_FILE, PLOTS, build_layout
    assert json.loads(LAYOUT_FILE.read_text()) == json.loads(build_layout()), \
        "docs/foxglove_layout.json is stale: python -m mavts_plant.study.viz_layout"
    geometry = geometry_from_airframe(prototype_airframe)
    n = geometry.n
    snapshot = Snapshot(t_s=0.0, position_m=np.zeros(3), rotation=np.eye(3), vehicle_rotation=np.array([np.eye(3)] * n),
                        thrust_N=np.ones(n), thrust_cmd_N=np.ones(n), goal_position_m=np.zeros(3))
    values = {**viz_plots.state_plots(geometry, snapshot), "solver": viz_plots.solver(0.0, 0.002, True, "none", 1, 0),
              "link": viz_plots.link(0.0, [True] * n, [False] * n, [0] * n, 0.01, False, 0)}
    assert set(values) == set(viz_plots.PLOT_NAMES)
    for channel, _, series in PLOTS:
        for path, _ in series:
            name, _, index = path.partition("[")
            assert name in values[channel], (channel, path)
            if index:
                assert isinstance(values[channel][name], list), (channel, path)


def test_the_test_decoder_reads_what_the_sdk_encodes(prototype_airframe) -> None:
    import foxglove.messages
    geometry = geometry_from_airframe(prototype_airframe, [[1.0, 0.0, -2.0]], [0.5])
    snapshot = Snapshot(t_s=12.5, position_m=np.array([0.3, -0.2, -1.0]), rotation=np.eye(3))
    entities = build_scene(geometry, snapshot)
    decoded = decode_scene(scene_update(foxglove.messages, entities, 12_500_000_000).encode())
    load = next(e for e in entities if e.id == "load")
    assert decoded["load"]["t_s"] == pytest.approx(12.5)
    assert decoded["load"]["cube_positions"][0] == pytest.approx(load.shapes[0].position_m)
    assert load_origin_m(decoded) == pytest.approx(snapshot.position_m)
    assert decoded["obstacles"]["sphere_sizes"][0] == pytest.approx((1.0, 1.0, 1.0))


@pytest.mark.parametrize("module, args", [
    ("mavts_plant.study.sim_cli", ["--scenario", "hover", "--controller", "baseline"]),
    ("mavts_bringup.hil_cli", ["--quiet", "--no-plots"])])
def test_a_port_in_use_is_refused_naming_the_port_and_the_flag(module: str, args: list[str], tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run([sys.executable, "-m", module, *args, "--out", str(tmp_path / "run"), "--viz",
                                 "--viz-port", str(port)], capture_output=True, text=True, cwd=REPO, env=source_env(),
                                timeout=120)
    assert result.returncode == 2, result.stderr
    assert f"--viz-port {port}" in result.stderr and "in use" in result.stderr, result.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_viz_without_the_sdk_names_the_package(tmp_path: Path) -> None:
    shadow = tmp_path / "shadow" / "foxglove"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('No module named foxglove (shadowed by the test)')\n")
    env = source_env()
    env["PYTHONPATH"] = f"{shadow.parent}:{env['PYTHONPATH']}"
    result = subprocess.run([sys.executable, "-m", "mavts_plant.study.sim_cli", "--scenario", "hover", "--controller",
                             "baseline", "--out", str(tmp_path / "run"), "--viz"], capture_output=True, text=True,
                            cwd=REPO, env=env, timeout=120)
    assert result.returncode == 2 and "foxglove-sdk" in result.stderr, result.stderr


# ----------------------------------------------------------------------------- the offline simulator
def refused_wrong_protocol(port: int) -> bool:
    """A client offering another subprotocol is refused; a raw HTTP request without upgrade gets no stream."""
    from websockets.exceptions import InvalidHandshake
    try:
        connect_when_up(f"ws://127.0.0.1:{port}", 60, subprotocol="foxglove.websocket.v1").close()
        return False
    except InvalidHandshake:
        pass
    with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
        raw.sendall(b"GARBAGE / NOT-HTTP\r\n\r\n\x00\x01\x02")
        raw.settimeout(5)
        try:
            raw.recv(4096)
        except (TimeoutError, ConnectionResetError):
            pass
    return True


@pytest.mark.slow
def test_sim_viz_streams_the_simulated_flight_and_mcap_holds_it(tmp_path: Path) -> None:
    port, out, mcap = free_port(), tmp_path / "run", tmp_path / "run.mcap"
    process = subprocess.Popen([sys.executable, "-m", "mavts_plant.study.sim_cli", "--config", "prototype_3quad",
                                "--scenario", "hover", "--seed", "2", "--out", str(out), "--quiet", "--viz",
                                "--viz-port", str(port), "--viz-speed", "2", "--mcap", str(mcap)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=source_env())
    try:
        assert refused_wrong_protocol(port)
        received = collect(f"ws://127.0.0.1:{port}", [SCENE_TOPIC, TILT_TOPIC], connect_timeout_s=60, max_s=120)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        process.kill() if process.poll() is None else None
    assert process.returncode == 0, stderr
    assert received.channels[SCENE_TOPIC]["schemaName"] == "foxglove.SceneUpdate"
    series = np.load(out / "timeseries.npz")
    scenes = [decode_scene(payload) for _, payload in received.messages[SCENE_TOPIC]]
    assert len(scenes) > 20
    ticks = []
    for scene in scenes:
        k = int(round(scene["load"]["t_s"] / 0.01))
        ticks.append(k)
        assert load_origin_m(scene) == pytest.approx(series["position_m"][k], abs=1e-9)
    assert all(k % SIM_SCENE_STRIDE == 0 for k in ticks) and ticks == sorted(set(ticks))
    for _, payload in received.messages[TILT_TOPIC]:
        tilt = json.loads(payload)
        k = int(round(tilt["t_s"] / 0.01))
        assert k % SIM_PLOT_STRIDE == 0 and tilt["tilt_cos"] == pytest.approx(series["rotation"][k][2, 2], abs=1e-12)
    counts, schemas = mcap_counts(mcap)
    n_samples = series["t_s"].size
    assert counts[SCENE_TOPIC] == len(range(0, n_samples, SIM_SCENE_STRIDE)) and schemas[SCENE_TOPIC] == "foxglove.SceneUpdate"
    for name in ("position_error", "tilt", "joints", "thrust", "solver"):
        assert counts[PLOT_TOPIC_PREFIX + name] == len(range(0, n_samples, SIM_PLOT_STRIDE)), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["viz"]["scene_messages"] == counts[SCENE_TOPIC]


@pytest.mark.slow
def test_write_trial_mcap_replays_a_finished_run(prototype_airframe, tmp_path: Path) -> None:
    from mavts_plant.scenario import load_scenario
    from mavts_plant.study.simulator import SimulationSettings, simulate
    from mavts_plant.study.viz_sim import write_trial_mcap
    from mavts_plant.study.viz_sim import keep_failed_trial
    result = simulate(prototype_airframe, load_scenario("hover"), SimulationSettings(controller="baseline", seed=1))
    assert keep_failed_trial(result, {"constraints_fulfilled": True}, tmp_path / "kept", prototype_airframe) is None
    kept = keep_failed_trial(result, {"constraints_fulfilled": False}, tmp_path / "kept", prototype_airframe)
    assert kept is not None and Path(kept).name == "trial_tau0.041_seed1.mcap" and Path(kept).is_file()
    path = tmp_path / "trial.mcap"
    sent = write_trial_mcap(result, path, prototype_airframe)
    counts, _ = mcap_counts(path)
    assert sent == counts[SCENE_TOPIC] == len(range(0, result.series.t_s.size, SIM_SCENE_STRIDE))
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[SCENE_TOPIC]):
            scene = decode_scene(message.data)
            k = int(round(scene["load"]["t_s"] / 0.01))
            assert load_origin_m(scene) == pytest.approx(result.series.position_m[k], abs=1e-9)


# ----------------------------------------------------------------------------- the HIL graph
LOWERED = ("import os; from mavts_bringup.nodes.viz_node import lower_priority; lower_priority(); "
           "print(os.sched_getscheduler(0), os.nice(0))")


def test_the_viz_node_leaves_the_real_time_set_and_runs_last(ros_env: dict[str, str]) -> None:
    """Started from a SCHED_FIFO parent (where permitted), the node drops to SCHED_OTHER at niceness 19."""
    from mavts_bringup.realtime import choose_scheduling, enter_realtime
    from mavts_bringup.nodes.viz_node import NICENESS
    priority = 1 if choose_scheduling(None).priority > 0 else 0  # 0: the default scheduler, niceness only
    out = subprocess.run([sys.executable, "-c", LOWERED], capture_output=True, text=True, timeout=60, env=ros_env,
                         preexec_fn=lambda: enter_realtime(priority), check=True)
    assert out.stdout.split() == [str(os.SCHED_OTHER), str(NICENESS)], out.stderr


HOP = """\
name: viz_hop
duration_s: 15.0
initial: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [0.2, 0.0, 0.0]}
goal: {position_m: [0.5, 0.0, -1.2], rotation_vector_rad: [0.15, 0.0, 0.0]}
obstacles:
  - {center_m: [0.3, 1.2, -0.8], radius_m: 0.3}
constraints: {load_tilt_cos: [0.95, 1.0], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 0.2, load_m_s2: 0.2, load_rad_s2: 0.2}
randomize: {position_m: [0.0, 0.0, 0.0], yaw_rad: 0.0}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 1.0}
"""


def run_report(out: Path, code: int | None, wall_s: float, stderr: str, lines: int = 15) -> str:
    """Why a HIL run went wrong: its exit code and time, its stderr, and the last lines of every node's log."""
    parts = [f"hil exit {code} after {wall_s:.0f} s; stderr:\n{stderr[-3000:]}"]
    for log in sorted((out / "logs").glob("*.log")):
        tail = log.read_text(errors="replace").splitlines()[-lines:]
        parts.append(f"--- {log.name} (last {len(tail)} lines)\n" + "\n".join(tail))
    return "\n".join(parts)


def recorded_load_states(out: Path, namespace: str) -> dict[int, np.ndarray]:
    """header stamp [ns] -> p0 [m; {E}] of every recorded load/state (rosbags reads the recording)."""
    from rosbags.highlevel import AnyReader
    recording = sorted(out.glob("recording*"))[0]
    states = {}
    with AnyReader([recording]) as reader:
        connections = [c for c in reader.connections if c.topic == f"{namespace}/load/state"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            p = msg.pose.position
            states[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = np.array([p.x, p.y, p.z])
    return states


@pytest.mark.slow
def test_hil_viz_serves_the_real_graph(ros_env: dict[str, str], tmp_path: Path) -> None:
    scenario, out, port = tmp_path / "hop.yaml", tmp_path / "run", free_port()
    scenario.write_text(HOP)
    process = subprocess.Popen([sys.executable, "-m", "mavts_bringup.hil_cli", "--scenario", str(scenario),
                                "--takeoff-height", "1.0", "--step-timeout", "25", "--seed", "1", "--out", str(out),
                                "--no-plots", "--quiet", "--viz", "--viz-port", str(port)],
                               env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started_s = time.monotonic()
    subscribed, run_over = threading.Event(), threading.Event()
    stall_errors: list[BaseException] = []

    def stall() -> None:  # subscribes to every channel, then never reads until the run is over
        try:
            with connect_when_up(f"ws://127.0.0.1:{port}", 150, keepalive=False) as ws:
                for _ in range(3):  # serverInfo, then advertise
                    message = json.loads(ws.recv(timeout=30))
                    if message.get("op") == "advertise":
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": i + 1, "channelId": c["id"]} for i, c in enumerate(message["channels"])]}))
                        subscribed.set()
                        break
                run_over.wait(300)
        except Exception as error:  # noqa: BLE001 - reported by the test below
            stall_errors.append(error)
    staller = threading.Thread(target=stall, daemon=True)
    try:
        staller.start()
        assert refused_wrong_protocol(port)
        received = collect(f"ws://127.0.0.1:{port}", [SCENE_TOPIC, TILT_TOPIC], connect_timeout_s=150, max_s=200)
        _, stderr = process.communicate(timeout=200)
    except BaseException:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        stderr = process.communicate(timeout=60)[1]
        print(run_report(out, process.returncode, time.monotonic() - started_s, stderr))  # pytest shows it on failure
        raise
    finally:
        run_over.set()
        staller.join(timeout=30)
    # 0 or 1: the graph ran to its end with no node crashed (3) and wrote its metrics; whether the flight
    # met its targets is test_hil's subject (and under a loaded machine may not), the viewer's is below.
    assert process.returncode in (0, 1), run_report(out, process.returncode, time.monotonic() - started_s, stderr)
    assert subscribed.is_set(), f"the non-reading client could not subscribe: {stall_errors}"
    metrics = json.loads((out / "metrics.json").read_text())
    states = recorded_load_states(out, metrics["namespace"])
    scenes = [decode_scene(payload) for _, payload in received.messages[SCENE_TOPIC]]
    assert len(scenes) > 50, run_report(out, process.returncode, time.monotonic() - started_s, stderr)
    stamps = [s["load"]["stamp_ns"] for s in scenes]
    assert stamps == sorted(set(stamps))  # newest samples only: nothing queued twice
    # The recorder (best effort, like the viz node) may lose samples under load: a scene whose sample it
    # lost is not compared; every other scene's load pose is the recorded sample with the same stamp.
    exact = [stamp for stamp in stamps if stamp in states]
    for scene, stamp in zip(scenes, stamps):
        if stamp in states:
            assert load_origin_m(scene) == pytest.approx(states[stamp], abs=1e-6)
    assert len(exact) >= 0.5 * len(scenes), f"{len(exact)} of {len(scenes)} scene poses are recorded samples"
    span_s = 1e-9 * (stamps[-1] - stamps[0])
    assert len(scenes) <= span_s * 25.0 + 2  # decimated to at most 25 Hz
    assert received.messages[TILT_TOPIC]
