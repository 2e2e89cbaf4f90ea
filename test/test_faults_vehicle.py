"""Fault rows `vehicle_*`: a vehicle of paper_6quad fails in flight (offline, seeded)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from mavts_bringup.faults import cli
from mavts_bringup.faults.table import select
from mavts_bringup.faults.vehicle_faults import FAILED_VEHICLE
from mavts_bringup.faults.vehicle_run import DETECTION_BOUND_S, run_failed_vehicle
from mavts_controller.tools import vehicle_loss_report
from support.project import REPO

DOC = REPO / "mavts_bringup" / "docs" / "faults.md"
SEED = 0


@pytest.fixture(scope="module")
def rows(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    out = tmp_path_factory.mktemp("vehicle_faults")
    return {case.name: cli.run_case(case, out, SEED).to_json()
            for case in select(["vehicle_rotors_lost", "vehicle_half_thrust"])} | {"_out": {"dir": str(out)}}


@pytest.mark.slow  # two 25 s flights of paper_6quad
@pytest.mark.parametrize(("name", "fraction", "expected_after_s"),
                         [("vehicle_rotors_lost", 0.0, 0.03), ("vehicle_half_thrust", 0.5, 0.05)])
def test_vehicle_rows_hold(rows: dict[str, dict], name: str, fraction: float, expected_after_s: float) -> None:
    row = rows[name]
    assert row["passed"], row["detail"]
    # detected from telemetry within the stated bound, and as fast as the lag analysis says
    assert row["detection_time_s"] <= DETECTION_BOUND_S
    assert row["detection_time_s"] == pytest.approx(expected_after_s, abs=0.0101)
    assert row["min_obstacle_clearance_m"] > 0.0
    assert row["margins"]["angular_rate_rad_s"] > 0.0
    # what the run recorded: the controller's own report names the vehicle, the case and the time
    run = json.loads((Path(rows["_out"]["dir"]) / name / "run.json").read_text())
    assert run["detected_vehicle"] == FAILED_VEHICLE and run["switched_fraction"] == fraction
    assert run["solver_built_once"] and run["other_failures"] == []
    assert run["injected_t_s"] < run["detected_t_s"] <= run["hold_requested_t_s"] < run["hold_reached_t_s"] \
        < run["landing_requested_t_s"] < run["landed_t_s"]
    # the constraints the row does not promise are reported, whichever way they went
    assert {"tilt_band", "joint_range", "thrust_N"} <= set(row["margins"])
    assert f"band margin {row['margins']['tilt_band']:+.4f}" in row["detail"]


@pytest.mark.slow  # a 25 s flight of paper_6quad
def test_without_a_failure_nothing_is_reported(tmp_path: Path) -> None:
    run = run_failed_vehicle(FAILED_VEHICLE, 0.0, SEED, fail_at_s=math.inf)
    assert not run.failure and run.detected_vehicle == -1 and run.other_failures == []
    # the fault-free shortfall figure the health monitor's thresholds are argued from
    assert 0.0 < run.max_healthy_shortfall < 0.1


@pytest.mark.slow  # the model report of every vehicle loss: ~15 s
def test_the_docs_guarantee_table_is_the_model_reports() -> None:
    rows = vehicle_loss_report.build("paper_6quad", "all")
    assert vehicle_loss_report.markdown(rows) in DOC.read_text(), \
        "regenerate: scripts/mavts model --config paper_6quad --failed-vehicle all"
    doc = " ".join(DOC.read_text().split())
    by = {r["case"]: r for r in rows}
    healthy, corner, middle = by["healthy"], by["vehicle 1 lost"], by["vehicle 0 lost"]
    # the figures the guarantees cite in words
    assert all(r["hover_in_U_w"] and not r["torque_tube_fits"] for r in rows)
    assert f"S7 shrinks from {healthy['tau_m_Nm']:.2f} to {corner['tau_m_Nm']:.2f} N m" in doc
    assert f"middle one (0, 3) to {middle['tau_m_Nm']:.2f} N m" in doc
    assert (f"from {healthy['tau_bar_m_Nm']:.2f} to {corner['tau_bar_m_Nm']:.2f} or "
            f"{middle['tau_bar_m_Nm']:.2f} N m") in doc
    assert (f"from {healthy['eps_r']:.3f} to {corner['eps_r']:.4f} or {middle['eps_r']:.4f}") in doc
    assert f"({healthy['delta_tau_Nm']:.2f} > {healthy['tau_m_Nm']:.2f} N m)" in doc
    assert f"τ_m {by['vehicle 1 at 0.5 T_m']['tau_m_Nm']:.2f} N m at a corner" in doc


@pytest.mark.slow
def test_the_docs_seed_0_results_are_the_rows(rows: dict[str, dict]) -> None:
    doc = " ".join(DOC.read_text().split())
    lost, half = (json.loads((Path(rows["_out"]["dir"]) / name / "run.json").read_text())
                  for name in ("vehicle_rotors_lost", "vehicle_half_thrust"))
    assert f"the tilt reached {lost['tilt_cos_range'][1]:.4f}, {-lost['margins']['tilt_band']:.4f} outside" in doc
    assert f"left its joint cone by {-lost['margins']['joint_range']:.3f}" in doc
    assert f"never below {min(lost['min_clearance_m'], half['min_clearance_m']):.2f} m" in doc
    assert f"|ω0| ≤ {max(lost['max_rate_rad_s'], half['max_rate_rad_s']):.2f} rad/s" in doc
    assert (f"(band margin {half['margins']['tilt_band']:+.3f}, cones {half['margins']['joint_range']:+.3f})"
            in doc)
