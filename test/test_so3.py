"""SO(3) tools: exactness near identity and pi, round trips, seeded samples."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavts_controller import so3

RNG_SEED = 20261213


def _random_rotvecs(n, max_angle=np.pi, seed=RNG_SEED):
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0.0, max_angle, size=(n, 1))


def test_hat_vee_roundtrip_and_cross_product():
    rng = np.random.default_rng(RNG_SEED)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(so3.hat(a) @ b, np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(so3.vee(so3.hat(a)), a, atol=0)
    with pytest.raises(ValueError, match="shape"):
        so3.hat([1.0, 2.0])


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 1e-5, 1e-4, 1e-3, 0.5, 2.0, np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9, np.pi])
def test_exp_log_roundtrip_at_critical_angles(angle):
    rng = np.random.default_rng(RNG_SEED)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    v = angle * axis
    R = so3.exp_so3(v)
    assert so3.is_rotation(R, tol=1e-14)
    w = so3.log_so3(R)
    if angle < np.pi - 1e-12:
        np.testing.assert_allclose(w, v, atol=4e-15 if angle < 1.0 else 1e-9)
    else:  # at pi, +axis and -axis are the same rotation
        assert np.isclose(np.linalg.norm(w), np.pi, atol=1e-12)
        np.testing.assert_allclose(so3.exp_so3(w), R, atol=1e-12)


def test_exp_of_tiny_vectors_is_exact_to_first_and_second_order():
    v = np.array([1e-9, -2e-9, 3e-9])
    R = so3.exp_so3(v)
    expected = np.eye(3) + so3.hat(v) + 0.5 * so3.hat(v) @ so3.hat(v)
    np.testing.assert_allclose(R, expected, atol=1e-24, rtol=0)


def test_log_near_pi_matches_series_reference():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    for eps in (1e-9, 1e-7, 1e-5):
        angle = np.pi - eps
        w = so3.log_so3(so3.exp_so3(angle * axis))
        np.testing.assert_allclose(w, angle * axis, atol=5e-9)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.floats(-np.pi, np.pi, allow_nan=False), min_size=3, max_size=3))
def test_exp_log_property(v):
    v = np.array(v)
    if np.linalg.norm(v) >= np.pi - 1e-6:
        v = v * (np.pi - 1e-3) / np.linalg.norm(v)
    R = so3.exp_so3(v)
    assert so3.is_rotation(R, tol=1e-12)
    np.testing.assert_allclose(so3.log_so3(R), v, atol=1e-9)


def test_attitude_error_and_trace_error():
    for v in _random_rotvecs(50):
        R_d = so3.exp_so3(_random_rotvecs(1, seed=int(1e3 * abs(v[0])) + 1)[0])
        R = R_d @ so3.exp_so3(v)
        theta = np.linalg.norm(v)
        e = so3.attitude_error(R, R_d)
        assert np.isclose(np.linalg.norm(e), np.sin(theta), atol=1e-12)
        assert np.isclose(so3.trace_error(R, R_d), 1.0 - np.cos(theta), atol=1e-12)
    small = np.array([1e-4, -2e-4, 3e-4])
    R_d = so3.exp_so3([0.3, -0.2, 0.1])
    np.testing.assert_allclose(so3.attitude_error(R_d @ so3.exp_so3(small), R_d), -small, atol=1e-11)
    assert so3.trace_error(R_d, R_d) == pytest.approx(0.0, abs=1e-15)


def test_project_to_so3_is_nearest_rotation():
    rng = np.random.default_rng(RNG_SEED)
    R = so3.exp_so3([0.4, 0.1, -0.7])
    M = R + 1e-3 * rng.normal(size=(3, 3))
    P = so3.project_to_so3(M)
    assert so3.is_rotation(P, tol=1e-13)
    assert np.linalg.norm(P - M) <= np.linalg.norm(R - M) + 1e-15
    reflected = np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(so3.project_to_so3(reflected)) > 0
    with pytest.raises(ValueError, match="finite"):
        so3.project_to_so3(np.full((3, 3), np.nan))


def test_quaternion_roundtrip_all_angles():
    for v in np.vstack([_random_rotvecs(200), [[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [0, 0, 0]]]):
        R = so3.exp_so3(v)
        q = so3.quaternion_from_rotation(R)
        assert q[0] >= 0.0
        assert np.isclose(np.linalg.norm(q), 1.0)
        np.testing.assert_allclose(so3.rotation_from_quaternion(q), R, atol=1e-13)
    # A known case: 90 deg about z.
    q = so3.quaternion_from_rotation(so3.exp_so3([0, 0, np.pi / 2]))
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)
    with pytest.raises(ValueError, match="non-zero"):
        so3.rotation_from_quaternion([0, 0, 0, 0])


def test_rotation_angle_robust():
    assert so3.rotation_angle(so3.exp_so3([0, 0, 1e-10])) == pytest.approx(1e-10, rel=1e-6)
    assert so3.rotation_angle(so3.exp_so3([0, np.pi - 1e-9, 0])) == pytest.approx(np.pi - 1e-9, abs=1e-12)
