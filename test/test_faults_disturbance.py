"""Disturbance row of the fault table: a gust beyond the tube's bound, reported and recovered from."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from mavts_bringup.faults import sim_faults
from mavts_bringup.faults.model import FaultContext
from mavts_bringup.faults.sim_harness import Gust
from mavts_plant.disturbance import DisturbanceBounds, DisturbanceGenerator


def test_gust_is_reported_against_the_tube(tmp_path: Path) -> None:
    result = sim_faults.run_gust(FaultContext(out_dir=tmp_path, seed=1))
    assert result.injected and result.detected, result.detail
    assert result.detection_time_s <= sim_faults.GUST_DETECTION_BOUND_S
    assert "obstacle_clearance" in result.detail  # the position tube was left and the loss named
    assert result.behaviour_held and result.recovered, result.detail


def test_the_gust_changes_only_its_window() -> None:
    bounds = DisturbanceBounds()
    plain, wrapped = DisturbanceGenerator(bounds, 3, 7), Gust(DisturbanceGenerator(bounds, 3, 7), 0.5, 0.2, 3.0)
    for k in range(100):
        t = 0.01 * k
        a, b = plain.at(t), wrapped.at(t)
        if 0.5 <= t < 0.7 - 1e-9:
            np.testing.assert_array_equal(b.load_accel_m_s2, [3.0, 3.0, 3.0])
            np.testing.assert_array_equal(b.vehicle_ang_accel_rad_s2, 3.0 * a.vehicle_ang_accel_rad_s2)
        else:
            np.testing.assert_array_equal(b.as_vector(), a.as_vector())
