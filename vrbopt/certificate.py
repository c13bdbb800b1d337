"""Limits certified between samples: thrust, rotor forces, tilt, body rate, the motion limits
(speeds, accelerations, ceiling, geofence) and height above the floor hold at every instant, not
only on the check grid.

The show is cut into intervals that never straddle a break of the VRB spline or of the local
plan (so a phase shorter than the check period is an interval of its own), ``CERTIFY_STRIDE``
check periods long at most. On each, the flatness map runs on interval jets
(:mod:`vrbopt.enclosure`), which bound every output over the whole interval. An interval whose
bound breaks a limit is looked at closer: if the quantity breaks the limit at the interval's
midpoint (evaluated through :mod:`vrbopt.sampling`), that is a violation, attained; otherwise the
interval is halved, up to ``MAX_REFINEMENTS`` times, after which the bound itself is reported as
the violation (the certificate never passes what it cannot bound). The worst point of an attained
violation episode is then searched closer on that vehicle alone (``LOCALIZE_ROUNDS`` rounds, each
narrowing the window four times).

The intervals are certified in consecutive parts (``CERTIFY_CHUNK`` interval-vehicles), so memory
does not grow with the show's length; every rule is one interval's own and the search starts from
the merged episodes, so the result does not depend on the parts or on what runs them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import enclosure as enc
from .checks import (
    TOLERANCE,
    Margin,
    Violation,
    actuator_quantities,
    limit_margins,
    merge_episodes,
    motion_margins,
    with_violations,
)
from .executor import Serial
from .flatness import flat_bounds, flat_to_state
from .polynomial import Gathered, PiecewisePolynomial
from .progress import progress
from .sampling import evaluate
from .vehicle import VehicleModel
from .vrb import VrbTrajectory

#: Base interval of the certificate, in check periods (refined where a bound is inconclusive).
CERTIFY_STRIDE = 20
#: Halvings of an inconclusive interval before its bound is reported as the violation.
MAX_REFINEMENTS = 20
#: Most intervals refined per level: past it, what is still inconclusive is reported as a bound
#: (the work stays bounded whatever the show).
MAX_REFINED = 100_000
#: Inconclusive intervals in one level from which a vehicle that already fails on an interval is
#: not refined there (see _certify_part).
SETTLE_ROWS = 2_000
#: Attained violation episodes whose worst point is searched closer (the first ones in time), and
#: the rounds of that search (each narrows the window four times).
LOCALIZE_MAX, LOCALIZE_ROUNDS = 256, 10
#: Intervals x vehicles certified at once (bounds memory whatever the show's length and team).
CERTIFY_CHUNK = 50_000


@dataclass(frozen=True, eq=False)
class LimitCertificate:
    """What held between samples: every violation found, and per quantity the worst certified bound
    of the intervals that passed (as a :class:`~vrbopt.checks.Margin`, limit minus bound)."""

    violations: list[Violation]
    worst: dict[str, Margin]
    intervals: int  # interval-vehicles evaluated, refinements included

    @property
    def extremes(self) -> dict[str, Margin]:
        """Per quantity, the worst certified value: :attr:`worst`, or the worst violation where
        one is worse (what a report shows; it never passes while a violation is listed)."""
        return with_violations(self.worst, self.violations)


def intervals(start: float, end: float, step: float, breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive intervals covering [start, end]: at most ``step`` long, split at every break."""
    n = max(1, int(np.ceil((end - start) / step - 1e-9)))
    edges = np.union1d(start + (end - start) * np.arange(n + 1) / n, breaks[(breaks > start) & (breaks < end)])
    keep = np.diff(edges) > 1e-12 * max(1.0, abs(end))
    return edges[:-1][keep], edges[1:][keep]


@dataclass(frozen=True, eq=False)
class PlanSource:
    """The planned flight: a VRB trajectory carrying the local plan (every vehicle flies the VRB's yaw)."""

    vrb: VrbTrajectory
    local: PiecewisePolynomial

    @property
    def span(self) -> tuple[float, float]:
        return self.vrb.start, self.vrb.end

    def breaks(self) -> np.ndarray:
        return np.union1d(self.vrb.coordinates.breaks, self.local.breaks)

    def enclosures(self, lo: np.ndarray, hi: np.ndarray) -> tuple[enc.IJet, enc.IJet]:
        """Interval jets of the positions (5, M, N, 3) and yaws (3, M, N) over each interval."""
        coords = enc.enclose(self.vrb.coordinates, lo, hi, 4)  # (5, M, 6)
        rot = enc.euler_zyx(coords[..., 3:6])  # (5, M, 3, 3)
        r = enc.enclose(self.local, lo, hi, 4)  # (5, M, N, 3)
        origin = enc.IJet(coords.c[..., None, :3], coords.r[..., None, :3])
        pos = origin + enc.matvec(enc.IJet(rot.c[:, :, None], rot.r[:, :, None]), r)
        n = r.c.shape[2]
        yaw = enc.IJet(np.repeat(coords.c[:3, :, None, 5], n, axis=2), np.repeat(coords.r[:3, :, None, 5], n, axis=2))
        return pos, yaw

    def pairs(self, columns: np.ndarray) -> PlanSource:
        """The flight of vehicle ``columns[k]`` over the k-th interval (or at the k-th time) only:
        K intervals of one vehicle each, where the whole is K x N."""
        # a Gathered stands in for the plan where only evaluation is asked of it (enclosures, points)
        return PlanSource(self.vrb, Gathered(self.local, columns))  # type: ignore[arg-type]

    def restrict(self, t0: float, t1: float) -> PlanSource:
        """The same flight with only the pieces owning some time in [t0, t1] (same bits there)."""
        return PlanSource(self.vrb.restrict(t0, t1), self.local.restrict(t0, t1))

    def points(self, t: np.ndarray, vehicle: VehicleModel):
        """Positions (5, T, N, 3) and the flatness map at the times t."""
        s = evaluate(self.vrb, self.local, t, vehicle)
        return s.position, s.state


@dataclass(frozen=True, eq=False)
class FlownSource:
    """A flown flight given as world-frame pieces: positions (value shape (N, 3), m) and yaws
    (value shape (N,), rad) on common breaks, e.g. the pieces an export uploads."""

    position: PiecewisePolynomial
    yaw: PiecewisePolynomial

    @property
    def span(self) -> tuple[float, float]:
        return self.position.start, self.position.end

    def breaks(self) -> np.ndarray:
        return np.union1d(self.position.breaks, self.yaw.breaks)

    def enclosures(self, lo: np.ndarray, hi: np.ndarray) -> tuple[enc.IJet, enc.IJet]:
        return enc.enclose(self.position, lo, hi, 4), enc.enclose(self.yaw, lo, hi, 2)

    def pairs(self, columns: np.ndarray) -> FlownSource:
        """The flight of vehicle ``columns[k]`` over the k-th interval only (see PlanSource.pairs)."""
        return FlownSource(Gathered(self.position, columns), Gathered(self.yaw, columns))  # type: ignore[arg-type]

    def restrict(self, t0: float, t1: float) -> FlownSource:
        """The same flight with only the pieces owning some time in [t0, t1] (same bits there)."""
        return FlownSource(self.position.restrict(t0, t1), self.yaw.restrict(t0, t1))

    def points(self, t: np.ndarray, vehicle: VehicleModel):
        position = self.position.derivatives(t, 4)
        return position, flat_to_state(position, self.yaw.derivatives(t, 2), vehicle)


def _bounds(source, vehicle: VehicleModel, lo: np.ndarray, hi: np.ndarray):
    """The flatness map's bounds over each interval, and the position jets' (M, N, 3) bounds of
    the position, velocity and acceleration ((low, high) each)."""
    pos, yaw = source.enclosures(lo, hi)
    motion = ((pos.lo[0], pos.hi[0]), (pos.lo[1], pos.hi[1]), (2.0 * pos.lo[2], 2.0 * pos.hi[2]))
    return flat_bounds(pos, yaw, vehicle), motion


def _checks(fb, motion: tuple, vehicle: VehicleModel, floor_z_m: float | None) -> dict:
    """quantity -> (margin, bound, limit), each (M, N): the margin is how far the bound stays inside
    the limit (negative: broken), the bound and limit those of the nearer side."""
    height_lo = motion[0][0][..., 2]
    out = limit_margins(vehicle, fb.rotor_force_n, fb.thrust_n, fb.tilt_rad, fb.body_rate_radps)
    out.update(motion_margins(vehicle, *motion))
    # where the attitude may be undefined the flag carries the violation; what depends on the
    # attitude is judged on the refined intervals that are clear of it
    undefined = fb.free_fall | fb.heading_singular
    for q in ("rotor_force_n", "tilt_rad", "body_rate_radps"):
        out[q] = (np.where(undefined, np.inf, out[q][0]),) + out[q][1:]
    _flags_and_floor(out, fb.free_fall, fb.heading_singular, height_lo, floor_z_m)
    # a bound that could not be computed is not a pass
    return {q: (np.where(np.isnan(m), -np.inf, m), b, lim) for q, (m, b, lim) in out.items()}


def _points(source, vehicle, floor_z_m, t: np.ndarray) -> dict:
    """quantity -> (margin, value, limit), each (T, N), at the times t (T,): the attained values."""
    position, state = source.points(t, vehicle)
    return _flags_and_floor(actuator_quantities(state, vehicle, position), state.free_fall, state.heading_singular,
                            position[0][..., 2], floor_z_m)


def _flags_and_floor(out: dict, free_fall: np.ndarray, heading_singular: np.ndarray, z_m: np.ndarray,
                     floor_z_m) -> dict:
    """Add to ``out`` the free fall and heading flags (margin -1 where set) and the floor against the
    (lowest) heights ``z_m``; every array of the shape of ``z_m`` ((M, N) or (T, N))."""
    ones = np.ones_like(z_m)
    for q, flag in (("free_fall", free_fall), ("heading_singular", heading_singular)):
        out[q] = (np.where(flag, -1.0, np.inf), ones, 0.0 * ones)
    if floor_z_m is not None:
        out["height_m"] = (z_m - floor_z_m, z_m, np.broadcast_to(floor_z_m, z_m.shape) + 0.0)
    return out


def certify_limits(vrb: VrbTrajectory, local: PiecewisePolynomial, vehicle: VehicleModel, names: list[str],
                   check_rate_hz: float, floor_z_m: float | None, executor: Serial | None = None,
                   windows: Sequence[WindowCertificate] = ()) -> LimitCertificate:
    """Certify every actuator limit and the floor between samples over the whole plan (taking the
    intervals of ``windows`` of the same degree and floor from them)."""
    usable = [w for w in windows if w.degree == local.degree and w.floor_z_m == floor_z_m]
    return certify(PlanSource(vrb, local), vehicle, names, check_rate_hz, floor_z_m, executor, usable)


def certify(source, vehicle: VehicleModel, names: list[str], check_rate_hz: float,
            floor_z_m: float | np.ndarray | None, executor: Serial | None = None,
            windows: Sequence[WindowCertificate] = ()) -> LimitCertificate:
    """Certify every actuator limit of ``vehicle`` and the floor between samples over a flight
    (a :class:`PlanSource` or a :class:`FlownSource`); ``floor_z_m`` may be one per vehicle (N,).
    The intervals are taken in consecutive parts of about :data:`CERTIFY_CHUNK` interval-vehicles,
    each refined to the end on its own (memory bounded whatever the show's length), as tasks of
    ``executor`` (the result does not depend on what runs them). The intervals of ``windows``
    (certified already, with the same floor) are taken from them, not computed again."""
    start, end = source.span
    lo, hi = intervals(start, end, CERTIFY_STRIDE / check_rate_hz, source.breaks())
    done = np.zeros(lo.size, dtype=bool)
    for w in windows:
        done |= _inside(lo, hi, w.t0_s, w.t1_s)
    size = max(1, CERTIFY_CHUNK // len(names))
    # the parts are those of the whole (their refinement caps count per part), less what is done
    todo = [k for a in range(0, lo.size, size) if (k := np.flatnonzero(~done[a : a + size]) + a).size]
    tasks = ((source.restrict(lo[k[0]], hi[k[-1]]), vehicle, names, floor_z_m, lo[k], hi[k]) for k in todo)
    parts = (executor or Serial()).map(_certify_task, tasks)
    if lo.size > size:
        parts = progress(parts, total=len(todo), desc="certificate between samples")
    violations: list[Violation] = []
    worst: dict[str, Margin] = {}
    evaluated = sum(w.evaluated for w in windows)
    for w in windows:
        _merge_worst(worst, w.worst)
    for n, v, w in parts:
        evaluated += n
        violations += v
        _merge_worst(worst, w)
    episodes = _localized(source, vehicle, names, floor_z_m, merge_episodes(violations), CERTIFY_STRIDE / check_rate_hz)
    return LimitCertificate(merge_episodes(episodes), worst, evaluated)


@dataclass(frozen=True, eq=False)
class WindowCertificate:
    """The certificate of a window [t0_s, t1_s] of the plan that passed (no violation): the
    show's own intervals there, their interval-vehicles evaluated and worst bounds, for the
    show's certificate to take instead of computing them again (:func:`certify`'s ``windows``).
    ``degree`` is the window's local plan's: the show's plan pads every piece to its largest
    degree, and only a window of that degree has the same bits there."""

    t0_s: float
    t1_s: float
    degree: int
    floor_z_m: float | None
    evaluated: int
    worst: dict[str, Margin]


def _inside(lo: np.ndarray, hi: np.ndarray, t0_s: float, t1_s: float) -> np.ndarray:
    return (lo >= t0_s) & (hi <= t1_s)


def certify_window(vrb: VrbTrajectory, local: PiecewisePolynomial, vehicle: VehicleModel, names: list[str],
                   check_rate_hz: float, floor_z_m: float | None) -> WindowCertificate | None:
    """Every limit and the floor certified over the span of ``local`` (a window of the show, on
    the show's VRB), on the intervals the show's certificate cuts there; None at the first part
    with a violation. Where it holds no sample there can break a limit by more than the
    tolerance: a sound screen for a sampled check of the window."""
    source = PlanSource(vrb, local)
    lo, hi = intervals(vrb.start, vrb.end, CERTIFY_STRIDE / check_rate_hz, source.breaks())
    keep = _inside(lo, hi, local.start, local.end)
    lo, hi = lo[keep], hi[keep]
    size = max(1, CERTIFY_CHUNK // len(names))
    worst: dict[str, Margin] = {}
    evaluated = 0
    for a in range(0, lo.size, size):
        violations: list[Violation] = []
        part: dict[str, Margin] = {}
        evaluated += _certify_part(source.restrict(lo[a], hi[min(a + size, lo.size) - 1]), vehicle, names, floor_z_m,
                                   lo[a : a + size], hi[a : a + size], violations, part)
        if violations:
            return None
        _merge_worst(worst, part)
    return WindowCertificate(local.start, local.end, local.degree, floor_z_m, evaluated, worst)


def _merge_worst(worst: dict[str, Margin], part: dict[str, Margin]) -> None:
    """Per quantity the smaller margin, the earlier time on a tie (as within a part)."""
    for q, m in part.items():
        if q not in worst or (m.margin, m.time_s) < (worst[q].margin, worst[q].time_s):
            worst[q] = m


def _localized(source, vehicle: VehicleModel, names: list[str], floor_z_m, violations: list[Violation],
               width_s: float) -> list[Violation]:
    """The violations with the worst point of each of the first :data:`LOCALIZE_MAX` attained
    episodes searched closer: 9 points across +-``width_s`` of its worst time (within the
    episode), then +-1/4 of that around the worst, :data:`LOCALIZE_ROUNDS` times (a resolution of
    width / 4^rounds), on that vehicle alone (every episode's points in one evaluation per round).
    The episodes come merged, in time order, so the search depends on nothing but the flight."""
    index = {name: n for n, name in enumerate(names)}
    chosen = [e for e, v in enumerate(violations) if not v.bound and v.quantity not in ("free_fall", "heading_singular")]
    chosen = chosen[:LOCALIZE_MAX]
    if not chosen:
        return list(violations)
    eps = [violations[e] for e in chosen]
    cols = np.repeat([index[v.vehicle] for v in eps], 9)
    start, end = (np.array([getattr(v, a) for v in eps])[:, None] for a in ("start_s", "end_s"))
    best_t = np.array([v.time_s for v in eps])
    best = np.full((3, len(eps)), np.inf)  # margin, value, limit of the best point so far
    by_quantity = {q: np.array([k for k, v in enumerate(eps) if v.quantity == q]) for q in {v.quantity for v in eps}}
    half, offsets = width_s, np.linspace(-1.0, 1.0, 9)
    pairs, floor = source.pairs(cols), _floor(floor_z_m, cols)
    for _ in range(LOCALIZE_ROUNDS):
        t = np.clip(best_t[:, None] + half * offsets, start, end)  # (E, 9)
        points = _points(pairs, vehicle, floor, t.ravel())
        for q, rows in by_quantity.items():
            margin, value, limit = (np.broadcast_to(a, (t.size, 1)).reshape(t.shape)[rows] for a in points[q])
            k = np.argmin(margin, axis=1)
            pick = np.arange(rows.size), k
            better = margin[pick] < best[0, rows]
            upd = rows[better]
            best[:, upd] = np.stack([margin[pick], value[pick], limit[pick]])[:, better]
            best_t[upd] = t[upd, k[better]]
        half /= 4.0
    out = list(violations)
    for k, (e, v) in enumerate(zip(chosen, eps)):
        m, value, limit = best[:, k]
        if m < -TOLERANCE and abs(value - limit) > abs(v.value - v.limit):
            out[e] = Violation(v.vehicle, v.quantity, float(best_t[k]), float(value), float(limit), v.start_s, v.end_s,
                               v.indices, v.bound)
    return out


def _certify_task(task) -> tuple[int, list[Violation], dict[str, Margin]]:
    """One part of the certificate (a task of the executor): intervals evaluated, violations and
    the worst passing bounds."""
    source, vehicle, names, floor_z_m, lo, hi = task
    violations: list[Violation] = []
    worst: dict[str, Margin] = {}
    evaluated = _certify_part(source, vehicle, names, floor_z_m, lo, hi, violations, worst)
    return evaluated, merge_episodes(violations), worst  # merged here: the parts are consecutive in time


def _certify_part(source, vehicle: VehicleModel, names: list[str], floor_z_m, lo: np.ndarray, hi: np.ndarray,
                  violations: list[Violation], worst: dict[str, Margin]) -> int:
    """Certify the intervals [lo, hi] (refining where inconclusive); adds to ``violations`` and
    ``worst``, returns the interval-vehicles evaluated.

    Every vehicle is bounded on every interval once; from there on the work is on (interval,
    vehicle) pairs and on the quantities still open for each: what is settled for one vehicle is
    not evaluated again because another is refined there (a team failing together costs its own
    pairs, not pairs x team)."""
    fb, motion = _bounds(source, vehicle, lo, hi)
    checks = _checks(fb, motion, vehicle, floor_z_m)
    evaluated = lo.size * len(names)
    _update_worst(worst, checks, lo, hi)
    quantities = list(checks)
    broken = np.stack([checks[q][0] < -TOLERANCE for q in quantities], axis=-1)  # (M, N, Q)
    rows, cols = np.nonzero(broken.any(axis=-1))
    lo, hi, open_ = lo[rows], hi[rows], broken[rows, cols]  # pairs: (K,), (K,), (K, Q)
    checks = {q: tuple(np.broadcast_to(a, broken.shape[:2])[rows, cols][:, None] for a in checks[q]) for q in quantities}
    for depth in range(MAX_REFINEMENTS + 1):
        if depth and lo.size:
            pairs = source.pairs(cols)
            fb, motion = _bounds(pairs, vehicle, lo, hi)
            checks = _checks(fb, motion, vehicle, _floor(floor_z_m, cols))
            evaluated += lo.size
            _update_worst(worst, checks, lo, hi, cols)
            open_ &= np.stack([checks[q][0][:, 0] < -TOLERANCE for q in quantities], axis=-1)
            size, keep = lo.size, np.flatnonzero(open_.any(axis=-1))
            lo, hi, cols, open_ = lo[keep], hi[keep], cols[keep], open_[keep]
            checks = {q: tuple(np.broadcast_to(a, (size, 1))[keep] for a in checks[q]) for q in quantities}
        if lo.size == 0:
            break
        mid = 0.5 * (lo + hi)
        points = _points(source.pairs(cols), vehicle, _floor(floor_z_m, cols), mid)
        attained = np.stack([points[q][0][:, 0] < -TOLERANCE for q in quantities], axis=-1) & open_
        # where many pairs are inconclusive (more than SETTLE_ROWS), a vehicle already failing at
        # an interval's midpoint (any quantity) is not refined there: its other inconclusive bounds
        # on that interval are reported as bounds. Its verdict is the same, and a show that breaks
        # its limits everywhere (a 999,999 degree yaw) costs seconds, not 2^20 halvings of every
        # interval; a local failure is still refined to what it is.
        settled = attained.any(axis=-1) if lo.size > SETTLE_ROWS else np.zeros(lo.size, dtype=bool)
        final = depth == MAX_REFINEMENTS or lo.size > MAX_REFINED
        as_bound = open_ & ~attained & (final | settled)[:, None]
        for j, q in enumerate(quantities):
            ks = np.flatnonzero(attained[:, j] | as_bound[:, j])
            if ks.size == 0:
                continue
            at = attained[ks, j]
            value, limit = (np.where(at, np.broadcast_to(p, (lo.size, 1))[ks, 0], np.broadcast_to(b, (lo.size, 1))[ks, 0])
                            for p, b in zip(points[q][1:], checks[q][1:]))
            violations += [Violation(names[n], q, t, v, lim, a, b, bound=not x) for n, t, v, lim, a, b, x in
                           zip(cols[ks].tolist(), mid[ks].tolist(), value.tolist(), limit.tolist(), lo[ks].tolist(),
                               hi[ks].tolist(), at.tolist())]
        open_ &= ~(attained | as_bound)
        split = np.flatnonzero(open_.any(axis=-1))
        lo, hi = np.concatenate([lo[split], mid[split]]), np.concatenate([mid[split], hi[split]])
        cols, open_ = np.concatenate([cols[split], cols[split]]), np.concatenate([open_[split], open_[split]])
    return evaluated


def _floor(floor_z_m, cols: np.ndarray):
    """The floor of pairs' vehicles: (K, 1) when there is one per vehicle."""
    return floor_z_m[cols][:, None] if isinstance(floor_z_m, np.ndarray) else floor_z_m


def _update_worst(worst: dict[str, Margin], checks: dict, lo: np.ndarray, hi: np.ndarray,
                  columns: np.ndarray | None = None) -> None:
    """Keep, per quantity, the smallest margin among the intervals whose bound passed; the checks
    are (M, N) over intervals x vehicles, or (K, 1) over pairs whose vehicles are ``columns``."""
    for q, (margin, bound, limit) in checks.items():
        passed = np.where(margin >= -TOLERANCE, margin, np.inf)
        if q in ("free_fall", "heading_singular") or not np.isfinite(passed).any():
            continue
        # the earliest of equal margins (a hold at one height ties on every interval), then the
        # first vehicle: the same choice whatever order the parts and refinements come in
        rows, cols = np.nonzero(passed == passed.min())
        mid = 0.5 * (lo[rows] + hi[rows])
        who = cols if columns is None else columns[rows]
        k = np.lexsort((who, mid))[0]
        m, n = rows[k], cols[k]
        if q not in worst or (passed[m, n], mid[k]) < (worst[q].margin, worst[q].time_s):
            worst[q] = Margin(float(passed[m, n]), float(bound[m, n]), float(limit[m, n]), float(mid[k]))
