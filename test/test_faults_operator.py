"""The operator row of the fault table against the decision node (its own process) and a stand-in plant."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # a decision node run of ~15 s

from ros_harness import rclpy  # noqa: E402,F401 - where rclpy is missing the module fails, saying why

from mavts_bringup.faults import hil_operator  # noqa: E402
from mavts_bringup.faults.model import FaultContext  # noqa: E402


def test_bad_operator_input_is_refused_and_the_reference_holds(ros_env: dict[str, str], tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    for key in ("ROS_DOMAIN_ID", "AMENT_PREFIX_PATH", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, ros_env[key])
    result = hil_operator.run(FaultContext(out_dir=tmp_path, seed=0))
    seen = json.loads((tmp_path / "observations.json").read_text())
    assert result.passed, (result.detail, seen)
    # Every bad input refused with its own reason, within the stated bound.
    for name, entry in seen["inputs"].items():
        assert entry["verdict_s"] is not None and entry["verdict_s"] <= hil_operator.VERDICT_BOUND_S, (name, entry)
    assert result.detection_time_s <= hil_operator.VERDICT_BOUND_S
    flood = seen["flood"]
    assert flood["seconds"] <= 1.5 * hil_operator.FLOOD_S and flood["accepted_events"] == 0
    assert 0 < flood["refused_events"] <= hil_operator.FLOOD_COUNT
    assert flood["max_reference_gap_s"] <= hil_operator.REFERENCE_GAP_BOUND_S
    assert flood["rss_after_kib"] - flood["rss_before_kib"] <= hil_operator.RSS_GROWTH_BOUND_KIB
    assert seen["recovery_s"] is not None and seen["alive"]
