"""Campaign: argument parsing, --set sweeps, the manifest, summary rows, table, bad input, a small local run.

The runs on a Dask cluster of separate processes (a killed worker, an interrupted and
resumed campaign, trials against their offline twins) are in ``test_campaign_dask.py``.
"""
from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from mavts_plant.study import campaign_spec as spec
from mavts_plant.study.campaign import parse_sweep, parse_taus
from mavts_plant.study.campaign_results import flatten, format_table, summarise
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
    (["--scheduler", "127.0.0.1:8786"], "--scheduler"),
    (["--set", "disturbance.load_ms2=1,2"], "no key 'load_ms2' at disturbance"),
    (["--set", "disturbance.load_m_s2=0.5,-1"], "disturbance.load_m_s2 = -1.0 must be >= 0"),
    (["--set", "load.mass_kg=5,0"], "load.mass_kg must be finite and > 0"),
    (["--set", "vehicle.actuator_time_constant_s=0.05"], "--actuator-tau"),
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
    per_trial = [json.loads(p.read_text())["metrics"] for p in trials]
    assert {m["seed"] for m in per_trial} == {0, 1}
    assert row["stable"] == sum(m["stable"] for m in per_trial)
    assert row["worst_final_position_error_m"] == max(m["final_position_error_m"] for m in per_trial)
    assert "0.021" in proc.stdout and "stability first lost" in proc.stdout
    assert summary["complete"] and summary["trials_missing"] == 0 and summary["trials_done"] == 2
    table = pq.read_table(out / "trials.parquet").to_pylist()
    assert sorted(r["seed"] for r in table) == [0, 1]
    assert {r["trial_id"] for r in table} == {p.stem for p in trials}
    for r, m in zip(sorted(table, key=lambda r: r["seed"]), per_trial):
        assert r["final_position_error_m"] == m["final_position_error_m"]
        assert r["constraints.load_tilt.min_margin"] == m["constraints"]["load_tilt"]["min_margin"]


@pytest.mark.slow  # a campaign
def test_mcap_failures_keeps_the_replay_of_a_trial_that_fails_a_constraint(tmp_path):
    """A load gust of 20 rad/s² (20x the bound) breaks the constraints: that trial's MCAP is kept and named."""
    out, kept = tmp_path / "camp", tmp_path / "failed"
    proc = _run(["--scenario", "short", "--trials", "1", "--actuator-tau", "0.021", "--workers", "1",
                 "--set", "scenario.disturbance.load_rad_s2=20", "--out", str(out), "--mcap-failures", str(kept),
                 "--quiet"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    (trial,) = [json.loads(p.read_text())["metrics"] for p in (out / "trials").glob("*.json")]
    assert not trial["constraints_fulfilled"], "the gust was meant to break a constraint"
    assert trial["mcap"] == str(kept / "trial_tau0.021_seed0.mcap")
    assert [p.name for p in kept.iterdir()] == ["trial_tau0.021_seed0.mcap"]
    assert (kept / "trial_tau0.021_seed0.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def documents():
    return spec.load_document("airframe", "paper_6quad"), spec.load_document("scenario", "short")


def test_set_finds_its_document_and_keys_every_combination(documents):
    airframe, scenario = documents
    sweeps = [spec.parse_set("disturbance.load_m_s2=0.5,1,2", airframe, scenario),
              spec.parse_set("load.mass_kg=4.5,5.5", airframe, scenario),
              spec.parse_set("scenario.obstacles.0.center_m=[0.5,0.8,0.3],[0.5,0.9,0.3]", airframe, scenario)]
    assert [s.name for s in sweeps] == ["scenario.disturbance.load_m_s2", "airframe.load.mass_kg",
                                        "scenario.obstacles.0.center_m"]
    combos = spec.combinations(airframe, scenario, sweeps)
    assert len(combos) == 12
    last = combos[-1]
    assert dict(last.values) == {"scenario.disturbance.load_m_s2": 2, "airframe.load.mass_kg": 5.5,
                                 "scenario.obstacles.0.center_m": [0.5, 0.9, 0.3]}
    assert last.scenario_data["disturbance"]["load_m_s2"] == 2 and last.airframe_data["load"]["mass_kg"] == 5.5
    assert last.scenario_data["obstacles"][0]["center_m"] == [0.5, 0.9, 0.3]
    assert scenario["disturbance"]["load_m_s2"] == 1.0, "the loaded document is not modified"
    ids = {spec.Trial(0.041, c, 3).trial_id for c in combos}
    assert len(ids) == 12 and all(i.startswith("Ta_0.041__scenario.disturbance.load_m_s2=") for i in ids)
    airframe_built, scenario_built = spec.build_inputs(last.airframe_data, last.scenario_data, "paper_6quad", "short")
    assert airframe_built.load.mass_kg == 5.5 and scenario_built.disturbance.load_m_s2 == 2.0


@pytest.mark.parametrize("text, message", [
    ("disturbance.load_m_s2", "must be NAME=v1,v2"),
    ("name=x", "prefix it with scenario. or airframe."),
    ("nothing.here=1", "in neither document"),
    ("disturbance=1", "is a section"),
    ("disturbance.load_m_s2=abc", "must be a number"),
    ("initial.position_m=[1,2]", "must be a list of 3"),
    ("obstacles.4.radius_m=0.2", "indices 0..0"),
    ("disturbance.load_m_s2=1,1", "repeat"),
])
def test_set_refuses_bad_names_and_values(documents, text, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.").replace("(", r"\(")):
        spec.parse_set(text, *documents)


def test_manifest_refuses_other_arguments_naming_the_difference(tmp_path, documents):
    airframe, scenario = documents
    pinned = spec.manifest({"trials": 4, "seed_base": 0}, airframe, scenario)
    assert spec.check_manifest(tmp_path, pinned) is False
    (tmp_path / spec.MANIFEST_FILE).write_text(json.dumps(pinned))
    assert spec.check_manifest(tmp_path, pinned) is True
    changed = dict(scenario, duration_s=5.0)
    with pytest.raises(ValueError, match=r"scenario_sha256: .* there, .* now.*trials: 4 there, 5 now"):
        spec.check_manifest(tmp_path, spec.manifest({"trials": 5, "seed_base": 0}, airframe, changed))
    (tmp_path / spec.MANIFEST_FILE).unlink()
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / "x.json").write_text("{}")
    with pytest.raises(ValueError, match="holds trials but no campaign.json"):
        spec.check_manifest(tmp_path, pinned)


def test_rows_and_table_keep_every_swept_value_and_every_scalar_metric():
    row = summarise({"actuator_time_constant_s": 0.041, "set": {"scenario.disturbance.load_m_s2": 2}},
                    [_metrics(0), _metrics(1, pos=0.3)])
    assert row["set"] == {"scenario.disturbance.load_m_s2": 2} and row["worst_final_position_error_m"] == 0.3
    table = format_table([row], ("scenario.disturbance.load_m_s2",))
    assert "load_m_s2" in table.splitlines()[0] and table.splitlines()[2].split()[0] == "2"
    flat = flatten({"a": {"b": 1, "c": [1, 2], "d": None}, "e": "x", "f": {"g": {"h": True}}})
    assert flat == {"a.b": 1, "a.d": None, "e": "x", "f.g.h": True}


def test_rows_keep_the_worst_and_p99_of_every_tube():
    trials = []
    for seed in range(5):
        m = _metrics(seed, ratio=0.1 * (seed + 1))
        m.update({"max_attitude_tube_excursion_ratio": 0.2 * seed, "max_velocity_tube_excursion_ratio": 0.5,
                  "max_angular_velocity_tube_excursion_ratio": None, "wrench_outside_admissible_fraction": 0.01 * seed,
                  "max_wrench_outside_admissible": {"force_N": float(seed), "torque_Nm": 0.0}})
        trials.append(m)
    row = summarise(0.041, trials)
    assert row["worst_max_tube_excursion_ratio"] == pytest.approx(0.5)
    assert row["worst_max_attitude_tube_excursion_ratio"] == pytest.approx(0.8)
    assert row["p99_max_attitude_tube_excursion_ratio"] == pytest.approx(np.percentile([0, 0.2, 0.4, 0.6, 0.8], 99))
    assert row["worst_max_angular_velocity_tube_excursion_ratio"] is None  # no trial recorded it
    assert row["worst_wrench_outside_admissible_fraction"] == pytest.approx(0.04)
    assert row["worst_max_wrench_outside_admissible.force_N"] == 4.0
    table = format_table([row])
    assert "0.80" in table and "4.00/0.00" in table and "n/a" in table
