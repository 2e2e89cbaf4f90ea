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
           "attitude_tracking": {"worst_delta_R_p99": 0.25}}
    (tmp_path / "s.json").write_text(json.dumps({"rows": [row], "trials_per_tau": 4, "seeds": [0, 3],
                                                 "scenario": "paper"}))
    renderer = doc_blocks.Renderer(tmp_path)
    body = renderer.render("campaign s.json")
    assert "| 0.041 | 4 | 4 | 3 | 0.25 (0.20) | 0.50 (0.40) | n/a (n/a) |" in body and "12.50 / 0.00" in body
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
