"""docs/parameters.md is what the nodes declare (generated, never edited by hand)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parent.parent


def test_parameter_doc_is_current(ros_env: dict[str, str]) -> None:
    result = subprocess.run([sys.executable, "-m", "mavts_controller.node_param_docs"], env=ros_env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    committed = (REPO / "docs" / "parameters.md").read_text()
    assert result.stdout == committed, "regenerate: python -m mavts_controller.node_param_docs > docs/parameters.md"
    for name in ("tilt_cos_min", "feedback_rate_hz", "can_log_path", "actuator_time_constant_s", "rate_hz"):
        assert f"`{name}`" in committed
