"""The pipeline: a validated :class:`~vrbopt.spec.Show` -> a solved :class:`ShowResult`.

Data flows one way: keyframes -> VRB trajectory (min-snap) -> the phase walk (slot assignment at
every transition) -> local plan r(t) (holds and transition methods) -> samples of every vehicle's
flat outputs and feed-forward (:mod:`vrbopt.sampling`) -> checks on the check grid, and the
certificates that hold between samples (clearance, limits and floor, continuity at the switches).

The verdict (:attr:`Diagnostics.passed`) is the show's: every limit, every pair's clearance and the
floor hold at every instant (within :data:`~vrbopt.checks.TOLERANCE`), the vehicles' trajectories
are continuous through snap at every switch, and no transition failed or stalled.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from functools import cached_property
from math import comb

import numpy as np

from . import _check_kernel
from .certificate import LimitCertificate, WindowCertificate, certify_limits
from .checks import (
    TOLERANCE,
    ClearanceReport,
    Margin,
    MarginTable,
    Violation,
    check_actuators,
    check_quantities,
    merge_episodes,
    with_violations,
)
from .clearance import certify_clearance
from .errors import SolverError
from .executor import Serial
from .formation import assign_slots, hold, vehicle_positions
from .polynomial import PiecewisePolynomial, _falling
from .progress import progress
from .sampling import Grid, Samples, evaluate_chunks, jet_chunks, plan_part
from .spec import Phase, Show
from .spline import solve
from .transitions import Outcome, OutcomeKind, TransitionPlan, TransitionRequest, method
from .transitions.paths import CERTIFIED
from .vrb import VrbTrajectory

#: Samples x vehicles evaluated at once (bounds memory whatever the show's length and team).
CHUNK_SAMPLES = 16_000


@dataclass(frozen=True, eq=False)
class PhaseStep:
    """One step of the phase walk: a phase with each vehicle's local slot at its start and end
    (VRB frame, m) and the slot index each vehicle ends in. The walk depends on the formations
    and the assignment only, never on how a transition is flown."""

    index: int
    phase: Phase
    start_local: np.ndarray  # (N, 3)
    end_local: np.ndarray  # (N, 3)
    end_slots: np.ndarray  # (N,) slot index in the phase's formation
    from_formation: str


@dataclass(frozen=True, eq=False)
class PlannedPhase:
    """A step of the phase walk with its plan: the method used and its outcome (None for holds)."""

    step: PhaseStep
    method: str | None
    outcome: Outcome | None
    solve_time_s: float
    limit_window: WindowCertificate | None = None  # its plan's limits certified by its method's re-check

    @property
    def phase(self) -> Phase:
        return self.step.phase


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """What the checks found.

    clearance : the certified minimum separation and the pairs that break their clearance.
    margins : per vehicle and quantity, the worst margin attained on the check grid.
    violations : every limit broken, on the grid, between samples (certified bounds), at the
        floor or as a jump at a switch, merged into episodes.
    limits : the certificate between samples (worst certified bounds per quantity).
    switch_jump : largest jump of any p_i^(k), k = 0..4, at any switch, relative to 1 + |p_i^(k)|.
    transitions : per transition phase index, its method and outcome.
    """

    clearance: ClearanceReport
    margins: dict[str, dict[str, Margin]]
    violations: list[Violation]
    limits: LimitCertificate
    switch_jump: float
    spline_status: str
    transitions: dict[int, tuple[str, Outcome]]
    timings_s: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    vrb_excursion_m: float = 0.0  # how far the VRB origin leaves its keyframes' bounding box

    @property
    def failed_transitions(self) -> dict[int, tuple[str, Outcome]]:
        """The transitions that failed or stalled (they fail the show)."""
        return {i: mo for i, mo in self.transitions.items() if mo[1].kind in (OutcomeKind.FAILED, OutcomeKind.STALLED)}

    @property
    def fallback_transitions(self) -> dict[int, tuple[str, Outcome]]:
        """The transitions that fell back to another method's plan (which passed its checks)."""
        return {i: mo for i, mo in self.transitions.items() if mo[1].kind is OutcomeKind.FALLBACK}

    @property
    def all_violations(self) -> list[Violation]:
        return self.clearance.violations + self.violations

    @property
    def passed(self) -> bool:
        return not self.all_violations and not self.failed_transitions

    def verdict(self) -> dict:
        """The plan's verdict as an export report carries it beside the flown trajectories'."""
        return {"passed": self.passed, "failed_transitions": [str(o) for _, o in self.failed_transitions.values()]}

    @property
    def extremes(self) -> dict[str, Margin]:
        """Per quantity, the worst certified value over the whole plan: the worst bound of the
        intervals that passed, or the worst violation (on the grid or between samples) where one is
        worse, so that a reported extreme never passes while a violation of it is listed
        (:attr:`violations` holds the certificate's too)."""
        return with_violations(self.limits.worst, self.violations)


@dataclass(frozen=True, eq=False)
class ShowResult:
    """A solved show: the plan and its diagnostics. The samples of the output grid
    (``show.rate_hz``) are evaluated when asked for, part by part (:meth:`output_chunks`, memory
    bounded by the chunk) or whole (:attr:`samples`, held once evaluated); ``check_samples`` is
    the check grid, kept only when asked for (the closed loop reuses it at the check rate)."""

    show: Show
    vrb: VrbTrajectory
    phases: list[PlannedPhase]
    local: PiecewisePolynomial  # value shape (N, 3) over the whole show
    diagnostics: Diagnostics
    check_samples: Samples | None = None

    @property
    def output_grid(self) -> Grid:
        return output_grid(self.show, self.vrb)

    def output_chunks(self, samples: int | None = None) -> Iterator[Samples]:
        """The output grid's samples in consecutive parts of about ``samples`` vehicle-samples
        (:data:`CHUNK_SAMPLES` by default)."""
        size = max(1, (samples or CHUNK_SAMPLES) // self.show.n_vehicles)
        return evaluate_chunks(self.vrb, self.local, self.output_grid, self.show.vehicle, size)

    @cached_property
    def samples(self) -> Samples:
        """Every sample of the output grid (memory grows with the show's length)."""
        return Samples.concatenate(list(self.output_chunks()))


def output_grid(show: Show, vrb: VrbTrajectory) -> Grid:
    """The output grid at ``show.rate_hz``. When the check rate is a whole multiple of it, its
    times are those of the check grid's every ``stride``-th sample (the same numbers, so the
    output samples are check samples)."""
    out = Grid.uniform(vrb.start, vrb.end, show.rate_hz)
    check = Grid.uniform(vrb.start, vrb.end, show.check_rate_hz)
    stride = int(round(show.check_rate_hz / show.rate_hz))
    if abs(stride * show.rate_hz - show.check_rate_hz) <= 1e-9 * show.check_rate_hz and (
            -(-check.count // stride) == out.count):
        return Grid(vrb.start, show.check_rate_hz, out.count, stride)
    return out


#: Degrees tried above the spec's when the VRB floor makes the bounded QP infeasible.
MAX_DEGREE = 15


def solve_vrb(show: Show) -> tuple[VrbTrajectory, list[str]]:
    """The VRB trajectory through the show's keyframes (banded back-end; Clarabel with a floor),
    and warnings. When ``spline.floor_z_m`` makes the bounded QP infeasible at the chosen degree,
    the degree is raised (by 2, up to :data:`MAX_DEGREE`) before giving up, and a warning says so."""
    problem = show.vrb_problem
    while True:
        try:
            solution = solve(problem)
            break
        except SolverError:
            if not problem.has_bounds or problem.degree + 2 > MAX_DEGREE:
                raise
            problem = replace(problem, degree=problem.degree + 2)
    warnings = []
    if problem.degree != show.vrb_problem.degree:
        bound = "inside spline.box_m" if show.box_m is not None else f"above spline.floor_z_m = {show.floor_z_m:g} m"
        warnings.append(f"spline: degree raised from {show.vrb_problem.degree} to {problem.degree} to keep the VRB "
                        f"{bound} (infeasible at the lower degree)")
    return VrbTrajectory(solution.trajectory, solution), warnings


#: The VRB may leave its keyframes' bounding box by this share of the box's largest side (or
#: ``EXCURSION_MIN_M``, whichever is larger) before a warning.
EXCURSION_SHARE, EXCURSION_MIN_M = 0.25, 0.5


def vrb_excursion(show: Show, vrb: VrbTrajectory, grid: Grid) -> float:
    """How far (m) the VRB origin leaves the bounding box of its keyframe positions on a grid."""
    keyframes = show.vrb_problem.values[:, :3]
    lo, hi = keyframes.min(axis=0), keyframes.max(axis=0)
    worst = 0.0
    for t in grid.chunks(CHUNK_SAMPLES):
        p = vrb.state(t).position[0]
        outside = np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)
        worst = max(worst, float(np.max(np.linalg.norm(outside, axis=1))))
    return worst


def phase_walk(show: Show) -> Iterator[PhaseStep]:
    """Every phase in order with its start and end slots: at a transition, the assignment the
    spec asks for (the Hungarian minimum total squared distance by default, the same slot
    indices, or the slots listed)."""
    local_now = show.formations[show.phases[0].formation][show.initial_slots]
    slots_now = show.initial_slots.copy()
    current = show.phases[0].formation
    for index, phase in enumerate(show.phases):
        if phase.kind == "hold":
            yield PhaseStep(index, phase, local_now, local_now, slots_now, current)
        else:
            formation = show.formations[phase.formation]
            if phase.assignment == "keep":
                slots_next = slots_now.copy()
            elif isinstance(phase.assignment, tuple):
                slots_next = np.array(phase.assignment)
            else:
                slots_next = assign_slots(local_now, formation)
            goal = formation[slots_next]
            yield PhaseStep(index, phase, local_now, goal, slots_next, current)
            local_now, slots_now = goal, slots_next
        current = phase.formation


#: Teams from this size plan their transitions in parallel (smaller ones take milliseconds each).
PARALLEL_TRANSITION_VEHICLES = 20


def plan_phases(show: Show, vrb: VrbTrajectory, executor: Serial | None = None
                ) -> tuple[list[PlannedPhase], PiecewisePolynomial]:
    """Plan every phase with the spec's methods (the transitions, independent once the slots are
    assigned, through ``executor``); returns the phases and the local plan r(t)."""
    steps = list(phase_walk(show))
    moves = [step for step in steps if step.phase.kind != "hold"]
    tasks = [(show, vrb, step) for step in moves]
    worthwhile = show.n_vehicles >= PARALLEL_TRANSITION_VEHICLES  # else each takes milliseconds
    plans = dict(zip((step.index for step in moves), progress(
        (executor or Serial()).map(_plan_task, tasks, window=len(tasks) or None, worthwhile=worthwhile),
        total=len(tasks), desc="transitions")))
    planned, pieces = [], []
    for step in steps:
        if step.phase.kind == "hold":
            pieces.append(hold(step.start_local, step.phase.start_s, step.phase.end_s))
            planned.append(PlannedPhase(step, None, None, 0.0))
        else:
            plan, elapsed = plans[step.index]
            pieces.append(plan.local)
            planned.append(PlannedPhase(step, plan.method, plan.outcome, elapsed, plan.limit_window))
    return planned, PiecewisePolynomial.concatenate(pieces)


def _plan_task(task) -> tuple[TransitionPlan, float]:
    """One transition with its spec's method, and the seconds it took (a task of the executor)."""
    show, vrb, step = task
    t0 = time.perf_counter()
    plan = plan_transition(show, vrb, step, step.phase.method)
    return plan, time.perf_counter() - t0


def plan_transition(show: Show, vrb: VrbTrajectory, step: PhaseStep, method_name: str) -> TransitionPlan:
    """Plan one transition with a named method, in a canonical vehicle order (by start slot) so
    that listing the vehicles in another order gives bit-for-bit the same flight. The returned
    plan's local positions are in the spec's vehicle order."""
    start, goal, phase = step.start_local, step.end_local, step.phase
    order = np.lexsort(start.T[::-1])
    names = tuple(show.vehicle_names[i] for i in order)
    request = TransitionRequest(start[order], goal[order], phase.start_s, phase.end_s,
                                show.clearance_m[order], names, vrb, show.vehicle, show.check_rate_hz,
                                None if show.clearance_vertical_m is None else show.clearance_vertical_m[order],
                                show.ground_z_m)
    plan = method(method_name, show.method_options).plan(request)
    inverse = np.argsort(order)
    local = PiecewisePolynomial(plan.local.breaks, plan.local.coefficients[:, :, inverse])
    # the window certificate the method's re-check made of this very plan, if it made one
    return TransitionPlan(local, plan.method, plan.outcome, plan.solve_time_s, plan.info, CERTIFIED.get(plan.local))


#: Names of the derivatives whose continuity at the switches is checked.
_ORDERS = ("position", "velocity", "acceleration", "jerk", "snap")


#: Safety factor on the rounding bound of a one-sided derivative at a switch (see _rounding_at).
SWITCH_ROUNDING_FACTOR = 4.0


def _rounding_at(local: PiecewisePolynomial, t: np.ndarray, side: str) -> np.ndarray:
    """(5, S, N) bounds of the rounding in r^(k)(t), k = 0..4, one-sided, on the pieces that own
    ``t`` from ``side``. On a piece of length h with coefficients c_j in tau = (t - t0) / h,
    r^(k) = h^-k sum_j c_j j!/(j-k)! tau^(j-k), a sum of terms up to |c_j| j!/(j-k)! whose exact
    value at a rest end is 0: what floating point leaves of it is at most
    (d + 2) eps h^-k sum_j |c_j| j!/(j-k)! (the evaluation's own rounding and that of the
    coefficients, each within eps of their value, summed over the d + 1 terms). That grows like
    distance / T^k: a 5 mm climb in 0.1 s leaves ~1e-7 m/s^4 of snap, far above a fixed 1e-9."""
    idx = local.piece_index(t, side)
    c = np.abs(local.coefficients[idx])  # (S, d+1, N, 3)
    deg = c.shape[1] - 1
    j = np.arange(deg + 1)
    h = local.durations[idx]
    eps = np.finfo(float).eps
    out = np.zeros((5, t.size, c.shape[2]))
    for k in range(5):
        total = np.einsum("j,sjna->sn", _falling(j, k), c)  # j!/(j-k)!, zero for j < k
        out[k] = SWITCH_ROUNDING_FACTOR * (deg + 2) * eps * total * (h ** -float(k))[:, None]
    return out


def _switch_continuity(vrb: VrbTrajectory, local: PiecewisePolynomial, phases: list[PlannedPhase],
                       names: list[str]) -> tuple[float, list[Violation]]:
    """Largest jump of any vehicle's p^(k), k = 0..4, across the switches, from the exact
    one-sided limits of the local plan, relative to 1 + |p^(k)|. A jump is a violation (vehicle,
    switch time, derivative) when it exceeds :data:`~vrbopt.checks.TOLERANCE` (1 + |p^(k)|) plus
    what rounding leaves at that order for that piece: p^(k) = sum_m binom(k, m) R^(k-m) r^(m), so
    the allowance is sum_m binom(k, m) |R^(k-m)| (e_m left + e_m right) with e from
    :func:`_rounding_at`."""
    switches = np.array([p.phase.start_s for p in phases[1:]])
    if switches.size == 0:
        return 0.0, []
    state = vrb.state(switches)
    left = vehicle_positions(state, local, side="left")
    right = vehicle_positions(state, local, side="right")
    size = 1.0 + np.linalg.norm(right, axis=-1)
    gap = np.linalg.norm(right - left, axis=-1)  # (5, S, N)
    jump = gap / size
    err = _rounding_at(local, switches, "left") + _rounding_at(local, switches, "right")
    rot = np.linalg.norm(state.rotation, axis=(-2, -1))  # (5, S): Frobenius norms of R^(k)
    allowance = np.zeros_like(gap)
    for k in range(5):
        for m in range(k + 1):
            allowance[k] += comb(k, m) * rot[k - m][:, None] * err[m]
    bad = gap > TOLERANCE * size + allowance
    violations = [Violation(names[n], f"switch_jump_{_ORDERS[k]}", float(switches[s]), float(jump[k, s, n]), TOLERANCE,
                            float(switches[s]), float(switches[s]))
                  for k, s, n in zip(*np.nonzero(bad))]
    return float(jump.max()), violations


#: Check-grid chunks per task of the executor (tasks are cut the same way whatever runs them).
CHUNKS_PER_TASK = 32
#: Checked vehicle-samples from which the check grid runs compiled when Numba is installed
#: (:mod:`vrbopt._check_kernel`: about 2.3x faster at 1000 vehicles; below it the array code runs,
#: whose numbers smaller shows have always had, and no compilation is waited for).
COMPILED_CHECK_SAMPLES = 20e6


def _sample_and_check(show: Show, vrb: VrbTrajectory, local: PiecewisePolynomial, keep_check_samples: bool,
                      executor: Serial | None = None):
    """Evaluate the plan on the check grid in chunks (memory bounded by the chunk) and check
    every sample, in tasks of :data:`CHUNKS_PER_TASK` chunks through ``executor``. Returns the
    worst margins, the violations and the check samples (or None)."""
    names = list(show.vehicle_names)
    grid = Grid.uniform(vrb.start, vrb.end, show.check_rate_hz)
    chunk = max(1, CHUNK_SAMPLES // show.n_vehicles)
    span = chunk * CHUNKS_PER_TASK
    compiled = (not keep_check_samples and show.n_vehicles * grid.count >= COMPILED_CHECK_SAMPLES
                and _check_kernel.compiled() is not None)
    tasks = ((*plan_part(vrb, local, grid, a, a + span), show.vehicle, names, grid, a, a + span, chunk, keep_check_samples,
              compiled) for a in range(0, grid.count, span))
    margins: MarginTable | None = None
    violations, kept_check = [], []
    for m, v, kept in progress((executor or Serial()).map(_check_task, tasks), total=-(-grid.count // span),
                               desc="sampling, flatness, checks"):
        margins = m if margins is None else margins.merge(m)
        violations += v
        kept_check += kept
    violations = merge_episodes(violations, 1.5 / show.check_rate_hz)  # split by the chunks
    check = Samples.concatenate(kept_check) if keep_check_samples else None
    assert margins is not None  # the grid has at least two samples, so one task at least
    return margins.as_dict(names), violations, check


def _check_task(task) -> tuple[MarginTable, list[Violation], list[Samples]]:
    """Check the grid's samples a..b-1 in chunks (a task of the executor, carrying only the
    pieces of the plan that own them): the worst margins, the violations, and the samples when
    asked to keep them."""
    vrb, local, vehicle, names, grid, a, b, chunk, keep, compiled = task
    margins: MarginTable | None = None
    violations: list[Violation] = []
    kept: list[Samples] = []
    if compiled:
        for t, jets in jet_chunks(vrb, local, grid, chunk, a, b):
            quantities, m_q, v_q, l_q, free_fall, heading = _check_kernel.check_chunk(*jets, vehicle)
            m, v = check_quantities(t, {q: (m_q[i], v_q[i], l_q[i]) for i, q in enumerate(quantities)}, free_fall,
                                    heading, names)
            margins = m if margins is None else margins.merge(m)
            violations += v
        assert margins is not None  # a task holds at least one sample
        return margins, violations, kept
    for samples in evaluate_chunks(vrb, local, grid, vehicle, chunk, a, b):
        m, v = check_actuators(samples.t, samples.flat, vehicle, names, samples.position)
        margins = m if margins is None else margins.merge(m)
        violations += v
        if keep:
            kept.append(samples)
    assert margins is not None  # a task holds at least one sample
    return margins, violations, kept


def solve_show(show: Show, keep_check_samples: bool = False, executor: Serial | None = None) -> ShowResult:
    """Solve a show: VRB spline, transitions, vehicle trajectories, flatness, checks.

    ``keep_check_samples`` keeps the check grid's samples in the result (memory grows with the
    show's length; the closed loop asks for it when it flies at the check rate). ``executor``
    runs the independent work (transitions, parts of the checks and of the certificate); the
    result is bit-identical whatever it is (one process by default).
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    vrb, warnings = solve_vrb(show)
    timings["vrb_spline"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    phases, local = plan_phases(show, vrb, executor)
    timings["transitions"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    margins, violations, check_samples = _sample_and_check(show, vrb, local, keep_check_samples, executor)
    timings["sampling_flatness_and_checks"] = time.perf_counter() - t0

    names = list(show.vehicle_names)
    t0 = time.perf_counter()
    clearance = certify_clearance(local, show.clearance_m, names, show.clearance_vertical_m, vrb)
    timings["clearance_certificate"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    limits = certify_limits(vrb, local, show.vehicle, names, show.check_rate_hz, show.ground_z_m, executor,
                            [p.limit_window for p in phases if p.limit_window is not None])
    timings["limit_certificate"] = time.perf_counter() - t0
    jump, jumps = _switch_continuity(vrb, local, phases, names)
    violations = merge_episodes(violations + limits.violations + jumps)

    warnings = list(show.warnings) + warnings
    excursion = vrb_excursion(show, vrb, output_grid(show, vrb))
    box = np.ptp(show.vrb_problem.values[:, :3], axis=0).max()
    if excursion > max(EXCURSION_MIN_M, EXCURSION_SHARE * box):
        warnings.append(f"the VRB leaves its keyframes' bounding box by {excursion:.3g} m (more than "
                        f"max({EXCURSION_MIN_M:g} m, {EXCURSION_SHARE:g} x the box's {box:.3g} m)): check the spline")
    transitions = {i: (p.method or "", p.outcome) for i, p in enumerate(phases) if p.outcome is not None}
    for i, (name, outcome) in transitions.items():
        if outcome.kind is OutcomeKind.FALLBACK:
            warnings.append(f"transition {i} ({name}) fell back: {outcome.reason}")
    spline_status = f"{vrb.solution.backend}: {vrb.solution.status}" if vrb.solution else "given"
    diagnostics = Diagnostics(clearance, margins, violations, limits, jump, spline_status, transitions, timings,
                              warnings, excursion)
    return ShowResult(show, vrb, phases, local, diagnostics, check_samples)


def in_local_frame(result: ShowResult) -> tuple[ShowResult, np.ndarray]:
    """The result moved so that the VRB starts above the origin (x and y; heights unchanged), and
    the offset (3,) m that was subtracted: for exports far from the origin, where float32 loses
    resolution. Distances, the floor and every limit are unchanged by the shift."""
    offset = np.array([*result.vrb.coordinates(result.vrb.start)[:2], 0.0])
    coeffs = result.vrb.coordinates.coefficients.copy()
    coeffs[:, 0, :3] -= offset  # the constant term of every piece (ascending powers of local time)
    vrb = VrbTrajectory(PiecewisePolynomial(result.vrb.coordinates.breaks, coeffs), result.vrb.solution)
    return replace(result, vrb=vrb, check_samples=None), offset
