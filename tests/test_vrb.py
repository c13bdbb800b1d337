import numpy as np
from scipy.spatial.transform import Rotation

from vrbopt import jet
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.vrb import VrbTrajectory


def random_vrb(seed=0):
    rng = np.random.default_rng(seed)
    coeffs = rng.normal(size=(3, 8, 6)) * np.array([1, 1, 1, 2, 0.5, 3])
    return VrbTrajectory(PiecewisePolynomial(np.array([0.0, 1.0, 2.5, 4.0]), coeffs))


def test_rotation_matches_scipy_zyx():
    vrb = random_vrb()
    t = np.linspace(0, 4, 57)
    st = vrb.state(t)
    roll, pitch, yaw = st.angles[0].T
    ref = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    assert np.max(np.abs(st.rotation[0] - ref)) < 1e-12


def test_rotation_derivatives_against_finite_differences():
    vrb = random_vrb(1)
    t = np.linspace(0.1, 3.9, 23)
    h = 1e-5
    st, sp, sm = vrb.state(t), vrb.state(t + h), vrb.state(t - h)
    for k in range(1, 5):
        fd = (sp.rotation[k - 1] - sm.rotation[k - 1]) / (2 * h)
        scale = 1 + np.max(np.abs(st.rotation[k]))
        assert np.max(np.abs(fd - st.rotation[k])) / scale < 1e-6, k


def test_rotation_stays_orthonormal_and_rate_is_skew():
    vrb = random_vrb(2)
    st = vrb.state(np.linspace(0, 4, 101))
    r, dr = st.rotation[0], st.rotation[1]
    eye = np.broadcast_to(np.eye(3), r.shape)
    assert np.max(np.abs(np.swapaxes(r, -1, -2) @ r - eye)) < 1e-12
    w = np.swapaxes(r, -1, -2) @ dr
    assert np.max(np.abs(w + np.swapaxes(w, -1, -2))) < 1e-10


def test_jet_arithmetic_against_finite_differences():
    t0, h = 0.37, 1e-4
    f = lambda t: np.sin(3 * t) * np.sqrt(2 + t) / (1.5 + np.cos(t))  # noqa: E731
    u = jet.from_derivatives(np.array([t0, 1.0, 0, 0, 0]))
    s, c = jet.sin_cos(3 * u)
    two, one_half = np.array([2.0, 0, 0, 0, 0]), np.array([1.5, 0, 0, 0, 0])
    val = jet.div(jet.mul(s, jet.sqrt(u + two)), one_half + jet.sin_cos(u)[1])
    d = jet.to_derivatives(val)
    # central differences of increasing order
    fd = [f(t0), (f(t0 + h) - f(t0 - h)) / (2 * h), (f(t0 + h) - 2 * f(t0) + f(t0 - h)) / h**2]
    assert abs(d[0] - fd[0]) < 1e-14
    assert abs(d[1] - fd[1]) < 1e-7
    assert abs(d[2] - fd[2]) < 1e-5
