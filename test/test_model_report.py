"""``mavts model`` report: keys, values against independent computations, CLI behaviour."""
import json

import numpy as np
import pytest
from mavts_controller.tools import model_report
from support.project import run_module


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    path = tmp_path_factory.mktemp("rep") / "model.json"
    assert model_report.main(["--config", "paper_6quad", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_json_has_the_documented_keys_and_sane_values(report):
    for key in model_report.JSON_KEYS:
        assert key in report
    assert report["m_t_kg"] == pytest.approx(5.0 + 6 * 1.121)
    assert np.array(report["B"]).shape == (6, 18)
    assert np.array(report["l_m"]).shape == (6, 3)
    assert report["T_m_N"] == pytest.approx(3 * 1.121 * 9.81)
    assert report["L_c"] == 0.7
    for name, value in report["tube"].items():
        assert value > 0.0, name
    assert {"attitude_error", "position_m", "velocity_m_s", "force_N", "torque_Nm", "angular_velocity_rad_s"} <= set(report["tube"])
    assert report["paper"]["tube.position_m"] == 0.3033
    assert report["tightened"]["obstacle_inflation_m"] == pytest.approx(report["tube"]["position_m"])


def test_prints_ours_next_to_paper(capsys):
    assert model_report.main(["--config", "paper_6quad"]) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith("F_m_h_N"))
    assert line.split()[-1] == "35"  # the paper's column
    assert "tube.position_m" in out and "0.3033" in out


def test_cli_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        model_report.main([])
    assert exc.value.code == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    assert model_report.main(["--config", str(bad)]) == 1
    assert "error:" in capsys.readouterr().err


def test_python_dash_m_works():
    proc = run_module("mavts_controller.tools.model_report", "--config", "prototype_3quad")
    assert proc.returncode == 0, proc.stderr
    assert "prototype_3quad" in proc.stdout


def test_nmpc_section_is_what_the_controller_imposes(report):
    from mavts_controller.airframe import load_airframe
    from mavts_controller.algorithm import TubeMpcController
    from mavts_controller.mpc import configure
    airframe = load_airframe("paper_6quad")
    controller = TubeMpcController(airframe, mpc_config=configure.mpc_config(airframe, codegen=False))
    c = controller.constraints
    assert report["nmpc"]["tilt_cos_band"] == pytest.approx([c.tilt_cos_min, c.tilt_cos_max])
    assert report["nmpc"]["omega_bar_max_rad_s"] == pytest.approx(c.omega_max_rad_s)
    assert report["nmpc"]["obstacle_inflation_m"] == pytest.approx(c.obstacle_inflation_m)
    assert report["terminal"] == pytest.approx({"eps_r": c.eps_r, "eps_t": c.eps_t})
    # The tube module's own band is a different policy and is reported under its own name.
    assert report["tightened"]["tilt_cos_band_tube_policy"] != report["nmpc"]["tilt_cos_band"]


def test_the_printed_report_names_both_bands(capsys):
    assert model_report.main(["--config", "paper_6quad"]) == 0
    out = capsys.readouterr().out
    band = next(line for line in out.splitlines() if line.startswith("nmpc.tilt_cos_band "))
    assert "0.82" in band and "0.83" in band
    assert "tightened.tilt_cos_band_tube_policy" in out and "used only without mpc.options.tilt_margin" in out


def test_markdown_table_rows_and_errors(report, capsys):
    assert model_report.main(["--config", "paper_6quad", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("| paper_6quad | key | ours | paper |")
    assert "| position tube (41) | `tube.position_m` |" in out and "| 0.3033 m |" in out
    table = model_report.markdown_table(report, ["M_t_kg_m2", "nmpc.tilt_cos_band"])
    assert "diag(" in table and "[0.82, 0.83]" in table
    with pytest.raises(KeyError, match="tube.nope"):
        model_report.markdown_table(report, ["tube.nope"])


def test_worst_case_tube_names_the_failing_condition_and_the_gain_that_fixes_it(report):
    """5.1.1's bounds (√3 per axis, the vehicles' d_i,t through the joints) and Prop. 1's Δ_R: no tube."""
    import dataclasses

    from mavts_controller.airframe import build_system_model, load_airframe
    from mavts_controller.guarantee import tube_case
    from mavts_controller.wrench_set import admissible_wrench_set

    worst = report["tube_worst_case"]
    bounds = worst["bounds"]
    m_i, n, m_t = 1.121, 6, report["m_t_kg"]
    assert bounds["b_0t_m_s2"] == pytest.approx(np.sqrt(3) * (1.0 + n * m_i / m_t))
    assert worst["delta_R"] == pytest.approx(report["disturbance"]["delta_R_prop1"])
    assert set(worst["cases"]) == {"prop1_delta_R", "configured_delta_R"}
    for case in worst["cases"].values():
        assert case["feasible"] is False and case["margin"] < 0.0
        assert case["failing_condition"] in ("beta2", "beta1", "rate_tube")
    assert worst["feasible"] is False
    # the k2 it names satisfies every condition: the same bounds then give a tube
    case = worst["cases"]["configured_delta_R"]
    af = load_airframe("paper_6quad")
    model = build_system_model(af)
    ws = admissible_wrench_set(model, af)
    assert case["k2"] == af.gains.k2 < case["k2_min_all_conditions"]
    fixed = dataclasses.replace(af, gains=dataclasses.replace(af.gains, k2=1.01 * case["k2_min_all_conditions"]))
    ok = tube_case(model, fixed, ws, case["b_0t_m_s2"], case["b_0r_rad_s2"], case["delta_R"])
    assert ok["feasible"] is True and ok["radii"]["angular_velocity_rad_s"] < af.limits.omega_max_rad_s
    short = dataclasses.replace(af, gains=dataclasses.replace(af.gains, k2=0.99 * case["k2_min_all_conditions"]))
    assert tube_case(model, short, ws, case["b_0t_m_s2"], case["b_0r_rad_s2"], case["delta_R"])["feasible"] is False


def test_input_tightening_reports_what_the_capped_44_leaves(report):
    it = report["input_tightening"]
    ws_h, ws_z, tau = report["F_m_h_N"], report["F_m_z_N"], report["tau_m_Nm"]
    assert it["complete"] is False and it["exact_empty"] is True
    assert it["delta_F_N"] == pytest.approx(report["tube"]["force_N"]) and it["delta_F_N"] > it["force_room_N"]
    assert it["force_room_N"] == pytest.approx(min(ws_h, ws_z)) and it["torque_room_Nm"] == pytest.approx(tau)
    dF, dtau = report["tightened"]["force_tightening_N"], report["tightened"]["torque_tightening_Nm"]
    assert it["remaining_fraction_force"] == pytest.approx(((ws_h - dF) / ws_h) ** 2 * (ws_z - dF) / ws_z)
    assert it["remaining_fraction_torque"] == pytest.approx(((tau - dtau) / tau) ** 3)
    assert 0.0 < it["remaining_fraction_torque"] < it["remaining_fraction_force"] < 1.0
    # no k3, k4 gets Δ_F below m_t W: the L1 norm of the force response is at least its DC gain m_t
    W = report["disturbance"]["translational_W_m_s2"]
    assert it["delta_F_lower_bound_any_k3_k4_N"] == pytest.approx(report["m_t_kg"] * W)
    assert it["delta_F_lower_bound_any_k3_k4_N"] <= it["delta_F_N"]
    assert it["W_max_any_k3_k4_m_s2"] < W and it["W_max_these_gains_m_s2"] < it["W_max_any_k3_k4_m_s2"]


def test_a_measured_delta_r_adds_a_worst_case(tmp_path):
    path = tmp_path / "m.json"
    assert model_report.main(["--config", "paper_6quad", "--measured-delta-r", "0.25", "--json", str(path)]) == 0
    case = json.loads(path.read_text())["tube_worst_case"]["cases"]["measured_delta_R"]
    assert case["delta_R"] == 0.25 and case["feasible"] is False
    assert model_report.main(["--config", "paper_6quad", "--measured-delta-r", "2.5"]) == 1
