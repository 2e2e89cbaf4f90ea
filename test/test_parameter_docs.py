"""The README's parameter tables are what the nodes declare (generated, never edited by hand)."""
from __future__ import annotations

from support.project import REPO, run_module


def test_readme_parameter_tables_are_current(ros_env: dict[str, str]) -> None:
    result = run_module("mavts_controller.nodes.node_param_docs", env=ros_env)
    assert result.returncode == 0, result.stderr
    readme = (REPO / "README.md").read_text()
    assert result.stdout in readme, "regenerate: python -m mavts_controller.nodes.node_param_docs --write README.md"
    for name in ("tilt_cos_min", "feedback_rate_hz", "can_log_path", "actuator_time_constant_s", "rate_hz"):
        assert f"`{name}`" in readme
