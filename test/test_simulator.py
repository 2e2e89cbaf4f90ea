"""Offline simulator: recording, metrics, outputs, and closed-loop runs with the core's controllers."""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from mavts_controller.state import VehicleCommand
from mavts_plant.scenario import load_scenario, scenario_from_dict
from mavts_plant.study.metrics import compute_metrics
from mavts_plant.study.sim_cli import save_series, write_json_atomic
from mavts_plant.study.simulator import SimulationSettings, level_vehicle_rotation, simulate
from support.project import run_module

REQUIRED_METRICS = ("seed", "config", "scenario", "controller", "actuator_time_constant_s", "duration_s", "stable",
                    "final_position_error_m", "final_attitude_error_rad", "min_obstacle_clearance_m",
                    "max_tube_excursion_ratio", "position_overshoot_m", "constraints", "mpc", "wall_time_s",
                    "real_time_factor")
MPC_KEYS = ("solves", "failures", "fallbacks", "median_solve_ms", "p99_solve_ms", "max_solve_ms")
HOVER_STILL = {
    "name": "still", "duration_s": 3.0,
    "initial": {"position_m": [0.0, 0.0, 0.0], "rotation_vector_rad": [-0.4243, -0.4243, 0.0]},
    "goal": {"position_m": [0.0, 0.0, 0.0], "rotation_vector_rad": [-0.4243, -0.4243, 0.0]},
    "obstacles": [{"center_m": [3.0, 0.0, 0.0], "radius_m": 1.0}],
    "constraints": {"load_tilt_cos": [0.8, 0.85], "joint_cos_min": 0.7, "angular_rate_max_rad_s": 1.0},
    "disturbance": {"vehicle_rad_s2": 0.0, "load_m_s2": 0.0, "load_rad_s2": 0.0},
    "randomize": {"position_m": [0.0, 0.0, 0.0], "yaw_rad": 0.0},
}


@dataclass
class _HoldOutput:
    commands: list
    nominal: object = None
    tube: object = None
    diagnostics: object = None


class HoldController:
    """Open-loop static balance: level vehicles, each m_t g / n. Exercises the simulator only."""

    def __init__(self, R0: np.ndarray, thrust_N: float, n: int) -> None:
        self.cmd = [VehicleCommand(level_vehicle_rotation(R0), np.zeros(3), thrust_N)] * n

    def step(self, load_state, vehicle_states, reference, t_s):
        return _HoldOutput(commands=self.cmd)


_PLANTS: dict = {}


def _hold_run(paper_airframe, scenario, seed=0):
    from mavts_plant.plant import plant_model_from_airframe
    model = plant_model_from_airframe(paper_airframe)
    realised = scenario.realise(seed)
    ctrl = HoldController(realised.initial_rotation, model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / model.n,
                          model.n)
    settings = SimulationSettings(controller="baseline", seed=seed)
    return simulate(paper_airframe, scenario, settings, controller=ctrl, plant_cache=_PLANTS)


def test_static_balance_metrics_are_exact(paper_airframe, tmp_path):
    scenario = scenario_from_dict(HOVER_STILL)
    result = _hold_run(paper_airframe, scenario)
    m = compute_metrics(result)
    for key in REQUIRED_METRICS:
        assert key in m, key
    for key in MPC_KEYS:
        assert key in m["mpc"], key
    assert set(m["constraints"]) == {"load_tilt", "joint_range", "thrust", "angular_rate"}
    assert m["stable"] is True and m["diverged"] is False
    assert m["final_position_error_m"] < 1e-9
    assert m["final_attitude_error_rad"] < 1e-6
    # Goal tilt cos(0.6) = 0.8253: 0.0253 from the lower edge, 0.0247 from the upper one.
    assert m["constraints"]["load_tilt"]["min_margin"] == pytest.approx(0.85 - np.cos(0.6), abs=1e-4)
    # Level vehicles under a tilted load: joint cos = tilt cos.
    assert m["constraints"]["joint_range"]["min_margin"] == pytest.approx(np.cos(0.6) - 0.7, abs=1e-4)
    assert m["constraints"]["thrust"]["min_margin"] == pytest.approx(
        paper_airframe.vehicle.max_thrust_N - result.series.thrust_cmd_N[0, 0], rel=1e-9)
    assert m["min_obstacle_clearance_m"] == pytest.approx(2.0, abs=1e-9)
    assert m["max_tube_excursion_ratio"] is None and m["mpc"]["solves"] == 0
    # Vehicles exactly on their commands: Lemma 3's errors vanish.
    tracking = m["attitude_tracking"]
    assert tracking["delta_R_configured"] == paper_airframe.disturbance_bounds.attitude_tracking_delta_R
    assert tracking["delta_R_max"] < 1e-9 and tracking["force_error_max_N"] < 1e-6
    assert m["simulated_s"] == pytest.approx(3.0)
    assert result.series.t_s.shape == (301,)
    json.dumps(m)  # JSON-ready
    save_series(tmp_path / "timeseries.npz", result)
    write_json_atomic(tmp_path / "metrics.json", m)
    data = np.load(tmp_path / "timeseries.npz")
    assert data["position_m"].shape == (301, 3) and int(data["seed"]) == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["stable"] is True


def test_disturbed_open_loop_is_not_stable_and_is_seeded(paper_airframe):
    data = copy.deepcopy(HOVER_STILL)
    data["disturbance"] = {"vehicle_rad_s2": 1.0, "load_m_s2": 1.0, "load_rad_s2": 1.0}
    scenario = scenario_from_dict(data)
    a, b = compute_metrics(_hold_run(paper_airframe, scenario, 5)), compute_metrics(_hold_run(paper_airframe, scenario, 5))
    c = compute_metrics(_hold_run(paper_airframe, scenario, 6))
    # Nobody controls the load: the disturbances push it away, the metrics must say so.
    assert a["stable"] is False and a["final_position_error_m"] > 0.15
    assert a["final_position_error_m"] == b["final_position_error_m"]
    assert c["final_position_error_m"] != a["final_position_error_m"]


def test_figures_are_written(paper_airframe, tmp_path):
    from mavts_plant.study.plots import write_figures
    result = _hold_run(paper_airframe, scenario_from_dict(HOVER_STILL))
    paths = write_figures(result, tmp_path)
    names = {p.name for p in paths}
    assert {"path_3d.png", "position.png", "tilt_band.png", "joint_range.png", "thrust.png",
            "vehicle1_attitude.png", "attitude_error.png", "clearance_tube.png"} <= names
    for p in paths:
        assert p.stat().st_size > 5000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tube_mpc_short_paper_like_run_reaches_the_goal_inside_its_tube(paper_airframe):
    """Closed loop of Algorithm 1 on the full plant (seeded, 8 s): goal reached, constraints and tube held.

    At the paper's default actuator time constant T_a = 0.041 s (docs/study_results.md).
    """
    scenario = load_scenario("short")
    settings = SimulationSettings(controller="tube_mpc", seed=1)
    m = compute_metrics(simulate(paper_airframe, scenario, settings, plant_cache=_PLANTS))
    assert m["stable"], m
    assert m["final_position_error_m"] <= 0.15 and m["final_attitude_error_rad"] <= 0.1
    for name, c in m["constraints"].items():
        assert not c["violated"], (name, c)
    assert m["min_obstacle_clearance_m"] > 0.0
    assert m["max_tube_excursion_ratio"] <= 1.0
    assert m["mpc"]["solves"] >= 80 and m["mpc"]["median_solve_ms"] is not None


def test_baseline_crosses_the_paper_obstacle(paper_airframe):
    """Section 5.2: the baseline (no constraint handling) flies through the obstacle at p0(0)/2."""
    scenario = scenario_from_dict({**yaml.safe_load((Path(__file__).resolve().parents[1] / "mavts_plant"
                                                     / "mavts_plant" / "scenarios" / "paper.yaml").read_text()),
                                   "duration_s": 6.0})
    m = compute_metrics(simulate(paper_airframe, scenario, SimulationSettings(controller="baseline", seed=2),
                                 plant_cache=_PLANTS))
    assert m["min_obstacle_clearance_m"] < 0.0
    assert m["mpc"]["solves"] == 0 and m["max_tube_excursion_ratio"] is None


@pytest.mark.slow
def test_sim_cli_writes_metrics_series_and_figures(tmp_path):
    out = tmp_path / "run"
    proc = run_module("mavts_plant.study.sim_cli", "--scenario", "hover", "--controller", "baseline", "--seed", "4",
                      "--actuator-tau", "0.021", "--out", str(out), "--plots", timeout_s=300)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    for key in REQUIRED_METRICS:
        assert key in m, key
    assert m["seed"] == 4 and m["controller"] == "baseline" and m["actuator_time_constant_s"] == 0.021
    assert m["config"] == "paper_6quad" and m["scenario"] == "hover" and m["duration_s"] == 5.0
    assert (out / "timeseries.npz").stat().st_size > 0
    assert len(list(out.glob("*.png"))) == 8 and set(m["figures"]) == {p.name for p in out.glob("*.png")}
    assert "sim hover/baseline" in proc.stderr  # the progress line


def test_bench_plant_only_writes_the_figures_json(tmp_path):
    from mavts_plant.study.bench_sim import main
    path = tmp_path / "bench.json"
    assert main(["--plant-only", "--json", str(path)]) == 0
    figures = json.loads(path.read_text())["figures"]
    assert set(figures) == {"plant_real_time_factor", "plant_step_us"}
    for f in figures.values():
        assert f["value"] > 0.0 and isinstance(f["unit"], str) and f["target"]


@pytest.mark.slow  # the paper's whole scenario on the full plant
def test_tube_mpc_paper_scenario_at_the_paper_actuator_time_constant(paper_airframe):
    """The paper's 20 s scenario as printed (start tilt 0.8442), T_a = 0.041 s, seed 0.

    Goal reached within c1, c2; obstacle kept clear; the COM inside its tube; every
    constraint held (docs/study_results.md).
    """
    m = compute_metrics(simulate(paper_airframe, load_scenario("paper"),
                                 SimulationSettings(controller="tube_mpc", seed=0), plant_cache=_PLANTS))
    assert m["stable"], m
    assert m["min_obstacle_clearance_m"] > 0.0
    assert m["max_tube_excursion_ratio"] <= 1.0
    assert m["constraints_fulfilled"], m["constraints"]


def test_attitude_tracking_metrics_measure_lemma_3(paper_airframe):
    """A known tilt error of vehicle 1 gives |(R_1 - R_bar_1) e3| = 2 sin(theta/2) and |dF| = T_1 times that."""
    from mavts_controller.so3 import exp_so3
    result = _hold_run(paper_airframe, scenario_from_dict(HOVER_STILL))
    theta = 0.1
    s = result.series
    s.vehicle_rotation[:, 0] = np.einsum("tij,jk->tik", s.vehicle_rotation_cmd[:, 0], exp_so3([theta, 0.0, 0.0]))
    tracking = compute_metrics(result)["attitude_tracking"]
    chord = 2.0 * np.sin(theta / 2.0)
    assert tracking["delta_R_max"] == pytest.approx(chord, rel=1e-9)
    assert tracking["delta_R_p99"] == pytest.approx(chord, rel=1e-9)  # 1 of 6 vehicles, all the time
    T_1 = float(s.thrust_cmd_N[0, 0])
    assert tracking["force_error_max_N"] == pytest.approx(T_1 * chord, rel=1e-9)
    assert tracking["force_error_window_max_N"] == pytest.approx(T_1 * chord, rel=1e-9)  # constant error
    n, T_m = s.thrust_cmd_N.shape[1], paper_airframe.vehicle.max_thrust_N
    assert tracking["delta_R_equivalent_force"] == pytest.approx(T_1 * chord / (n * T_m), rel=1e-9)
    assert tracking["torque_error_max_Nm"] > 0.0


def test_offline_controller_sees_the_scenario_like_the_hil_node(prototype_airframe):
    """One conversion for both: the scenario's band, rate bound and L_c, and a wrench set for that band."""
    from mavts_controller.controller_setup import airframe_with_state_limits
    from mavts_plant.study.controllers import airframe_for_scenario, build_controller

    prototype = prototype_airframe
    realised = load_scenario("hil_demo").realise(0)
    offline = airframe_for_scenario(prototype, realised)
    cons = realised.scenario.constraints
    hil = airframe_with_state_limits(prototype, cons.load_tilt_cos, cons.angular_rate_max_rad_s, cons.joint_cos_min)
    assert (offline.limits, offline.wrench_set, offline.joint_cos_min) == (hil.limits, hil.wrench_set, hil.joint_cos_min)
    assert (offline.wrench_set.hover_tilt_cos_min, offline.wrench_set.hover_tilt_cos_max) == (0.95, 1.0)
    controller = build_controller("tube_mpc", prototype, realised)  # refused before: wrench set for [0.8, 0.85]
    assert controller.airframe.limits.tilt_cos_min == 0.95
