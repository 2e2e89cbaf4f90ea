"""The parameter tables of docs/nodes.md are what the nodes declare (generated, never edited by hand)."""
from __future__ import annotations

from pathlib import Path

import pytest

from support.project import REPO, run_module

NODE_DOC = REPO / "docs" / "nodes.md"


def test_node_doc_parameter_tables_are_current(ros_env: dict[str, str]) -> None:
    result = run_module("mavts_controller.nodes.node_param_docs", env=ros_env)
    assert result.returncode == 0, result.stderr
    doc = NODE_DOC.read_text()
    assert result.stdout in doc, "regenerate: python -m mavts_controller.nodes.node_param_docs --write docs/nodes.md"
    for name in ("tilt_cos_min", "feedback_rate_hz", "can_log_path", "actuator_time_constant_s", "rate_hz",
                 "goal_position_m", "settle_s"):
        assert f"`{name}`" in doc
    for executable in ("decision", "controller", "plant", "swarmlink", "vehicle_bridge", "operator", "recorder"):
        assert f"### `{executable}` (" in doc


@pytest.mark.slow
def test_check_mode_flags_a_stale_table(ros_env: dict[str, str], tmp_path: Path) -> None:
    stale = tmp_path / "nodes.md"
    stale.write_text(NODE_DOC.read_text().replace("`feedback_rate_hz` | `100.0`", "`feedback_rate_hz` | `99.0`"))
    command = ["mavts_controller.nodes.node_param_docs", "--check", "--write"]
    bad = run_module(*command, str(stale), env=ros_env)
    assert bad.returncode == 1 and "stale" in bad.stderr
    good = run_module(*command, str(NODE_DOC), env=ros_env)
    assert good.returncode == 0, good.stderr
