"""Sensor rows of the fault table: the controller node fed corrupt, delayed or no load/state samples."""
from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # each row is a controller node run of ~10 s
from ros_harness import rclpy  # noqa: E402,F401 - where rclpy is missing the module fails, saying why

from mavts_bringup.faults import sim_sensor  # noqa: E402
from mavts_bringup.faults.model import FaultContext  # noqa: E402


@pytest.mark.parametrize("case", sim_sensor.CASES, ids=[c.name for c in sim_sensor.CASES])
def test_sensor_faults_are_rejected_and_reported(case, ros_env: dict[str, str], tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    for key, value in ros_env.items():  # the injector and the node it starts share this private domain
        monkeypatch.setenv(key, value)
    result = case.run(FaultContext(out_dir=tmp_path, seed=0))
    assert result.injected and result.detected, result.detail
    bound = sim_sensor.STOP_DETECTION_BOUND_S if case.name == "sensor_stopped" else sim_sensor.DETECTION_BOUND_S
    assert result.detection_time_s <= bound
    assert result.lost == 0, "a setpoint was computed from a rejected sample"
    assert result.behaviour_held and result.recovered, result.detail
