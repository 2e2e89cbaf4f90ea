"""The load-state plausibility check: every reason it rejects for, and the motion it lets through."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavts_controller.so3 import exp_so3
from mavts_controller.state_check import REASONS, LoadStateCheck, StateCheckLimits

PERIOD_S = 0.01


def stream(check: LoadStateCheck, n: int, t0_s: float = 0.0, v_m_s: float = 2.0, w_rad_s: float = 0.5):
    """n samples of a load moving at v along x and turning at w about z, each checked on arrival."""
    verdicts = []
    for k in range(n):
        t = t0_s + k * PERIOD_S
        verdicts.append(check.check(np.array([v_m_s * t, 0.0, -2.0]), exp_so3(np.array([0.0, 0.0, w_rad_s * t])),
                                    np.array([v_m_s, 0.0, 0.0]), np.array([0.0, 0.0, w_rad_s]), t, t + 0.002))
    return verdicts


def test_a_moving_load_is_accepted() -> None:
    check = LoadStateCheck()
    assert all(v.accepted for v in stream(check, 300))
    assert check.rejected_total == 0 and check.accepted_count == 300


@pytest.mark.parametrize("reason, change", [
    ("non_finite", lambda p, R, v, w, s: (p * math.nan, R, v, w, s)),
    ("not_rotation", lambda p, R, v, w, s: (p, 1.1 * R, v, w, s)),
    ("not_monotonic", lambda p, R, v, w, s: (p, R, v, w, s - 0.02)),
    ("stale", lambda p, R, v, w, s: (p, R, v, w, s)),  # arrives 0.2 s late (below)
    ("position_step", lambda p, R, v, w, s: (p + np.array([0.0, 0.0, 10.0]), R, v, w, s)),
    ("attitude_step", lambda p, R, v, w, s: (p, R @ np.diag([1.0, -1.0, -1.0]), v, w, s)),
    ("velocity_step", lambda p, R, v, w, s: (p, R, v + 3.0, w, s)),
    ("rate_step", lambda p, R, v, w, s: (p, R, v, w + 3.0, s)),
])
def test_each_fault_is_rejected_with_its_reason(reason: str, change) -> None:
    check = LoadStateCheck()
    stream(check, 10)
    t = 10 * PERIOD_S
    good = (np.array([2.0 * t, 0.0, -2.0]), exp_so3(np.array([0.0, 0.0, 0.5 * t])), np.array([2.0, 0.0, 0.0]),
            np.array([0.0, 0.0, 0.5]), t)
    p, R, v, w, s = change(*good)
    verdict = check.check(p, R, v, w, s, t + (0.2 if reason == "stale" else 0.002))
    assert not verdict.accepted and verdict.reason == reason, verdict
    assert check.rejected[reason] == 1 and verdict.consecutive_rejections == 1 and not verdict.lost
    later = t + PERIOD_S  # the next good sample is taken again
    assert check.check(good[0] + 2.0 * PERIOD_S * np.array([1.0, 0.0, 0.0]), exp_so3(np.array([0.0, 0.0, 0.5 * later])),
                       good[2], good[3], later, later + 0.002).accepted


def test_consecutive_rejections_mark_the_stream_lost_and_a_good_sample_ends_it() -> None:
    check = LoadStateCheck(StateCheckLimits(max_consecutive_rejections=3))
    stream(check, 5)
    t = 5 * PERIOD_S
    bad = [check.check(np.array([2.0 * t, 0.0, 8.0]), np.eye(3), np.zeros(3), np.zeros(3), t + k * PERIOD_S,
                       t + k * PERIOD_S) for k in range(3)]
    assert [v.lost for v in bad] == [False, False, True]
    assert check.consecutive_rejections == 3
    back = stream(check, 1, t0_s=t + 3 * PERIOD_S)[0]
    assert back.accepted and check.consecutive_rejections == 0


def test_a_resumed_stream_is_accepted_when_the_motion_fits_the_gap() -> None:
    check = LoadStateCheck()
    stream(check, 5, v_m_s=0.0, w_rad_s=0.0)
    # 0.5 s without samples, then 1 m lower: within a_max t^2 / 2 = 2.45 m
    verdict = check.check(np.array([0.0, 0.0, -1.0]), np.eye(3), np.array([0.0, 0.0, 2.0]), np.zeros(3), 0.54, 0.54)
    assert verdict.accepted, verdict


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="state_check.max_age_s = -1.0 must be finite and > 0"):
        StateCheckLimits(max_age_s=-1.0)
    assert REASONS[0] == "non_finite"


def test_the_fault_doc_states_the_thresholds_in_use() -> None:
    from mavts_controller.mpc.worker import MAX_RESTARTS
    from support.project import REPO

    doc = " ".join((REPO / "mavts_bringup" / "docs" / "faults.md").read_text().split())
    lim = StateCheckLimits()
    assert "a_max = 2g" in doc and lim.max_accel_m_s2 == pytest.approx(2 * 9.81)
    assert f"α_max = {lim.max_angular_accel_rad_s2:.0f} rad/s²" in doc
    assert f"+ {lim.position_noise_m} m" in doc and f"+ {lim.attitude_noise_rad} rad" in doc
    assert f"at most {lim.max_age_s} s old" in doc
    assert f"{['', 'one', 'two', 'three', 'four'][lim.max_consecutive_rejections]} in a row" in doc
    assert f"`MAX_RESTARTS` = {MAX_RESTARTS}" in doc


def test_the_sensor_rows_count_the_loss_the_check_declares() -> None:
    from mavts_bringup.faults import sim_sensor

    assert sim_sensor.LOSS_REJECTIONS == StateCheckLimits().max_consecutive_rejections
