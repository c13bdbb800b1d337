"""Interval jets enclose the point jets they bound: for random polynomials, every Taylor
coefficient of every operation, evaluated at many times of an interval, lies within the interval
jet computed for the whole interval (the foundation of the certificate between samples)."""

import numpy as np
import pytest

from vrbopt import enclosure as enc
from vrbopt import jet
from vrbopt.flatness import flat_bounds, flat_to_state
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.vehicle import preset


def inside(point, ij, m):
    """point (K+1, T, ...) at T times of interval m; ij the interval jet (K+1, M, ...)."""
    lo, hi = ij.lo[:, m][:, None], ij.hi[:, m][:, None]
    slack = 1e-12 * (1.0 + np.abs(point))
    return bool(np.all((point >= lo - slack) & (point <= hi + slack)))


@pytest.mark.parametrize("seed", range(4))
def test_every_operation_encloses_its_point_values(seed):
    rng = np.random.default_rng(seed)
    pp = PiecewisePolynomial(np.array([0.0, 2.0]), rng.normal(size=(1, 9, 3)))
    lo, hi = np.array([0.1, 0.7, 1.9]), np.array([0.13, 0.9, 2.0])
    x = enc.enclose(pp, lo, hi, 4)
    norm = enc.sqrt(enc.dot(x, x))
    ops = {
        "x": (x, lambda p: p),
        "x*x": (x * x, lambda p: jet.mul(p, p)),
        "|x|": (norm, lambda p: jet.sqrt(jet.dot(p, p))),
        "x/|x|": (enc.div(x, enc.IJet(norm.c[..., None], norm.r[..., None])),
                  lambda p: jet.div(p, jet.sqrt(jet.dot(p, p))[..., None])),
        "sin": (enc.sin_cos(x[..., 0])[0], lambda p: jet.sin_cos(p[..., 0])[0]),
        "cos": (enc.sin_cos(x[..., 0])[1], lambda p: jet.sin_cos(p[..., 0])[1]),
        "cross": (enc.cross(x, x * x), lambda p: jet.cross(p, jet.mul(p, p))),
    }
    for m in range(lo.size):
        t = np.linspace(lo[m], hi[m], 201)
        p = jet.from_derivatives(pp.derivatives(t, 4))
        for name, (ij, point) in ops.items():
            assert inside(point(p), ij, m), (name, m)


def test_the_flatness_bounds_hold_at_every_sampled_time():
    rng = np.random.default_rng(7)
    veh = preset("hummingbird")
    coeffs = rng.normal(size=(1, 9, 1, 4)) * 0.3
    coeffs[0, 0, 0, 2] += 1.0
    pp = PiecewisePolynomial(np.array([0.0, 2.0]), coeffs)
    lo, hi = np.linspace(0.0, 1.9, 20), np.linspace(0.1, 2.0, 20)
    all4 = enc.enclose(pp, lo, hi, 4)
    pos = enc.IJet(all4.c[..., :3], all4.r[..., :3])
    yaw = enc.IJet(all4.c[:3, ..., 3], all4.r[:3, ..., 3])
    fb = flat_bounds(pos, yaw, veh)
    for m in range(lo.size):
        t = np.linspace(lo[m], hi[m], 101)
        d = pp.derivatives(t, 4)  # (5, T, 1, 4)
        st = flat_to_state(d[..., :3], d[:3, ..., 3], veh)
        assert np.all(st.thrust_n >= fb.thrust_n[0][m] - 1e-9) and np.all(st.thrust_n <= fb.thrust_n[1][m] + 1e-9)
        assert np.all(st.rotor_force_n >= fb.rotor_force_n[0][m] - 1e-9)
        assert np.all(st.rotor_force_n <= fb.rotor_force_n[1][m] + 1e-9)
        assert np.all(st.tilt_rad <= fb.tilt_rad[m] + 1e-9)
        assert np.all(np.linalg.norm(st.body_rate_radps, axis=-1) <= fb.body_rate_radps[m] + 1e-9)
