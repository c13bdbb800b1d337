"""Interval jets: enclosures of a quantity and its derivatives over a whole time interval.

A jet (:mod:`vrbopt.jet`) holds the Taylor coefficients ``q^(k)(t) / k!`` of a quantity at one
time. An *interval jet* holds, for every k, an interval ``center +- radius`` that contains
``q^(k)(t) / k!`` for **every** t of a time interval. The inputs (polynomial pieces) are enclosed
exactly by their Taylor expansion about the interval's midpoint; every operation of the jet
recurrences is then done in midpoint-radius interval arithmetic, whose results contain the true
values, so the enclosure of any output (thrust, tilt, rotor forces, body rates, height) bounds it
between samples, not only at them. Radii are widened by a few ulps per operation for rounding.

Shapes follow :mod:`vrbopt.jet`: a leading jet axis (K+1,), then ordinary broadcasting axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb, factorial

import numpy as np

from .polynomial import PiecewisePolynomial

_EPS = 4.0 * np.finfo(float).eps  # rounding allowance per operation, relative to the magnitude


def _widen(c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Radius widened for rounding of one operation (an addition, a product), whose error is at
    most half an ulp of its result. (An unknown radius, inf * 0 upstream, is NaN: whoever reads
    a bound treats NaN as unbounded.)"""
    return r * (1.0 + _EPS) + _EPS * np.abs(c)


# The rounding of a sum of n products is bounded by gamma_n sum |a_j| |b_j|: the operands'
# magnitudes, not the result's, which cancellation can make arbitrarily smaller (two products of
# 1 - 2^-54 summing to 0 in floating point have the exact sum 2^-54). The products below fold
# that term into one operand's radius: |a| (r_b + gamma |b|) = |a| r_b + gamma |a| |b|.


@dataclass(frozen=True, eq=False)
class IJet:
    """An interval jet: ``c`` centers and ``r`` radii (>= 0), both ``(K+1, ...)``."""

    c: np.ndarray
    r: np.ndarray

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def lo(self) -> np.ndarray:
        return self.c - self.r

    @property
    def hi(self) -> np.ndarray:
        return self.c + self.r

    def magnitude(self) -> np.ndarray:
        """Upper bound of |coefficient|, ``(K+1, ...)``."""
        return np.abs(self.c) + self.r

    def __getitem__(self, index) -> IJet:
        """Index the trailing (value) axes; use ``...`` first: ``x[..., 0]`` is the x component."""
        return IJet(self.c[index], self.r[index])

    def __add__(self, other: IJet) -> IJet:
        c = self.c + other.c
        return IJet(c, _widen(c, self.r + other.r))

    def __sub__(self, other: IJet) -> IJet:
        c = self.c - other.c
        return IJet(c, _widen(c, self.r + other.r))

    def __neg__(self) -> IJet:
        return IJet(-self.c, self.r)

    def scale(self, s) -> IJet:
        """Times exact numbers ``s`` (broadcast over the value axes)."""
        return IJet(self.c * s, self.r * np.abs(s))

    def shift(self, value) -> IJet:
        """Plus an exact constant (order 0 only)."""
        c = self.c.copy()
        c[0] = c[0] + value
        return IJet(c, self.r)

    def __mul__(self, other: IJet) -> IJet:
        """Cauchy product with interval coefficients."""
        with np.errstate(invalid="ignore", over="ignore"):
            return self._mul(other)

    def _mul(self, other: IJet) -> IJet:
        a, b = self, other
        shape = np.broadcast_shapes(a.c.shape, b.c.shape)
        c, r = np.empty(shape), np.empty(shape)
        am, bm = np.abs(a.c), np.abs(b.c)
        # the rounding of the sum of up to K+1 products, gamma sum |a_j| |b_j| (_widen_sum), folded
        # into b's radius once: the inner loop costs what it did without it
        b_rw = b.r + (_EPS * shape[0]) * bm
        for k in range(shape[0]):
            acc_c = a.c[0] * b.c[k]
            acc_r = am[0] * b_rw[k] + a.r[0] * (bm[k] + b.r[k])
            for j in range(1, k + 1):
                acc_c = acc_c + a.c[j] * b.c[k - j]
                acc_r = acc_r + am[j] * b_rw[k - j] + a.r[j] * (bm[k - j] + b.r[k - j])
            c[k], r[k] = acc_c, _widen(acc_c, acc_r)
        return IJet(c, r)


def _recip(c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1 / [c - r, c + r]; infinite radius where the interval contains zero."""
    gap = np.abs(c) - r
    ok = gap > 0
    safe_c = np.where(ok, c, 1.0)
    rad = np.where(ok, r / np.where(ok, np.abs(safe_c) * gap, 1.0), np.inf)
    return np.where(ok, 1.0 / safe_c, 0.0), _widen(1.0 / safe_c, rad)


def _times0(a_c, a_r, b_c, b_r):
    """Product of two plain intervals."""
    with np.errstate(invalid="ignore", over="ignore"):
        c = a_c * b_c
        return c, _widen(c, np.abs(a_c) * b_r + a_r * (np.abs(b_c) + b_r))


def div(a: IJet, b: IJet) -> IJet:
    """``a / b``; where ``b``'s value interval contains zero the radii are infinite."""
    shape = np.broadcast_shapes(a.c.shape, b.c.shape)
    inv_c, inv_r = _recip(b.c[0], b.r[0])
    c, r = np.empty(shape), np.empty(shape)
    for k in range(shape[0]):
        num = IJet(a.c[k : k + 1], a.r[k : k + 1])
        for j in range(1, k + 1):
            num = num - IJet(b.c[j : j + 1], b.r[j : j + 1]) * IJet(c[k - j : k - j + 1], r[k - j : k - j + 1])
        c[k], r[k] = _times0(num.c[0], num.r[0], inv_c, inv_r)
    return IJet(c, r)


def sqrt(a: IJet) -> IJet:
    """Square root; where the value interval reaches zero the radii are infinite."""
    lo = a.c[0] - a.r[0]
    ok = lo > 0
    c, r = np.empty_like(a.c), np.empty_like(a.r)
    c[0] = np.sqrt(np.maximum(a.c[0], 0.0))
    r[0] = np.where(ok, c[0] - np.sqrt(np.where(ok, lo, 0.0)), np.inf)
    r[0] = _widen(c[0], r[0])
    inv_c, inv_r = _recip(2.0 * c[0], 2.0 * r[0])
    for k in range(1, a.c.shape[0]):
        num = IJet(a.c[k : k + 1], a.r[k : k + 1])
        for j in range(1, k):
            num = num - IJet(c[j : j + 1], r[j : j + 1]) * IJet(c[k - j : k - j + 1], r[k - j : k - j + 1])
        c[k], r[k] = _times0(num.c[0], num.r[0], inv_c, inv_r)
    return IJet(c, r)


def sin_cos(u: IJet) -> tuple[IJet, IJet]:
    """Sine and cosine by the recurrences s' = c u', c' = -s u' (|sin'|, |cos'| <= 1 at order 0)."""
    sc, sr = np.empty_like(u.c), np.empty_like(u.r)
    cc, cr = np.empty_like(u.c), np.empty_like(u.r)
    sc[0], cc[0] = np.sin(u.c[0]), np.cos(u.c[0])
    sr[0] = _widen(sc[0], np.minimum(u.r[0], 2.0))
    cr[0] = _widen(cc[0], np.minimum(u.r[0], 2.0))
    for k in range(1, u.c.shape[0]):
        acc_s = IJet(np.zeros_like(u.c[:1]), np.zeros_like(u.r[:1]))
        acc_c = IJet(np.zeros_like(u.c[:1]), np.zeros_like(u.r[:1]))
        for j in range(1, k + 1):
            uj = IJet(j * u.c[j : j + 1], j * u.r[j : j + 1])
            acc_s = acc_s + uj * IJet(cc[k - j : k - j + 1], cr[k - j : k - j + 1])
            acc_c = acc_c + uj * IJet(sc[k - j : k - j + 1], sr[k - j : k - j + 1])
        sc[k], sr[k] = acc_s.c[0] / k, acc_s.r[0] / k
        cc[k], cr[k] = -acc_c.c[0] / k, acc_c.r[0] / k
    return IJet(sc, sr), IJet(cc, cr)


def dot(a: IJet, b: IJet) -> IJet:
    """Dot product over the last axis (length 3)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def stack(parts: list[IJet]) -> IJet:
    """Stack jets along a new last axis."""
    return IJet(np.stack([p.c for p in parts], axis=-1), np.stack([p.r for p in parts], axis=-1))


def cross(a: IJet, b: IJet) -> IJet:
    """Cross product over the last axis."""
    return stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                  a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                  a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]])


def matvec(m: IJet, v: IJet) -> IJet:
    """Matrix-vector product: ``m`` (K+1, ..., 3, 3), ``v`` (K+1, ..., 3). Orders of ``v`` that are
    exactly zero (a hold's constant slots) are skipped."""
    order = m.c.shape[0]
    live = [k for k in range(order) if np.any(v.c[k]) or np.any(v.r[k])]
    shape = np.broadcast_shapes(m.c.shape[:-1], v.c.shape)
    c, r = np.zeros(shape), np.zeros(shape)
    # the rounding of the sum of products (3 per term), gamma sum |m| |v| (_widen_sum), folded
    # into v's radius once per term; gamma counts every order, live or not, so that the bound of
    # an interval does not depend on which other intervals share the call
    gamma = _EPS * 3 * order
    with np.errstate(invalid="ignore", over="ignore"):
        wide = {j: v.r[j] + gamma * np.abs(v.c[j]) for j in live}
        for k in range(order):
            for j in live:
                if j > k:
                    break
                mc, mr, vc, vr, vw = m.c[k - j], m.r[k - j], v.c[j], v.r[j], wide[j]
                va = np.abs(vc) + vr
                # the sum over the row, written out: the same additions in the same order as a
                # reduction over an axis of 3, without its (..., 3, 3) temporaries
                for i in range(3):
                    ci, ri, ai = mc[..., i, :], mr[..., i, :], np.abs(mc[..., i, :])
                    c[k][..., i] += (ci[..., 0] * vc[..., 0] + ci[..., 1] * vc[..., 1]) + ci[..., 2] * vc[..., 2]
                    r[k][..., i] += ((ai[..., 0] * vw[..., 0] + ri[..., 0] * va[..., 0])
                                     + (ai[..., 1] * vw[..., 1] + ri[..., 1] * va[..., 1])) \
                        + (ai[..., 2] * vw[..., 2] + ri[..., 2] * va[..., 2])
        r = _widen(c, r)
    return IJet(c, r)


def enclose(pp: PiecewisePolynomial, lo: np.ndarray, hi: np.ndarray, order: int) -> IJet:
    """Enclosures of ``pp``'s Taylor coefficients 0..order over each interval [lo_m, hi_m].

    Each interval must lie within one piece (split at breaks). About the midpoint t_m, with
    ``tau_k = pp^(k)(t_m) / k!`` and half-width w, ``pp^(k)(t_m + s) / k! = sum_j C(k+j, j)
    tau_(k+j) s^j`` exactly (a polynomial), so for |s| <= w the radius
    ``sum_(j>=1) C(k+j, j) |tau_(k+j)| w^j`` encloses it. Returns ``(order+1, M, *value_shape)``.
    """
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    deg = pp.degree
    d = pp.derivatives(mid, deg)  # (deg+1, M, ...)
    tau = d / np.array([float(factorial(k)) for k in range(deg + 1)]).reshape((-1,) + (1,) * (d.ndim - 1))
    w = half.reshape((-1,) + (1,) * (d.ndim - 2))
    c = np.zeros((order + 1,) + d.shape[1:])
    r = np.zeros_like(c)
    for k in range(min(order, deg) + 1):
        c[k] = tau[k]
        for j in range(1, deg - k + 1):
            r[k] += comb(k + j, j) * np.abs(tau[k + j]) * w**j
        r[k] = _widen(c[k], r[k])
    return IJet(c, r)


def euler_zyx(angles: IJet) -> IJet:
    """Interval jet of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` from one of (roll, pitch, yaw),
    ``(K+1, ..., 3)`` -> ``(K+1, ..., 3, 3)`` (the same formula as :func:`vrbopt.vrb.euler_zyx_jet`)."""
    sr, cr = sin_cos(angles[..., 0])
    sp, cp = sin_cos(angles[..., 1])
    sy, cy = sin_cos(angles[..., 2])
    cy_sp, sy_sp = cy * sp, sy * sp
    rows = [
        [cy * cp, cy_sp * sr - sy * cr, cy_sp * cr + sy * sr],
        [sy * cp, sy_sp * sr + cy * cr, sy_sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    row_jets = [stack(r) for r in rows]  # (K+1, ..., 3) each
    return IJet(np.stack([j.c for j in row_jets], axis=-2), np.stack([j.r for j in row_jets], axis=-2))
