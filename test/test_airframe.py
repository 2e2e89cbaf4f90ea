"""Airframe YAML loading, derived system model (8), (13) and bad-input checks."""
import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from mavts_controller.so3 import hat

from mavts_controller import airframe as af

PAPER_POSITIONS = np.array(
    [[0.35, 0, 0], [0.35, -0.45, 0], [-0.35, -0.45, 0], [-0.35, 0, 0], [-0.35, 0.45, 0], [0.35, 0.45, 0]]
)


def _raw(name):
    pkg = Path(af.__file__).parent / "airframes" / f"{name}.yaml"
    return yaml.safe_load(pkg.read_text())


@pytest.mark.parametrize("name", af.AIRFRAME_NAMES)
def test_load_by_name_and_path_agree(name, tmp_path):
    a = af.load_airframe(name)
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(_raw(name)))
    b = af.load_airframe(str(path))
    np.testing.assert_array_equal(a.vehicle_positions_m, b.vehicle_positions_m)
    assert a.gains == b.gains and a.mpc.horizon_steps == 7


def test_paper_6quad_matches_table_2():
    a = af.load_airframe("paper_6quad")
    np.testing.assert_array_equal(a.vehicle_positions_m, PAPER_POSITIONS)
    assert a.vehicle.mass_kg == 1.121 and a.load.mass_kg == 5.0
    np.testing.assert_array_equal(np.diag(a.vehicle.inertia_kg_m2), [0.01, 0.0082, 0.0148])
    assert a.vehicle.max_thrust_N == pytest.approx(3 * 1.121 * 9.81)
    assert a.joint_cos_min == 0.7
    assert (a.mpc.horizon_s, a.mpc.sample_s) == (0.7, 0.1)
    assert a.disturbance_bounds.b_a_rad_s2 == pytest.approx(np.sqrt(3.0))  # vehicles: worst case


def test_load_inertia_from_plate_shape():
    a = af.load_airframe("paper_6quad")
    m, (x, y, z) = 5.0, (0.9, 1.1, 0.02)
    np.testing.assert_allclose(np.diag(a.load.inertia_kg_m2), m / 12 * np.array([y**2 + z**2, x**2 + z**2, x**2 + y**2]))


@pytest.mark.parametrize("name", af.AIRFRAME_NAMES)
def test_system_model_equals_parallel_axis_theorem(name):
    a = af.load_airframe(name)
    s = af.build_system_model(a)
    m_i = a.vehicle.mass_kg
    assert s.m_t_kg == pytest.approx(a.load.mass_kg + a.n * m_i)
    # Independent computation: parallel-axis inertia about the system COM.
    c = s.w_c_m
    J = a.load.inertia_kg_m2 + a.load.mass_kg * (c @ c * np.eye(3) - np.outer(c, c))
    for w in a.vehicle_positions_m:
        d = w - c
        J = J + m_i * (d @ d * np.eye(3) - np.outer(d, d))
    np.testing.assert_allclose(s.M_t_kg_m2, J, atol=1e-12)
    np.testing.assert_allclose(s.M_t_kg_m2 @ s.M_t_inv, np.eye(3), atol=1e-12)
    # B (13): u0 = sum Y_i, sum l_i x Y_i.
    rng = np.random.default_rng(7)
    Y = rng.normal(size=(a.n, 3))
    u = s.B @ Y.ravel()
    np.testing.assert_allclose(u[:3], Y.sum(axis=0), atol=1e-12)
    np.testing.assert_allclose(u[3:], sum(np.cross(l, y) for l, y in zip(s.l_m, Y)), atol=1e-12)
    assert np.linalg.matrix_rank(s.B) == 6


def test_offset_com_is_handled():
    raw = _raw("prototype_3quad")
    raw["vehicle_positions_m"] = [[0.5, 0.0, 0.1], [-0.2, 0.3, 0.1], [-0.2, -0.35, 0.1]]
    a = af.airframe_from_dict(raw)
    s = af.build_system_model(a)
    expected_wc = a.vehicle.mass_kg * np.sum(raw["vehicle_positions_m"], axis=0) / s.m_t_kg
    np.testing.assert_allclose(s.w_c_m, expected_wc)
    np.testing.assert_allclose(s.l_m, np.array(raw["vehicle_positions_m"]) - expected_wc)
    M0 = a.load.inertia_kg_m2
    paper_8 = M0 - sum(a.vehicle.mass_kg * hat(w) @ (hat(w) - hat(s.w_c_m)) for w in a.vehicle_positions_m)
    np.testing.assert_allclose(s.M_t_kg_m2, 0.5 * (paper_8 + paper_8.T), atol=1e-12)


@pytest.mark.parametrize(
    "path, value, match",
    [
        (("vehicle", "mass_kg"), -1.0, r"vehicle.mass_kg must be finite and > 0, got -1.0"),
        (("load", "mass_kg"), 0.0, r"load.mass_kg must be finite and > 0, got 0.0"),
        (("joint_cos_min",), 1.2, r"joint_cos_min \(L_c\) must be in \(0, 1\), got 1.2"),
        (("joint_cos_min",), 0.0, r"joint_cos_min \(L_c\) must be in \(0, 1\), got 0.0"),
        (("vehicle_positions_m",), [[0, 0, 0], [1, 0, 0], [2, 0, 0]], r"collinear.*bound"),
        (("vehicle_positions_m",), [[0, 0, 0], [1, 0, 0]], r"n >= 3"),
        (("gains", "k1"), -2.0, r"gains.k1 must be finite and > 0, got -2.0"),
        (("attitude_gains", "eps"), 0.0, r"attitude_gains.eps must be finite and > 0"),
        (("limits", "tilt_cos_min"), 0.9, r"tilt_cos_min < tilt_cos_max"),
        (("vehicle", "thrust_weight_ratio"), 0.9, r"thrust_weight_ratio must be > 1, got 0.9"),
        (("load", "dimensions_m"), [0.9, -1.0, 0.02], r"load.dimensions_m\[b\] must be finite and > 0"),
        (("mpc", "sample_s"), 0.0, r"mpc.sample_s must be finite and > 0"),
        (("disturbance_bounds", "b_0t_m_s2"), -1.0, r"b_0t_m_s2 must be >= 0, got -1.0"),
    ],
)
def test_bad_yaml_raises_naming_field_value_bound(path, value, match):
    raw = copy.deepcopy(_raw("paper_6quad"))
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(ValueError, match=match):
        af.airframe_from_dict(raw)


def test_unknown_key_and_missing_section_rejected():
    raw = copy.deepcopy(_raw("paper_6quad"))
    raw["gains"]["k_typo"] = 1.0
    with pytest.raises(ValueError, match="unknown key 'gains.k_typo'"):
        af.airframe_from_dict(raw)
    raw = copy.deepcopy(_raw("paper_6quad"))
    raw["gravity_m_s"] = 9.8  # a typo at the top level: refused, not run on the default gravity
    with pytest.raises(ValueError, match="unknown key 'gravity_m_s'; did you mean 'gravity_m_s2'"):
        af.airframe_from_dict(raw)
    raw = copy.deepcopy(_raw("paper_6quad"))
    raw["mpc"]["horizn_s"] = raw["mpc"].pop("horizon_s")
    with pytest.raises(ValueError, match="unknown key 'mpc.horizn_s'; did you mean 'mpc.horizon_s'"):
        af.airframe_from_dict(raw)
    raw = copy.deepcopy(_raw("paper_6quad"))
    del raw["limits"]
    with pytest.raises(ValueError, match="missing section 'limits'"):
        af.airframe_from_dict(raw)
    with pytest.raises(ValueError, match="neither"):
        af.load_airframe("no_such_airframe")


def test_arrays_are_read_only():
    s = af.build_system_model(af.load_airframe("paper_6quad"))
    with pytest.raises(ValueError):
        s.B[0, 0] = 2.0
