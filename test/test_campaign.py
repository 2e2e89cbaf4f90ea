"""Campaign: argument parsing, summary rows, table, bad input, and a small parallel run."""
from __future__ import annotations

import json

import pytest
from mavts_plant.study.campaign import format_table, parse_sweep, parse_taus, summarise
from support.project import UNKNOWN_NAMES, assert_refused_before_writing, run_module


def _metrics(seed, stable=True, fulfilled=True, clearance=0.5, ratio=0.4, pos=0.05, att=0.02, tilt=0.01):
    cons = {k: {"min_margin": v, "violated": v < 0} for k, v in
            (("load_tilt", tilt), ("joint_range", 0.1), ("thrust", 5.0), ("angular_rate", 0.3))}
    return {"seed": seed, "stable": stable, "constraints_fulfilled": fulfilled, "min_obstacle_clearance_m": clearance,
            "max_tube_excursion_ratio": ratio, "final_position_error_m": pos, "final_attitude_error_rad": att,
            "position_overshoot_m": 0.1, "constraints": cons,
            "mpc": {"solves": 200, "failures": 1, "fallbacks": 2, "median_solve_ms": 3.0, "p99_solve_ms": 9.0,
                    "max_solve_ms": 12.0}}


def test_summary_row_counts_and_worst_cases():
    trials = [_metrics(0), _metrics(1, stable=False, pos=0.4), _metrics(2, fulfilled=False, clearance=-0.1, tilt=-0.02),
              {"seed": 3, "stable": False, "constraints_fulfilled": False, "error": "RuntimeError: boom"}]
    row = summarise(0.041, trials)
    assert row["actuator_time_constant_s"] == 0.041
    assert row["trials"] == 4 and row["stable"] == 2 and row["constraints_fulfilled"] == 2
    assert row["stable_and_fulfilled"] == 1 and row["errors"] == 1
    assert row["worst_min_obstacle_clearance_m"] == -0.1
    assert row["worst_final_position_error_m"] == 0.4
    assert row["worst_margins"]["load_tilt"] == -0.02
    assert row["mpc_failures"] == 3 and row["mpc_worst_max_solve_ms"] == 12.0
    assert row["unstable_seeds"] == [1, 3]
    table = format_table([row])
    assert "0.041" in table and "-0.100" in table


def test_tau_and_sweep_parsing():
    assert parse_taus("0.021,0.041, 0.07") == [0.021, 0.041, 0.07]
    assert parse_sweep("0.08:0.12:0.02") == [0.08, 0.1, 0.12]
    for bad in ("0.02,x", "-0.01", ""):
        with pytest.raises(ValueError, match="actuator-tau"):
            parse_taus(bad)
    with pytest.raises(ValueError, match="sweep"):
        parse_sweep("0.1:0.05:0.01")


def _run(args, tmp_path):
    return run_module("mavts_plant.study.campaign", *args, timeout_s=600)


@pytest.mark.parametrize("extra, message", [
    *UNKNOWN_NAMES,
    (["--actuator-tau", "0.04,abc"], "actuator-tau"),
    (["--trials", "0"], "--trials"),
    (["--workers", "0"], "--workers"),
])
def test_campaign_bad_input_exits_2_and_writes_nothing(tmp_path, extra, message):
    assert_refused_before_writing("mavts_plant.study.campaign", *extra, out=tmp_path / "camp", message=message)


@pytest.mark.slow
def test_small_parallel_campaign_writes_summary_rows(tmp_path):
    """Two trials on two spawned workers, the short scenario at T_a = 0.021 s: real runs, real rows."""
    out = tmp_path / "camp"
    proc = _run(["--scenario", "short", "--trials", "2", "--actuator-tau", "0.021", "--workers", "2",
                 "--out", str(out), "--quiet"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials_per_tau"] == 2 and summary["seeds"] == [0, 1]
    (row,) = summary["rows"]
    assert row["actuator_time_constant_s"] == 0.021 and row["trials"] == 2
    assert 0 <= row["stable"] <= 2 and 0 <= row["constraints_fulfilled"] <= 2
    assert row["errors"] == 0, row
    trials = sorted((out / "trials").glob("*.json"))
    assert len(trials) == 2
    per_trial = [json.loads(p.read_text()) for p in trials]
    assert {m["seed"] for m in per_trial} == {0, 1}
    assert row["stable"] == sum(m["stable"] for m in per_trial)
    assert row["worst_final_position_error_m"] == max(m["final_position_error_m"] for m in per_trial)
    assert "0.021" in proc.stdout and "stability first lost" in proc.stdout
