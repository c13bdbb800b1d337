"""Feasibility checks: certified clearance and actuator limits.

Clearance is planned and certified in the VRB frame, where ``||p_i - p_j|| = ||r_i - r_j||``
exactly (R_v is a rotation). On every piece of the local plan the squared distance of a pair is a
polynomial; its Bernstein coefficients on sub-intervals bound it from below everywhere, so the
reported minimum is a certificate between samples, not a sample minimum.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .flatness import FlatState
from .polynomial import PiecewisePolynomial, subdivided_bernstein
from .vehicle import VehicleModel

#: The one tolerance of every check, in SI units (m, N, rad, rad/s): a value within it of its limit
#: passes. The spec validator, the clearance certificate and the limit checks use it alike.
TOLERANCE = 1e-9

#: Sub-intervals per piece for the Bernstein lower bound, and the finer split used for pairs whose
#: bound is inconclusive (lower bound below the limit, sampled minimum above it).
CLEARANCE_SUBDIVISIONS = (32, 1024)
#: Samples of the refined search for the attained minimum around the best node.
FINE_SAMPLES = 257


@dataclass(frozen=True)
class Violation:
    """One limit broken: by whom, when (worst time and the episode), what, how much, and the limit."""

    vehicle: str
    quantity: str
    time_s: float
    value: float
    limit: float
    start_s: float
    end_s: float
    indices: tuple = ()  # the vehicle indices of a pair (clearance violations)
    bound: bool = False  # the value is a certified bound between samples, not an attained value
    offsets_m: tuple = ()  # a clearance ellipsoid's pair: (horizontal, vertical) offsets at time_s, m
    binds: str = ""  # ... and which of its radii binds there: "horizontal" or "vertical"

    @property
    def margin(self) -> float:
        """How far beyond its limit (negative): -|value - limit|."""
        return -abs(self.value - self.limit)

    def message(self) -> str:
        span = "" if self.start_s == self.end_s else f" (from {self.start_s:.3f} s to {self.end_s:.3f} s)"
        what = "bound between samples " if self.bound else ""
        if self.quantity in ("free_fall", "heading_singular"):
            return f"{self.vehicle}: {self.quantity} at t = {self.time_s:.3f} s{span}"
        side = "above the upper" if self.value > self.limit else "below the lower"
        value, limit = distinct(self.value, self.limit)
        shape = (f" (offsets {self.offsets_m[0]:.4g} m horizontal, {self.offsets_m[1]:.4g} m vertical: the "
                 f"{self.binds} radius binds)" if self.offsets_m else "")
        return (f"{self.vehicle}: {self.quantity} {what}= {value} at t = {self.time_s:.3f} s, {side} limit {limit}"
                f"{shape}{span}")

    def as_dict(self) -> dict:
        """The violation as diagnostics and reports list it."""
        return {"vehicle": self.vehicle, "quantity": self.quantity, "time_s": self.time_s,
                "value": float(self.value) if np.isfinite(self.value) else None, "limit": self.limit,
                "start_s": self.start_s, "end_s": self.end_s, "bound": self.bound, "message": self.message(),
                **({"vehicle_indices": [int(i) for i in self.indices]} if self.indices else {}),
                **({"horizontal_offset_m": self.offsets_m[0], "vertical_offset_m": self.offsets_m[1],
                    "binding_radius": self.binds} if self.offsets_m else {})}


#: Violations that are states (no value beyond a limit) or jumps, not extremes of a quantity.
_NOT_EXTREMES = ("free_fall", "heading_singular", "switch_jump_")


def with_violations(worst: dict[str, Margin], violations: list[Violation]) -> dict[str, Margin]:
    """Per quantity, the worse of ``worst`` (the certified bound of what passed) and the worst
    violation: a reported extreme never passes while a violation of it is listed."""
    out = dict(worst)
    for v in violations:
        if v.quantity.startswith(_NOT_EXTREMES):
            continue
        if v.quantity not in out or v.margin < out[v.quantity].margin:
            out[v.quantity] = Margin(v.margin, v.value, v.limit, v.time_s)
    return out


def tagged(plan: list[Violation], flown: list[Violation]) -> list[dict]:
    """An export report's violations: the plan's and the flown trajectories', each saying which."""
    return [{**v.as_dict(), "source": "plan"} for v in plan] + [{**v.as_dict(), "source": "flown"} for v in flown]


def distinct(value: float, limit: float, digits: int = 6) -> tuple[str, str]:
    """``value`` and ``limit`` printed with at least ``digits`` significant digits and as many more
    as it takes for a value beyond :data:`TOLERANCE` of its limit not to print as the limit (a
    separation of 0.19999985 m against 0.2 m is not "0.2000"). A value within the tolerance
    passes, and prints as its limit."""
    if not (np.isfinite(value) and np.isfinite(limit)):
        return f"{value:.{digits}g}", f"{limit:.{digits}g}"
    if abs(value - limit) <= TOLERANCE:
        return f"{limit:.{digits}g}", f"{limit:.{digits}g}"
    for d in range(digits, 18):
        a, b = f"{value:.{d}g}", f"{limit:.{d}g}"
        if a != b:
            return a, b
    return repr(float(value)), repr(float(limit))


def shown(value: float, limit: float, digits: int = 4) -> str:
    """A reported figure (a worst value, a separation): :func:`distinct`'s value at ``digits``."""
    return distinct(value, limit, digits)[0]


def limit_side(margin: float, value: float, limit: float) -> str:
    """Which limit a margin is measured to: "upper" when it is limit - value, "lower" when it is
    value - limit (two-sided quantities report the nearer side)."""
    return "upper" if abs((limit - value) - margin) <= abs((value - limit) - margin) else "lower"


@dataclass(frozen=True)
class ClearanceReport:
    """The pair with the smallest clearance margin over the whole plan.

    certified_m is a lower bound of its distance valid at every time; achieved_m is attained at
    ``time_s`` (they differ by the certificate's resolution); limit_m is its own s_i + s_j.
    """

    certified_m: float
    achieved_m: float
    pair: tuple[str, str]
    time_s: float
    limit_m: float
    violations: list[Violation] = field(default_factory=list)
    offsets_m: tuple = ()  # clearance ellipsoids: the pair's (horizontal, vertical) offsets at time_s, m
    binds: str = ""  # ... and the radius that binds there

    @property
    def margin_m(self) -> float:
        """certified_m - limit_m: how far the worst pair stays outside its clearance."""
        return self.certified_m - self.limit_m


def _pair_sq_distance(coeffs: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Ascending coefficients (P, 2d+1) of ||r_i - r_j||^2 on one piece; coeffs (d+1, N, 3)."""
    diff = coeffs[:, pairs[:, 0], :] - coeffs[:, pairs[:, 1], :]  # (d+1, P, 3)
    n = diff.shape[0]
    q = np.zeros((pairs.shape[0], 2 * n - 1))
    for i in range(n):
        q[:, i : i + n] += np.einsum("pa,jpa->pj", diff[i], diff)
    return q


#: Pairs whose Bernstein bounds are computed together: a block's temporaries ((pairs, n_sub (m+1))
#: coefficients, (pairs, FINE_SAMPLES) values) stay in the cache (per pair the same operations: the
#: same numbers as all pairs at once, at half the time on 100,000 pairs of degree 32).
BERNSTEIN_BLOCK = 256


def _bernstein_bounds(q: np.ndarray, n_sub: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For polynomials q (P, m+1) on [0, 1]: a certified lower bound, an attained value close to
    the minimum, and the tau where it is attained.

    The lower bound is the least Bernstein coefficient over ``n_sub`` sub-intervals. The attained
    value is refined on a fine grid around the best node, so it approaches the true minimum.
    """
    m = q.shape[1] - 1
    basis = subdivided_bernstein(m, n_sub)
    flat = basis.reshape(-1, m + 1).T  # (m+1, n_sub (m+1)): one matrix product for every pair
    abs_flat = np.abs(flat)
    fine = np.linspace(0.0, 1.0, FINE_SAMPLES)[None, :]
    lower, attained, where = np.empty(q.shape[0]), np.empty(q.shape[0]), np.empty(q.shape[0])
    for a in range(0, q.shape[0], BERNSTEIN_BLOCK):
        qb = q[a : a + BERNSTEIN_BLOCK]
        b = qb @ flat  # (P, n_sub (m+1))
        # the change of basis rounds: widen the bound by the standard forward-error bound of the
        # product, (m + 1) eps |B| |q| (coefficient by coefficient, whatever the order of the sum)
        low = np.abs(qb) @ abs_flat
        low *= (m + 1) * np.finfo(float).eps
        np.subtract(b, low, out=low)
        b = b.reshape(qb.shape[0], n_sub, m + 1)
        ends = np.concatenate([b[:, :, 0], b[:, -1:, -1]], axis=1)  # values at the n_sub+1 nodes
        k = np.argmin(ends, axis=1)
        lo = np.maximum(k - 1, 0) / n_sub
        hi = np.minimum(k + 1, n_sub) / n_sub
        tau = lo[:, None] + (hi - lo)[:, None] * fine
        vals = np.zeros_like(tau)
        for j in range(m, -1, -1):  # Horner, one pair per row (in place: the same roundings)
            vals *= tau
            vals += qb[:, j : j + 1]
        best = np.argmin(vals, axis=1)
        rows = np.arange(qb.shape[0])
        block = slice(a, a + qb.shape[0])
        attained[block] = vals[rows, best]
        where[block] = tau[rows, best]
        lower[block] = np.minimum(low.min(axis=1), attained[block])
    return lower, attained, where


#: Points of the grid on which a too-close pair's episodes are located, then bisected at their ends.
EPISODE_GRID = 513
#: Bisection steps at each end of an episode: its ends to 2^-40 of the piece.
EPISODE_BISECTIONS = 40


def _horner(q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    out = np.zeros_like(tau)
    for c in q[::-1]:
        out = out * tau + c
    return out


def _too_close(q, limit_sq: float, tau_min: float) -> list[tuple[float, float]]:
    """The spans of tau in [0, 1] where the squared distance q (ascending coefficients, or a
    function of tau arrays) is below ``limit_sq``: located on a grid (which holds the attained
    minimum ``tau_min``, so the worst point's episode is never missed), each end bisected. The
    times a pair is actually too close, not its whole polynomial piece."""
    tau = np.union1d(np.linspace(0.0, 1.0, EPISODE_GRID), [tau_min])
    bad = _value(q, tau) < limit_sq
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    out = []
    for a, b in zip(starts, ends):
        lo = tau[a] if a == 0 else _bisect(q, limit_sq, tau[a - 1], tau[a])
        hi = tau[b] if b == tau.size - 1 else _bisect(q, limit_sq, tau[b + 1], tau[b])
        out.append((float(lo), float(hi)))
    return out


def _value(q, tau: np.ndarray) -> np.ndarray:
    return q(tau) if callable(q) else _horner(q, tau)


def _bisect(q, limit_sq: float, good: float, bad: float) -> float:
    """The boundary between a point outside the clearance and one inside it (the inside end)."""
    for _ in range(EPISODE_BISECTIONS):
        mid = 0.5 * (good + bad)
        if _value(q, np.array([mid]))[0] < limit_sq:
            bad = mid
        else:
            good = mid
    return bad


def _bound_span(q: np.ndarray, limit_sq: float) -> list[tuple[float, float]]:
    """Where only the Bernstein bound breaks the clearance: the span of the fine sub-intervals
    whose bound is below ``limit_sq``."""
    n_sub = CLEARANCE_SUBDIVISIONS[1]
    b = np.einsum("qij,j->qi", subdivided_bernstein(q.size - 1, n_sub), q).min(axis=1)
    low = np.flatnonzero(b < limit_sq)
    return [(float(low[0] / n_sub), float((low[-1] + 1) / n_sub))] if low.size else [(0.0, 1.0)]


def _candidate_pairs(coeffs: np.ndarray, threshold: float) -> np.ndarray:
    """Pairs whose Bernstein hull boxes on the piece come within ``threshold`` (m)."""
    n_veh = coeffs.shape[1]
    if n_veh < 2:
        return np.zeros((0, 2), dtype=int)
    to_b = subdivided_bernstein(coeffs.shape[0] - 1, 1)[0]
    hull = np.einsum("ij,jna->ina", to_b, coeffs)
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    radius = np.linalg.norm(half, axis=1)
    tree = cKDTree(centre)
    pairs = tree.query_pairs(threshold + 2.0 * float(radius.max()) + 1e-12, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=int)
    gap = np.maximum(np.abs(centre[pairs[:, 0]] - centre[pairs[:, 1]]) - half[pairs[:, 0]] - half[pairs[:, 1]], 0.0)
    keep = np.linalg.norm(gap, axis=1) <= threshold
    return pairs[keep]


def certify_spheres(local: PiecewisePolynomial, radii_m: np.ndarray, names: list[str]) -> ClearanceReport:
    """Certified separation of a local plan (value shape (N, 3)) over its whole span; ``radii_m``
    (N,), or (S, N) radii per piece (an allowance that varies along the flight).

    The report names the pair with the smallest margin (certified distance minus its own
    s_i + s_j), which with mixed radii need not be the closest pair. A pair breaks its clearance
    when its attained distance is below s_i + s_j by more than :data:`TOLERANCE`, or when only
    the bound (after the fine subdivision) is (reported as a bound). Pairs are pruned with hull
    boxes and a k-d tree, so the cost grows with the number of pairs that come close, not N^2.
    """
    n_veh = local.value_shape[0]
    if n_veh < 2:
        return ClearanceReport(np.inf, np.inf, ("", ""), local.start, 0.0, [])
    per_piece = np.ndim(radii_m) == 2
    all_radii = radii_m
    limit_max = 2.0 * float(np.max(radii_m))
    best: tuple[float, float, float, tuple[int, int], float, float] = (np.inf, np.inf, np.inf, (0, 1),
                                                                      float(local.start), np.nan)
    # margin, certified, achieved, pair, time, limit
    violations: list[Violation] = []
    h = local.durations
    for s in range(local.n_pieces):
        coeffs = local.coefficients[s]
        if per_piece:
            radii_m = all_radii[s]
            limit_max = 2.0 * float(np.max(radii_m))
        start = coeffs[0]
        # an upper bound on this piece's smallest margin from its start, so pruning keeps it
        dist, idx = cKDTree(start).query(start, k=2)
        start_margin = float(np.min(dist[:, 1] - radii_m - radii_m[idx[:, 1]]))
        threshold = limit_max + max(0.0, min(best[0], start_margin))
        pairs = _candidate_pairs(coeffs, threshold)
        if pairs.size == 0:
            continue
        q = _pair_sq_distance(coeffs, pairs)
        limit_pair = radii_m[pairs[:, 0]] + radii_m[pairs[:, 1]]
        moving = np.any(np.abs(q[:, 1:]) > 0.0, axis=1)
        lower = q[:, 0].copy()
        achieved = q[:, 0].copy()
        tau = np.zeros(pairs.shape[0])
        if np.any(moving):
            lo_m, ach_m, tau_m = _bernstein_bounds(q[moving], CLEARANCE_SUBDIVISIONS[0])
            lower[moving], achieved[moving], tau[moving] = lo_m, ach_m, tau_m
            limit_sq = (limit_pair - TOLERANCE) ** 2
            unsure = moving & (lower < limit_sq) & (achieved >= limit_sq)
            if np.any(unsure):
                lo_f, ach_f, tau_f = _bernstein_bounds(q[unsure], CLEARANCE_SUBDIVISIONS[1])
                lower[unsure], achieved[unsure], tau[unsure] = lo_f, ach_f, tau_f
        t_min = local.breaks[s] + tau * h[s]
        lower_m = np.sqrt(np.maximum(lower, 0.0))
        achieved_m = np.sqrt(np.maximum(achieved, 0.0))
        margin = lower_m - limit_pair
        k = int(np.argmin(margin))
        if margin[k] < best[0]:
            i, j = sorted(pairs[k])
            best = (float(margin[k]), float(lower_m[k]), float(achieved_m[k]), (int(i), int(j)), float(t_min[k]),
                    float(limit_pair[k]))
        for p in np.flatnonzero(lower_m < limit_pair - TOLERANCE):
            attained = achieved_m[p] < limit_pair[p] - TOLERANCE
            i, j = sorted(pairs[p])
            spans = (_too_close(q[p], (limit_pair[p] - TOLERANCE) ** 2, tau[p]) if attained
                     else _bound_span(q[p], (limit_pair[p] - TOLERANCE) ** 2))
            for a, b in spans:
                violations.append(Violation(
                    f"{names[i]}-{names[j]}", "separation_m", float(t_min[p]),
                    float(achieved_m[p] if attained else lower_m[p]), float(limit_pair[p]),
                    float(local.breaks[s] + a * h[s]), float(local.breaks[s] + b * h[s]), (int(i), int(j)),
                    bound=not attained,
                ))
    _, certified_m, achieved_min, (i, j), t_best, limit = best
    violations = merge_episodes(violations)  # a pair's violations on consecutive pieces
    if not np.isfinite(limit):  # no pair ever came near: the limit of the named pair
        limit = float(np.max(all_radii[..., i]) + np.max(all_radii[..., j]))
    return ClearanceReport(certified_m, achieved_min, (names[i], names[j]), t_best, limit, violations)


def merge_episodes(violations: list[Violation], gap_s: float = 0.0) -> list[Violation]:
    """Join episodes of one vehicle (or pair) and quantity that touch (start within ``gap_s`` of
    the previous end) into one, keeping the point furthest beyond its limit."""
    merged: list[Violation] = []
    for v in sorted(violations, key=lambda v: (v.vehicle, v.quantity, v.start_s)):
        last = merged[-1] if merged else None
        if last and (last.vehicle, last.quantity) == (v.vehicle, v.quantity) and v.start_s - last.end_s <= gap_s + 1e-9:
            worst = v if abs(v.value - v.limit) > abs(last.value - last.limit) else last
            merged[-1] = Violation(v.vehicle, v.quantity, worst.time_s, worst.value, worst.limit,
                                   last.start_s, max(last.end_s, v.end_s), v.indices, worst.bound,
                                   worst.offsets_m, worst.binds)
        else:
            merged.append(v)
    return sorted(merged, key=lambda v: (v.time_s, v.vehicle, v.quantity))


# ------------------------------------------------------------------------------------- actuators
@dataclass(frozen=True)
class Margin:
    """Worst margin of one quantity for one vehicle: limit minus value (negative = violated)."""

    margin: float
    value: float
    limit: float
    time_s: float


def _episodes(bad: np.ndarray) -> list[tuple[int, int]]:
    """[start, end] index pairs of the runs of True in a 1-D bool array."""
    if not np.any(bad):
        return []
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def two_sided(lo: np.ndarray, hi: np.ndarray, low: float, high: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(margin, value, limit) of values within [lo, hi] against the limits [low, high], judged on the
    nearer side (a point is lo == hi). The margin is how far inside the limit (negative: broken)."""
    below, above = lo - low, high - hi
    lower = below < above
    value = lo if lo is hi else np.where(lower, lo, hi)
    return np.minimum(below, above), value, np.where(lower, low, high)


def limit_margins(vehicle: VehicleModel, rotor_n: tuple, thrust_n: tuple, tilt_rad: np.ndarray,
                  body_rate_radps: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per quantity: (margin, value, limit), each of the leading shape (..., N).

    ``rotor_n`` (low, high) bounds of the rotor forces (..., N, 4), ``thrust_n`` (low, high) of the
    thrust (..., N), ``tilt_rad`` and ``body_rate_radps`` (the norm) upper bounds (..., N). Values at a
    time pass equal low and high; bounds over an interval give the margin of the worst value in it.
    The rotor entry is the worst rotor.
    """
    rotor = two_sided(rotor_n[0], rotor_n[1], vehicle.rotor_force_min_n, vehicle.rotor_force_max_n)  # (..., N, 4) each
    worst_rotor = np.argmin(rotor[0], axis=-1)[..., None]
    return {
        "rotor_force_n": (np.take_along_axis(rotor[0], worst_rotor, axis=-1)[..., 0],
                          np.take_along_axis(rotor[1], worst_rotor, axis=-1)[..., 0],
                          np.take_along_axis(rotor[2], worst_rotor, axis=-1)[..., 0]),
        "thrust_n": two_sided(thrust_n[0], thrust_n[1], vehicle.thrust_min_n, vehicle.thrust_max_n),
        "tilt_rad": (vehicle.max_tilt_rad - tilt_rad, tilt_rad, np.broadcast_to(vehicle.max_tilt_rad, tilt_rad.shape)),
        "body_rate_radps": (vehicle.max_body_rate_radps - body_rate_radps, body_rate_radps,
                            np.broadcast_to(vehicle.max_body_rate_radps, body_rate_radps.shape)),
    }


def limit_scales(vehicle: VehicleModel) -> dict[str, float]:
    """Per quantity, the scale a margin is divided by to compare limits of different units: the
    width of a two-sided range, else the limit (1 where that is zero)."""
    m = vehicle.motion
    out = {"rotor_force_n": vehicle.rotor_force_max_n - vehicle.rotor_force_min_n,
           "thrust_n": vehicle.thrust_max_n - vehicle.thrust_min_n, "tilt_rad": vehicle.max_tilt_rad,
           "body_rate_radps": vehicle.max_body_rate_radps, "speed_xy_mps": m.max_speed_xy_mps,
           "climb_mps": m.max_climb_mps, "descent_mps": m.max_descent_mps, "acceleration_xy_mps2": m.max_acceleration_mps2,
           "acceleration_z_mps2": m.max_acceleration_mps2, "altitude_m": m.ceiling_m}
    if m.geofence_m is not None:
        for a, axis in enumerate("xyz"):
            out[f"geofence_{axis}_m"] = m.geofence_m[1][a] - m.geofence_m[0][a]
    return {q: abs(s) if s else 1.0 for q, s in out.items() if s is not None}


def motion_margins(vehicle: VehicleModel, position: tuple, velocity: tuple, acceleration: tuple) -> dict:
    """Per motion limit of ``vehicle`` that is set: (margin, value, limit), each (..., N).

    ``position``, ``velocity`` and ``acceleration`` are (low, high) bounds (..., N, 3) of the world
    position (m), velocity (m/s) and acceleration (m/s^2), equal at a point. The horizontal
    speed and acceleration are bounded by the norm of the larger magnitudes of x and y; the
    vertical ones (climb = up, descent = down, |a_z|) and the ceiling and geofence by the bounds.
    """
    lim = vehicle.motion
    out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def upper(q: str, value: np.ndarray, limit: float | None) -> None:
        if limit is not None:
            out[q] = (limit - value, value, np.broadcast_to(limit, value.shape))

    def peak(b: tuple) -> np.ndarray:
        return b[0] if b[0] is b[1] else np.maximum(np.abs(b[0]), np.abs(b[1]))

    def norm_xy(b: tuple) -> np.ndarray:
        m = peak(b)
        return np.sqrt(m[..., 0] * m[..., 0] + m[..., 1] * m[..., 1])

    upper("speed_xy_mps", norm_xy(velocity), lim.max_speed_xy_mps)
    upper("climb_mps", velocity[1][..., 2], lim.max_climb_mps)
    upper("descent_mps", -velocity[0][..., 2], lim.max_descent_mps)
    upper("acceleration_xy_mps2", norm_xy(acceleration), lim.max_acceleration_mps2)
    upper("acceleration_z_mps2", np.abs(peak(acceleration)[..., 2]), lim.max_acceleration_mps2)
    upper("altitude_m", position[1][..., 2], lim.ceiling_m)
    if lim.geofence_m is not None:
        for a, axis in enumerate("xyz"):
            out[f"geofence_{axis}_m"] = two_sided(position[0][..., a], position[1][..., a], lim.geofence_m[0][a],
                                                  lim.geofence_m[1][a])
    return out


def actuator_quantities(state: FlatState, vehicle: VehicleModel,
                        position: np.ndarray | None = None) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per quantity: (margin, value, limit) arrays of shape (T, N) at the sampled states, and the
    motion limits when ``position`` (5, T, N, 3) (position and its derivatives) is given."""
    u, f = state.rotor_force_n, state.thrust_n
    out = limit_margins(vehicle, (u, u), (f, f), state.tilt_rad, np.linalg.norm(state.body_rate_radps, axis=-1))
    if position is not None:
        out.update(motion_margins(vehicle, (position[0], position[0]), (position[1], position[1]),
                                  (position[2], position[2])))
    return out


@dataclass(frozen=True, eq=False)
class MarginTable:
    """Worst margin of every quantity for every vehicle, as arrays (Q, N): margin (limit minus
    value, negative = violated), the value, the limit and the time (s) where it is attained."""

    quantities: tuple[str, ...]
    margin: np.ndarray
    value: np.ndarray
    limit: np.ndarray
    time_s: np.ndarray

    def merge(self, other: MarginTable) -> MarginTable:
        """The worse of two tables entry by entry; on a tie this one (the earlier chunk) is kept."""
        take = ~(self.margin <= other.margin)
        return MarginTable(self.quantities, *(np.where(take, b, a) for a, b in (
            (self.margin, other.margin), (self.value, other.value), (self.limit, other.limit),
            (self.time_s, other.time_s))))

    def as_dict(self, names: list[str]) -> dict[str, dict[str, Margin]]:
        """vehicle name -> quantity -> :class:`Margin`."""
        cols = [a.tolist() for a in (self.margin, self.value, self.limit, self.time_s)]
        return {name: {q: Margin(cols[0][i][n], cols[1][i][n], cols[2][i][n], cols[3][i][n])
                       for i, q in enumerate(self.quantities)} for n, name in enumerate(names)}


def check_actuators(
    t: np.ndarray, state: FlatState, vehicle: VehicleModel, names: list[str], position: np.ndarray | None = None
) -> tuple[MarginTable, list[Violation]]:
    """Worst margins per vehicle and quantity, and every violation as an episode.

    ``t`` (T,) and ``state`` with leading shape (T, N); with ``position`` (5, T, N, 3) the motion
    limits too. Free fall and heading singularities are violations too (quantities
    ``free_fall`` and ``heading_singular``).
    """
    return check_quantities(t, actuator_quantities(state, vehicle, position), state.free_fall,
                            state.heading_singular, names)


def check_quantities(t: np.ndarray, quantities: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                     free_fall: np.ndarray, heading_singular: np.ndarray, names: list[str]
                     ) -> tuple[MarginTable, list[Violation]]:
    """:func:`check_actuators` from the quantities' (margin, value, limit) arrays (T, N) and the
    (T, N) free-fall and heading flags."""
    violations: list[Violation] = []
    cols = np.arange(len(names))
    table = []
    for quantity, (margin, value, limit) in quantities.items():
        k = np.argmin(margin, axis=0)  # worst sample of every vehicle at once
        worst_m, worst_v, worst_l = margin[k, cols], value[k, cols], limit[k, cols]
        table.append((worst_m, worst_v, worst_l, t[k]))
        for n in np.flatnonzero(worst_m < -TOLERANCE):
            for a, b in _episodes(margin[:, n] < -TOLERANCE):
                w = a + int(np.argmin(margin[a : b + 1, n]))
                violations.append(Violation(names[n], quantity, float(t[w]), float(value[w, n]), float(limit[w, n]), float(t[a]), float(t[b])))
    for quantity, flag in (("free_fall", free_fall), ("heading_singular", heading_singular)):
        for n in np.flatnonzero(np.any(flag, axis=0)):
            for a, b in _episodes(flag[:, n]):
                violations.append(Violation(names[n], quantity, float(t[a]), 1.0, 0.0, float(t[a]), float(t[b])))
    margins = MarginTable(tuple(quantities), *(np.array([row[i] for row in table], dtype=float) for i in range(4)))
    return margins, violations
