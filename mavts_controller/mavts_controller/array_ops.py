"""Backend-neutral small-vector algebra, so a law is written once and runs on
numpy arrays or CasADi SX/MX symbols (used by attitude_control).

Each backend exposes the same functions: ``vec3``, ``hat``, ``vee``, ``mtimes``,
``transpose``, ``tanh``, ``dot``, ``cross``, ``norm``, ``sqrt``, ``trace``.
"""
from __future__ import annotations

from typing import Any

import numpy as np


class NumpyOps:
    """numpy backend (float64 arrays)."""

    @staticmethod
    def vec3(a: Any, b: Any, c: Any) -> np.ndarray:
        return np.array([a, b, c], dtype=float)

    @staticmethod
    def hat(v: Any) -> np.ndarray:
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

    @staticmethod
    def vee(S: Any) -> np.ndarray:
        return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])

    mtimes = staticmethod(np.matmul)
    transpose = staticmethod(np.transpose)
    tanh = staticmethod(np.tanh)
    sqrt = staticmethod(np.sqrt)
    trace = staticmethod(np.trace)

    @staticmethod
    def dot(a: Any, b: Any) -> Any:
        return float(np.dot(a, b))

    @staticmethod
    def cross(a: Any, b: Any) -> np.ndarray:
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])

    @staticmethod
    def norm(a: Any) -> Any:
        return float(np.sqrt(np.dot(a, a)))


class CasadiOps:
    """CasADi backend: works on SX, MX and DM (column vectors for 3-vectors)."""

    def __init__(self) -> None:
        import casadi  # local: numpy users never pay the import

        self.ca = casadi

    def vec3(self, a: Any, b: Any, c: Any) -> Any:
        return self.ca.vertcat(a, b, c)

    def hat(self, v: Any) -> Any:
        ca = self.ca
        return ca.vertcat(
            ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
        )

    def vee(self, S: Any) -> Any:
        return 0.5 * self.ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])

    def mtimes(self, A: Any, B: Any) -> Any:
        return self.ca.mtimes(A, B)

    def transpose(self, A: Any) -> Any:
        return self.ca.transpose(A)

    def tanh(self, a: Any) -> Any:
        return self.ca.tanh(a)

    def sqrt(self, a: Any) -> Any:
        return self.ca.sqrt(a)

    def trace(self, A: Any) -> Any:
        return self.ca.trace(A)

    def dot(self, a: Any, b: Any) -> Any:
        return self.ca.dot(a, b)

    def cross(self, a: Any, b: Any) -> Any:
        return self.ca.cross(a, b)

    def norm(self, a: Any) -> Any:
        return self.ca.norm_2(a)


NUMPY_OPS = NumpyOps()
_CASADI_OPS: CasadiOps | None = None


def casadi_ops() -> CasadiOps:
    """The shared CasADi backend (imports casadi on first use)."""
    global _CASADI_OPS
    if _CASADI_OPS is None:
        _CASADI_OPS = CasadiOps()
    return _CASADI_OPS
