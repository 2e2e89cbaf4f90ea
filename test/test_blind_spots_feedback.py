"""The compiled ancillary law (CasADi SX) against the numpy law, and the unchecked NominalPoint constructor."""
from __future__ import annotations

import casadi as ca
import numpy as np
from mavts_controller.feedback import NominalPoint, ancillary_wrench, ancillary_wrench_sx, nominal_angular_accel
from mavts_controller.so3 import exp_so3
from mavts_controller.state import LoadState

SEED = 34
FIELDS = ("position_m", "rotation", "velocity_m_s", "angular_velocity_rad_s", "force_N", "torque_Nm",
          "angular_accel_rad_s2")


def random_point(rng: np.random.Generator, m) -> NominalPoint:
    R = exp_so3(rng.uniform(-1.0, 1.0, 3))
    w, tau = rng.normal(size=3), rng.normal(size=3)
    return NominalPoint(rng.normal(size=3), R, rng.normal(size=3), w, rng.normal(size=3) * 10.0, tau,
                        nominal_angular_accel(w, tau, m))


def test_the_symbolic_law_is_the_numpy_law_away_from_the_nominal(paper_airframe, paper_model) -> None:
    """Numpy is checked against the derivation in test_feedback; the SX form the controller compiles must agree."""
    gains, m = paper_airframe.gains, paper_model
    sym = {name: ca.SX.sym(name, *shape) for name, shape in
           (("p0", (3, 1)), ("R0", (3, 3)), ("v0", (3, 1)), ("w0", (3, 1)), ("pb", (3, 1)), ("Rb", (3, 3)),
            ("vb", (3, 1)), ("wb", (3, 1)), ("Fb", (3, 1)), ("wdb", (3, 1)))}
    F, tau = ancillary_wrench_sx(*sym.values(), m.M_t_kg_m2, gains)
    law = ca.Function("ancillary", list(sym.values()), [F, tau])
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        nom = random_point(rng, m)
        state = LoadState(rng.normal(size=3), exp_so3(rng.uniform(-1.0, 1.0, 3)), rng.normal(size=3),
                          rng.normal(size=3))
        F_np, tau_np = ancillary_wrench(state, nom, m, gains)
        F_sx, tau_sx = law(state.position_m, state.rotation, state.velocity_m_s, state.angular_velocity_rad_s,
                           nom.position_m, nom.rotation, nom.velocity_m_s, nom.angular_velocity_rad_s,
                           nom.force_N, nom.angular_accel_rad_s2)
        np.testing.assert_allclose(np.asarray(F_sx).ravel(), F_np, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.asarray(tau_sx).ravel(), tau_np, rtol=1e-10, atol=1e-10)


def test_the_trusted_constructor_keeps_every_field_in_its_place(paper_model) -> None:
    rng = np.random.default_rng(SEED + 1)
    checked = random_point(rng, paper_model)
    trusted = NominalPoint.trusted(*(getattr(checked, name) for name in FIELDS))
    assert isinstance(trusted, NominalPoint)
    for name in FIELDS:
        assert getattr(trusted, name) is getattr(checked, name), name
