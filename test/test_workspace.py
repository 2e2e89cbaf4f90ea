"""The workspace: CLI contract, idempotent set-up, interfaces across processes."""
from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import subprocess
import sys
import types
from pathlib import Path

import pytest
from support.project import PYTHON_PACKAGES, REPO, TEST_DIR

MAVTS = REPO / "scripts" / "mavts"
SUPPORT = TEST_DIR / "support"
MESSAGE_TIMEOUT_S = 20.0


def load_cli() -> types.ModuleType:
    """Import scripts/mavts (a file without .py) as a module to test its steps."""
    loader = importlib.machinery.SourceFileLoader("mavts_cli", str(MAVTS))
    spec = importlib.util.spec_from_loader("mavts_cli", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["mavts_cli"] = module  # dataclasses resolve their module through sys.modules
    loader.exec_module(module)
    return module


def run_cli(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(MAVTS), *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO)


def test_help_lists_the_subcommands() -> None:
    result = run_cli("--help")
    assert result.returncode == 0
    for subcommand in ("setup", "test", "demo", "bench", "swarmlink", "ros2", "env"):
        assert subcommand in result.stdout


@pytest.mark.parametrize("args", [("no-such-command",), ("setup", "--no-such-option"), ("bench", "no-such-bench")])
def test_unknown_subcommand_or_option_prints_usage_and_exits_2(args: tuple[str, ...]) -> None:
    result = run_cli(*args)
    assert result.returncode == 2
    assert "usage:" in result.stderr


def test_setup_is_idempotent_and_fast_when_nothing_changed() -> None:
    result = run_cli("setup")
    assert result.returncode == 0, result.stderr
    assert "colcon build" not in result.stderr, "a second set-up must not rebuild unchanged sources"
    assert "pip install" not in result.stderr


def test_failed_step_names_step_command_and_log(tmp_path: Path) -> None:
    cli = load_cli()
    cli.LOG_DIR = tmp_path
    with pytest.raises(cli.BootstrapError) as error:
        cli.run_step("fake step", [sys.executable, "-c", "print('boom'); raise SystemExit(3)"])
    message = str(error.value)
    assert "'fake step'" in message and "exit 3" in message
    assert str(tmp_path / "fake_step.log") in message
    assert "boom" in (tmp_path / "fake_step.log").read_text()


def test_interrupted_venv_step_is_not_trusted_next_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failed pip step leaves no stamp, so the next call installs again."""
    cli = load_cli()
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").write_text("")
    (venv / ".mavts-requirements-stamp").write_text("stale\n")
    monkeypatch.setattr(cli, "VENV", venv)
    monkeypatch.setattr(cli, "CACHE", tmp_path / "cache")
    monkeypatch.setattr(cli, "LOG_DIR", tmp_path / "logs")

    def failing_step(step: str, command: list[str], **_: object) -> None:
        raise cli.BootstrapError(f"set-up step '{step}' failed")

    monkeypatch.setattr(cli, "run_step", failing_step)
    with pytest.raises(cli.BootstrapError):
        cli.ensure_venv(cli.Platform(system_ros=False))
    assert not (venv / ".mavts-requirements-stamp").exists()


def test_build_inputs_cover_interfaces_and_packaging() -> None:
    cli = load_cli()
    names = {str(p.relative_to(REPO)) for p in cli.build_inputs()}
    assert "mavts_msgs/msg/LoadState.msg" in names
    assert "mavts_msgs/srv/SetMode.srv" in names
    assert "mavts_controller/setup.py" in names
    assert not any(name.endswith(".py") and not name.endswith("setup.py") for name in names)


def test_workspace_src_reaches_the_four_packages() -> None:
    for package in ("mavts_msgs", *PYTHON_PACKAGES):
        assert (REPO / "ros2_ws" / "src" / package / "package.xml").is_file()


def test_generated_message_round_trips_between_two_processes(ros_env: dict[str, str]) -> None:
    topic = "/mavts_test/setpoints"
    listener = subprocess.Popen([sys.executable, str(SUPPORT / "setpoint_listener.py"), topic, str(MESSAGE_TIMEOUT_S)],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    talker = subprocess.Popen([sys.executable, str(SUPPORT / "setpoint_talker.py"), topic, "400", "0.05"],
                              env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out, err = listener.communicate(timeout=MESSAGE_TIMEOUT_S + 10)
    finally:
        for process in (talker, listener):
            if process.poll() is None:
                process.kill()
            process.wait(timeout=10)
    assert listener.returncode == 0, f"nothing received: {err[-2000:]}"
    message = json.loads(out.strip().splitlines()[-1])
    assert message["frame_id"] == "world"
    assert message["load_state_stamp"] == [12, 345]
    assert [s["vehicle_id"] for s in message["setpoints"]] == [1, 2, 3]
    assert message["setpoints"][1]["thrust_n"] == pytest.approx(12.0)
    assert message["setpoints"][2]["body_rate"] == pytest.approx([0.3, -0.25, 1.5])
    assert message["setpoints"][0]["attitude_wxyz"] == pytest.approx([0.5, 0.5, -0.5, 0.5])


def test_activate_gives_localhost_discovery_and_the_overlay(ros_env: dict[str, str]) -> None:
    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "mavts_msgs" in ros_env["AMENT_PREFIX_PATH"]
    result = subprocess.run([sys.executable, "-c", "import mavts_msgs.srv as s; print(s.SetMode.Request().mode.mode)"],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "0"


def test_silent_step_still_reports_progress(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cli = load_cli()
    cli.LOG_DIR = tmp_path
    cli.PROGRESS_EVERY_S = 0.3
    cli.run_step("quiet step", [sys.executable, "-c", "import time; print('start', flush=True); time.sleep(1.2)"])
    assert capsys.readouterr().err.count("quiet step running for") >= 2
