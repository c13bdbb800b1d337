"""Piecewise polynomials: the one value type for every trajectory in vrbopt.

Vocabulary (as in Drake): *breaks* are the times that bound the pieces; a piece's polynomial is
stored in ascending powers of its **normalised local time** ``tau = (t - breaks[s]) / h[s]`` in
[0, 1], where ``h[s] = breaks[s+1] - breaks[s]``. Normalised time keeps every coefficient in the
units of the value (metres, radians) whatever the piece length, so nothing overflows for pieces of
milliseconds or of hours.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from math import comb, factorial, perm

import numpy as np


def _falling(j: np.ndarray | int, k: int) -> np.ndarray:
    """j (j-1) ... (j-k+1): the factor the k-th derivative puts on tau^j."""
    out = np.ones_like(np.asarray(j, dtype=float))
    for i in range(k):
        out = out * (np.asarray(j) - i)
    return out


#: Pieces whose derivative matrices a polynomial keeps (about 2 MB each for 1000 vehicles).
PIECE_MATRICES = 4


@dataclass(frozen=True, eq=False)
class PiecewisePolynomial:
    """A piecewise polynomial with array values.

    Parameters
    ----------
    breaks : (S+1,) float, s
        Strictly increasing break times.
    coefficients : (S, degree+1, *value_shape) float
        Per piece, coefficients in ascending powers of normalised local time ``tau``.

    Calling ``pp(t, k)`` evaluates the k-th time derivative at times ``t`` (any shape), giving an
    array of shape ``t.shape + value_shape``. Times must lie in ``[breaks[0], breaks[-1]]`` (to
    within 1e-9 of the span); at a break the piece to the right is used, at the last break the last
    piece.
    """

    breaks: np.ndarray
    coefficients: np.ndarray
    # derivative matrices of the last pieces evaluated (see _piece_matrix); not part of the value
    _matrices: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        breaks = np.array(self.breaks, dtype=float)
        coefficients = np.array(self.coefficients, dtype=float)
        if breaks.ndim != 1 or breaks.size < 2:
            raise ValueError("breaks must be a 1-D array of at least two times")
        if not (breaks[1:] > breaks[:-1]).all():
            raise ValueError("breaks must be strictly increasing")
        if coefficients.ndim < 2 or coefficients.shape[0] != breaks.size - 1:
            raise ValueError("coefficients must have shape (pieces, degree+1, ...)")
        if not (np.isfinite(breaks).all() and np.isfinite(coefficients).all()):
            raise ValueError("breaks and coefficients must be finite")
        breaks.setflags(write=False)
        coefficients.setflags(write=False)
        object.__setattr__(self, "breaks", breaks)
        object.__setattr__(self, "coefficients", coefficients)

    def __getstate__(self) -> dict:
        return {"breaks": self.breaks, "coefficients": self.coefficients}  # not the cache below

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_matrices", {})

    # ------------------------------------------------------------------ properties
    @property
    def degree(self) -> int:
        return self.coefficients.shape[1] - 1

    @property
    def n_pieces(self) -> int:
        return self.coefficients.shape[0]

    @property
    def value_shape(self) -> tuple[int, ...]:
        return self.coefficients.shape[2:]

    @property
    def durations(self) -> np.ndarray:
        """(S,) piece lengths h, s."""
        return np.diff(self.breaks)

    @property
    def start(self) -> float:
        return float(self.breaks[0])

    @property
    def end(self) -> float:
        return float(self.breaks[-1])

    def restrict(self, t0: float, t1: float) -> PiecewisePolynomial:
        """The pieces that own some time in [t0, t1] (a piece that merely ends at t0 or starts at
        t1 included), unchanged: evaluated anywhere in [t0, t1] they give the same bits as the
        whole. For work on a part of a long trajectory (less to send to a worker)."""
        first = max(0, int(np.searchsorted(self.breaks, t0, side="right")) - 2)
        last = min(self.n_pieces, int(np.searchsorted(self.breaks, t1, side="left")) + 1)
        return PiecewisePolynomial(self.breaks[first : last + 1], self.coefficients[first:last])

    # ------------------------------------------------------------------ evaluation
    def piece_index(self, t: np.ndarray, side: str = "right") -> np.ndarray:
        """Index of the piece that owns each time: right-continuous (last piece closed) or, with
        ``side="left"``, left-continuous (first piece closed) for one-sided limits at breaks."""
        t = np.asarray(t, dtype=float)
        span = self.end - self.start
        tol = 1e-9 * max(span, 1.0)
        if np.any(t < self.start - tol) or np.any(t > self.end + tol):
            raise ValueError(
                f"time outside the trajectory [{self.start:g}, {self.end:g}] s: "
                f"[{float(np.min(t)):g}, {float(np.max(t)):g}] s"
            )
        if side == "left":
            idx = np.searchsorted(self.breaks, t, side="left") - 1
        else:
            idx = np.searchsorted(self.breaks, t, side="right") - 1
        return np.clip(idx, 0, self.n_pieces - 1)

    def __call__(self, t: np.ndarray | float, k: int = 0, side: str = "right") -> np.ndarray:
        """Evaluate the k-th derivative at times ``t``; returns ``t.shape + value_shape``.

        At a break the right-hand piece is used; ``side="left"`` takes the left-hand limit.
        """
        return self.derivatives(t, k, side, k_min=k)[0]

    def derivatives(
        self, t: np.ndarray | float, k_max: int, side: str = "right", k_min: int = 0
    ) -> np.ndarray:
        """Derivatives k_min..k_max stacked on a new leading axis:
        ``(k_max-k_min+1,) + t.shape + value_shape``.

        Times are grouped by piece, and each piece's derivatives are one matrix product of
        powers of tau (with the derivative factors) by its coefficients.
        """
        t = np.asarray(t, dtype=float)
        shape = t.shape
        t = t.ravel()
        idx = self.piece_index(t, side)
        deg = self.degree
        n_k = k_max - k_min + 1
        value_size = int(np.prod(self.value_shape, dtype=int))
        out = np.zeros((n_k, t.size, value_size))
        if t.size and k_min <= deg:
            in_order = bool((idx[1:] >= idx[:-1]).all())
            order = np.arange(t.size) if in_order else np.argsort(idx, kind="stable")
            sorted_idx = idx[order]
            cuts = np.flatnonzero(np.diff(sorted_idx)) + 1
            h_all = self.durations
            coeffs = self.coefficients.reshape(self.n_pieces, deg + 1, value_size)
            # derivative k of sum_j c_j tau^j is sum_i c_(i+k) (i+k)!/i! tau^i / h^k: shift the
            # coefficients once per order, then one matrix product per piece does every order
            ks = [k for k in range(k_min, k_max + 1) if k <= deg]
            shift = np.zeros((len(ks), deg + 1, deg + 1))  # (k, i, j): picks c_j for tau^i
            for q, k in enumerate(ks):
                i = np.arange(deg + 1 - k)
                shift[q, i, i + k] = _falling(i + k, k)
            for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [t.size]])):
                s = sorted_idx[a]
                sel = order[a:b]
                tau = (t[sel] - self.breaks[s]) / h_all[s]
                vander = np.cumprod(np.concatenate([np.ones((tau.size, 1)), np.repeat(tau[:, None], deg, axis=1)], axis=1), axis=1)
                # a single row would go to BLAS's matrix-vector kernel, which rounds differently
                # from the matrix-matrix one: pad it (other row counts still take other SIMD
                # paths on some CPUs, so chunked evaluation agrees to ulps, not bit for bit)
                rows = vander if tau.size > 1 else np.vstack([vander, vander])
                vals = (rows @ self._piece_matrix(s, ks, shift, coeffs))[: tau.size]  # (T_s, k*V)
                # times in order (the usual case) make the piece's samples one slice: no gather
                rows_out = slice(sel[0], sel[-1] + 1) if sel[-1] - sel[0] == sel.size - 1 and in_order else sel
                out[ks[0] - k_min : ks[-1] - k_min + 1, rows_out] = vals.reshape(sel.size, len(ks), value_size).transpose(1, 0, 2)
        return out.reshape((n_k,) + shape + self.value_shape)

    def _piece_matrix(self, s: int, ks: list[int], shift: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
        """(degree+1, K*V): piece s's coefficients of derivatives ``ks`` in powers of tau, scaled by
        1/h^k. Kept for the last :data:`PIECE_MATRICES` pieces asked: a check grid evaluates
        each piece in many consecutive chunks (the same bits as computing it each time)."""
        key = (s, tuple(ks))
        mat = self._matrices.get(key)
        if mat is None:
            scale = self.durations[s] ** -np.array(ks, dtype=float)
            mats = (shift @ coeffs[s]) * scale[:, None, None]  # (k, i, V)
            mat = mats.transpose(1, 0, 2).reshape(self.degree + 1, -1)
            if len(self._matrices) >= PIECE_MATRICES:
                del self._matrices[next(iter(self._matrices))]
            self._matrices[key] = mat
        return mat

    def derivative(self, k: int = 1) -> PiecewisePolynomial:
        """The k-th derivative as a new piecewise polynomial (degree reduced by k, at least 0)."""
        deg = self.degree
        if k == 0:
            return self
        if k > deg:
            return PiecewisePolynomial(self.breaks, np.zeros((self.n_pieces, 1) + self.value_shape))
        powers = np.arange(k, deg + 1)
        factor = _falling(powers, k).reshape((1, -1) + (1,) * len(self.value_shape))
        h = self.durations.reshape((-1, 1) + (1,) * len(self.value_shape))
        return PiecewisePolynomial(self.breaks, self.coefficients[:, k:] * factor / h**k)

    def cost(self, k: int) -> np.ndarray:
        """Exact integral over the whole span of the squared k-th derivative, per value component.

        Returns ``value_shape`` array, units of value^2 / s^(2k-1).
        """
        d = self.derivative(k)
        c = d.coefficients  # (S, m+1, ...)
        m = d.degree
        i = np.arange(m + 1)
        gram = 1.0 / (i[:, None] + i[None, :] + 1.0)
        per_piece = np.einsum("si...,ij,sj...->s...", c, gram, c)
        h = self.durations.reshape((-1,) + (1,) * len(self.value_shape))
        return np.sum(per_piece * h, axis=0)

    # ------------------------------------------------------------------ construction
    def with_degree(self, degree: int) -> PiecewisePolynomial:
        """The same function stored with a higher degree (zero-padded coefficients)."""
        if degree < self.degree:
            raise ValueError("cannot lower the degree of a piecewise polynomial")
        pad = [(0, 0), (0, degree - self.degree)] + [(0, 0)] * len(self.value_shape)
        return PiecewisePolynomial(self.breaks, np.pad(self.coefficients, pad))

    @staticmethod
    def concatenate(parts: list[PiecewisePolynomial]) -> PiecewisePolynomial:
        """Join piecewise polynomials that meet end to start, in time order, into one."""
        degree = max(p.degree for p in parts)
        for a, b in zip(parts[:-1], parts[1:]):
            if abs(a.end - b.start) > 1e-9 * max(1.0, abs(a.end)):
                raise ValueError(f"pieces do not meet: {a.end:g} s then {b.start:g} s")
        breaks = np.concatenate([parts[0].breaks] + [p.breaks[1:] for p in parts[1:]])
        coefficients = np.concatenate([p.with_degree(degree).coefficients for p in parts])
        return PiecewisePolynomial(breaks, coefficients)


@lru_cache(maxsize=64)
def monomial_to_bernstein(degree: int) -> np.ndarray:
    """Matrix M with ``b = M @ a``: Bernstein coefficients on [0, 1] from ascending monomials.

    b_i = sum_{j<=i} comb(i, j) / comb(n, j) a_j. A polynomial lies within the hull of its
    Bernstein coefficients on [0, 1], which certifies bounds between samples.
    """
    n = degree
    m = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for j in range(i + 1):
            m[i, j] = comb(i, j) / comb(n, j)
    m.setflags(write=False)
    return m


@lru_cache(maxsize=64)
def subdivided_bernstein(degree: int, n_sub: int) -> np.ndarray:
    """Matrix ``(n_sub, degree+1, degree+1)``: Bernstein coefficients of each of ``n_sub`` equal
    sub-intervals of [0, 1] from the ascending monomial coefficients on [0, 1]."""
    to_b = monomial_to_bernstein(degree)
    out = np.empty((n_sub, degree + 1, degree + 1))
    width = 1.0 / n_sub
    for q in range(n_sub):
        lo = q * width
        basis = np.zeros((degree + 1, degree + 1))
        for j in range(degree + 1):
            for i in range(j + 1):
                basis[i, j] = comb(j, i) * lo ** (j - i) * width**i
        out[q] = to_b @ basis
    out.setflags(write=False)
    return out


def smoothstep_coefficients(rest_order: int = 4) -> np.ndarray:
    """Ascending coefficients of the polynomial s(tau) on [0, 1] with s(0)=0, s(1)=1 and
    derivatives 1..rest_order zero at both ends (degree 2*rest_order+1)."""
    n = 2 * rest_order + 1
    rows, rhs = [], []
    for end in (0.0, 1.0):
        for k in range(rest_order + 1):
            row = np.zeros(n + 1)
            for j in range(k, n + 1):
                row[j] = factorial(j) / factorial(j - k) * (end ** (j - k) if j > k else 1.0)
            rows.append(row)
            rhs.append(1.0 if (end == 1.0 and k == 0) else 0.0)
    return np.linalg.solve(np.array(rows), np.array(rhs))


@dataclass(frozen=True, eq=False)
class Gathered:
    """One column per time: column ``columns[k]`` of ``pp``'s first value axis, evaluated only at
    the k-th time. It is the diagonal of evaluating every column at every time (K values where that
    is K x N), for work on (time, vehicle) pairs such as the certificate's refinement.

    Duck-types the part of :class:`PiecewisePolynomial` that evaluation uses (``degree``,
    ``value_shape`` = (1, *rest), ``derivatives``). Each value is Horner's rule applied
    elementwise, so it does not depend on the other pairs (nor on the machine's vector width).
    """

    pp: PiecewisePolynomial
    columns: np.ndarray  # (K,) int

    @property
    def degree(self) -> int:
        return self.pp.degree

    @property
    def value_shape(self) -> tuple[int, ...]:
        return (1,) + self.pp.value_shape[1:]

    def derivatives(self, t: np.ndarray, k_max: int, side: str = "right", k_min: int = 0) -> np.ndarray:
        """Derivatives k_min..k_max of pair k's column at t[k]: ``(k_max-k_min+1, K, 1, *rest)``."""
        t = np.asarray(t, dtype=float)
        if t.shape != self.columns.shape:
            raise ValueError(f"one time per pair: {t.shape} times for {self.columns.shape} pairs")
        idx = self.pp.piece_index(t, side)
        tau = (t - self.pp.breaks[idx]) / self.pp.durations[idx]
        c = self.pp.coefficients[idx, :, self.columns]  # (K, deg+1, *rest)
        rest = (1,) * (c.ndim - 2)
        tau, h = tau.reshape((-1,) + rest), self.pp.durations[idx].reshape((-1,) + rest)
        deg = self.degree
        out = np.zeros((k_max - k_min + 1, t.size) + c.shape[2:])
        for k in range(k_min, min(k_max, deg) + 1):
            acc = c[:, deg] * float(perm(deg, k))  # perm(j, k) = j (j-1) ... (j-k+1)
            for j in range(deg - 1, k - 1, -1):
                acc = acc * tau + c[:, j] * float(perm(j, k))
            out[k - k_min] = acc / h**k
        return out[:, :, None]
