"""Campaigns on Dask clusters of separate processes, all on 127.0.0.1.

* a real ``dask scheduler`` and two ``dask worker`` processes (``--no-nanny``, so a killed
  worker stays dead): one worker is killed mid-campaign, every trial is still there exactly
  once, and each equals its offline twin run by ``mavts sim`` with the same seed and settings;
* a campaign on the default LocalCluster interrupted (SIGINT to its process group, as Ctrl-C) and resumed;
* an unreachable scheduler and a worker without the project's environment: clear errors in time.

The trials fly a 3 s cut of the ``short`` scenario, to keep the suite's budget.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from mavts_plant.study import sim_cli
from mavts_plant.study.campaign_spec import load_document
from support.processes import wait_for
from support.project import REPO, run_module, source_env

START_TIMEOUT_S = 60.0
CAMPAIGN_TIMEOUT_S = 300.0
# Wall-clock figures: the only keys a trial's metrics may differ in from its twin's.
TIMING_KEYS = ("wall_time_s", "real_time_factor")
TIMING_MPC_KEYS = ("median_solve_ms", "p99_solve_ms", "max_solve_ms")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait_port(port: int, proc: subprocess.Popen) -> None:
    wait_for(lambda: _port_open(port), START_TIMEOUT_S, f"a listener on 127.0.0.1:{port}", proc)


def _dask(*args: str) -> list[str]:
    return [str(Path(sys.executable).with_name("dask")), *args]


@contextlib.contextmanager
def _processes():
    started: list[subprocess.Popen] = []
    try:
        yield started
    finally:
        for proc in started:
            if proc.poll() is None:
                proc.terminate()
        for proc in started:
            try:
                proc.wait(timeout=5)  # a dask process that does not stop on SIGTERM in time is killed
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


def _scheduler(started: list, tmp_path: Path) -> str:
    port = _free_port()
    env = source_env(DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="2")
    with open(tmp_path / "scheduler.log", "w") as log:
        proc = subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                                      "--dashboard-address", "127.0.0.1:0", "--no-show"),
                                env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=log)
    started.append(proc)
    _wait_port(port, proc)
    return f"tcp://127.0.0.1:{port}"


def _worker(started: list, tmp_path: Path, scheduler: str, name: str, env: dict) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    with open(tmp_path / f"{name}.log", "w") as log:
        proc = subprocess.Popen(_dask("worker", scheduler, "--host", "127.0.0.1", "--worker-port", str(port),
                                      "--no-nanny", "--nthreads", "1", "--no-dashboard", "--name", name),
                                env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=log)
    started.append(proc)
    _wait_port(port, proc)
    return proc, f"tcp://127.0.0.1:{port}"


@pytest.fixture(scope="module")
def tiny_scenario(tmp_path_factory) -> Path:
    """The ``short`` scenario cut to 3 s (goal tolerances judged over its last second)."""
    data = load_document("scenario", "short")
    data.update(name="short_3s", duration_s=3.0)
    data["tolerances"]["settle_window_s"] = 1.0
    path = tmp_path_factory.mktemp("scenario") / "short_3s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _campaign_args(scenario: Path, out: Path, trials: int, *extra: str) -> list[str]:
    return ["--scenario", str(scenario), "--trials", str(trials), "--actuator-tau", "0.041", "--quiet",
            "--out", str(out), *extra]


def _ctrl_c_live() -> None:
    """In the child: SIGINT as in a terminal. A job started in the background by a shell (as CI may
    run the suite) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt for it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _popen_campaign(args: list[str], log: Path, new_session: bool = False) -> subprocess.Popen:
    with open(log, "w") as stream:
        return subprocess.Popen([sys.executable, "-m", "mavts_plant.study.campaign", *args], cwd=REPO,
                                env=source_env(), stdout=subprocess.PIPE, stderr=stream, text=True,
                                start_new_session=new_session, preexec_fn=_ctrl_c_live)


def _trials(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (out / "trials").glob("*.json")}


def _without_timing(metrics: dict) -> dict:
    kept = {k: v for k, v in metrics.items() if k not in TIMING_KEYS}
    kept["mpc"] = {k: v for k, v in metrics["mpc"].items() if k not in TIMING_MPC_KEYS}
    return kept


@pytest.mark.slow
def test_campaign_on_a_cluster_survives_a_killed_worker_and_equals_offline_runs(tmp_path, tiny_scenario):
    # Enough trials that some are left when the doomed worker dies: with warm solver caches a trial takes
    # about 0.2 s, and 4 of them could all be done before the kill.
    out, trials = tmp_path / "camp", 16
    with _processes() as started:
        scheduler = _scheduler(started, tmp_path)
        doomed, doomed_address = _worker(started, tmp_path, scheduler, "doomed", source_env())
        _worker(started, tmp_path, scheduler, "survivor", source_env())
        campaign = _popen_campaign(_campaign_args(tiny_scenario, out, trials, "--scheduler", scheduler),
                                   tmp_path / "campaign.log")
        started.append(campaign)
        # Killed the moment its first trial is written, the worker is into its next one.
        wait_for(lambda: any(r["worker"] == doomed_address for r in _trials(out).values())
                  or campaign.poll() is not None, CAMPAIGN_TIMEOUT_S, "a trial finished by the doomed worker")
        done_before_kill = set(_trials(out))
        doomed.kill()
        doomed.wait(timeout=10)
        assert len(done_before_kill) < trials, "the worker must die while trials are left"
        stdout, _ = campaign.communicate(timeout=CAMPAIGN_TIMEOUT_S)
    log = (tmp_path / "campaign.log").read_text()
    assert campaign.returncode == 0, log
    found = _trials(out)
    assert sorted(r["metrics"]["seed"] for r in found.values()) == list(range(trials)), "every trial exactly once"
    for record in found.values():
        assert "error" not in record["metrics"], record["metrics"]
    # The trials left at the kill were finished by the survivor (all but a result the doomed worker may have
    # sent just before it died, still on its way to the campaign when the trials were listed).
    after_kill = [found[t]["worker"] for t in found if t not in done_before_kill]
    by_doomed = after_kill.count(doomed_address)
    assert by_doomed <= 1 and len(after_kill) > by_doomed, after_kill
    table = pq.read_table(out / "trials.parquet").to_pylist()
    assert sorted(r["trial_id"] for r in table) == sorted(found), "one table row per trial"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["trials_done"] == trials and summary["trials_failed"] == 0
    assert summary["rows"][0]["trials"] == trials

    for record in found.values():  # each trial against `mavts sim` with the same seed and settings
        seed = record["metrics"]["seed"]
        twin_dir = tmp_path / f"sim_{seed}"
        assert sim_cli.main(["--scenario", str(tiny_scenario), "--seed", str(seed), "--actuator-tau", "0.041",
                             "--quiet", "--out", str(twin_dir)]) == 0
        twin = json.loads((twin_dir / sim_cli.METRICS_FILE).read_text())
        assert _without_timing(record["metrics"]) == _without_timing(twin), f"seed {seed}"


@pytest.mark.slow
def test_interrupted_campaign_keeps_its_trials_and_resumes(tmp_path, tiny_scenario):
    # Enough trials that Ctrl-C after the first lands mid-campaign (a trial of the 3 s scenario takes
    # about 0.2 s with warm solver caches).
    out, trials = tmp_path / "camp", 12
    args = _campaign_args(tiny_scenario, out, trials, "--workers", "2")
    with _processes() as started:
        campaign = _popen_campaign(args, tmp_path / "first.log", new_session=True)
        started.append(campaign)
        wait_for(lambda: len(_trials(out)) >= 1 or campaign.poll() is not None, CAMPAIGN_TIMEOUT_S,
                  "a first finished trial")
        os.killpg(campaign.pid, signal.SIGINT)  # Ctrl-C: the whole process group, local workers too
        campaign.communicate(timeout=60)
    first_log = (tmp_path / "first.log").read_text()
    assert campaign.returncode == 130, first_log
    assert "Traceback" not in first_log, "the workers ignore Ctrl-C; the campaign stops them"
    kept = {p.name: p.read_bytes() for p in (out / "trials").glob("*.json")}
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["complete"] and summary["state"] == "interrupted"
    assert 1 <= len(kept) < trials and summary["trials_missing"] == trials - len(kept)
    assert "trials missing" in first_log

    refused = run_module("mavts_plant.study.campaign", *_campaign_args(tiny_scenario, out, trials + 1))
    assert refused.returncode == 2 and f"trials: {trials} there, {trials + 1} now" in refused.stderr

    resumed = run_module("mavts_plant.study.campaign", *args, timeout_s=CAMPAIGN_TIMEOUT_S)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["trials_done"] == trials and summary["trials_missing"] == 0
    found = _trials(out)
    assert sorted(r["metrics"]["seed"] for r in found.values()) == list(range(trials))
    assert all((out / "trials" / name).read_bytes() == data for name, data in kept.items()), \
        "finished trials are skipped, not run again"
    assert len(pq.read_table(out / "trials.parquet")) == trials


@pytest.mark.slow
def test_set_sweeps_reach_the_trials_and_key_the_rows(tmp_path, tiny_scenario):
    out = tmp_path / "camp"
    proc = run_module("mavts_plant.study.campaign",
                      *_campaign_args(tiny_scenario, out, 1, "--workers", "1", "--set", "disturbance.load_m_s2=0.5,2"),
                      timeout_s=CAMPAIGN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [(r["set"], r["trials"]) for r in summary["rows"]] == [({"scenario.disturbance.load_m_s2": 0.5}, 1),
                                                                 ({"scenario.disturbance.load_m_s2": 2}, 1)]
    table = pq.read_table(out / "trials.parquet").to_pylist()
    assert sorted(r["set.scenario.disturbance.load_m_s2"] for r in table) == [0.5, 2.0]
    for row in table:  # the swept value is the one the trial's plant ran with
        assert row["disturbance.load_m_s2"] == row["set.scenario.disturbance.load_m_s2"]
    assert "scenario.disturbance.load_m_s2" in proc.stdout.splitlines()[0]


@pytest.mark.slow
def test_unreachable_scheduler_is_named_within_the_timeout(tmp_path, tiny_scenario):
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    proc = run_module("mavts_plant.study.campaign",
                      *_campaign_args(tiny_scenario, tmp_path / "camp", 1, "--scheduler", address,
                                      "--connect-timeout", "3"))
    assert proc.returncode == 1, proc.stderr
    assert f"scheduler {address} not reachable within 3 s" in proc.stderr
    assert time.monotonic() - start < 60.0
    assert json.loads((tmp_path / "camp" / "summary.json").read_text())["state"] == "cluster_error"


@pytest.mark.slow
def test_worker_without_the_environment_is_named(tmp_path, tiny_scenario):
    bare = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    check = subprocess.run([sys.executable, "-c", "import mavts_plant"], env=bare, cwd=tmp_path,
                           capture_output=True, timeout=60)
    assert check.returncode != 0, "the bare environment must lack the project"
    with _processes() as started:
        scheduler = _scheduler(started, tmp_path)
        _, address = _worker(started, tmp_path, scheduler, "bare", bare)
        start = time.monotonic()
        proc = run_module("mavts_plant.study.campaign",
                          *_campaign_args(tiny_scenario, tmp_path / "camp", 1, "--scheduler", scheduler,
                                          "--connect-timeout", "20"))
    assert proc.returncode == 1, proc.stderr
    assert address in proc.stderr and "No module named 'mavts_plant'" in proc.stderr, proc.stderr
    assert "source scripts/activate" in proc.stderr
    assert time.monotonic() - start < 90.0
