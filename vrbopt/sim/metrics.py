"""What a closed-loop flight measured: tracking errors and the flown separation of every pair."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .closed_loop import SimulationResult

#: Teams up to this size measure every pair densely; larger ones through a k-d tree per step.
DENSE_TEAM = 40
#: A flight whose vehicles leave their plan by more than this (m) failed (a diverging loop).
MAX_TRACKING_ERROR_M = 0.5


def _finite(x: float) -> float | None:
    """JSON has no infinities or NaN: a number that is not finite is reported as null."""
    return float(x) if np.isfinite(x) else None


@dataclass(frozen=True)
class SeparationReport:
    min_m: float
    pair: tuple[str, str]
    time_s: float
    limit_m: float
    breaches: list[dict]  # one per pair that came closer than its limit: worst distance and time


def directional_limit(diff: np.ndarray, a_sum: np.ndarray, c_sum: np.ndarray) -> np.ndarray:
    """The radius (...,) of the clearance ellipsoid (horizontal a_sum, vertical c_sum, m) in the
    direction of the offsets diff (..., 3): a pair is too close when |diff| is below it."""
    h2 = diff[..., 0] ** 2 + diff[..., 1] ** 2
    v2 = diff[..., 2] ** 2
    q2 = h2 / a_sum**2 + v2 / c_sum**2
    return np.sqrt(np.divide(h2 + v2, q2, out=np.array(np.broadcast_to(a_sum, q2.shape), dtype=float), where=q2 > 0))


def closed_loop_separation(sim: SimulationResult, radii_m: np.ndarray, names: list[str],
                           vertical_m: np.ndarray | None = None) -> SeparationReport:
    """Minimum pairwise distance of the flown positions at every control step (with ``vertical_m``
    the pair of least margin to its clearance ellipsoid, and breaches of the ellipsoids)."""
    pos = sim.position
    k_steps, n = pos.shape[:2]
    if n < 2:
        return SeparationReport(float("inf"), ("", ""), 0.0, 0.0, [])
    if vertical_m is not None and not np.array_equal(vertical_m, radii_m):
        return _ellipsoid_separation(sim, radii_m, vertical_m, names)
    limits = radii_m[:, None] + radii_m[None, :]
    worst: dict[tuple[int, int], tuple[float, int]] = {}
    best: tuple[float, int, int, int] = (np.inf, 0, 1, 0)
    if n <= DENSE_TEAM:
        iu, ju = np.triu_indices(n, 1)
        for a in range(0, k_steps, 4000):
            d = np.linalg.norm(pos[a : a + 4000, iu] - pos[a : a + 4000, ju], axis=-1)  # (K, P)
            kb, qb = np.unravel_index(np.argmin(d), d.shape)
            if d[kb, qb] < best[0]:
                best = (float(d[kb, qb]), int(iu[qb]), int(ju[qb]), a + int(kb))
            for q in np.flatnonzero((d < limits[iu, ju]).any(axis=0)):
                kk = int(np.argmin(d[:, q]))
                key = (int(iu[q]), int(ju[q]))
                if key not in worst or d[kk, q] < worst[key][0]:
                    worst[key] = (float(d[kk, q]), int(a + kk))
    else:
        reach = 2.0 * float(radii_m.max())
        for k in range(k_steps):
            tree = cKDTree(pos[k])
            d, idx = tree.query(pos[k], k=2)
            c = int(np.argmin(d[:, 1]))
            if d[c, 1] < best[0]:
                best = (float(d[c, 1]), min(c, int(idx[c, 1])), max(c, int(idx[c, 1])), int(k))
            for pi, pj in tree.query_pairs(reach, output_type="ndarray"):
                dij = float(np.linalg.norm(pos[k, pi] - pos[k, pj]))
                key = (int(pi), int(pj))
                if dij < limits[pi, pj] and (key not in worst or dij < worst[key][0]):
                    worst[key] = (dij, int(k))
    d, i, j, k = best
    breaches = [{"pair": [names[a], names[b]], "distance_m": dist, "time_s": float(sim.t[kk]), "limit_m": float(limits[a, b])}
                for (a, b), (dist, kk) in sorted(worst.items())]
    return SeparationReport(d, (names[i], names[j]), float(sim.t[k]), float(limits[i, j]), breaches)


def _ellipsoid_separation(sim: SimulationResult, a: np.ndarray, c: np.ndarray, names: list[str]) -> SeparationReport:
    pos = sim.position
    reach = 2.0 * float(np.max(np.maximum(a, c)))
    worst: dict[tuple[int, int], tuple[float, float, int]] = {}  # pair -> (margin, distance, step)
    best: tuple[float, float, float, int, int, int] = (np.inf, np.inf, 0.0, 0, 1, 0)  # margin, d, limit, i, j, k
    for k in range(pos.shape[0]):
        pairs = cKDTree(pos[k]).query_pairs(reach, output_type="ndarray")
        if pairs.size == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        diff = pos[k, i] - pos[k, j]
        d = np.linalg.norm(diff, axis=1)
        lim = directional_limit(diff, a[i] + a[j], c[i] + c[j])
        margin = d - lim
        q = int(np.argmin(margin))
        if margin[q] < best[0]:
            best = (float(margin[q]), float(d[q]), float(lim[q]), int(i[q]), int(j[q]), k)
        for q in np.flatnonzero(margin < 0).tolist():
            key = (int(i[q]), int(j[q]))
            if key not in worst or margin[q] < worst[key][0]:
                worst[key] = (float(margin[q]), float(d[q]), k)
    _, d_best, lim_best, i0, j0, k0 = best
    breaches = [{"pair": [names[p], names[r]], "distance_m": dist, "time_s": float(sim.t[kk]),
                 "limit_m": dist - m} for (p, r), (m, dist, kk) in sorted(worst.items())]
    if not np.isfinite(d_best):  # no pair ever within reach
        d_best, lim_best = reach, float(a[0] + a[1])
    return SeparationReport(d_best, (names[i0], names[j0]), float(sim.t[k0]), lim_best, breaches)


def summary(sim: SimulationResult, show) -> dict:
    """Per-vehicle tracking figures and the closed-loop separation (JSON-ready)."""
    names = list(show.vehicle_names)
    err = sim.position_error_m
    dt = 1.0 / sim.settings.control_rate_hz
    sep = closed_loop_separation(sim, show.clearance_m, names, show.clearance_vertical_m)
    s = sim.settings
    finite = bool(np.all(np.isfinite(sim.position)) and np.all(np.isfinite(sim.rotor_force_n)))
    worst = float(np.nanmax(err)) if np.isfinite(err).any() else float("inf")
    failures = []
    if not finite:
        failures.append("the flight diverged (non-finite states)")
    elif worst > MAX_TRACKING_ERROR_M:
        failures.append(f"a vehicle left its plan by {worst:.3g} m (more than {MAX_TRACKING_ERROR_M:g} m)")
    if sep.breaches:
        failures.append(f"{len(sep.breaches)} pair(s) broke their clearance")
    return {
        "passed": not failures,
        "failures": failures,
        "max_tracking_error_m": MAX_TRACKING_ERROR_M,
        "show": show.name,
        "control_rate_hz": s.control_rate_hz,
        "feedforward": s.feedforward,
        "disturbances": s.disturbances.__dict__,
        "gains": show.vehicle.gains.__dict__,
        "rotor_lag_s": show.vehicle.rotor_lag_s,
        "drag_nspm": show.vehicle.drag_nspm,
        "vehicles": {
            name: {
                "rms_position_error_m": _finite(np.sqrt(np.mean(err[:, n] ** 2))),
                "max_position_error_m": _finite(err[:, n].max()),
                "max_position_error_time_s": float(sim.t[int(np.nanargmax(err[:, n]))]) if np.isfinite(err[:, n]).any() else None,
                "max_attitude_error_deg": _finite(np.degrees(sim.attitude_error_rad[:, n].max())),
                "saturated_s": float(sim.saturated[:, n].sum() * dt),
            }
            for n, name in enumerate(names)
        },
        "closed_loop_min_separation": {"distance_m": _finite(sep.min_m), "pair": list(sep.pair), "time_s": sep.time_s,
                                       "limit_m": sep.limit_m, "breaches": sep.breaches},
        "clearance_held": not sep.breaches,
        "wall_time_s": sim.wall_time_s,
    }
