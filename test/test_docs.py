"""The docs agree with the code: generated blocks are current, the README is the front door.

Every figure a doc cites from the model report or a benchmark sits in a block
that ``scripts/mavts docs`` (``mavts_controller.tools.doc_blocks``) writes; a
block whose body differs from what the code gives now fails here.
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest
from mavts_controller.tools import doc_blocks

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
DOCS_WITH_MODEL_FIGURES = ("mavts_controller/docs/nmpc.md", "mavts_controller/docs/model_and_sets.md",
                           "mavts_plant/docs/scenarios.md")


@pytest.fixture(scope="module")
def renderer() -> doc_blocks.Renderer:
    return doc_blocks.Renderer(REPO)


def test_every_generated_block_is_current(renderer):
    stale = {str(p.relative_to(REPO)): doc_blocks.stale_blocks(p.read_text(), renderer)
             for p in doc_blocks.repo_docs(REPO)}
    stale = {path: specs for path, specs in stale.items() if specs}
    assert not stale, f"regenerate with `scripts/mavts docs`: {stale}"


@pytest.mark.parametrize("name", DOCS_WITH_MODEL_FIGURES)
def test_docs_quoting_the_model_report_carry_generated_blocks(name):
    specs = [m.group("spec") for m in doc_blocks.BLOCK.finditer((REPO / name).read_text())]
    assert any(spec.startswith("model ") for spec in specs), name


def test_a_changed_figure_is_caught(renderer):
    text = (REPO / "mavts_controller/docs/nmpc.md").read_text()
    match = re.search(r"(`nmpc\.tilt_cos_band` \| )\[([0-9.]+), ", text)
    assert match, "nmpc.md shows the NMPC's tilt band"
    edited = text.replace(match.group(0), f"{match.group(1)}[0.81, ", 1)
    assert doc_blocks.stale_blocks(edited, renderer) != []
    assert doc_blocks.updated(edited, renderer) == text


def test_the_nmpc_band_shown_is_the_report_band(renderer):
    from mavts_controller.tools import model_report
    rep = model_report.build_report("paper_6quad")
    text = (REPO / "mavts_controller/docs/nmpc.md").read_text()
    lo, hi = rep["nmpc"]["tilt_cos_band"]
    assert f"| `nmpc.tilt_cos_band` | [{lo:.4g}, {hi:.4g}] |" in text


def test_bench_block_renders_the_json(tmp_path):
    (tmp_path / "b.json").write_text(json.dumps({
        "figures": {"solve_ms": {"value": 1.23456, "unit": "ms", "target": "<= 2"}},
        "seed": 3, "extra": {"load_average": 0.5}}))
    body = doc_blocks.Renderer(tmp_path).render("bench b.json")
    assert "| `solve_ms` | 1.23 | ms | <= 2 |" in body
    assert "seed 3" in body and "load_average 0.5" in body


def test_campaign_and_guarantee_blocks_render_a_summary(tmp_path):
    row = {"actuator_time_constant_s": 0.041, "trials": 4, "stable": 4, "constraints_fulfilled": 3,
           "worst_max_tube_excursion_ratio": 0.5, "p99_max_tube_excursion_ratio": 0.4,
           "worst_max_attitude_tube_excursion_ratio": 0.25, "p99_max_attitude_tube_excursion_ratio": 0.2,
           "worst_wrench_outside_admissible_fraction": 0.05, "p99_wrench_outside_admissible_fraction": 0.04,
           "worst_max_wrench_outside_admissible.force_N": 12.5, "worst_max_wrench_outside_admissible.torque_Nm": 0.0,
           "attitude_tracking": {"worst_delta_R_p99": 0.25}, "worst_min_obstacle_clearance_m": 0.2154,
           "worst_margins": {"load_tilt": -0.000012, "joint_range": 0.01153}}
    (tmp_path / "s.json").write_text(json.dumps({"rows": [row], "trials_per_tau": 4, "seeds": [0, 3],
                                                 "scenario": "paper", "cluster": "LocalCluster(2 workers)",
                                                 "wall_time_s": 10.0}))
    renderer = doc_blocks.Renderer(tmp_path)
    body = renderer.render("campaign s.json")
    assert "| 0.041 | 4 | 4 | 3 | 0.25 (0.20) | 0.50 (0.40) | n/a (n/a) |" in body and "12.50 / 0.00" in body
    body = renderer.render("record s.json")
    assert "| 0.041 | 50 / 50 | 4 | 4 | 3 | 0.215 | n/a | n/a | -0.00001 / +0.0115 | n/a | 0.250 |" in body
    assert "4 trials (seeds 0-3 per T_a, scenario paper, 2 workers): wall time 10 s (5.00 s per trial and worker)." in body
    with_set = {"rows": [dict(row, set={"airframe.mpc.options.tilt_margin": 0.0225}),
                         dict(row, actuator_time_constant_s=0.09, set={"airframe.mpc.options.tilt_entry_edges": "near"})],
                "seeds": [0, 3], "scenario": "paper"}
    (tmp_path / "set.json").write_text(json.dumps(with_set))
    assert "| set | T_a [s] |" in renderer.render("record set.json")
    assert "| tilt_margin 0.0225 | 0.041 | 50 / 50 | 4 |" in renderer.render("record set.json")
    assert "| tilt_entry_edges near | 0.090 | — | 4 |" in renderer.render("record set.json"), "not a T_a of the paper"
    with_set["scenario"] = "paper_fig7"  # the record is 5.1.1's scenario's: no paper column elsewhere
    (tmp_path / "set.json").write_text(json.dumps(with_set))
    assert "| tilt_margin 0.0225 | 0.041 | 4 |" in renderer.render("record set.json")
    body = renderer.render("guarantee paper_6quad s.json")
    from mavts_controller.tools import model_report
    rep = model_report.build_report("paper_6quad", 0.25)
    radius = rep["tube"]["position_m"]
    row = f"| position ‖p̃‖ [m] | {radius:.4g} | none | none | 0.40 / 0.50 | {0.4 * radius:.3g} / {0.5 * radius:.3g} m |"
    assert row in body
    assert "Δ_R 0.25 (measured p99)" in body and "12.5 N / 0 N m outside" in body
    assert f"k2 ≥ {rep['tube_worst_case']['k2_min_all_conditions']:.4g}" in body


@pytest.mark.parametrize("spec, message", [
    ("model paper_6quad tube.no_such_radius", "'tube.no_such_radius'"),
    ("model paper_6quad", "needs 'model CONFIG KEY...'"),
    ("bench missing.json", "no file missing.json"),
    ("weather today", "kind 'weather' unknown"),
    ("campaign missing.json", "no file missing.json"),
    ("guarantee paper_6quad", "needs 'guarantee CONFIG FILE'"),
    ("record", "needs 'record FILE'"),
    ("compare a.json b.json", "needs 'compare FILE'"),
])
def test_bad_block_specs_name_the_problem(renderer, spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        renderer.render(spec)


def test_check_mode_exits_1_on_a_stale_doc(tmp_path, capsys):
    doc = tmp_path / "x.md"
    doc.write_text("<!-- generated: model paper_6quad tube.position_m -->\nold\n<!-- end generated -->\n")
    assert doc_blocks.main(["--check", "--no-nodes", str(doc)]) == 1
    assert "stale" in capsys.readouterr().err
    assert doc_blocks.main(["--no-nodes", str(doc)]) == 0
    assert "`tube.position_m`" in doc.read_text()
    assert doc_blocks.main(["--check", "--no-nodes", str(doc)]) == 0


def _cli_subcommands() -> set[str]:
    loader = importlib.machinery.SourceFileLoader("mavts_cli", str(REPO / "scripts" / "mavts"))
    spec = importlib.util.spec_from_loader("mavts_cli", loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules["mavts_cli"] = module  # dataclasses look their module up while the file runs
    try:
        loader.exec_module(module)
    finally:
        del sys.modules["mavts_cli"]
    return set(module.MODULE_COMMANDS) | {"setup", "test", "demo", "bench", "swarmlink", "ros2", "env"}


def test_readme_is_the_front_door():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    for command in ("scripts/mavts demo", "scripts/mavts test"):
        assert command in text
    table = text.split("## Subcommands", 1)[1].split("\n## ", 1)[0]
    first_cells = [line.split("|")[1] for line in table.splitlines() if line.startswith("| `")]
    listed = {name for cell in first_cells for name in re.findall(r"`([a-z0-9]+)", cell)}
    assert _cli_subcommands() <= listed, f"missing from the subcommand table: {_cli_subcommands() - listed}"
    layout = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    for folder in ("mavts_bringup/", "mpc/", "nodes/", "tools/", "study/", "docs/"):
        assert folder in layout, folder
    for doc in re.findall(r"\]\(([^)#]+\.md)\)", text):
        assert (REPO / doc).is_file(), f"README links to a missing {doc}"


def test_the_lemma_3_figures_the_sets_doc_argues_from_are_the_campaigns():
    """model_and_sets.md argues from the 250-trial campaign's Lemma 3 figures: they are the kept summary's."""
    rows = json.loads((REPO / "docs" / "results" / "campaign_paper_250.json").read_text())["rows"]

    def worst(key: str) -> float:
        return max(r["attitude_tracking"][key] for r in rows)
    text = " ".join((REPO / "mavts_controller" / "docs" / "model_and_sets.md").read_text().split())
    assert f"‖(R_i − R̄_i)e3‖ p99 {worst('worst_delta_R_p99'):.2f};" in text
    assert f"equivalent to Δ_R {worst('worst_delta_R_equivalent_torque'):.3f};" in text
    assert (f"up to {worst('worst_force_error_window_max_N'):.0f} N, equivalent to Δ_R "
            f"{worst('worst_delta_R_equivalent_force'):.2f}.") in text


def test_the_stability_limit_the_study_doc_states_is_the_sweeps():
    summary = json.loads((REPO / "docs" / "results" / "campaign_paper_sweep.json").read_text())
    first = summary["first_unstable_actuator_time_constant_s"]
    held = max(r["actuator_time_constant_s"] for r in summary["rows"] + summary["sweep_rows"]
               if r["stable"] == r["trials"] and r["actuator_time_constant_s"] < first)
    text = " ".join((REPO / "mavts_plant" / "docs" / "study_results.md").read_text().split())
    assert f"Ours holds to T_a = {held:g} s and is lost at {first:g} s" in text


def test_compare_block_renders_one_column_per_controller(tmp_path):
    def run(controller: str, clearance: float) -> dict:
        margin = {"min_margin": -0.07, "violated": True}
        return {"controller": controller, "stable": controller == "tube_mpc", "constraints_fulfilled": False,
                "min_obstacle_clearance_m": clearance, "position_overshoot_m": 0.0, "final_position_error_m": 0.03,
                "final_attitude_error_rad": 0.02, "max_tube_excursion_ratio": None, "actuator_time_constant_s": 0.041,
                "constraints": {k: margin for k in ("load_tilt", "joint_range", "thrust", "angular_rate")}}
    (tmp_path / "c.json").write_text(json.dumps({"seed": 1, "scenario": "paper", "config": "paper_6quad",
                                                 "runs": {"baseline": run("baseline", -1.3921),
                                                          "tube_mpc": run("tube_mpc", 0.2444)}}))
    body = doc_blocks.Renderer(tmp_path).render("compare c.json")
    assert "|  | baseline | tube_mpc |" in body
    assert "| min obstacle clearance [m] | -1.392 | 0.244 |" in body
    assert "| stable / constraints fulfilled | False / False | True / False |" in body
    assert "| margins tilt / joint / thrust / rate | -0.070 / -0.070 / -0.070 / -0.070 |" in body
    assert "Scenario paper, seed 1, T_a 0.041 s." in body


@pytest.mark.parametrize("name", ["record_joint_cone_0.72_seeds_0-49.json", "record_joint_cone_0.72_seeds_5000-5049.json"])
def test_the_narrower_joint_cone_rows_hold_the_papers_cone_as_the_study_doc_says(name):
    """study_results.md item 4: judged against 0.72, every row's worst joint margin is above -0.02 and every
    other worst margin positive, so every trial holds the paper's 0.7."""
    summary = json.loads((REPO / "docs" / "results" / name).read_text())
    assert {r["set"]["scenario.constraints.joint_cos_min"] for r in summary["rows"]} == {0.72}
    for row in summary["rows"]:
        margins = row["worst_margins"]
        assert margins["joint_range"] > -0.02 and row["stable"] == row["trials"], row["actuator_time_constant_s"]
        assert all(margins[k] > 0.0 for k in ("load_tilt", "thrust", "angular_rate")), row["actuator_time_constant_s"]
        assert row["worst_min_obstacle_clearance_m"] > 0.0
