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


@pytest.mark.parametrize("spec, message", [
    ("model paper_6quad tube.no_such_radius", "'tube.no_such_radius'"),
    ("model paper_6quad", "needs 'model CONFIG KEY...'"),
    ("bench missing.json", "no file missing.json"),
    ("weather today", "kind 'weather' unknown"),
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
