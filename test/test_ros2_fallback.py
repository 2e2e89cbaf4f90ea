"""The fallback ``ros2`` command (tools/ros2_fallback) against real ROS 2 processes.

The CLI runs as ``python -m mavts_ros2_fallback.cli`` with tools/ros2_fallback
on PYTHONPATH, so no install is needed; the installed ``ros2`` console
script is checked too where the set-up put it in the venv. Publishers and
subscribers are separate rclpy processes on a private ROS_DOMAIN_ID with
loopback-only discovery (conftest's ``ros_env``).
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
from support.processes import READY_LINE, STOP_TIMEOUT_S, start_logged, stop_process_group, wait_for, wait_until_ready
from support.project import REPO, activated_env

FALLBACK_DIR = REPO / "tools" / "ros2_fallback"
CLI = [sys.executable, "-m", "mavts_ros2_fallback.cli"]
CLI_TIMEOUT_S = 40.0
TALKER_RATE_HZ = 20.0
# Loose: the machine is shared and the publisher's timer is not real-time.
HZ_LOW, HZ_HIGH = 14.0, 26.0
HZ_REPORTS_WANTED = 2


def publisher_script(node_name: str, imports: str, body: str) -> str:
    """A script for node ``node_name``: ``imports``, then ``body`` (its publishers and timers), then it prints
    the ready line and spins until Ctrl-C."""
    head = textwrap.dedent(imports) + textwrap.dedent(f"""\
        import rclpy
        from rclpy.executors import ExternalShutdownException

        rclpy.init()
        node = rclpy.create_node({node_name!r})
        """)
    tail = textwrap.dedent(f"""\
        print({READY_LINE!r}, flush=True)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
        """)
    return head + textwrap.dedent(body) + tail


TALKER = publisher_script("fallback_test_talker", """\
    from std_msgs.msg import String
    from geometry_msgs.msg import PoseStamped
    """, f"""\
    pub_s = node.create_publisher(String, "fallback_chatter", 10)
    pub_p = node.create_publisher(PoseStamped, "fallback_pose", 10)
    count = [0]

    def tick():
        count[0] += 1
        pub_s.publish(String(data=f"hello fallback {{count[0]}}"))
        m = PoseStamped()
        m.header.frame_id = "world"
        m.header.stamp.sec = 42
        m.pose.position.x, m.pose.position.y, m.pose.position.z = 1.5, -2.25, 0.125
        m.pose.orientation.w = 1.0
        pub_p.publish(m)

    node.create_timer(1.0 / {TALKER_RATE_HZ!r}, tick)
    """)

LOAD_STATE_TALKER = publisher_script("fallback_test_load_state", """\
    from mavts_msgs.msg import LoadState
    """, """\
    pub = node.create_publisher(LoadState, "fallback_load_state", 10)
    msg = LoadState()
    msg.header.frame_id = "world"
    msg.pose.position.z = -1.25
    msg.linear_velocity.x, msg.linear_velocity.y, msg.linear_velocity.z = 0.5, -0.25, 1.0
    msg.angular_velocity.z = 0.125
    node.create_timer(0.05, lambda: pub.publish(msg))
    """)

LISTENER = textwrap.dedent("""\
    import sys
    import time
    import rclpy
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("fallback_test_listener")
    got = []
    node.create_subscription(String, sys.argv[1], lambda m: got.append(m.data), 10)
    print("READY_LINE", flush=True)
    deadline = time.monotonic() + float(sys.argv[2])
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("RECEIVED:" + got[0] if got else "NOTHING", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    """).replace("READY_LINE", READY_LINE)


def with_fallback(env: dict[str, str]) -> dict[str, str]:
    """``env`` with tools/ros2_fallback importable."""
    env = dict(env)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(FALLBACK_DIR), env.get("PYTHONPATH", "")) if p)
    return env


def ros2(env: dict[str, str], *args: str, timeout_s: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], env=env, capture_output=True, text=True, timeout=timeout_s)


def ros2_parallel(env: dict[str, str], *commands: list[str]) -> list[subprocess.CompletedProcess[str]]:
    """Run several CLI calls at once (they mostly wait for discovery); results in order."""
    processes = [subprocess.Popen([*CLI, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for args in commands]
    results = []
    try:
        for args, process in zip(commands, processes):
            out, err = process.communicate(timeout=CLI_TIMEOUT_S)
            results.append(subprocess.CompletedProcess(args, process.returncode, out, err))
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=STOP_TIMEOUT_S)
    return results


def start_script(source: str, args: list[str], env: dict[str, str], tmp_path: Path,
                 name: str) -> tuple[subprocess.Popen, Path]:
    """Start a Python script in a session of its own; return once it printed its ready line."""
    script = tmp_path / f"{name}.py"
    script.write_text(source)
    log = tmp_path / f"{name}.log"
    process = start_logged([sys.executable, str(script), *args], env, log)
    wait_until_ready(process, log)
    return process, log


@pytest.fixture
def env(ros_env: dict[str, str]) -> dict[str, str]:
    return with_fallback(ros_env)


@pytest.fixture
def talker(env: dict[str, str], tmp_path: Path) -> Iterator[dict[str, str]]:
    """A String + PoseStamped publisher at 20 Hz in another process."""
    process, _log = start_script(TALKER, [], env, tmp_path, "talker")
    try:
        yield env
    finally:
        stop_process_group(process)


def first_document(text: str) -> str:
    assert "\n---\n" in text, text
    return text.split("\n---\n", 1)[0] + "\n"


# --------------------------------------------------------------- graph


@pytest.mark.slow
def test_topic_list_info_and_node_list_show_the_publisher(talker: dict[str, str]) -> None:
    listed, info, nodes = ros2_parallel(talker, ["topic", "list", "-t", "--spin-time", "0.5"],
                                        ["topic", "info", "/fallback_chatter"],
                                        ["node", "list", "--spin-time", "0.5"])
    assert listed.returncode == 0, listed.stderr
    lines = listed.stdout.splitlines()
    assert "/fallback_chatter [std_msgs/msg/String]" in lines
    assert "/fallback_pose [geometry_msgs/msg/PoseStamped]" in lines
    assert lines == sorted(lines)

    assert info.returncode == 0, info.stderr
    assert info.stdout.splitlines()[:2] == ["Type: std_msgs/msg/String", "Publisher count: 1"]

    assert nodes.returncode == 0, nodes.stderr
    assert "/fallback_test_talker" in nodes.stdout.splitlines()
    assert "ros2cli" not in nodes.stdout, "the CLI's own node must be hidden"


def test_echo_once_prints_the_message_as_ros2cli_yaml(talker: dict[str, str]) -> None:
    # The second call: relative topic name, explicit type after an option, one field only.
    result, field = ros2_parallel(
        talker, ["topic", "echo", "--once", "/fallback_pose"],
        ["topic", "echo", "fallback_chatter", "--once", "std_msgs/msg/String", "--field", "data"])
    assert result.returncode == 0, result.stderr
    assert result.stdout == textwrap.dedent("""\
        header:
          stamp:
            sec: 42
            nanosec: 0
          frame_id: world
        pose:
          position:
            x: 1.5
            y: -2.25
            z: 0.125
          orientation:
            x: 0.0
            y: 0.0
            z: 0.0
            w: 1.0
        ---
        """)
    assert field.returncode == 0, field.stderr
    assert re.fullmatch(r"hello fallback \d+\n---\n", field.stdout), field.stdout


@pytest.mark.slow
def test_hz_reports_the_publishing_rate_and_ctrl_c_exits_cleanly(talker: dict[str, str], tmp_path: Path) -> None:
    out_path, err_path = tmp_path / "hz.out", tmp_path / "hz.err"
    with open(out_path, "w") as out, open(err_path, "w") as err_file:
        process = subprocess.Popen([*CLI, "topic", "hz", "/fallback_chatter"], env=talker, stdout=out,
                                   stderr=err_file, text=True, start_new_session=True)
    try:
        wait_for(lambda: out_path.read_text().count("\tmin:") >= HZ_REPORTS_WANTED, CLI_TIMEOUT_S,
                 f"{HZ_REPORTS_WANTED} rate reports", process, err_path)
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C, and what it prints on the way out
        process.wait(timeout=STOP_TIMEOUT_S)
    finally:
        stop_process_group(process)
    err = err_path.read_text()
    assert process.returncode == 0, err
    assert "Traceback" not in err
    output = out_path.read_text()
    rates = [float(r) for r in re.findall(r"^average rate: (\d+\.\d{3})$", output, re.M)]
    assert HZ_LOW < rates[-1] < HZ_HIGH, output
    stats = re.findall(r"^\tmin: (\d+\.\d{3})s max: (\d+\.\d{3})s std dev: (\d+\.\d{5})s window: (\d+)$",
                       output, re.M)
    assert len(stats) == len(rates)
    low, high, _std, window = stats[-1]
    rounding = 0.5e-3  # min and max are printed with 3 decimals, as ros2cli prints them
    assert float(low) - rounding <= 1.0 / rates[-1] <= float(high) + rounding
    assert int(window) >= 2


def test_pub_once_reaches_a_subscriber_in_another_process(env: dict[str, str], tmp_path: Path) -> None:
    listener, log = start_script(LISTENER, ["/fallback_cmd", str(CLI_TIMEOUT_S)], env, tmp_path, "listener")
    try:
        result = ros2(env, "topic", "pub", "--once", "/fallback_cmd", "std_msgs/msg/String", "{data: ping 7}")
        listener.wait(timeout=CLI_TIMEOUT_S)
    finally:
        stop_process_group(listener)
    assert result.returncode == 0, result.stderr
    assert "publishing #1: std_msgs.msg.String(data='ping 7')" in result.stdout
    assert "RECEIVED:ping 7" in log.read_text()


@pytest.mark.slow
def test_echo_without_a_publisher_says_so_and_fails(env: dict[str, str]) -> None:
    result, timed_out = ros2_parallel(env, ["topic", "echo", "/fallback_nobody", "--spin-time", "0.5"],
                                      ["topic", "echo", "/fallback_nobody", "std_msgs/msg/String", "--timeout", "0.5"])
    assert result.returncode == 1
    assert "Could not determine the type" in result.stderr
    assert timed_out.returncode == 1
    assert "no message on /fallback_nobody for 0.5 s" in timed_out.stderr
    assert timed_out.stdout == ""


# --------------------------------------------------------------- no graph needed


@pytest.fixture
def cli() -> Callable[..., tuple[int, str, str]]:
    """The CLI in this process (no DDS involved): ``cli(*argv) -> (status, stdout, stderr)``."""
    from mavts_ros2_fallback import cli as module

    def call(*argv: str) -> tuple[int, str, str]:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = module.main(list(argv))
            except SystemExit as exc:  # argparse usage errors
                status = exc.code
        return status, out.getvalue(), err.getvalue()

    return call


@pytest.mark.parametrize("values, message", [
    ("{dat: x}", "field 'dat' is not a field of String (fields: data)"),
    ("[1, 2]", "YAML mapping"),
    ("{data: [unclosed", "not valid YAML"),
])
def test_pub_rejects_bad_values_before_publishing(cli: Callable[..., tuple[int, str, str]], values: str,
                                                  message: str) -> None:
    status, _out, err = cli("topic", "pub", "--once", "/fallback_bad", "std_msgs/msg/String", values)
    assert status == 1
    assert message in err


@pytest.mark.parametrize("argv", [
    ["topic", "pub", "-r", "0", "/x", "std_msgs/msg/String"],
    ["topic", "echo", "/x", "--qos-depth", "-3"],
    ["topic"],
    ["no-such-command"],
    ["topic", "list", "--no-such-option"],
    ["topic", "pub", "/x", "std_msgs/msg/String", "{}", "extra"],
    ["run"],
])
def test_usage_errors_exit_2(cli: Callable[..., tuple[int, str, str]], argv: list[str]) -> None:
    status, _out, err = cli(*argv)
    assert status == 2
    assert "usage:" in err


def test_unknown_type_exits_1_naming_it(cli: Callable[..., tuple[int, str, str]], env: dict[str, str]) -> None:
    status, _out, err = cli("topic", "pub", "--once", "/x", "std_msgs/msg/NoSuchType", "{}")
    assert status == 1 and "std_msgs/msg/NoSuchType" in err
    # The module entry point gives the same status codes as a process.
    assert ros2(env, "no-such-command").returncode == 2


def test_interface_show_expands_nested_types(cli: Callable[..., tuple[int, str, str]]) -> None:
    status, header, err = cli("interface", "show", "std_msgs/msg/Header")
    assert status == 0, err
    assert "builtin_interfaces/Time stamp\n\tint32 sec\n\tuint32 nanosec\n" in header
    assert header.rstrip().endswith("string frame_id")
    assert header.startswith("# Standard metadata")

    status, pose, err = cli("interface", "show", "geometry_msgs/PoseStamped", "--no-comments")
    assert status == 0, err
    assert pose == textwrap.dedent("""\
        std_msgs/Header header
        \tbuiltin_interfaces/Time stamp
        \t\tint32 sec
        \t\tuint32 nanosec
        \tstring frame_id
        Pose pose
        \tPoint position
        \t\tfloat64 x
        \t\tfloat64 y
        \t\tfloat64 z
        \tQuaternion orientation
        \t\tfloat64 x 0
        \t\tfloat64 y 0
        \t\tfloat64 z 0
        \t\tfloat64 w 1
        """)

    status, service, err = cli("interface", "show", "std_srvs/srv/SetBool")
    assert status == 0, err
    assert re.fullmatch(r"(?s).*^bool data.*^---$.*^bool success.*^string message.*", service, re.M), service

    status, _out, err = cli("interface", "show", "std_msgs/msg/NoSuchType")
    assert status == 1 and "NoSuchType" in err


def test_interface_list_names_messages_and_services(cli: Callable[..., tuple[int, str, str]]) -> None:
    status, out, err = cli("interface", "list")
    assert status == 0, err
    lines = out.splitlines()
    assert lines.index("Messages:") < lines.index("    std_msgs/msg/String") < lines.index("Services:")
    assert lines.index("Services:") < lines.index("    std_srvs/srv/Trigger")


def fake_prefix(root: Path, package: str, executable: str, script: str) -> Path:
    """A minimal ament prefix registering ``package`` with one executable."""
    marker = root / "share" / "ament_index" / "resource_index" / "packages" / package
    marker.parent.mkdir(parents=True)
    marker.write_text("")
    exe = root / "lib" / package / executable
    exe.parent.mkdir(parents=True)
    exe.write_text(script)
    exe.chmod(0o755)
    return root


def test_run_execs_the_executable_found_through_ament_prefix_path(env: dict[str, str], tmp_path: Path) -> None:
    script = "#!/bin/sh\necho \"args=[$*] range=$ROS_AUTOMATIC_DISCOVERY_RANGE\"\nexit 3\n"
    prefix = fake_prefix(tmp_path / "prefix", "fallback_fake_pkg", "hello", script)
    run_env = dict(env, AMENT_PREFIX_PATH=os.pathsep.join((str(tmp_path / "empty"), str(prefix))))
    run_env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)

    result = ros2(run_env, "run", "fallback_fake_pkg", "hello", "a b", "--ros-args", "-p", "x:=1")
    assert result.returncode == 3, "the executable's exit status must come through"
    assert result.stdout == "args=[a b --ros-args -p x:=1] range=LOCALHOST\n"

    subnet = ros2(dict(run_env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET"), "run", "fallback_fake_pkg", "hello")
    assert subnet.stdout == "args=[] range=SUBNET\n", "a user's explicit choice wins"



def test_run_names_what_it_did_not_find(cli: Callable[..., tuple[int, str, str]], tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    prefix = fake_prefix(tmp_path / "prefix", "fallback_fake_pkg", "hello", "#!/bin/sh\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    status, _out, err = cli("run", "fallback_fake_pkg", "nothere")
    assert status == 1 and "'nothere'" in err and "executables: hello" in err
    status, _out, err = cli("run", "fallback_no_pkg", "hello")
    assert status == 1 and "Package 'fallback_no_pkg' not found" in err


# --------------------------------------------------------------- pure helpers


def test_rate_statistics_and_yaml_round_trip() -> None:
    from mavts_ros2_fallback import msg_yaml, topic_hz
    stats = topic_hz.rate_statistics([0.0, 0.05, 0.10, 0.20])
    assert stats.rate_hz == pytest.approx(15.0)
    assert (stats.min_s, stats.max_s, stats.window) == (pytest.approx(0.05), pytest.approx(0.10), 4)
    assert stats.std_dev_s == pytest.approx((2 * (0.05 / 3) ** 2 + (0.1 / 3) ** 2) ** 0.5 / 3 ** 0.5)
    assert topic_hz.rate_statistics([1.0]) is None
    with pytest.raises(ValueError, match="must not decrease"):
        topic_hz.rate_statistics([0.0, 0.1, 0.05])

    from std_msgs.msg import Float64MultiArray

    values = {"layout": {"dim": [{"label": "rows", "size": 2, "stride": 4}], "data_offset": 1},
              "data": [1.0, -2.5, 3.0e-7, 4.0]}
    msg = msg_yaml.fill_message(Float64MultiArray(), values)
    assert yaml.safe_load(msg_yaml.message_to_yaml(msg)) == values
    assert "- 3.0e-07" in msg_yaml.message_to_yaml(msg)
    with pytest.raises(ValueError, match=r"layout\.data_offset.*-1.*\[0, 4294967295\]"):
        msg_yaml.fill_message(Float64MultiArray(), {"layout": {"data_offset": -1}})
    with pytest.raises(ValueError, match=r"data\[1\].*double"):
        msg_yaml.fill_message(Float64MultiArray(), {"data": [1.0, "x"]})


# --------------------------------------------------------------- workspace


def reactivated(env: dict[str, str]) -> dict[str, str]:
    """``env`` after ``source scripts/activate`` once more (without set-up), ROS_DOMAIN_ID kept."""
    return with_fallback({**activated_env(env), "ROS_DOMAIN_ID": env["ROS_DOMAIN_ID"]})


def test_workspace_message_echo_show_and_executable_lookup(env: dict[str, str], tmp_path: Path) -> None:
    assert (REPO / "ros2_ws" / "install" / "mavts_msgs").is_dir(), "ros2_ws is not built (scripts/mavts setup)"
    ws_env = reactivated(env)
    shown = ros2(ws_env, "interface", "show", "mavts_msgs/msg/LoadState")
    assert shown.returncode == 0, shown.stderr
    assert re.search(r"^geometry_msgs/Vector3 linear_velocity.*\n\tfloat64 x\n\tfloat64 y\n\tfloat64 z$",
                     shown.stdout, re.M), shown.stdout

    # `--prefix echo` prints the command ros2 run would exec: the installed entry point.
    located = ros2(ws_env, "run", "--prefix", "echo", "mavts_controller", "decision", "--ros-args")
    assert located.returncode == 0, located.stderr
    installed = REPO / "ros2_ws" / "install" / "mavts_controller" / "lib" / "mavts_controller" / "decision"
    assert located.stdout == f"{installed} --ros-args\n"

    process, _log = start_script(LOAD_STATE_TALKER, [], ws_env, tmp_path, "load_state_talker")
    try:
        echoed = ros2(ws_env, "topic", "echo", "--once", "/fallback_load_state")
    finally:
        stop_process_group(process)
    assert echoed.returncode == 0, echoed.stderr
    message = yaml.safe_load(first_document(echoed.stdout))
    assert message["header"]["frame_id"] == "world"
    assert message["pose"]["position"] == {"x": 0.0, "y": 0.0, "z": -1.25}
    assert message["linear_velocity"] == {"x": 0.5, "y": -0.25, "z": 1.0}
    assert message["angular_velocity"] == {"x": 0.0, "y": 0.0, "z": 0.125}


def test_installed_console_script_is_the_fallback(env: dict[str, str]) -> None:
    script = Path(sys.prefix) / "bin" / "ros2"
    assert script.is_file() and "mavts_ros2_fallback" in script.read_text(errors="replace"), \
        f"{script} is not the fallback ros2 (scripts/mavts setup installs it)"
    result = subprocess.run([str(script), "interface", "show", "std_msgs/msg/String"], env=env,
                            capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    assert result.stdout.rstrip().endswith("string data")
