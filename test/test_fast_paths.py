"""Hot-path shortcuts keep the checks and the numbers of the plain code they replace.

* ``solver_cache.BufferedCall`` against calling the CasADi Function directly;
* ``VehicleState.batch`` against one ``VehicleState`` per row (same values, same errors);
* the allocation's command fast paths against their general branches.
"""
import casadi as ca
import numpy as np
import pytest
from mavts_controller.allocation import AllocationResult, Allocator, vehicle_commands
from mavts_controller.so3 import exp_so3
from mavts_controller.solver_cache import BufferedCall
from mavts_controller.state import VehicleState

SEED = 7


# ------------------------------------------------------------------ BufferedCall
@pytest.fixture(scope="module")
def two_output_function():
    x = ca.SX.sym("x", 3)
    M = ca.SX.sym("M", 2, 3)
    return ca.Function("f", [x, M], [M @ x, ca.sin(x) * ca.sumsqr(M)])


def test_buffered_call_gives_the_functions_numbers(two_output_function):
    rng = np.random.default_rng(SEED)
    call = BufferedCall(two_output_function)
    for _ in range(5):
        x, M = rng.normal(size=3), rng.normal(size=(2, 3))
        y, z = call(x, M.ravel(order="F"))  # flat nonzeros: CasADi is column-major
        y_ref, z_ref = (np.ravel(r.full()) for r in two_output_function(x, M))
        assert np.array_equal(y, y_ref) and np.array_equal(z, z_ref)


def test_buffered_call_single_output_is_an_array_and_a_copy():
    x = ca.SX.sym("x", 2)
    call = BufferedCall(ca.Function("g", [x], [2.0 * x]))
    first = call(np.array([1.0, 2.0]))
    second = call(np.array([3.0, 4.0]))
    assert isinstance(first, np.ndarray)
    assert first.tolist() == [2.0, 4.0] and second.tolist() == [6.0, 8.0]  # the buffer is not handed out


def test_buffered_call_rejects_a_wrong_argument_count(two_output_function):
    call = BufferedCall(two_output_function)
    with pytest.raises(ValueError, match="1 arguments, the Function takes 2"):
        call(np.zeros(3))


@pytest.mark.parametrize("bad", [np.float64(1.0), np.zeros(2), np.zeros(4), np.zeros((3, 3))])
def test_buffered_call_does_not_broadcast(two_output_function, bad):
    call = BufferedCall(two_output_function)
    with pytest.raises(ValueError, match=r"argument 0 has \d+ entries, expected 3"):
        call(bad, np.zeros(6))


def test_buffered_call_can_be_shared_by_threads():
    import threading

    x = ca.SX.sym("x", 3)
    call = BufferedCall(ca.Function("h", [x], [ca.sin(x) + x]))
    wrong = []

    def hammer(offset):
        for k in range(2000):
            v = np.full(3, offset + 1e-3 * k)
            if not np.array_equal(call(v), np.sin(v) + v):
                wrong.append((offset, k))

    threads = [threading.Thread(target=hammer, args=(offset,)) for offset in (0.0, 10.0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not wrong


def test_buffered_call_with_a_shared_input_reads_the_other_calls_output():
    x = ca.SX.sym("x", 2)
    first = BufferedCall(ca.Function("a", [x], [3.0 * x]))
    second = BufferedCall(ca.Function("b", [x], [x + 1.0]), fresh_workspace=True)
    second.share_input(0, first.outputs[0])
    first.inputs[0][:] = [1.0, 2.0]
    first.evaluate()
    second.evaluate()
    assert second.outputs[0].tolist() == [4.0, 7.0]
    with pytest.raises(ValueError, match="input 0 has 2 entries, the array 3"):
        second.share_input(0, np.zeros(3))


# ------------------------------------------------------------------ VehicleState.batch
def _valid_batch(n=4):
    rng = np.random.default_rng(SEED)
    R = np.array([exp_so3(rng.normal(size=3)) for _ in range(n)])
    return R, rng.normal(size=(n, 3)), rng.uniform(0.0, 20.0, n)


def test_batch_equals_one_constructor_per_row():
    R, w, T = _valid_batch()
    batch = VehicleState.batch(R, w, T)
    assert len(batch) == len(R)
    for state, R_i, w_i, T_i in zip(batch, R, w, T):
        single = VehicleState(R_i, w_i, T_i)
        assert np.array_equal(state.rotation, single.rotation)
        assert np.array_equal(state.angular_velocity_rad_s, single.angular_velocity_rad_s)
        assert state.thrust_N == single.thrust_N and isinstance(state.thrust_N, float)
        assert not state.rotation.flags.writeable and not state.angular_velocity_rad_s.flags.writeable


def test_batch_copies_its_inputs():
    R, w, T = _valid_batch()
    state = VehicleState.batch(R, w, T)[0]
    kept_R, kept_w = state.rotation.copy(), state.angular_velocity_rad_s.copy()
    R[0] = np.eye(3)
    w[0] = 0.0
    assert np.array_equal(state.rotation, kept_R) and np.array_equal(state.angular_velocity_rad_s, kept_w)


def _spoil(case):
    """A batch whose row 2 is invalid in one way, and the single-constructor arguments of that row."""
    R, w, T = _valid_batch()
    if case == "rotation_nan":
        R[2, 0, 0] = np.nan
    elif case == "rotation_scaled":
        R[2] *= 1.01
    elif case == "rotation_reflected":
        R[2, :, 0] *= -1.0
    elif case == "rate_inf":
        w[2, 1] = np.inf
    elif case == "thrust_negative":
        T[2] = -1.0
    elif case == "thrust_nan":
        T[2] = np.nan
    return (R, w, T), (R[2], w[2], T[2])


@pytest.mark.parametrize("case", ["rotation_nan", "rotation_scaled", "rotation_reflected", "rate_inf",
                                  "thrust_negative", "thrust_nan"])
def test_batch_rejects_what_the_constructor_rejects_with_its_message(case):
    batch_args, single_args = _spoil(case)
    with pytest.raises(ValueError) as single_error:
        VehicleState(*single_args)
    with pytest.raises(ValueError) as batch_error:
        VehicleState.batch(*batch_args)
    if case == "rotation_nan":  # the message lists the offending values: the whole stack vs the one matrix
        assert str(batch_error.value).startswith("rotation must be finite")
        assert str(single_error.value).startswith("rotation must be finite")
    elif case == "rate_inf":
        assert str(batch_error.value).startswith("angular_velocity_rad_s must be finite")
        assert str(single_error.value).startswith("angular_velocity_rad_s must be finite")
    else:
        assert str(batch_error.value) == str(single_error.value)


@pytest.mark.parametrize("shapes, message", [
    (((3, 3), (1, 3), (1,)), r"rotation must have shape \(n, 3, 3\)"),
    (((2, 3, 3), (3, 3), (2,)), r"angular_velocity_rad_s must have shape \(2, 3\)"),
    (((2, 3, 3), (2, 3), (3,)), r"thrust_N must have shape \(2,\)"),
])
def test_batch_rejects_mismatched_shapes(shapes, message):
    R_shape, w_shape, T_shape = shapes
    R = np.broadcast_to(np.eye(3), R_shape)
    with pytest.raises(ValueError, match=message):
        VehicleState.batch(R, np.zeros(w_shape), np.ones(T_shape))


# ------------------------------------------------------------------ allocation commands
@pytest.fixture(scope="module")
def allocator(paper_airframe, paper_model):
    return Allocator(paper_model, paper_airframe)


def _result(Y):
    zero6 = np.zeros(6)
    return AllocationResult(Y, True, zero6, "min_norm", 0, zero6)


def test_one_yaw_and_one_yaw_per_vehicle_give_the_same_bits(allocator):
    rng = np.random.default_rng(SEED)
    r = allocator.allocate(np.array([3.0, -2.0, -120.0]), np.array([0.4, -0.3, 0.2]))
    R0 = exp_so3(rng.normal(scale=0.2, size=3))
    for yaw in rng.uniform(-4.0, 4.0, 20):
        one = vehicle_commands(r, R0, float(yaw))
        each = vehicle_commands(r, R0, np.full(allocator.n, yaw))
        for a, b in zip(one, each):
            assert np.array_equal(a.rotation_cmd, b.rotation_cmd) and a.thrust_N == b.thrust_N


def test_commands_without_thrust_or_along_the_heading_take_the_general_branches(allocator):
    R0 = exp_so3(np.array([0.1, -0.2, 0.3]))
    Y = np.tile(np.array([0.0, 0.0, -20.0]), (allocator.n, 1))
    Y[1] = 0.0  # no thrust: home attitude R0 e3
    Y[2] = -R0.T @ np.array([1.0, 0.0, 0.0]) * 5.0  # thrust axis along c = (cos 0, sin 0, 0)
    commands = vehicle_commands(_result(Y), R0, 0.0)
    np.testing.assert_allclose(commands[1].rotation_cmd[:, 2], R0[:, 2], atol=1e-15)
    np.testing.assert_allclose(commands[2].rotation_cmd[:, 2], [1.0, 0.0, 0.0], atol=1e-15)
    for c in commands:
        R = c.rotation_cmd
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0.0 and not R.flags.writeable
        assert not c.angular_accel_cmd_rad_s2.flags.writeable and not c.angular_accel_cmd_rad_s2.any()


@pytest.mark.parametrize("F, tau", [([np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]), ([0.0, 0.0, -1.0], [0.0, np.inf, 0.0])])
def test_allocate_rejects_non_finite_wrenches(allocator, F, tau):
    with pytest.raises(ValueError, match="must be two finite 3-vectors"):
        allocator.allocate(F, tau)


def test_allocate_rejects_a_wrench_of_the_wrong_size(allocator):
    with pytest.raises(ValueError, match="must be two finite 3-vectors"):
        allocator.allocate([0.0, 0.0, -1.0, 0.0], [0.0, 0.0])


# ------------------------------------------------------------------ compiled nominal (algorithm)
@pytest.fixture(scope="module")
def nominal_setup(paper_airframe, paper_model):
    from mavts_controller.mpc import configure

    return paper_airframe, paper_model, configure.nominal_model(paper_model)


def _random_nominal(rng, scale=0.3):
    from mavts_controller.mpc import model as nm

    x = nm.pack_state(rng.normal(size=3), exp_so3(rng.normal(size=3)), rng.normal(size=3),
                      scale * rng.normal(size=3))
    u = np.concatenate([rng.normal(0.0, 20.0, 3) + [0.0, 0.0, -100.0], rng.normal(0.0, 2.0, 3)])
    return x, u


def test_knot_function_is_rk4_then_the_nearest_rotation(nominal_setup):
    from mavts_controller.algorithm import knot_function
    from mavts_controller.mpc import model as nm
    from mavts_controller.so3 import project_to_so3

    _, _, nom = nominal_setup
    call = BufferedCall(knot_function(nom, 0.1))
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        x, u = _random_nominal(rng)
        expected = nm.rk4_numpy(x, u, 0.1, nom.m_t_kg, nom.M_t_kg_m2, nom.gravity_m_s2)
        expected[nm.ROT] = project_to_so3(expected[nm.ROT].reshape(3, 3)).reshape(9)
        got = call(x, u)
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12)
        R = got[nm.ROT].reshape(3, 3)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)


def test_flow_function_is_the_numpy_rk4(nominal_setup):
    from mavts_controller.algorithm import flow_function
    from mavts_controller.mpc import model as nm

    _, _, nom = nominal_setup
    call = BufferedCall(flow_function(nom))
    rng = np.random.default_rng(SEED + 1)
    for h in (0.0, 0.013, 0.1):
        x, u = _random_nominal(rng)
        expected = nm.rk4_numpy(x, u, h, nom.m_t_kg, nom.M_t_kg_m2, nom.gravity_m_s2)
        np.testing.assert_allclose(call(x, u, h), expected, rtol=0.0, atol=1e-12)


def test_nominal_feedback_function_is_the_numpy_nominal_and_law(nominal_setup):
    from mavts_controller.algorithm import nominal_feedback_function
    from mavts_controller.feedback import NominalPoint, ancillary_wrench_arrays
    from mavts_controller.mpc import model as nm

    a, m, nom = nominal_setup
    call = BufferedCall(nominal_feedback_function(nom, m.M_t_kg_m2, a.gains))
    rng = np.random.default_rng(SEED + 2)
    for _ in range(20):
        x, u = _random_nominal(rng)
        h = float(rng.uniform(0.0, 0.1))
        p0, R0 = rng.normal(size=3), exp_so3(rng.normal(size=3))
        v0, w0 = rng.normal(size=3), 0.3 * rng.normal(size=3)
        x_bar, w_dot, F, tau = call(x, u, h, p0, R0, v0, w0)
        x_ref = nm.rk4_numpy(x, u, h, nom.m_t_kg, nom.M_t_kg_m2, nom.gravity_m_s2)
        p, R, v, w = nm.unpack_state(x_ref)
        w_dot_ref = nm.angular_accel_numpy(w, u[nm.TORQUE], nom.M_t_kg_m2)
        point = NominalPoint(p, R, v, w, u[nm.FORCE], u[nm.TORQUE], w_dot_ref)
        F_ref, tau_ref = ancillary_wrench_arrays(p0, R0, v0, w0, point, m.M_t_kg_m2, m.m_t_kg, a.gains)
        np.testing.assert_allclose(x_bar, x_ref, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(w_dot, w_dot_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(F, F_ref, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-12, atol=1e-10)


def test_controller_feedback_nominal_matches_nominal_state(nominal_setup):
    """The fused tick and ``_nominal_state`` (used for the next MPC's start) agree on ζ̄(t)."""
    from mavts_controller.algorithm import TubeMpcController
    from mavts_controller.mpc import model as nm
    from mavts_controller.nominal_sim import paper_scenario
    from mavts_controller.state import LoadReference

    a, _, _ = nominal_setup
    ctrl = TubeMpcController(a)
    scenario = paper_scenario(3)
    load = scenario.initial
    ctrl.solve_mpc(load, LoadReference(scenario.goal_position_m, scenario.goal_rotation), 0.0)
    vehicles = [VehicleState(np.eye(3), np.zeros(3), 10.0)] * a.n
    for t in (0.0, 0.037, 0.1, 0.25, 5.0):  # at a knot, between knots, past the horizon
        out = ctrl.feedback(load, vehicles, t)
        x_bar, _ = ctrl._nominal_state(ctrl.plan, t)
        np.testing.assert_allclose(out.nominal.position_m, x_bar[nm.POS], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(out.nominal.rotation, x_bar[nm.ROT].reshape(3, 3), rtol=0.0, atol=1e-12)
    assert ctrl.compile_errors == []
