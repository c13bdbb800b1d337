import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from vrbopt.flatness import GRAVITY_MPS2, flat_to_state, quaternions
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.vehicle import preset

VEHICLE = preset("hummingbird")


def flat_trajectory(seed=0, scale=0.3):
    """A random smooth flat output: p (x, y, z) and yaw as one polynomial piece over [0, 2] s."""
    rng = np.random.default_rng(seed)
    coeffs = rng.normal(size=(1, 9, 4)) * scale
    return PiecewisePolynomial(np.array([0.0, 2.0]), coeffs)


def state_at(pp, t):
    d = pp.derivatives(np.atleast_1d(t), 4)  # (5, T, 4)
    return flat_to_state(d[:, :, :3], d[:3, :, 3], VEHICLE)


def test_hover_identity_attitude_and_weight_thrust():
    pos = np.zeros((5, 4, 3))
    pos[0] = [1.0, 2.0, 3.0]
    yaw = np.zeros((3, 4))
    st = flat_to_state(pos, yaw, VEHICLE)
    assert np.allclose(st.rotation, np.eye(3), atol=1e-15)
    assert np.allclose(quaternions(st.rotation), [0, 0, 0, 1])
    assert np.allclose(st.thrust_n, VEHICLE.mass_kg * GRAVITY_MPS2, rtol=1e-14)
    assert np.allclose(st.rotor_force_n, VEHICLE.mass_kg * GRAVITY_MPS2 / 4, rtol=1e-12)
    assert np.allclose(st.body_rate_radps, 0) and np.allclose(st.torque_nm, 0, atol=1e-15)


def test_quaternions_reproduce_the_matrices_and_scipys_conversion():
    """Every branch of Shepperd's method (the trace or one diagonal entry the largest: half turns
    about x, y, z), random rotations and a (T, N) stack: the quaternion's own matrix is the input,
    w >= 0, and SciPy's conversion (an independent implementation) agrees to rounding."""
    half_turns = Rotation.from_rotvec(np.pi * 0.999 * np.eye(3)).as_matrix()
    matrices = np.concatenate([Rotation.random(20_000, random_state=6).as_matrix(), half_turns, np.eye(3)[None]])
    stack = Rotation.random(12, random_state=7).as_matrix().reshape(3, 4, 3, 3)
    for rotation in (matrices, stack, np.ascontiguousarray(matrices.transpose(1, 2, 0)).transpose(2, 0, 1)):
        quat = quaternions(rotation)
        assert quat.shape == rotation.shape[:-2] + (4,) and np.all(quat[..., 3] >= 0)
        assert np.allclose(Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(rotation.shape), rotation,
                           rtol=0, atol=2e-15)
        scipy_quat = Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_quat().reshape(quat.shape)
        scipy_quat = np.where(scipy_quat[..., 3:4] < 0, -scipy_quat, scipy_quat)
        assert np.abs(quat - scipy_quat).max() < 1e-15


def test_constant_yaw_rate_hover():
    pos = np.zeros((5, 1, 3))
    yaw = np.array([[0.4], [0.7], [0.0]])
    st = flat_to_state(pos, yaw, VEHICLE)
    assert np.allclose(st.body_rate_radps[0], [0, 0, 0.7], atol=1e-14)
    ref = Rotation.from_euler("z", 0.4).as_matrix()
    assert np.allclose(st.rotation[0], ref, atol=1e-14)


def test_body_rates_and_accelerations_against_finite_differences():
    pp = flat_trajectory()
    t = np.linspace(0.2, 1.8, 17)
    h = 1e-5
    st, sp, sm = state_at(pp, t), state_at(pp, t + h), state_at(pp, t - h)
    dr = (sp.rotation - sm.rotation) / (2 * h)
    w_mat = np.swapaxes(st.rotation, -1, -2) @ dr
    w_fd = np.stack([w_mat[..., 2, 1], w_mat[..., 0, 2], w_mat[..., 1, 0]], axis=-1)
    assert np.max(np.abs(w_fd - st.body_rate_radps)) < 1e-6 * (1 + np.max(np.abs(w_fd)))
    wdot_fd = (sp.body_rate_radps - sm.body_rate_radps) / (2 * h)
    assert np.max(np.abs(wdot_fd - st.body_acc_radps2)) < 1e-5 * (1 + np.max(np.abs(wdot_fd)))


def test_mixer_round_trip_and_euler_equation():
    pp = flat_trajectory(1)
    st = state_at(pp, np.linspace(0, 2, 31))
    wrench = st.rotor_force_n @ VEHICLE.mixer.T
    assert np.allclose(wrench[:, 0], st.thrust_n) and np.allclose(wrench[:, 1:], st.torque_nm, atol=1e-14)
    j = VEHICLE.inertia_kgm2
    tau = st.body_acc_radps2 @ j.T + np.cross(st.body_rate_radps, st.body_rate_radps @ j.T)
    assert np.allclose(tau, st.torque_nm)


def test_body_z_follows_the_acceleration_and_heading():
    pp = flat_trajectory(2)
    t = np.linspace(0, 2, 11)
    d = pp.derivatives(t, 4)
    st = state_at(pp, t)
    # the rotors push against gravity and the linear drag: m (p'' + g e_z) + d p'
    acc = d[2, :, :3] + [0, 0, GRAVITY_MPS2] + VEHICLE.drag_nspm / VEHICLE.mass_kg * d[1, :, :3]
    assert VEHICLE.drag_nspm > 0
    z_b = st.rotation[..., :, 2]
    assert np.allclose(z_b, acc / np.linalg.norm(acc, axis=1)[:, None])
    x_b = st.rotation[..., :, 0]
    heading = np.column_stack([np.cos(d[0, :, 3]), np.sin(d[0, :, 3]), np.zeros(t.size)])
    # x_B lies in the plane spanned by z_B and the heading, on the heading's side
    assert np.allclose(np.einsum("ij,ij->i", np.cross(z_b, heading), x_b), 0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", x_b, heading) > 0)


def test_open_loop_integration_follows_the_plan():
    """Integrate m p'' = f z_B - m g e_z - d p', R' = R [w]x, J w' = tau - w x J w with the
    feed-forward: the planned thrust carries the drag, so the vehicle flies the plan."""
    pp = flat_trajectory(3, scale=0.5)
    m, j = VEHICLE.mass_kg, VEHICLE.inertia_kgm2
    j_inv = np.linalg.inv(j)

    def inputs(t):
        st = state_at(pp, t)
        return st.thrust_n[0], st.torque_nm[0]

    def rhs(t, y):
        v, r, w = y[3:6], y[6:15].reshape(3, 3), y[15:18]
        f, tau = inputs(min(max(t, 0.0), 2.0))
        acc = f / m * r[:, 2] - [0, 0, GRAVITY_MPS2] - VEHICLE.drag_nspm / m * v
        wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([v, acc, (r @ wx).ravel(), j_inv @ (tau - np.cross(w, j @ w))])

    d0 = pp.derivatives(np.array([0.0]), 4)
    st0 = state_at(pp, 0.0)
    y0 = np.concatenate([d0[0, 0, :3], d0[1, 0, :3], st0.rotation[0].ravel(), st0.body_rate_radps[0]])
    sol = solve_ivp(rhs, (0.0, 2.0), y0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    t = np.linspace(0, 2, 41)
    err = np.linalg.norm(sol.sol(t)[:3].T - pp(t)[:, :3], axis=1)
    assert err.max() < 1e-6, err.max()
    r_sim = sol.sol(2.0)[6:15].reshape(3, 3)
    assert np.linalg.norm(r_sim - state_at(pp, 2.0).rotation[0]) < 1e-6


def test_free_fall_and_heading_singularity_are_flagged_not_nan():
    pos = np.zeros((5, 3, 3))
    pos[2, 0] = [0, 0, -GRAVITY_MPS2]  # free fall
    pos[2, 1] = [5.0, 0, -GRAVITY_MPS2]  # thrust along +x = heading at yaw 0
    yaw = np.zeros((3, 3))
    st = flat_to_state(pos, yaw, VEHICLE)
    assert st.free_fall.tolist() == [True, False, False]
    assert st.heading_singular.tolist() == [False, True, False]
    for f in ("rotation", "body_rate_radps", "body_acc_radps2", "thrust_n", "torque_nm", "rotor_force_n", "tilt_rad"):
        assert np.all(np.isfinite(getattr(st, f))), f
    assert st.tilt_rad[1] == pytest.approx(np.pi / 2)
