"""The solver cache's compiler child: never at the caller's real-time priority."""
from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import casadi as ca
import pytest
from mavts_controller import solver_cache

POLICY_NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}


def policy_recording_compiler(tmp_path: Path) -> tuple[Path, Path]:
    """A stand-in 'gcc' that writes the scheduling policy it runs under, then fails the compile."""
    record = tmp_path / "policy.txt"
    script = tmp_path / "fake_gcc"
    script.write_text(f"#!{sys.executable}\nimport os\nopen({str(record)!r}, 'w').write(str(os.sched_getscheduler(0)))\n"
                      "raise SystemExit(1)\n")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script, record


def compile_and_read_policy(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> int:
    script, record = policy_recording_compiler(tmp_path)
    monkeypatch.setattr(solver_cache, "COMPILER", str(script))
    monkeypatch.setenv(solver_cache.CACHE_ENV_VAR, str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    with pytest.raises(RuntimeError, match="compiling f failed"):
        solver_cache.compiled_function(ca.Function("f", [x], [2 * x]))
    return int(record.read_text())


def test_the_compiler_runs_at_normal_priority_under_a_real_time_caller(monkeypatch, tmp_path):
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        pytest.skip("SCHED_FIFO not permitted to this user (needs CAP_SYS_NICE or an rtprio limit)")
    try:
        policy = compile_and_read_policy(monkeypatch, tmp_path)
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    assert policy == os.SCHED_OTHER, f"the compiler ran under {POLICY_NAMES.get(policy, policy)}"


def test_the_compiler_of_a_normal_caller_is_left_as_it_is(monkeypatch, tmp_path):
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert compile_and_read_policy(monkeypatch, tmp_path) == os.SCHED_OTHER
