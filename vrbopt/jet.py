"""Taylor-mode ("jet") arithmetic on numpy arrays.

A jet of order K is an array whose leading axis holds the normalised Taylor coefficients
``a[k] = a^(k)(t) / k!`` for k = 0..K; the trailing axes are ordinary numpy broadcasting axes.
Products follow the Cauchy product of the series, so chain and product rules are applied
mechanically and exactly: evaluating a formula on jets gives all its time derivatives at once.
This serves the VRB attitude (Euler angles -> R_v and its derivatives), Theorem 2 (the Leibniz
rule is a jet product) and the flatness map.
"""

from __future__ import annotations

from math import factorial

import numpy as np


def from_derivatives(derivs: np.ndarray, in_place: bool = False) -> np.ndarray:
    """Convert stacked derivatives ``(K+1, ...)`` into a jet (divide the k-th by k!); with
    ``in_place``, a float array of the caller's is scaled and returned (the same numbers)."""
    derivs = np.asarray(derivs, dtype=float)
    scale = np.array([1.0 / factorial(k) for k in range(derivs.shape[0])]).reshape((-1,) + (1,) * (derivs.ndim - 1))
    return np.multiply(derivs, scale, out=derivs if in_place else None)


def to_derivatives(jet: np.ndarray, in_place: bool = False) -> np.ndarray:
    """Convert a jet ``(K+1, ...)`` back into stacked derivatives (multiply the k-th by k!); with
    ``in_place``, the jet itself is scaled and returned (the same numbers)."""
    scale = np.array([float(factorial(k)) for k in range(jet.shape[0])]).reshape((-1,) + (1,) * (jet.ndim - 1))
    return np.multiply(jet, scale, out=jet if in_place else None)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of two jets of the same order (Cauchy product), broadcasting trailing axes."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for k in range(a.shape[0]):
        acc = out[k, ...]  # a view even for 1-D jets; accumulated in place, in the order a0 b_k + a1 b_(k-1) + ...
        np.multiply(a[0], b[k], out=acc)
        for j in range(1, k + 1):
            acc += a[j] * b[k - j]
    return out


def div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quotient ``a / b`` of two jets; ``b[0]`` must be non-zero."""
    order = max(a.shape[0], b.shape[0])
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.divide(a[0], b[0], out=out[0, ...])
    for k in range(1, order):
        acc = a[k] - b[1] * out[k - 1]
        for j in range(2, k + 1):
            acc -= b[j] * out[k - j]
        np.divide(acc, b[0], out=out[k, ...])
    return out


def sqrt(a: np.ndarray) -> np.ndarray:
    """Square root of a jet; ``a[0]`` must be positive."""
    out = np.empty_like(a, dtype=float)
    np.sqrt(a[0], out=out[0, ...])
    two = 2.0 * out[0]
    for k in range(1, a.shape[0]):
        acc = a[k]
        if k > 1:
            acc = acc - out[1] * out[k - 1]
            for j in range(2, k):
                acc -= out[j] * out[k - j]
        np.divide(acc, two, out=out[k, ...])
    return out


def sin_cos(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sine and cosine of a jet, by the recurrences s' = c u', c' = -s u'."""
    s = np.empty_like(u, dtype=float)
    c = np.empty_like(u, dtype=float)
    s[0] = np.sin(u[0])
    c[0] = np.cos(u[0])
    for k in range(1, u.shape[0]):
        acc_s = 0.0
        acc_c = 0.0
        for j in range(1, k + 1):
            acc_s = acc_s + j * u[j] * c[k - j]
            acc_c = acc_c + j * u[j] * s[k - j]
        s[k] = acc_s / k
        c[k] = -acc_c / k
    return s, c


def dot_xyz(a, b) -> np.ndarray:
    """Dot product of two vector jets given as their (x, y, z) component jets (each (K+1, ...)),
    summed as (x + y) + z."""
    return mul(a[0], b[0]) + mul(a[1], b[1]) + mul(a[2], b[2])


def cross_xyz(a, b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cross product of two vector jets given as their (x, y, z) component jets."""
    return (mul(a[1], b[2]) - mul(a[2], b[1]), mul(a[2], b[0]) - mul(a[0], b[2]), mul(a[0], b[1]) - mul(a[1], b[0]))


def _xyz(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return a[..., 0], a[..., 1], a[..., 2]


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis (length 3) of two vector jets ``(K+1, ..., 3)``."""
    return dot_xyz(_xyz(a), _xyz(b))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis of two vector jets ``(K+1, ..., 3)``."""
    return np.stack(cross_xyz(_xyz(a), _xyz(b)), axis=-1)


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product of jets: ``m`` is ``(K+1, ..., 3, 3)``, ``v`` is ``(K+1, ..., 3)``.

    The result ``(K+1, ..., 3)`` is a view of a component-first array (each component's jet
    contiguous), which is what the flatness map reads; row i of term (j, k-j) is summed as
    ``(m_i0 v_0 + m_i1 v_1) + m_i2 v_2``.
    """
    order = m.shape[0]
    batch = np.broadcast_shapes(m.shape[1:-2], v.shape[1:-1])
    out = np.zeros((order, 3) + batch)
    # a hold's r has no moving terms: skip them; each live term's components copied contiguous
    # once (a term is used by every higher order k; read at v's stride of 3, matvec took 10 % longer)
    parts = [tuple(np.ascontiguousarray(v[k][..., a]) for a in range(3)) if np.any(v[k]) else None
             for k in range(order)]
    for k in range(order):
        for j in range(k + 1):
            term = parts[k - j]
            if term is not None:
                mj = m[j]
                v0, v1, v2 = term
                for i in range(3):
                    out[k, i] += mj[..., i, 0] * v0 + mj[..., i, 1] * v1 + mj[..., i, 2] * v2
    return np.moveaxis(out, 1, -1)
