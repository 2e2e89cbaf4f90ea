"""Scenario files: keys, randomisation (z4 as a yaw), admissibility, bad input, CLI exit codes."""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from mavts_controller.so3 import exp_so3
from mavts_plant.scenario import SCENARIO_NAMES, load_scenario, scenario_from_dict
from support.paper import PAPER_GOAL_ROTATION
from support.project import UNKNOWN_NAMES, assert_refused_before_writing, call_main, run_module

PAPER_DICT = {
    "name": "t", "duration_s": 20.0,
    "initial": {"position_m": [2.0, 0.0, 10.0], "rotation_vector_rad": [0.4, 0.4, 0.0]},
    "goal": {"position_m": [0.0, 0.0, 0.0], "rotation_vector_rad": [-0.4243, -0.4243, 0.0]},
    "obstacles": [{"center_m": "midpoint", "radius_m": 1.5}],
    "constraints": {"load_tilt_cos": [0.8, 0.85], "joint_cos_min": 0.7, "angular_rate_max_rad_s": 1.0},
    "disturbance": {"vehicle_rad_s2": 1.0, "load_m_s2": 1.0, "load_rad_s2": 1.0},
    "randomize": {"position_m": [1.0, 1.0, 1.0], "yaw_rad": 3.14159},
}


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_packaged_scenarios_load_and_realise(name):
    sc = load_scenario(name)
    r = sc.realise(7)
    assert r.seed == 7
    lo, hi = sc.constraints.load_tilt_cos
    assert lo <= r.initial_rotation[2, 2] <= hi


def test_paper_scenario_matches_section_5_1_1():
    sc = load_scenario("paper")
    assert sc.duration_s == 20.0
    assert sc.constraints.load_tilt_cos == (0.8, 0.85)  # Sec. 5.1.1, not Fig. 7's 0.7
    assert sc.constraints.joint_cos_min == 0.7
    np.testing.assert_allclose(exp_so3(sc.goal_rotation_vector_rad), PAPER_GOAL_ROTATION, atol=1e-4)
    for seed in range(20):
        r = sc.realise(seed)
        off = r.initial_position_m - np.array([2.0, 0.0, 10.0])
        assert np.all(off >= 0.0) and np.all(off < 1.0)
        # Obstacle at p0(0)/2 (the goal is the origin).
        np.testing.assert_allclose(r.obstacle_centres_m[0], r.initial_position_m / 2)
        # z4 as a yaw: R0 = Rz(psi) exp(0.4(1,1,0)^) keeps the tilt cos(0.566) = 0.844 for every draw.
        assert r.initial_rotation[2, 2] == pytest.approx(np.cos(0.4 * np.sqrt(2)), abs=1e-12)
        np.testing.assert_allclose(r.initial_rotation,
                                   exp_so3([0, 0, r.initial_yaw_rad]) @ exp_so3([0.4, 0.4, 0.0]), atol=1e-12)
    yaws = [sc.realise(s).initial_yaw_rad for s in range(200)]
    assert min(yaws) < -2.5 and max(yaws) > 2.5


def test_realisation_is_seeded():
    sc = load_scenario("paper")
    a, b, c = sc.realise(3), sc.realise(3), sc.realise(4)
    np.testing.assert_array_equal(a.initial_position_m, b.initial_position_m)
    assert a.initial_yaw_rad == b.initial_yaw_rad
    assert not np.array_equal(a.initial_position_m, c.initial_position_m)


def _modified(path: tuple, value):
    data = copy.deepcopy(PAPER_DICT)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


@pytest.mark.parametrize("path, value, field", [
    (("obstacles",), [{"center_m": "midpoint", "radius_m": -1.5}], "obstacles\\[0\\].radius_m"),
    (("obstacles",), [{"center_m": [0.0, 0.0, 0.5], "radius_m": 1.0}], "goal.position_m .* inside obstacles\\[0\\]"),
    (("duration_s",), -1.0, "duration_s"),
    (("initial", "rotation_vector_rad"), [1.0, 1.0, 0.0], "initial.rotation_vector_rad .*load_tilt_cos"),
    (("goal", "rotation_vector_rad"), [0.0, 0.0, 0.0], "goal.rotation_vector_rad"),
    (("constraints", "load_tilt_cos"), [0.9, 0.8], "load_tilt_cos"),
    (("constraints", "joint_cos_min"), 1.5, "constraints.joint_cos_min"),
    (("disturbance", "load_m_s2"), -1.0, "disturbance.load_m_s2"),
    (("randomize", "position_m"), [1.0, -1.0, 0.0], "randomize.position_m"),
    (("initial", "position_m"), [1.0, 2.0], "initial.position_m"),
    (("tolerances",), {"position_m": 0.5}, "tolerances.position_m"),
])
def test_bad_scenarios_name_the_field(path, value, field):
    with pytest.raises(ValueError, match=field):
        scenario_from_dict(_modified(path, value))


def test_missing_key_is_named():
    data = copy.deepcopy(PAPER_DICT)
    del data["constraints"]
    with pytest.raises(ValueError, match="constraints"):
        scenario_from_dict(data)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.setdefault("tolerances", {}).update(positon_m=0.1),
         r"unknown key 'tolerances.positon_m'; did you mean 'tolerances.position_m'\?"),
        (lambda d: d.update(durations_s=5.0), r"unknown key 'durations_s'; did you mean 'duration_s'\?"),
        (lambda d: d.update(wind=1.0), r"unknown key 'wind' \(known: constraints, "),
        (lambda d: d["obstacles"][0].update(radius=1.0),
         r"unknown key 'obstacles\[0\].radius'; did you mean 'obstacles\[0\].radius_m'\?"),
        (lambda d: d["disturbance"].update(load_m_s=1.0),
         r"unknown key 'disturbance.load_m_s'; did you mean 'disturbance.load_m_s2'\?"),
    ],
)
def test_unknown_keys_are_refused_at_every_level(edit, message):
    data = copy.deepcopy(PAPER_DICT)
    edit(data)
    with pytest.raises(ValueError, match=message):
        scenario_from_dict(data, "paper.yaml")


def test_every_packaged_scenario_key_is_known():
    """The schema is complete: each packaged file passes it (a key the loader reads but the schema lacks fails)."""
    for name in SCENARIO_NAMES:
        load_scenario(name)


def test_unknown_name_and_malformed_yaml(tmp_path):
    with pytest.raises(ValueError, match="neither one of"):
        load_scenario("no_such_scenario")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="malformed YAML"):
        load_scenario(str(bad))


@pytest.mark.parametrize("extra, message", [
    *UNKNOWN_NAMES,
    (["--scenario", "{bad}"], "malformed YAML"),
    (["--scenario", "{neg}"], "radius_m"),
    (["--scenario", "{inside}"], "inside obstacles"),
    (["--seed", "-3"], "seed"),
])
def test_sim_cli_bad_input_exits_2_and_writes_nothing(tmp_path, extra, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    neg = tmp_path / "neg.yaml"
    neg.write_text(yaml.safe_dump(_modified(("obstacles",), [{"center_m": "midpoint", "radius_m": -1.0}])))
    inside = tmp_path / "inside.yaml"
    inside.write_text(yaml.safe_dump(_modified(("obstacles",), [{"center_m": [0, 0, 0], "radius_m": 0.5}])))
    extra = [e.format(bad=bad, neg=neg, inside=inside) for e in extra]
    assert_refused_before_writing("mavts_plant.study.sim_cli", "--controller", "baseline", *extra,
                                  out=tmp_path / "out", message=message)


def test_sim_cli_usage_error_exits_2(tmp_path):
    proc = run_module("mavts_plant.study.sim_cli", "--controller", "pid", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr


def test_sim_cli_out_that_is_a_file_exits_2_and_keeps_it(tmp_path):
    out = tmp_path / "not_a_dir"
    out.write_text("keep")
    proc = call_main("mavts_plant.study.sim_cli", "--scenario", "short", "--controller", "baseline", "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert f"--out {out} exists and is not a directory" in proc.stderr
    assert out.read_text() == "keep"


@pytest.mark.parametrize("extra, message", UNKNOWN_NAMES)
def test_compare_bad_input_exits_2_and_writes_nothing(tmp_path, extra, message):
    assert_refused_before_writing("mavts_plant.study.compare", *extra, out=tmp_path / "out", message=message)
