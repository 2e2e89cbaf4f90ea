"""SO(3) tools used throughout the control core (paper eq. (3), (19), (22), (A.8)).

All functions take and return numpy arrays. Rotations are 3x3 matrices
``R`` mapping body coordinates to the parent frame (``x_parent = R x_body``).
Rotation vectors are in radians (axis times angle).

Numerics
--------
``exp_so3`` and ``log_so3`` switch to Taylor series near angle 0 and to an
eigen-axis extraction from the symmetric part near angle pi, so both are
exact to machine precision at and near the identity and up to pi.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Below this angle [rad] sin(x)/x and (1-cos x)/x^2 use their Taylor series:
# at 1e-4 the series truncation error (x^4/120 ~ 1e-18) is below eps.
_SMALL_ANGLE_RAD = 1e-4
# Above pi - this [rad] log_so3 recovers the axis from R + R^T, because
# sin(theta) in the skew part has lost its relative precision there.
_NEAR_PI_RAD = 1e-3


def _as_vec3(v: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    return arr


def _as_mat3(m: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(m, dtype=float)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {arr.shape}")
    return arr


def hat(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix of a 3-vector, eq. (3): ``hat(a) @ b = a x b``."""
    a = _as_vec3(v, "v")
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def vee(S: ArrayLike) -> FloatArray:
    """Inverse of :func:`hat`; takes the skew part, so ``vee(hat(a)) == a``.

    Notes
    -----
    For a non-skew input the result is ``vee((S - S^T)/2)``.
    """
    m = _as_mat3(S, "S")
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def exp_so3(rotvec_rad: ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector [rad] (Rodrigues' formula).

    Notes
    -----
    ``R = I + sin(t)/t * hat(a) + (1 - cos t)/t^2 * hat(a)^2`` with ``t = |a|``;
    the coefficients use Taylor series for ``t < 1e-4`` so tiny vectors are exact.
    """
    a = _as_vec3(rotvec_rad, "rotvec_rad")
    theta_sq = float(a @ a)
    theta = np.sqrt(theta_sq)
    if theta < _SMALL_ANGLE_RAD:
        c1 = 1.0 - theta_sq / 6.0
        c2 = 0.5 - theta_sq / 24.0
    else:
        c1 = np.sin(theta) / theta
        c2 = (1.0 - np.cos(theta)) / theta_sq
    A = hat(a)
    return np.eye(3) + c1 * A + c2 * (A @ A)


def rotation_angle(R: ArrayLike) -> float:
    """Eigen-angle of a rotation [rad], in [0, pi], robust at both ends."""
    m = _as_mat3(R, "R")
    cos_t = 0.5 * (np.trace(m) - 1.0)
    sin_t = np.linalg.norm(vee(m))
    return float(np.arctan2(sin_t, cos_t))


def log_so3(R: ArrayLike) -> FloatArray:
    """Rotation vector [rad] of a rotation matrix, angle in [0, pi].

    Notes
    -----
    Uses ``theta = atan2(|vee(R)|, (tr R - 1)/2)`` and ``theta/sin(theta) vee(R)``
    (Taylor for small theta). Near pi the axis comes from the largest column of
    ``(R + R^T)/2 - cos(theta) I = (1 - cos theta) a a^T``; its sign is taken
    from the (small but exact) skew part so the result is continuous.
    """
    m = _as_mat3(R, "R")
    # Scalar arithmetic on Python floats: the same IEEE operations as vee and np.trace,
    # without numpy's per-call dispatch (this runs per vehicle per tick). np.arctan2 stays:
    # numpy's own atan2 differs from libm's (math.atan2) in the last bit.
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = m.tolist()
    w = 0.5 * np.array([r21 - r12, r02 - r20, r10 - r01])
    sin_t = math.sqrt(float(w.dot(w)))  # = np.linalg.norm(w): it also takes the root of w.w
    cos_t = 0.5 * ((r00 + r11 + r22) - 1.0)
    theta = float(np.arctan2(sin_t, cos_t))
    if theta < _SMALL_ANGLE_RAD:
        return (1.0 + theta * theta / 6.0) * w
    if theta < np.pi - _NEAR_PI_RAD:
        return (theta / sin_t) * w
    sym = 0.5 * (m + m.T) - cos_t * np.eye(3)
    col = int(np.argmax(np.diag(sym)))
    axis = sym[:, col] / np.sqrt(max(sym[col, col], np.finfo(float).tiny))
    axis /= np.linalg.norm(axis)
    if float(axis @ w) < 0.0:
        axis = -axis
    return theta * axis


def attitude_error(R: ArrayLike, R_d: ArrayLike) -> FloatArray:
    """Attitude error ``e_R = 1/2 (R^T R_d - R_d^T R)^vee`` of the paper (22).

    Notes
    -----
    Expressed in the body frame of ``R``. Sign: for ``R = R_d exp(hat(d))``
    with small ``d``, ``e_R ~ -d`` (the paper's convention, opposite to Lee et
    al.). Its norm is ``sin(theta)`` with ``theta`` the angle of ``R_d^T R``.
    """
    Rm = _as_mat3(R, "R")
    Rd = _as_mat3(R_d, "R_d")
    return vee(Rm.T @ Rd)


def trace_error(R: ArrayLike, R_d: ArrayLike) -> float:
    """Configuration error ``Psi = 1/2 tr(I - R_d^T R) = 1 - cos(theta)`` in [0, 2] (A.8), (A.10)."""
    Rm = _as_mat3(R, "R")
    Rd = _as_mat3(R_d, "R_d")
    return float(0.5 * (3.0 - np.sum(Rd * Rm)))


def project_to_so3(M: ArrayLike) -> FloatArray:
    """Nearest rotation (Frobenius norm) to a 3x3 matrix, via the SVD.

    Raises
    ------
    ValueError
        If ``M`` is not finite.
    """
    m = _as_mat3(M, "M")
    if not np.all(np.isfinite(m)):
        raise ValueError("M must be finite")
    U, _, Vt = np.linalg.svd(m)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
    return U @ D @ Vt


def quaternion_from_rotation(R: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix.

    Notes
    -----
    Shepperd's method: the largest of ``w^2, x^2, y^2, z^2`` is computed from
    the trace/diagonal and the others from off-diagonal sums, which keeps full
    precision at every angle.
    """
    m = _as_mat3(R, "R")
    t = float(np.trace(m))
    diag = np.diag(m)
    k = int(np.argmax([t, diag[0], diag[1], diag[2]]))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + t, 0.0))
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif k == 1:
        s = 2.0 * np.sqrt(max(1.0 + 2.0 * diag[0] - t, 0.0))
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif k == 2:
        s = 2.0 * np.sqrt(max(1.0 + 2.0 * diag[1] - t, 0.0))
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(max(1.0 + 2.0 * diag[2] - t, 0.0))
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0.0 else q


def rotation_from_quaternion(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix of a quaternion ``(w, x, y, z)``; normalised first.

    Raises
    ------
    ValueError
        If the quaternion has zero or non-finite norm.
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"q_wxyz must have shape (4,), got {q.shape}")
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"q_wxyz must have a finite non-zero norm, got {norm}")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def is_rotation(R: ArrayLike, tol: float = 1e-6) -> bool:
    """True if ``R`` is 3x3, finite, orthonormal within ``tol`` and has det +1."""
    m = np.asarray(R, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        return False
    return bool(np.max(np.abs(m.T @ m - np.eye(3))) <= tol and np.linalg.det(m) > 0.0)
