"""Clearance ellipsoids: separation certified in the world frame, with a vertical (downwash) radius.

Vehicle i has a horizontal radius a_i and a vertical radius c_i. A pair keeps its clearance when
its world-frame offset d = p_i - p_j satisfies

    (dx^2 + dy^2) / (a_i + a_j)^2 + dz^2 / (c_i + c_j)^2 >= 1,

the ellipsoid with the radii summed per axis. It contains the Minkowski sum of the two vehicles'
ellipsoids (for a sphere and an ellipsoid alike), so the condition is conservative: a pair that
keeps it cannot touch. Scaling z by k = (a_i + a_j) / (c_i + c_j) turns it into a sphere of
radius a_i + a_j, ``g = dx^2 + dy^2 + k^2 dz^2 >= (a_i + a_j)^2``.

The world-frame offset of a local plan is ``R_v(t) (r_i - r_j)``: not a polynomial, since R_v
is trigonometric in the VRB's angles, so the Bernstein certificate of spheres (where the rotation
drops out) does not apply. Instead:

1. Pairs are pruned as spheres in the VRB frame with the larger radius max(a, c): a pair whose
   Bernstein lower bound of |r_i - r_j| is at least max(a_i, c_i) + max(a_j, c_j) on a piece keeps
   any ellipsoid there whatever the rotation.
2. The rest are certified by branch and bound on sub-intervals of the piece: interval jets
   (:mod:`vrbopt.enclosure`) enclose d and d' over each sub-interval, and g is bounded from
   below by the larger of its box bound and its mean-value bound ``g(mid) - w max|g'|``. A
   sub-interval whose bound clears the limit passes; one whose midpoint breaks it is a violation
   (attained); the others are halved, up to :data:`LEVELS` times, after which the bound is
   reported (never a silent pass).
3. The episodes of an attained violation are located on a fine grid and bisected at their ends.

Reported in metres: a pair's separation |d| against the ellipsoid's radius in the direction of
d, with the horizontal and vertical offsets and the radius that binds.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import enclosure as enc
from .checks import (
    CLEARANCE_SUBDIVISIONS,
    TOLERANCE,
    ClearanceReport,
    Violation,
    _bernstein_bounds,
    _candidate_pairs,
    _pair_sq_distance,
    _too_close,
    certify_spheres,
    merge_episodes,
)
from .polynomial import PiecewisePolynomial
from .vrb import euler_zyx_jet

#: Sub-intervals per piece the branch and bound starts from, its most halvings, and the most
#: (sub-interval, pair) rows it refines at once (past it, what is inconclusive is reported).
SUBDIVISIONS, LEVELS, MAX_ROWS = 16, 40, 400_000
#: Points per piece on which an attained violation's episodes and worst point are located, and
#: the rounds that search the worst point closer (each 32 times narrower).
EPISODE_POINTS, WORST_ROUNDS = 2049, 4
_EPS = 8.0 * np.finfo(float).eps


def _taylor(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Taylor coefficients p^(k)(x) / k! (d+1, R, 3) of polynomials with ascending coefficients
    a (d+1, R, 3) at the points x (R,) (repeated synthetic division)."""
    out = a.copy()
    d = a.shape[0] - 1
    for k in range(d):
        for j in range(d - 1, k - 1, -1):
            out[j] = out[j] + x[:, None] * out[j + 1]
    return out


class _Pairs:
    """The offsets of some pairs on one piece of a plan: ``diff`` (d+1, P, 3) ascending
    coefficients in the piece's tau, the piece's start ``t0`` and length ``h``, the VRB (or None:
    world frame), and per pair the scale k^2 of z and the limit (a_i + a_j)^2."""

    def __init__(self, diff, t0, h, vrb, a_sum, c_sum):
        if diff.shape[0] < 2:  # a hold's constant piece: a zero slope term keeps one code path
            diff = np.concatenate([diff, np.zeros_like(diff)])
        self.diff, self.t0, self.h, self.vrb = diff, t0, h, vrb
        self.k2 = (a_sum / c_sum) ** 2
        self.true_sq = a_sum**2  # the ellipsoid in g: reported radii
        self.limit_sq = (a_sum - TOLERANCE) ** 2  # what passes: within TOLERANCE of it

    def world(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        """World-frame offsets (R, 3) of pairs p (R,) at times t (R,)."""
        tau = (t - self.t0) / self.h
        d = np.zeros((t.size, 3))
        for c in self.diff[::-1, p]:
            d = d * tau[:, None] + c
        if self.vrb is None:
            return d
        return np.einsum("rij,rj->ri", euler_zyx_jet(self.vrb.coordinates(t)[None, :, 3:6])[0], d)

    def g(self, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        return x[:, 0] ** 2 + x[:, 1] ** 2 + self.k2[p] * x[:, 2] ** 2

    def lower(self, p: np.ndarray, lo: np.ndarray, hi: np.ndarray, g_mid: np.ndarray) -> np.ndarray:
        """A lower bound of g over each row's [lo, hi] (R,)."""
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        w = (half / self.h)[:, None]
        v = _taylor(self.diff[:, p], (mid - self.t0) / self.h)  # (d+1, R, 3)
        deg = v.shape[0] - 1
        r0 = sum(np.abs(v[j]) * w**j for j in range(1, deg + 1))
        r1 = sum((j * np.abs(v[j]) * w ** (j - 1) for j in range(2, deg + 1)), np.zeros_like(v[0]))
        slack = _EPS * (deg + 1) * sum(np.abs(v[j]) for j in range(deg + 1))
        d = enc.IJet(np.stack([v[0], v[1] / self.h]), np.stack([r0 + slack, (r1 + slack) / self.h]))
        if self.vrb is not None:
            angles = enc.enclose(self.vrb.coordinates, lo, hi, 1)
            d = enc.matvec(enc.euler_zyx(enc.IJet(angles.c[..., 3:6], angles.r[..., 3:6])), d)
        weights = np.stack([np.ones_like(self.k2[p]), np.ones_like(self.k2[p]), self.k2[p]], axis=-1)
        box = np.sum(weights * np.maximum(np.abs(d.c[0]) - d.r[0], 0.0) ** 2, axis=-1)
        slope = 2.0 * np.sum(weights * (np.abs(d.c[0]) + d.r[0]) * (np.abs(d.c[1]) + d.r[1]), axis=-1)
        mean_value = g_mid * (1.0 - 1e-12) - half * slope
        out = np.maximum(box, mean_value)
        return np.where(np.isnan(out), -np.inf, out)


def _report(x: np.ndarray, k2: float) -> tuple[tuple[float, float], str]:
    """For a world offset x (3,) of a pair with z scale k^2: the (horizontal, vertical) offsets
    and the radius that binds (the larger term of the ellipsoid's normalised distance)."""
    horizontal, vertical = float(np.hypot(x[0], x[1])), float(abs(x[2]))
    return (horizontal, vertical), "vertical" if k2 * x[2] ** 2 > horizontal**2 else "horizontal"


def certify_clearance(local: PiecewisePolynomial, radii_m: np.ndarray, names: list[str],
                      vertical_m: np.ndarray | None = None, vrb=None) -> ClearanceReport:
    """Certified separation of a plan (value shape (N, 3)) over its whole span: spheres of radii
    ``radii_m`` (N,), or (S, N) per piece of ``local`` (:func:`vrbopt.checks.certify_spheres`, in
    any frame), or, with ``vertical_m``
    (N,) vertical radii that differ from them, clearance ellipsoids in the world frame
    (:func:`certify_ellipsoids`; ``vrb`` the VRB that carries a local plan, None when ``local``
    is in the world frame already)."""
    if vertical_m is not None and not np.array_equal(vertical_m, radii_m):
        return certify_ellipsoids(local, radii_m, vertical_m, names, vrb)
    return certify_spheres(local, radii_m, names)


def certify_ellipsoids(local: PiecewisePolynomial, horizontal_m: np.ndarray, vertical_m: np.ndarray,
                       names: list[str], vrb=None) -> ClearanceReport:
    """Certified clearance of a plan (value shape (N, 3); in the VRB frame of ``vrb``, or the world
    frame when it is None) against the clearance ellipsoids of radii ``horizontal_m`` and
    ``vertical_m`` (N,), m. The report names the pair of least margin (its separation against the
    ellipsoid's radius in its direction), with its offsets and the radius that binds."""
    n = local.value_shape[0]
    if n < 2:
        return ClearanceReport(np.inf, np.inf, ("", ""), local.start, 0.0, [])
    per_piece = np.ndim(horizontal_m) == 2  # (S, N) radii: an allowance that varies along the flight
    all_h, all_v = horizontal_m, vertical_m
    best = (np.inf, np.inf, np.inf, (0, 1), float(local.start), (), "", 0.0)  # margin, certified, achieved, pair, t, offsets, binds, limit
    violations: list[Violation] = []
    vrb_breaks = vrb.coordinates.breaks if vrb is not None else np.zeros(0)
    for s in range(local.n_pieces):
        coeffs = local.coefficients[s]
        horizontal_m, vertical_m = (all_h[s], all_v[s]) if per_piece else (all_h, all_v)
        big = np.maximum(horizontal_m, vertical_m)
        reach = 2.0 * float(np.max(big))
        t0, t1 = local.breaks[s], local.breaks[s + 1]
        dist, idx = cKDTree(coeffs[0]).query(coeffs[0], k=2)
        start_margin = float(np.min(dist[:, 1] - big - big[idx[:, 1]]))
        pairs = _candidate_pairs(coeffs, reach + max(0.0, min(best[0], start_margin)))
        if pairs.size == 0:
            continue
        pairs = np.sort(pairs, axis=1)
        q = _pair_sq_distance(coeffs, pairs)
        lower_sq, _, tau_min = _bernstein_bounds(q, CLEARANCE_SUBDIVISIONS[0])
        big_lim = big[pairs[:, 0]] + big[pairs[:, 1]]
        lower_m = np.sqrt(np.maximum(lower_sq, 0.0))
        safe = lower_m >= big_lim
        if np.any(safe):  # a bound of the margin whatever the rotation: |d| - the largest radius
            k = int(np.argmin(np.where(safe, lower_m - big_lim, np.inf)))
            if lower_m[k] - big_lim[k] < best[0]:
                best = (float(lower_m[k] - big_lim[k]), float(lower_m[k]), float(lower_m[k]),
                        (int(pairs[k, 0]), int(pairs[k, 1])), float(t0 + tau_min[k] * (t1 - t0)), (), "",
                        float(big_lim[k]))
        near = pairs[~safe]
        if near.size == 0:
            continue
        a_sum = horizontal_m[near[:, 0]] + horizontal_m[near[:, 1]]
        c_sum = vertical_m[near[:, 0]] + vertical_m[near[:, 1]]
        piece = _Pairs(coeffs[:, near[:, 0]] - coeffs[:, near[:, 1]], t0, t1 - t0, vrb, a_sum, c_sum)
        best, found = _branch_and_bound(piece, near, t0, t1, vrb_breaks, best, names)
        violations += found
    margin, certified, achieved, (i, j), t_best, offsets, binds, limit = best
    if not np.isfinite(certified):  # no pair ever came near
        limit = float(np.max(np.maximum(all_h, all_v)[..., i]) + np.max(np.maximum(all_h, all_v)[..., j]))
    return ClearanceReport(certified, achieved, (names[i], names[j]), t_best, limit, merge_episodes(violations),
                           offsets, binds)


def _branch_and_bound(piece: _Pairs, pairs: np.ndarray, t0: float, t1: float, vrb_breaks: np.ndarray, best: tuple,
                      names: list[str]) -> tuple[tuple, list[Violation]]:
    edges = np.union1d(np.linspace(t0, t1, SUBDIVISIONS + 1), vrb_breaks[(vrb_breaks > t0) & (vrb_breaks < t1)])
    n_int, n_pair = edges.size - 1, pairs.shape[0]
    lo = np.repeat(edges[:-1], n_pair)
    hi = np.repeat(edges[1:], n_pair)
    p = np.tile(np.arange(n_pair), n_int)
    attained: dict[int, tuple[float, float]] = {}  # pair -> (g, t) of its worst attained midpoint
    bound_only: dict[int, tuple[float, float, float, float]] = {}  # pair -> (g bound, t, lo, hi)
    for level in range(LEVELS + 1):
        if lo.size == 0:
            break
        mid = 0.5 * (lo + hi)
        x_mid = piece.world(p, mid)
        g_mid = piece.g(p, x_mid)
        lower = piece.lower(p, lo, hi, g_mid)
        limit = piece.limit_sq[p]
        passed = lower >= limit
        # the pair's margin in metres along the midpoint's direction: |x| (sqrt(lower / g) - 1)
        length = np.linalg.norm(x_mid, axis=1)
        ratio = np.sqrt(np.maximum(lower, 0.0) / np.maximum(g_mid, 1e-300))
        radius = length * np.sqrt(piece.true_sq[p] / np.maximum(g_mid, 1e-300))
        margin = np.where(passed, length * ratio - radius, np.inf)
        if np.any(passed):
            k = int(np.argmin(margin))
            if margin[k] < best[0]:
                x = x_mid[k]
                offsets, binds = _report(x, float(piece.k2[p[k]]))
                best = (float(margin[k]), float(length[k] * ratio[k]), float(length[k]),
                        (int(pairs[p[k], 0]), int(pairs[p[k], 1])), float(mid[k]), offsets, binds, float(radius[k]))
        hit = ~passed & (g_mid < limit)
        for r in np.flatnonzero(hit):
            if p[r] not in attained or g_mid[r] < attained[p[r]][0]:
                attained[int(p[r])] = (float(g_mid[r]), float(mid[r]))
        split = ~passed & ~hit
        if level == LEVELS or np.count_nonzero(split) > MAX_ROWS:
            for r in np.flatnonzero(split):
                if int(p[r]) not in attained and (p[r] not in bound_only or lower[r] < bound_only[p[r]][0]):
                    bound_only[int(p[r])] = (float(lower[r]), float(mid[r]), float(lo[r]), float(hi[r]))
            break
        # a pair already seen to break its clearance needs no more bounds (its episodes are
        # located from its attained points below)
        split &= ~np.isin(p, list(attained))
        c = mid[split]
        lo, hi, p = np.concatenate([lo[split], c]), np.concatenate([c, hi[split]]), np.tile(p[split], 2)
    return _violations(piece, pairs, attained, bound_only, t0, t1, best, names)


def _violations(piece: _Pairs, pairs, attained, bound_only, t0, t1, best, names):
    out: list[Violation] = []
    h = t1 - t0
    for q, (_, t_worst) in sorted(attained.items()):
        ids = np.array([q])

        def g_of_tau(tau, ids=ids):
            t = t0 + np.asarray(tau) * h
            return piece.g(np.repeat(ids, t.size), piece.world(np.repeat(ids, t.size), t))

        grid = np.union1d(np.linspace(0.0, 1.0, EPISODE_POINTS), [(t_worst - t0) / h])
        values = g_of_tau(grid)
        k = int(np.argmin(values))
        tau_w, width = float(grid[k]), 1.0 / (EPISODE_POINTS - 1)
        for _ in range(WORST_ROUNDS):  # the attained minimum, closer: 65 points across +-width, then +-width/32
            fine = np.clip(tau_w + width * np.linspace(-1.0, 1.0, 65), 0.0, 1.0)
            f_vals = g_of_tau(fine)
            if f_vals.min() < values[k]:
                tau_w, values[k] = float(fine[np.argmin(f_vals)]), float(f_vals.min())
            width /= 32.0
        x = piece.world(ids, np.array([t0 + tau_w * h]))[0]
        length = float(np.linalg.norm(x))
        offsets, binds = _report(x, float(piece.k2[q]))
        radius = length * float(np.sqrt(piece.true_sq[q] / max(values[k], 1e-300)))
        i, j = int(pairs[q, 0]), int(pairs[q, 1])
        for a, b in _too_close(g_of_tau, float(piece.limit_sq[q]), tau_w):
            out.append(Violation(f"{names[i]}-{names[j]}", "separation_m", t0 + tau_w * h, length, radius,
                                 t0 + a * h, t0 + b * h, (i, j), False, offsets, binds))
        if length - radius < best[0]:
            best = (length - radius, length, length, (i, j), t0 + tau_w * h, offsets, binds, radius)
    for q, (g_low, t_mid, lo, hi) in sorted(bound_only.items()):
        i, j = int(pairs[q, 0]), int(pairs[q, 1])
        x = piece.world(np.array([q]), np.array([t_mid]))[0]
        length = float(np.linalg.norm(x))
        offsets, binds = _report(x, float(piece.k2[q]))
        g_mid = float(piece.g(np.array([q]), x[None])[0])
        radius = length * float(np.sqrt(piece.true_sq[q] / max(g_mid, 1e-300)))
        value = length * float(np.sqrt(max(g_low, 0.0) / max(g_mid, 1e-300)))
        out.append(Violation(f"{names[i]}-{names[j]}", "separation_m", t_mid, value, radius, lo, hi, (i, j), True,
                             offsets, binds))
        if value - radius < best[0]:
            best = (value - radius, value, length, (i, j), t_mid, offsets, binds, radius)
    return best, out
