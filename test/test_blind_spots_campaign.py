"""Campaign counting where the campaign tests do not look: the attitude-tracking columns of a row, the
rows of a campaign from its finished trials (in process, without running one), the first unstable T_a."""
from __future__ import annotations

import argparse
from pathlib import Path

from mavts_plant.study.campaign import Campaign, _first_unstable
from mavts_plant.study.campaign_results import _TRACKING, summarise
from mavts_plant.study.campaign_spec import Combination, Trial
from test_campaign import _metrics


def tracked(seed: int, level: float, delta_R: float) -> dict:
    metrics = _metrics(seed)
    metrics["attitude_tracking"] = {**{k: level + i for i, k in enumerate(_TRACKING)}, "delta_R_configured": delta_R}
    return metrics


def test_the_attitude_tracking_columns_take_the_worst_trial_and_the_configured_bound():
    row = summarise(0.041, [tracked(0, 0.1, 0.05), tracked(1, 0.3, 0.05), _metrics(2)])
    assert row["attitude_tracking"]["delta_R_configured"] == 0.05
    for i, k in enumerate(_TRACKING):
        assert row["attitude_tracking"][f"worst_{k}"] == 0.3 + i, k
    assert summarise(0.041, [_metrics(0), _metrics(1)])["attitude_tracking"] is None
    one = summarise(0.041, [_metrics(0), tracked(1, 0.2, 0.07)])  # one trial with tracking figures
    assert one["attitude_tracking"]["delta_R_configured"] == 0.07


def test_the_rows_of_a_campaign_are_its_finished_trials_per_T_a_and_combination(tmp_path: Path):
    combos = [Combination((), {}, {}), Combination((("scenario.disturbance.load_m_s2", 2.0),), {}, {})]
    args = argparse.Namespace(out=tmp_path, trials=3, seed_base=10)
    campaign = Campaign(args, combos, [])
    finished = [Trial(0.02, combos[0], 12), Trial(0.02, combos[0], 10), Trial(0.04, combos[1], 11)]
    for trial in finished:
        campaign.done[trial.trial_id] = {"metrics": _metrics(trial.seed, stable=trial.seed != 12)}
    rows = campaign.rows([0.02, 0.04])
    assert [(r["actuator_time_constant_s"], r.get("set"), r["trials"]) for r in rows] == [
        (0.02, None, 2), (0.02, {"scenario.disturbance.load_m_s2": 2.0}, 0),
        (0.04, None, 0), (0.04, {"scenario.disturbance.load_m_s2": 2.0}, 1)]
    assert rows[0]["unstable_seeds"] == [12] and rows[0]["stable"] == 1
    assert rows[3]["unstable_seeds"] == [] and rows[3]["stable"] == 1


def test_the_first_unstable_T_a_is_the_first_row_with_an_unstable_trial():
    rows = [{"actuator_time_constant_s": t, "stable": s, "trials": 4} for t, s in ((0.02, 4), (0.04, 3), (0.06, 0))]
    assert _first_unstable(rows) == 0.04
    assert _first_unstable(rows[:1]) is None
