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
