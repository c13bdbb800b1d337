"""The Crazyflie export: fit, upload plan, and the certificate of what the vehicles will fly.

What a Crazyflie flies is not the plan but the uploaded pieces, evaluated by the firmware's
``piecewise_eval`` (``src/modules/src/pptraj.c``): float32 coefficients, Horner's rule in float32
on the piece-local time, obtained by subtracting the float32 piece durations one after another
from the time since the trajectory's start. So the export certifies those pieces, like the plan:

- every pair's separation, by the Bernstein certificate on the pieces re-expanded over the merged
  breakpoints of all vehicles, less an allowance per vehicle for the firmware's float32
  arithmetic (Horner rounding ``14 u sum |c_j| h^j`` and a time error ``u T (pieces + 1)`` times
  the largest speed, u = 2^-24);
- the floor (to within the same allowance: a landing at z = 0 cannot be certified closer) and
  every actuator limit of the *target* vehicle (the Crazyflie preset), from the pieces' own
  derivatives, between samples (:mod:`vrbopt.certificate`).

The default fit tolerance spends at most ``FIT_MARGIN_SHARE`` of the plan's smallest certified
clearance margin (shared by the two vehicles of a pair), within [MIN_TOLERANCE_M, MAX_TOLERANCE_M].

Shows longer than the trajectory memory (31 pieces of 132 bytes in 4096 bytes) fly in parts with
common boundaries for every vehicle, each of at most ``REGION_PIECES`` pieces, alternating between
two memory regions: while part k flies from one region, part k+1 is uploaded into the other and
started, with one broadcast, at its start time. Part ends meet through jerk (Hermite pieces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..certificate import FlownSource, LimitCertificate, certify
from ..checks import TOLERANCE, ClearanceReport, Violation
from ..clearance import certify_clearance
from ..errors import SpecError
from ..pipeline import ShowResult
from ..polynomial import PiecewisePolynomial, subdivided_bernstein
from ..progress import progress
from ..sampling import evaluate, sample_times
from ..vehicle import PRESETS, VehicleModel
from . import crazyflie_compressed as compressed
from .crazyflie import (
    MEMORY_BYTES,
    PIECE_BYTES,
    PIECES_PER_UPLOAD,
    CrazyflieFile,
    CrazyflieTrajectory,
    FitReport,
    _piece_errors,
    build,
    csv_text,
    fit_vehicle,
)

#: Verification grid of the fit, in times the fitting grid.
VERIFY_FACTOR = 3
#: Share of the plan's smallest clearance margin that the fits of a pair may spend together.
FIT_MARGIN_SHARE = 0.5
MIN_TOLERANCE_M, MAX_TOLERANCE_M = 1e-4, 0.01
#: Pieces of one memory region when a show flies in parts (two regions fit the 31-piece memory).
REGION_PIECES = PIECES_PER_UPLOAD // 2
#: Fit tolerance given up to the compressed storage: control points rounded to 1 mm (0.5 mm) and
#: moved up to 1 mm to continue the previous piece's derivatives.
COMPRESSION_BUDGET_M = 1.5e-3
#: The start-time skew (ms) certified for shows started vehicle by vehicle (the compressed
#: format's cflib script: one start packet per link, in parallel threads; a show in parts: one
#: unicast start per vehicle and part). An assumption, not a measurement: about ten vehicles
#: sharing a radio at a packet or two per millisecond.
START_SKEW_MS = 20.0
#: The start-time skew (ms) certified for the broadcast start of Crazyswarm2 (pieces): its servers
#: repeat a broadcast ``broadcasts.num_repeats`` = 15 times ``delay_between_repeats_ms`` = 1 ms
#: apart (crazyflies.yaml), each repeat restarts the trajectory, and a vehicle that misses the
#: last repeats starts up to 14 ms before the others.
BROADCAST_SKEW_MS = 14.0
#: How long (s) fly_show.py waits after starting a part before uploading into the region the
#: previous part flew from (far beyond the starts' latency: tens of milliseconds).
UPLOAD_GUARD_S = 0.5
#: The shortest overlap (s) of a part with the next that passes without a warning: a switch
#: that late (the host's scheduling, the radio's queue) still flies on.
SWITCH_LATE_S = 0.1
#: Certifications spent searching a larger placement than the margin's bound gives, and the
#: largest team the search is spent on (each step certifies every pair again).
PLACEMENT_STEPS, PLACEMENT_SEARCH_VEHICLES = 5, 200
#: The most a vehicle may stand from its initial position at the start that an export certifies
#: when not told (the largest the clearance margin covers, up to this).
MAX_PLACEMENT_M = 0.02
#: float32 unit roundoff.
U32 = 2.0**-24
#: The uptime (s) at which the flown pieces are certified by default: the firmware's clock is
#: ``usecTimestamp() / 1e6`` stored in a float32, whose resolution coarsens with the time since
#: power-on (0.24 ms after an hour). An hour covers a session of flights on one battery and its
#: spares; power-cycle the vehicles before a show when they have been on longer (or export with a
#: larger ``--max-uptime-s``).
MAX_UPTIME_S = 3600.0


@dataclass(frozen=True)
class Part:
    """One upload part, common to every vehicle: show times [start_s, end_s], memory region."""

    index: int
    start_s: float
    end_s: float
    trajectory_id: int
    piece_offset: int


@dataclass(frozen=True, eq=False)
class FlownCertificate:
    """What the uploaded pieces fly: clearance (allowances subtracted), floor and limits of the
    target vehicle, and the per-vehicle float32 allowance (m)."""

    clearance: ClearanceReport
    separation_m: float  # certified flown distance of the worst pair, allowances subtracted
    limits: LimitCertificate
    allowance_m: dict[str, float]
    target: str

    @property
    def violations(self) -> list[Violation]:
        return self.clearance.violations + self.limits.violations

    @property
    def passed(self) -> bool:
        return not self.violations


@dataclass(frozen=True, eq=False)
class CrazyflieExport:
    """The fitted pieces per vehicle (float32 values), the parts, the fit reports, the certificate."""

    trajectories: dict[str, CrazyflieTrajectory]
    part_pieces: dict[str, list[CrazyflieTrajectory]]
    parts: list[Part]
    reports: list[FitReport]
    tolerance_m: float
    certificate: FlownCertificate
    warnings: list[str]
    max_uptime_s: float = MAX_UPTIME_S  # the vehicles' uptime the certificate holds to
    storage: str = "pieces"  # "pieces" (uncompressed) or "compressed"
    compressed: dict = field(default_factory=dict)  # name -> CompressedTrajectory (compressed storage)
    start_skew_s: float = 0.0  # the start-time skew certified (first to last vehicle)
    placement_m: float = 0.0  # how far from its initial position a vehicle may stand at the start
    synchronous_separation_m: float | None = None  # the flown separation of a synchronous, exact start
    start: str = "broadcast"  # how fly_show.py starts: "broadcast" (Crazyswarm2), "unicast" (parts), "cflib"
    start_drift_m: dict[str, float] = field(default_factory=dict)  # a relative start's repeats: shift (m)


def default_tolerance(result: ShowResult) -> float:
    """Fit tolerance per vehicle: a share of the plan's smallest certified clearance margin."""
    if result.show.n_vehicles < 2:
        return MAX_TOLERANCE_M
    margin = result.diagnostics.clearance.margin_m
    return float(np.clip(FIT_MARGIN_SHARE * margin / 2.0, MIN_TOLERANCE_M, MAX_TOLERANCE_M))


def _fit_grid(result: ShowResult, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    start, end = result.vrb.start, result.vrb.end
    t = sample_times(start, end, rate_hz)
    if t[-1] < end - 1e-9:
        t = np.append(t, end)
    fine = np.unique(np.concatenate([sample_times(start, end, VERIFY_FACTOR * rate_hz), t]))
    return t, fine


def _common_parts(bounds: list[list[tuple[int, int]]], n_grid: int) -> list[int]:
    """Grid indices of part boundaries common to every vehicle, each part at most REGION_PIECES - 1
    pieces for every vehicle (a vehicle's piece that straddles a boundary is split there): its
    region also holds the next part's first piece, flown when the next start comes late."""
    if max(len(b) for b in bounds) <= PIECES_PER_UPLOAD:
        return [0, n_grid - 1]
    cuts = [0]
    while cuts[-1] < n_grid - 1:
        start = cuts[-1]
        ends = []
        for b in bounds:
            later = [e for _, e in b if e > start]
            # pieces that start after the cut, plus the one the cut splits, stay within the region
            ends.append(later[REGION_PIECES - 3] if len(later) >= REGION_PIECES - 2 else n_grid - 1)
        cut = max(min(ends), start + 1)
        cuts.append(min(cut, n_grid - 1))
    return cuts


def _split_at(bounds: list[tuple[int, int]], cuts: list[int]) -> list[tuple[int, int]]:
    """Piece bounds with every cut made a piece boundary."""
    out = []
    for a, b in bounds:
        inner = [c for c in cuts if a < c < b]
        edges = [a] + inner + [b]
        out += list(zip(edges[:-1], edges[1:]))
    return out


def fit_show(result: ShowResult, tol_m: float, tol_yaw_rad: float, rate_hz: float = 200.0, ground_z_m: float | None = 0.0):
    """Per vehicle the piece bounds on the fitting grid, common part cuts, and the grids.

    Every piece is verified on a grid ``VERIFY_FACTOR`` times finer against the position and yaw
    tolerances and the floor; pieces that fail there are split. Every part has two pieces at
    least (the Crazyswarm loaders read a one-row file as a 1-D array and fail).
    """
    t, fine = _fit_grid(result, rate_hz)
    fit, ver = evaluate(result.vrb, result.local, t), evaluate(result.vrb, result.local, fine)
    n_veh = result.show.n_vehicles
    bounds = [fit_vehicle(t, fit.position[:4, :, n], fit.yaw[:, :, n], tol_m, tol_yaw_rad) for n in range(n_veh)]
    while True:  # cuts common to all vehicles; verification may split pieces, so cut again until stable
        cuts = _common_parts(bounds, t.size)
        worst = []
        for n in progress(range(n_veh), desc="Crazyflie pieces"):
            bounds[n], errors = _verified(t, fine, fit, ver, n, _at_least_two_per_part(_split_at(bounds[n], cuts), cuts),
                                          tol_m, tol_yaw_rad, ground_z_m)
            worst.append(errors)
        limit = PIECES_PER_UPLOAD if len(cuts) == 2 else REGION_PIECES - 1
        if all(sum(1 for a, _ in b if lo <= a < hi) <= limit for b in bounds for lo, hi in zip(cuts[:-1], cuts[1:])):
            return t, bounds, cuts, worst


def _verified(t, fine, fit, ver, n, b, tol_m, tol_yaw_rad, ground_z_m):
    """Vehicle n's piece bounds after splitting every piece that fails on the fine grid, and its
    worst position and yaw errors."""
    p, y = fit.position[:4, :, n], fit.yaw[:, :, n]
    while True:
        traj = build(t, p, y, b)
        err_p, err_y, low = _piece_errors(traj, t, fine, ver.position[0, :, n], ver.yaw[0, :, n], b)
        floor_bad = (low < ground_z_m - TOLERANCE) if ground_z_m is not None else np.zeros(len(b), bool)
        bad = [i for i, (a, e) in enumerate(b)
               if (err_p[i] > tol_m or err_y[i] > tol_yaw_rad or floor_bad[i]) and e - a > 1]
        if not bad:
            return b, (float(err_p.max()), float(err_y.max()))
        for i in reversed(bad):
            a, e = b[i]
            b[i : i + 1] = [(a, (a + e) // 2), ((a + e) // 2, e)]


def _at_least_two_per_part(bounds: list[tuple[int, int]], cuts: list[int]) -> list[tuple[int, int]]:
    out = []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        inside = [ab for ab in bounds if lo <= ab[0] and ab[1] <= hi]
        if len(inside) == 1 and inside[0][1] - inside[0][0] > 1:
            a, b = inside[0]
            inside = [(a, (a + b) // 2), ((a + b) // 2, b)]
        out += inside
    return out


def _flown_source(trajs: list[CrazyflieTrajectory], start_s: float) -> FlownSource:
    """The pieces of every vehicle as one piecewise polynomial over the merged breakpoints."""
    starts = [start_s + np.concatenate([[0.0], np.cumsum(tr.durations)]) for tr in trajs]
    end = min(s[-1] for s in starts)
    breaks = np.unique(np.concatenate([s[(s >= start_s) & (s <= end)] for s in starts] + [[end]]))
    breaks = breaks[np.concatenate([[True], np.diff(breaks) > 1e-12])]
    lo, hi = breaks[:-1], breaks[1:]
    coeffs = np.zeros((lo.size, 8, len(trajs), 4))
    binom = np.array([[math.comb(j, i) for j in range(8)] for i in range(8)], dtype=float)
    for n, (tr, st) in enumerate(zip(trajs, starts)):
        piece = np.clip(np.searchsorted(st, 0.5 * (lo + hi), side="right") - 1, 0, tr.pieces - 1)
        s0, h = lo - st[piece], hi - lo  # the sub-interval in the piece's local time
        c = tr.coefficients[piece]  # (M, 4, 8) ascending in local time
        # c(s0 + h tau) = sum_j c_j sum_i C(j, i) s0^(j-i) h^i tau^i
        powers = s0[:, None, None] ** np.maximum(np.arange(8)[None, :] - np.arange(8)[:, None], 0)[None]  # (M, i, j)
        shift = binom[None] * np.where(np.arange(8)[None, :] >= np.arange(8)[:, None], powers, 0.0)
        tau = np.einsum("mij,maj->mia", shift, c) * (h[:, None] ** np.arange(8)[None, :])[:, :, None]
        coeffs[:, :, n, :] = tau
    return FlownSource(PiecewisePolynomial(breaks, coeffs[..., :3]), PiecewisePolynomial(breaks, coeffs[..., 3]))




def _allowance(tr: CrazyflieTrajectory, show_s: float, speed_mps: float, uptime_s: float = MAX_UPTIME_S) -> float:
    """Bound (m) of the firmware's float32 evaluation error for one vehicle's pieces: Horner's
    rounding, and the time error times the largest speed. The time is the float32 clock at an
    uptime of at most ``uptime_s`` + the show (``t`` and ``t_begin`` each rounded: u (2 U + T)),
    then the elapsed time's subtraction of every piece's duration (u T (pieces + 1)),
    ``crtp_commander_high_level.c`` and ``pptraj.c``."""
    h = tr.durations[:, None, None] ** np.arange(8)[None, None, :]
    horner = 14 * U32 / (1 - 14 * U32) * np.sqrt(np.sum((np.abs(tr.coefficients[:, :3]) * h[:, :1]).sum(-1) ** 2, axis=-1))
    timing = U32 * (show_s * (tr.pieces + 1) + 2.0 * uptime_s + show_s) * speed_mps
    return float(horner.max() + timing)


def target_vehicle(result: ShowResult) -> tuple[VehicleModel, list[str]]:
    """The Crazyflie preset the pieces are certified for, and a warning when the plan was not."""
    cf = PRESETS["crazyflie"]
    plan = result.show.vehicle
    same = plan.mass_kg == cf.mass_kg and np.array_equal(plan.inertia_kgm2, cf.inertia_kgm2) and all(
        getattr(plan, f) == getattr(cf, f) for f in ("rotor_force_min_n", "rotor_force_max_n", "max_body_rate_radps",
                                                       "max_tilt_rad", "arm_length_m", "torque_to_thrust_m"))
    if same:
        return plan, []
    return cf, [f"the show was planned for the vehicle model {plan.name!r} ({plan.mass_kg:g} kg) and is exported to the "
                f"Crazyflie stack: the flown pieces are certified against the crazyflie preset's limits "
                f"({cf.mass_kg:g} kg, rotors {cf.rotor_force_min_n:g}..{cf.rotor_force_max_n:g} N)"]


def piece_speeds(position: PiecewisePolynomial) -> np.ndarray:
    """(S, N) an upper bound of every vehicle's speed on every piece of ``position`` (value shape
    (N, 3)): the norm of the largest Bernstein coefficients of the velocity, axis by axis."""
    v = position.derivative(1)
    to_b = subdivided_bernstein(v.degree, 1)[0]
    b = np.einsum("ij,sjna->sina", to_b, v.coefficients)
    return np.sqrt(np.sum(np.max(np.abs(b), axis=1) ** 2, axis=-1)) * (1.0 + 1e-12)


def start_drift(trajs: list[CrazyflieTrajectory], skew_s: float) -> np.ndarray:
    """(N,) m: how far a broadcast start's repeats may shift each vehicle's show when the firmware
    gets ``relative = true`` (Crazyswarm2's cpp server). The first repeat anchors the show on the
    vehicle's position estimate (placement); each later one, ``plan_start_trajectory`` in
    ``planner.c``, on the last setpoint, the show evaluated tau_r after the previous restart, so
    the shift grows by p(tau_r) - p(0) with sum tau_r <= skew. For the first piece's polynomial
    p(tau) - p(0) = sum_k c_k tau^k, so the drift is at most sum_k |c_k| skew^k (k >= 1)."""
    out = np.zeros(len(trajs))
    if skew_s <= 0:
        return out
    for n, tr in enumerate(trajs):
        c = np.asarray(tr.coefficients[0, :3, 1:], float)  # (3, 7) ascending, k = 1..7
        if float(tr.durations[0]) >= skew_s:
            out[n] = float(np.sum(np.linalg.norm(c, axis=0) * skew_s ** np.arange(1, 8)))
        else:  # a first piece shorter than the skew: its speed bound over the show
            out[n] = skew_s * float(np.max(piece_speeds(_flown_source([tr], 0.0).position)))
    return out


@dataclass(frozen=True, eq=False)
class Flight:
    """What the uploaded pieces fly, prepared once for the clearance certificates of several
    starts: the flown source, each vehicle's float32 allowance (N,) m, its speed bound on every
    piece (S, N) m/s, and the limit and floor certificate (which no start changes)."""

    source: FlownSource
    float32_m: np.ndarray
    speeds_mps: np.ndarray
    limits: LimitCertificate


def flight(result: ShowResult, trajs: list[CrazyflieTrajectory], vehicle: VehicleModel,
           uptime_s: float = MAX_UPTIME_S) -> Flight:
    """The flown pieces, their float32 allowances, speed bounds and limit certificate."""
    show = result.show
    source = _flown_source(trajs, result.vrb.start)
    t = sample_times(source.span[0], source.span[1], show.check_rate_hz)
    speed = np.linalg.norm(source.position(t, 1), axis=-1).max(axis=0)  # (N,)
    float32 = np.array([_allowance(tr, result.vrb.end - result.vrb.start, 1.1 * v, uptime_s)
                        for tr, v in zip(trajs, speed)])
    # the floor holds to the firmware's own float32 resolution (a landing at z = 0 cannot do better)
    floor = None if show.ground_z_m is None else show.ground_z_m - float32
    limits = certify(source, vehicle, list(show.vehicle_names), show.check_rate_hz, floor)
    return Flight(source, float32, piece_speeds(source.position), limits)


def certify_pieces(result: ShowResult, trajs: list[CrazyflieTrajectory], vehicle: VehicleModel,
                   uptime_s: float = MAX_UPTIME_S, skew_s: float = 0.0, placement_m: float = 0.0,
                   flown: Flight | None = None, drift_m: np.ndarray | None = None) -> FlownCertificate:
    """Certify what the uploaded pieces fly (see the module docstring), for vehicles started up to
    ``skew_s`` apart (first to last) and standing up to ``placement_m`` from their initial
    positions at the start (a start that shifts the show to where a vehicle stands moves it that
    far). A skew moves each vehicle along its path by at most its speed times half the skew from
    the middle start time, so on every piece its allowance grows by that much (its own top speed
    on the piece, not the show's). ``flown``: the :func:`flight` of these pieces, when made already;
    ``drift_m`` (N,): a further shift of each vehicle's whole show (a relative start's repeats)."""
    show = result.show
    names = list(show.vehicle_names)
    flown = flown or flight(result, trajs, vehicle, uptime_s)
    source = flown.source
    base = flown.float32_m + placement_m + (0.0 if drift_m is None else drift_m)
    allowance = base + 0.5 * skew_s * flown.speeds_mps if skew_s > 0 else base  # (S, N) or (N,)
    vertical = None if show.clearance_vertical_m is None else show.clearance_vertical_m + allowance
    clearance = certify_clearance(source.position, show.clearance_m + allowance, names, vertical)
    worst = np.max(allowance, axis=0) if allowance.ndim == 2 else allowance
    if show.n_vehicles > 1:
        i, j = names.index(clearance.pair[0]), names.index(clearance.pair[1])
        at = allowance[int(source.position.piece_index(np.array([clearance.time_s]))[0])] if allowance.ndim == 2 else allowance
        separation = clearance.certified_m - at[i] - at[j]
        limit = clearance.limit_m - float(at[i] + at[j])
        if clearance.offsets_m and show.clearance_vertical_m is not None:  # an ellipsoid: its own radius along d
            h, v = clearance.offsets_m
            a_sum = show.clearance_m[i] + show.clearance_m[j]
            c_sum = show.clearance_vertical_m[i] + show.clearance_vertical_m[j]
            limit = float(np.hypot(h, v) / max(np.sqrt((h / a_sum) ** 2 + (v / c_sum) ** 2), 1e-300))
        clearance = replace(clearance, limit_m=limit)
    else:
        separation = math.inf
    return FlownCertificate(clearance, float(separation), flown.limits, dict(zip(names, worst.tolist())), vehicle.name)


def certify_start(result: ShowResult, trajs: list[CrazyflieTrajectory], vehicle: VehicleModel, uptime_s: float,
                  skew_s: float, placement_m: float | None,
                  drift_m: np.ndarray | None = None) -> tuple[FlownCertificate, float, float | None]:
    """The certificate for a start skew and a placement tolerance: ``placement_m`` as given, or
    (None) the largest the clearance margin left by the skew covers, at most
    :data:`MAX_PLACEMENT_M` (half the pair's margin: both vehicles may stand off), confirmed by
    certifying with it. ``drift_m``: the start's further shift per vehicle (:func:`start_drift`)."""
    synchronous = None
    flown = flight(result, trajs, vehicle, uptime_s)

    def certified(skew: float, placement: float) -> FlownCertificate:
        return certify_pieces(result, trajs, vehicle, uptime_s, skew, placement, flown, drift_m if skew > 0 else None)

    if placement_m is not None:
        cert = certified(skew_s, placement_m)
    else:
        placement_m = 0.0
        cert = first = certified(skew_s, 0.0)
        room = first.separation_m - first.clearance.limit_m if result.show.n_vehicles > 1 else np.inf
        if not first.violations and room > 0:
            trial = min(MAX_PLACEMENT_M, 0.5 * room * (1.0 - 1e-6))
            for _ in range(4):  # ellipsoids turn with an offset: confirm, halving if it does not hold
                attempt = certified(skew_s, trial)
                if not attempt.violations:
                    cert, placement_m = attempt, trial
                    break
                trial *= 0.5
            # the margin above is a bound (pairs far apart are judged as spheres of their larger
            # radius), so more may hold: bisect towards MAX_PLACEMENT_M, certifying each step
            low, high = placement_m, MAX_PLACEMENT_M
            for _ in range(PLACEMENT_STEPS if len(trajs) <= PLACEMENT_SEARCH_VEHICLES and low > 0 else 0):
                trial = high if high - low > 0.5 * high else 0.5 * (low + high)
                attempt = certified(skew_s, trial)
                if attempt.violations:
                    high = trial
                else:
                    cert, placement_m, low = attempt, trial, trial
                if high - low <= 1e-4:
                    break
    if cert.violations and (skew_s > 0 or placement_m > 0):  # what the pieces themselves keep
        synchronous = certified(0.0, 0.0).separation_m
    return cert, placement_m, synchronous


def compressed_export(result: ShowResult, tol: float, tol_yaw: float, fit_rate_hz: float, vehicle: VehicleModel,
                      max_uptime_s: float, skew_s: float, warnings: list[str],
                      placement_m: float | None = None) -> CrazyflieExport | None:
    """The whole show in one upload per vehicle in the firmware's compressed format, or None when
    a vehicle's trajectory does not fit the memory. The pieces are fitted tighter than ``tol`` by
    the storage's rounding (:data:`COMPRESSION_BUDGET_M`), decoded as the firmware decodes them,
    checked against the plan on the verification grid and certified as decoded."""
    names = list(result.show.vehicle_names)
    fit_tol = tol - COMPRESSION_BUDGET_M if tol > 2 * COMPRESSION_BUDGET_M else 0.5 * tol
    t, fine = _fit_grid(result, fit_rate_hz)
    fit, ver = evaluate(result.vrb, result.local, t), evaluate(result.vrb, result.local, fine)
    trajs, stored, reports = {}, {}, []
    for n, name in enumerate(progress(names, desc="Crazyflie compressed")):
        p, y = fit.position[:4, :, n], fit.yaw[:, :, n]
        b = fit_vehicle(t, p, y, fit_tol, tol_yaw)
        b, _ = _verified(t, fine, fit, ver, n, b, fit_tol, tol_yaw, result.show.ground_z_m)
        try:
            ct = compressed.encode(build(t, p, y, b).as_float32())
        except compressed.EncodingError as exc:
            warnings.append(f"{name}: the compressed format cannot store it ({exc})")
            return None
        if ct.nbytes() > MEMORY_BYTES:
            return None
        decoded, _ = compressed.decode(ct)
        file = CrazyflieFile(decoded.durations, decoded.coefficients)
        span = fine - fine[0]
        inside = span <= file.breaks[-1]
        got = file.evaluate(span[inside])
        err_p = float(np.linalg.norm(got[:, :3] - ver.position[0, inside, n], axis=-1).max())
        err_y = float(np.abs(got[:, 3] - ver.yaw[0, inside, n]).max())
        if err_p > tol or err_y > tol_yaw:  # the stored units are too coarse for this tolerance
            return None
        trajs[name], stored[name] = decoded, ct
        reports.append(FitReport(name, decoded.pieces, err_p, err_y, ct.nbytes(), True, [decoded.pieces]))
    end = result.vrb.end - result.vrb.start
    short = [name for name, tr in trajs.items() if float(np.sum(tr.durations, dtype=np.float32)) < end - 1e-3]
    if short:
        warnings.append(f"{short[0]}: the compressed pieces end before the show (the firmware then holds the last point)")
    parts = [Part(0, float(t[0]), float(t[-1]), 1, 0)]
    certificate, placement, synchronous = certify_start(result, [trajs[n] for n in names], vehicle, max_uptime_s,
                                                        skew_s, placement_m)
    return CrazyflieExport(trajs, {n: [trajs[n]] for n in names}, parts, reports, tol, certificate, warnings,
                           max_uptime_s, "compressed", stored, skew_s, placement, synchronous, "cflib")


def export_crazyflie(result: ShowResult, tol_m: float | None = None, tol_yaw_deg: float = 1.0,
                     fit_rate_hz: float = 200.0, max_uptime_s: float = MAX_UPTIME_S, storage: str = "auto",
                     start_skew_ms: float | None = None, placement_m: float | None = None) -> CrazyflieExport:
    """Fit, split into parts, and certify a show for the Crazyflie (nothing is written here).

    ``storage``: ``pieces`` (uncompressed, in parts when longer than the memory), ``compressed``
    (one upload, an error when it does not fit) or ``auto``: uncompressed when the show fits one
    upload, else compressed when it fits, else an error (parts only when asked for)."""
    tol = default_tolerance(result) if tol_m is None else float(tol_m)
    tol_yaw = math.radians(tol_yaw_deg)
    vehicle, warnings = target_vehicle(result)
    # starts made one vehicle after another (the cflib script's links, a show in parts' unicasts)
    sequential_skew = (START_SKEW_MS if start_skew_ms is None else start_skew_ms) / 1000.0
    broadcast_skew = (BROADCAST_SKEW_MS if start_skew_ms is None else start_skew_ms) / 1000.0
    if storage == "compressed":
        x = compressed_export(result, tol, tol_yaw, fit_rate_hz, vehicle, max_uptime_s, sequential_skew, warnings,
                              placement_m)
        if x is None:
            raise SpecError([f"--crazyflie-storage compressed: the show does not fit the trajectory memory "
                             f"({MEMORY_BYTES} bytes) in the compressed format within --tolerance-m {tol:g} (its "
                             "millimetre storage needs about 2 mm): use --crazyflie-storage pieces (uploads in parts) "
                             "or a larger --tolerance-m"])
        return x
    t, bounds, cuts, worst = fit_show(result, tol, tol_yaw, fit_rate_hz, result.show.ground_z_m)
    if storage == "auto" and len(cuts) > 2:
        x = compressed_export(result, tol, tol_yaw, fit_rate_hz, vehicle, max_uptime_s, sequential_skew,
                              list(warnings), placement_m)
        if x is not None:
            return x
        if not result.diagnostics.passed:  # not flyable anyway: exported in parts to show what would fly
            warnings.append("the show needs several uploads (parts), as its plan fails its checks")
        else:
            raise SpecError([f"the show fits the trajectory memory ({MEMORY_BYTES} bytes) in one upload neither as "
                             f"pieces nor compressed within --tolerance-m {tol:g}: pass --crazyflie-storage pieces to "
                             "fly it in parts (uploaded while it flies: see docs/exports.md for what Crazyswarm2's "
                             "servers do with them) or a larger --tolerance-m"])
    fit = evaluate(result.vrb, result.local, t)
    in_parts = len(cuts) > 2
    # one upload: one broadcast start (its repeats skew it); parts: unicast starts, vehicle by vehicle
    skew = sequential_skew if in_parts else broadcast_skew
    if in_parts:
        switch_speed = float(np.max(np.linalg.norm(fit.position[1][cuts[1:-1]], axis=-1)))
        warnings.append(f"the show flies in {len(cuts) - 1} upload parts, uploaded while it flies and started vehicle "
                        f"by vehicle (certified for starts up to {skew * 1e3:g} ms apart); at a switch a vehicle's "
                        f"setpoint jumps by up to {switch_speed * skew * 1e3:.1f} mm ({switch_speed:.2f} m/s times the "
                        "skew), within its allowance; Crazyswarm2's cflib back-end cannot fly parts (docs/exports.md)")
        short = [k + 1 for k, (a, b) in enumerate(zip(cuts[1:-1], cuts[2:]), start=1) if t[b] - t[a] < UPLOAD_GUARD_S + 1.0]
        if short:
            warnings.append(f"upload part(s) {', '.join(map(str, short))} last less than {UPLOAD_GUARD_S + 1.0:g} s: the "
                            "next part may not be uploaded before it starts")
    names = list(result.show.vehicle_names)
    trajs, part_pieces, reports = {}, {}, []
    parts = [Part(k, float(t[a]), float(t[b]), 1 + k % 2, (k % 2) * REGION_PIECES if len(cuts) > 2 else 0)
             for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]
    for n, name in enumerate(names):
        traj = build(t, fit.position[:4, :, n], fit.yaw[:, :, n], bounds[n]).as_float32(result.vrb.end - result.vrb.start)
        trajs[name] = traj
        ends = np.array([b for _, b in bounds[n]])
        first = [int(np.searchsorted(ends, a, side="right")) for a in cuts[:-1]] + [traj.pieces]
        # each part but the last also holds the next part's first piece: a late switch flies on
        part_pieces[name] = [traj.take(first[k], min(first[k + 1] + 1, traj.pieces)) for k in range(len(parts))]
        reports.append(FitReport(name, traj.pieces, worst[n][0], worst[n][1], traj.pieces * PIECE_BYTES,
                                 traj.pieces * PIECE_BYTES <= MEMORY_BYTES, [p.pieces for p in part_pieces[name]]))
    if in_parts:
        late = min(float(part_pieces[n][k].durations[-1]) for n in names for k in range(len(parts) - 1))
        if late < SWITCH_LATE_S:
            warnings.append(f"a part's overlap with the next lasts {late * 1e3:.0f} ms: a switch later than that "
                            "stops the vehicle (the firmware holds a finished trajectory's last point)")
    drift = None if in_parts else start_drift([trajs[n] for n in names], skew)
    certificate, placement, synchronous = certify_start(result, [trajs[n] for n in names], vehicle, max_uptime_s,
                                                        skew, placement_m, drift)
    return CrazyflieExport(trajs, part_pieces, parts, reports, tol, certificate, warnings, max_uptime_s, "pieces", {},
                           skew, placement, synchronous, "unicast" if in_parts else "broadcast",
                           {} if drift is None else dict(zip(names, drift.tolist())))


#: Crazyswarm2 robot type written into the crazyflies.yaml fragment.
ROBOT_TYPE = "cf21"


def part_file(name: str, part: Part, parts: int) -> str:
    """The file of a vehicle's part: NAME.csv for a show that fits, NAME.partNN.csv otherwise."""
    return f"{name}.csv" if parts == 1 else f"{name}.part{part.index + 1:02d}.csv"


def bundle(result: ShowResult, x: CrazyflieExport, uris: dict[str, str]) -> dict[str, str | bytes]:
    """Every file of the export: per vehicle its pieces (NAME.csv, the whole show, and, when the
    show needs several uploads, NAME.partNN.csv), a crazyflies.yaml fragment for Crazyswarm2 and a
    crazyflie_py script that flies the show. Raises SpecError when two files would share a name
    (names are compared case-insensitively: file systems may not tell them apart)."""
    names = list(result.show.vehicle_names)
    files: dict[str, str | bytes] = {}
    for name in names:
        files[f"{name}.csv"] = csv_text(x.trajectories[name])  # compressed: the pieces as the firmware decodes them
        if x.storage == "compressed":
            files[f"{name}.bin"] = x.compressed[name].pack()
        elif len(x.parts) > 1:
            for part, pieces in zip(x.parts, x.part_pieces[name]):
                files[part_file(name, part, len(x.parts))] = csv_text(pieces)
    files["crazyflies.yaml"] = _crazyflies_yaml(result, uris)
    files["fly_show.py"] = _script_compressed(result, x, uris) if x.storage == "compressed" else _script(result, x)
    seen: dict[str, str] = {}
    problems = []
    for f in list(files) + ["crazyflie_report.json"]:
        if f.lower() in seen:
            problems.append(f"team: the files {seen[f.lower()]!r} and {f!r} collide (vehicle names must differ "
                            "case-insensitively and from the part files NAME.partNN.csv)")
        seen[f.lower()] = f
    if problems:
        raise SpecError(problems)
    return files


def initial_positions(result: ShowResult) -> np.ndarray:
    """(N, 3) where every vehicle stands when the show starts (m, world frame)."""
    return evaluate(result.vrb, result.local, result.output_grid.times(0, 1)).position[0, 0]


def _crazyflies_yaml(result: ShowResult, uris: dict[str, str]) -> str:
    """A fragment for Crazyswarm2's crazyflie/config/crazyflies.yaml: every vehicle, enabled, at
    the show's first position (the trajectory starts there, relative=False)."""
    first = initial_positions(result)
    lines = ["# vrbopt: merge under `robots:` of crazyflie/config/crazyflies.yaml (Crazyswarm2).",
             "# initial_position: where each vehicle stands when the show starts (m, world frame).", "robots:"]
    for n, name in enumerate(result.show.vehicle_names):
        x, y, z = (float(v) + 0.0 for v in first[n])
        uri = uris.get(name, f"radio://0/80/2M/E7E7E7E7{n + 1:02X}")
        lines += [f"  {name}:", "    enabled: true", f"    uri: {uri}", f"    initial_position: [{x:.4f}, {y:.4f}, {z:.4f}]",
                  f"    type: {ROBOT_TYPE}"]
    return "\n".join(lines) + "\n"


def _script_compressed(result: ShowResult, x: CrazyflieExport, uris: dict[str, str]) -> str:
    """A cflib script for a show in the compressed format (Crazyswarm2's servers upload
    uncompressed pieces only): one upload per vehicle of the certified bytes, one start each with
    relative_position=False (honoured on every link: no shift to the current setpoint), land."""
    names = list(result.show.vehicle_names)
    links = {name: uris.get(name, f"radio://0/80/2M/E7E7E7E7{n + 1:02X}") for n, name in enumerate(names)}
    pieces = {name: x.compressed[name].pieces for name in names}
    duration = result.vrb.end - result.vrb.start
    initial = {name: [round(v, 6) + 0.0 for v in p] for name, p in zip(names, initial_positions(result).tolist())}
    return f'''"""Fly {result.show.name!r} with cflib, as exported by vrbopt: compressed trajectories.

Each vehicle's NAME.bin is the firmware's compressed trajectory, written as it is into trajectory
memory (one upload, {max(c.nbytes() for c in x.compressed.values())} bytes at most of 4096) and
started once with relative_position=False, so the show flies in its own coordinates whatever
the vehicle's setpoint was. Run it next to the .bin files with the vehicles on the ground at
their initial positions (crazyflies.yaml), powered on less than {x.max_uptime_s:g} s ago, and a
Crazyradio; the starts go out link by link (certified for a skew of {x.start_skew_s * 1e3:g} ms), and
every vehicle must stand within {x.placement_m * 1e3:.2f} mm of its initial position (checked first).
"""

import math
import time
from pathlib import Path

import cflib.crtp
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.swarm import CachedCfFactory, Swarm
from cflib.crazyflie.syncLogger import SyncLogger

HERE = Path(__file__).resolve().parent
LINKS = {links!r}
PIECES = {pieces!r}
TRAJECTORY_ID = 1
DURATION_S = {duration!r}
NAMES = {{uri: name for name, uri in LINKS.items()}}
#: Where each vehicle must stand at the start (m, world frame), and how closely.
INITIAL = {initial!r}
PLACEMENT_M = {x.placement_m!r}


class Stored:
    """The certified bytes, packed as they are (cflib's trajectory memory calls pack())."""

    def __init__(self, data):
        self.data = data

    def pack(self):
        return self.data


def upload(scf):
    name = NAMES[scf.cf.link_uri]
    memory = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
    memory.trajectory = [Stored((HERE / f"{{name}}.bin").read_bytes())]
    if not memory.write_data_sync():
        raise RuntimeError(f"{{name}}: the trajectory upload failed")
    scf.cf.high_level_commander.define_trajectory(TRAJECTORY_ID, 0, PIECES[name],
                                                  type=HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED)


def check_placement(scf):
    """Refuse to start unless the vehicle's position estimate is where the certificate assumes."""
    name = NAMES[scf.cf.link_uri]
    config = LogConfig(name="position", period_in_ms=100)
    for axis in "xyz":
        config.add_variable(f"stateEstimate.{{axis}}", "float")
    with SyncLogger(scf, config) as logger:
        for _, data, _ in logger:
            position = [data[f"stateEstimate.{{axis}}"] for axis in "xyz"]
            break
    off = math.dist(position, INITIAL[name])
    if off > PLACEMENT_M:
        raise RuntimeError(f"{{name}} stands {{off * 1e3:.1f}} mm from its initial position {{INITIAL[name]}}; "
                           f"the show is certified for {{PLACEMENT_M * 1e3:.2f}} mm")


def arm(scf):
    if hasattr(scf.cf.platform, "send_arming_request"):
        scf.cf.platform.send_arming_request(True)


def start(scf):
    scf.cf.high_level_commander.start_trajectory(TRAJECTORY_ID, 1.0, relative_position=False)


def land(scf):
    scf.cf.high_level_commander.land(0.0, 2.0)


def main():
    cflib.crtp.init_drivers()
    with Swarm(list(LINKS.values()), factory=CachedCfFactory(rw_cache=str(HERE / "cache"))) as swarm:
        swarm.parallel_safe(upload)
        swarm.parallel_safe(check_placement)
        swarm.parallel_safe(arm)
        time.sleep(1.0)
        swarm.parallel_safe(start)
        time.sleep(DURATION_S + 1.0)
        swarm.parallel_safe(land)
        time.sleep(2.5)


if __name__ == "__main__":
    main()
'''


def _script(result: ShowResult, x: CrazyflieExport) -> str:
    """A crazyflie_py script (Crazyswarm2) that uploads, starts the show (one broadcast when it
    fits one upload; else every part at its time with one unicast start per vehicle, relative=False
    honoured by every back-end) and lands."""
    names = list(result.show.vehicle_names)
    parts = [(p.start_s - result.vrb.start, p.trajectory_id, p.piece_offset, part_file("{name}", p, len(x.parts)))
             for p in x.parts]
    duration = result.vrb.end - result.vrb.start
    initial = {name: [round(v, 6) + 0.0 for v in p] for name, p in zip(names, initial_positions(result).tolist())}
    if len(parts) == 1:
        how = f"""started with one broadcast with relative=False. The default cpp server drops the flag on
broadcasts (the firmware gets relative=true and starts each vehicle from where it stands), so the
show is certified for vehicles standing within {x.placement_m * 1e3:.2f} mm of their initial positions,
which this script checks before the start, for starts up to {x.start_skew_s * 1e3:g} ms apart (the server
repeats a broadcast 15 times 1 ms apart and each repeat restarts the show) and for the shift those
repeats add under relative=true (each re-anchors the show on the last setpoint)."""
    else:
        how = f"""uploaded before it flies, into the memory region the flying part does not use, and started at
its time with one unicast start per vehicle with relative=False (the cpp, cflib and sim back-ends
all honour the flag on a unicast; a broadcast's would be dropped by cpp, and each of its repeats
would re-anchor the part). Certified for vehicles standing within {x.placement_m * 1e3:.2f} mm of their
initial positions (checked first) and for every vehicle's every start within {x.start_skew_s * 1e3:g} ms of
the others (a common latency moves all alike); the script reports a part it starts later than
that. The cflib back-end writes every upload at address 0: use cpp (default) or sim."""
    return f'''"""Fly {result.show.name!r} with Crazyswarm2 (crazyflie_py), as exported by vrbopt.

Run it next to the CSV files, with the crazyflie server up (ros2 launch crazyflie launch.py).
The show is {how}
Power-cycle vehicles that have been on for more than {x.max_uptime_s:g} s.
"""

import math
import sys
from pathlib import Path

from crazyflie_py import Crazyswarm
from crazyflie_py.uav_trajectory import Trajectory

HERE = Path(__file__).resolve().parent
VEHICLES = {names!r}
#: (start s from the show's start, trajectory id, piece offset, file pattern)
PARTS = {parts!r}
DURATION_S = {duration!r}
#: Where each vehicle must stand at the start (m, world frame), and how closely.
INITIAL = {initial!r}
PLACEMENT_M = {x.placement_m!r}
POSE_WAIT_S = 0.5
#: How long after a part's start the next upload waits (s): far beyond a broadcast's latency
#: and repeats (tens of milliseconds), well within a part.
UPLOAD_GUARD_S = {UPLOAD_GUARD_S!r}
#: The start skew the show is certified for (s).
START_SKEW_S = {x.start_skew_s!r}


def check_placement(cfs):
    """Refuse to start unless every vehicle stands where the certificate assumes. crazyflie_py
    keeps the last /NAME/pose received (get_pose() is empty before the first one, and
    get_position() then reads [0, 0, 0]); the time helper's sleep spins the node to receive them."""
    for name, cf in cfs.items():
        if not cf.get_pose():  # no pose received (motion capture or pose logging off)
            raise SystemExit(f"{{name}}: no position known; the show is certified for vehicles within "
                             f"{{PLACEMENT_M * 1e3:.2f}} mm of their initial positions")
        off = math.dist(cf.get_position(), INITIAL[name])
        if off > PLACEMENT_M:
            raise SystemExit(f"{{name}} stands {{off * 1e3:.1f}} mm from its initial position {{INITIAL[name]}}; "
                             f"the show is certified for {{PLACEMENT_M * 1e3:.2f}} mm")


def upload(cfs, k):
    _, trajectory_id, piece_offset, pattern = PARTS[k]
    for name, cf in cfs.items():
        trajectory = Trajectory()
        trajectory.loadcsv(str(HERE / pattern.format(name=name)))
        cf.uploadTrajectory(trajectory_id, piece_offset, trajectory)


def main():
    swarm = Crazyswarm()
    time_helper, allcfs = swarm.timeHelper, swarm.allcfs
    cfs = {{name: allcfs.crazyfliesByName[name] for name in VEHICLES}}
    for k in range(min(2, len(PARTS))):
        upload(cfs, k)
    time_helper.sleep(POSE_WAIT_S)  # receive every vehicle's latest pose
    check_placement(cfs)
    t0 = time_helper.time()
    for k, (start, trajectory_id, _, _) in enumerate(PARTS):
        time_helper.sleep(max(0.0, t0 + start - time_helper.time()))
        if len(PARTS) == 1:
            allcfs.startTrajectory(trajectory_id, relative=False)
            continue
        for cf in cfs.values():  # unicast: relative=False reaches the firmware on every back-end
            cf.startTrajectory(trajectory_id, relative=False)
        late = time_helper.time() - (t0 + start)
        if late > START_SKEW_S:
            print(f"part {{k + 1}} started {{late * 1e3:.0f}} ms late: beyond the {{START_SKEW_S * 1e3:g}} ms "
                  "the show is certified for", file=sys.stderr)
        if 1 <= k and k + 1 < len(PARTS):
            # into the region part k - 1 flew from, once every vehicle has surely left it: the
            # starts are not confirmed, so wait out their latency first
            time_helper.sleep(UPLOAD_GUARD_S)
            upload(cfs, k + 1)
    time_helper.sleep(max(0.0, t0 + DURATION_S - time_helper.time()) + 1.0)
    allcfs.land(targetHeight=0.0, duration=2.0)
    time_helper.sleep(2.0)


if __name__ == "__main__":
    main()
'''
