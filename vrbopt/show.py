"""Orchestration: a validated :class:`~vrbopt.spec.Show` -> a solved :class:`ShowResult`.

Data flows one way: keyframes -> VRB trajectory (min-snap) -> phases with slot assignments ->
local plan r(t) -> vehicle flat outputs (Theorem 2) -> flatness map -> checks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .checks import ClearanceReport, Margin, Violation, certify_clearance, check_actuators, merge_episodes, merge_margins
from .flatness import FlatState, flat_to_state, quaternions
from .formation import assign_slots, hold, vehicle_positions
from .minsnap import make_problem, solve
from .polynomial import PiecewisePolynomial
from .spec import Phase, Show
from .transition import TransitionPlan, TransitionRequest, method
from .vrb import VrbState, VrbTrajectory

#: Check-grid samples evaluated at once (bounds memory for large teams).
CHECK_CHUNK_SAMPLES = 8_000


@dataclass(frozen=True, eq=False)
class PlannedPhase:
    """A phase with each vehicle's local slot at its start and end (VRB frame, m)."""

    phase: Phase
    start_local: np.ndarray  # (N, 3)
    end_local: np.ndarray  # (N, 3)
    end_slots: np.ndarray  # (N,) slot index in the phase's formation
    status: str
    solve_time_s: float


@dataclass(frozen=True, eq=False)
class Samples:
    """Everything on the output grid: times (T,), VRB state, vehicle flat outputs and state."""

    t: np.ndarray
    vrb: VrbState
    position: np.ndarray  # (5, T, N, 3)
    yaw: np.ndarray  # (3, T, N)
    state: FlatState
    quaternion: np.ndarray  # (T, N, 4) scalar-last, w >= 0


@dataclass(frozen=True, eq=False)
class Diagnostics:
    clearance: ClearanceReport
    margins: dict[str, dict[str, Margin]]
    violations: list[Violation]
    switch_jump: float  # largest jump of p_i^(k), k = 0..4, at any switch (relative)
    solver_statuses: dict[str, str]
    timings_s: dict[str, float]
    warnings: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.violations and not self.clearance.violations


@dataclass(frozen=True, eq=False)
class ShowResult:
    show: Show
    vrb: VrbTrajectory
    phases: list[PlannedPhase]
    local: PiecewisePolynomial  # value shape (N, 3) over the whole show
    samples: Samples
    diagnostics: Diagnostics


def solve_vrb(show: Show) -> VrbTrajectory:
    """The VRB trajectory through the show's keyframes (banded back-end; Clarabel with a floor)."""
    lower = None
    if show.floor_z_m is not None:
        lower = np.array([np.nan, np.nan, show.floor_z_m, np.nan, np.nan, np.nan])
    problem = make_problem(
        show.keyframe_times_s,
        show.keyframe_values,
        show.keyframe_derivatives,
        cost_order=show.cost_order,
        rest_order=show.cost_order if show.rest_at_ends else 0,
        degree=show.spline_degree,
        lower=lower,
    )
    solution = solve(problem)
    return VrbTrajectory(solution.trajectory, solution)


def plan_phases(
    show: Show, vrb: VrbTrajectory, methods: dict[str, str] | None = None
) -> tuple[list[PlannedPhase], PiecewisePolynomial]:
    """Assign slots and plan every transition; returns the phases and the local plan r(t).

    ``methods`` maps a phase index to a method name that overrides the spec's (for comparisons).
    """
    first = show.formations[show.phases[0].formation]
    local_now = first[show.initial_slots]
    slots_now = show.initial_slots.copy()
    planned, pieces = [], []
    for index, phase in enumerate(show.phases):
        formation = show.formations[phase.formation]
        if phase.kind == "hold":
            pieces.append(hold(local_now, phase.start_s, phase.end_s))
            planned.append(PlannedPhase(phase, local_now, local_now, slots_now, "hold", 0.0))
            continue
        slots_next = assign_slots(local_now, formation)
        goal = formation[slots_next]
        name = (methods or {}).get(index, phase.method)
        t0 = time.perf_counter()
        plan = plan_transition(show, vrb, local_now, goal, phase, name)
        pieces.append(plan.local)
        planned.append(PlannedPhase(phase, local_now, goal, slots_next, plan.status, time.perf_counter() - t0))
        local_now, slots_now = goal, slots_next
    return planned, PiecewisePolynomial.concatenate(pieces)


def plan_transition(show: Show, vrb: VrbTrajectory, start: np.ndarray, goal: np.ndarray, phase: Phase,
                    method_name: str) -> TransitionPlan:
    """Plan one transition with a named method, in a canonical vehicle order (by start slot) so
    that listing the vehicles in another order gives bit-for-bit the same flight. The returned
    plan's local positions are in the spec's vehicle order."""
    order = np.lexsort(start.T[::-1])
    names = tuple(show.vehicle_names[i] for i in order)
    request = TransitionRequest(start[order], goal[order], phase.start_s, phase.end_s,
                                show.clearance_m[order], names, vrb, show.vehicle)
    plan: TransitionPlan = method(method_name, show.method_options[method_name]).plan(request)
    inverse = np.argsort(order)
    local = PiecewisePolynomial(plan.local.breaks, plan.local.coefficients[:, :, inverse])
    return TransitionPlan(local, plan.method, plan.status, plan.solve_time_s, plan.info)


def sample_times(start: float, end: float, rate_hz: float) -> np.ndarray:
    """Uniform grid ``start + k / rate`` up to ``end`` (the end itself when it lies on the grid)."""
    n = int(np.floor((end - start) * rate_hz + 1e-9)) + 1
    return start + np.arange(n) / rate_hz


def flat_outputs(vrb: VrbTrajectory, local: PiecewisePolynomial, t: np.ndarray) -> tuple[VrbState, np.ndarray, np.ndarray]:
    """VRB state, vehicle positions (5, T, N, 3) and yaw (3, T, N) at times t."""
    state = vrb.state(t)
    position = vehicle_positions(state, local)
    n_veh = local.value_shape[0]
    yaw = np.repeat(state.angles[:3, :, 2][:, :, None], n_veh, axis=2)  # inherited from the VRB
    return state, position, yaw


def _switch_jump(vrb: VrbTrajectory, local: PiecewisePolynomial, phases: list[PlannedPhase]) -> float:
    """Largest jump of any vehicle's p^(k), k = 0..4, across the switches, from the exact
    one-sided limits of the local plan (relative to 1 + |p^(k)|)."""
    switches = np.array([p.phase.start_s for p in phases[1:]])
    if switches.size == 0:
        return 0.0
    state = vrb.state(switches)
    left = vehicle_positions(state, local, side="left")
    right = vehicle_positions(state, local, side="right")
    return max(
        float(np.max(np.abs(right[k] - left[k]))) / (1.0 + float(np.max(np.abs(right[k]))))
        for k in range(5)
    )


def _sample_and_check(show: Show, vrb: VrbTrajectory, local: PiecewisePolynomial):
    """Evaluate the plan on the check grid in chunks (bounded memory), check every sample, and
    keep the output-grid samples. When the check rate is a whole multiple of the output rate the
    output grid is a subset of the check grid and is not evaluated twice."""
    names = list(show.vehicle_names)
    t_out = sample_times(vrb.start, vrb.end, show.rate_hz)
    t_check = sample_times(vrb.start, vrb.end, show.check_rate_hz)
    stride = int(round(show.check_rate_hz / show.rate_hz))
    shared = abs(stride * show.rate_hz - show.check_rate_hz) <= 1e-9 * show.check_rate_hz and (
        t_check[::stride].size == t_out.size)
    chunk = max(1, CHECK_CHUNK_SAMPLES // (show.n_vehicles * stride)) * stride
    margins, violations, kept = None, [], []
    for a in range(0, t_check.size, chunk):
        tc = t_check[a : a + chunk]
        vrb_c, pos_c, yaw_c = flat_outputs(vrb, local, tc)
        st = flat_to_state(pos_c, yaw_c, show.vehicle)
        m, v = check_actuators(tc, st, show.vehicle, names)
        margins = m if margins is None else merge_margins(margins, m)
        violations += v
        if shared:
            sl = slice(0, None, stride)
            kept.append((tc[sl], vrb_c.position[:, sl], vrb_c.angles[:, sl], vrb_c.rotation[:, sl],
                         pos_c[:, sl], yaw_c[:, sl], st.take(sl)))
    violations = merge_episodes(violations, 1.5 / show.check_rate_hz)  # split by the chunks
    if shared:
        t = np.concatenate([k[0] for k in kept])
        vrb_state = VrbState(t, *(np.concatenate([k[i] for k in kept], axis=1) for i in (1, 2, 3)))
        position = np.concatenate([k[4] for k in kept], axis=1)
        yaw = np.concatenate([k[5] for k in kept], axis=1)
        state = FlatState.concatenate([k[6] for k in kept])
    else:
        vrb_state, position, yaw = flat_outputs(vrb, local, t_out)
        state = flat_to_state(position, yaw, show.vehicle)
    return Samples(vrb_state.t, vrb_state, position, yaw, state, quaternions(state.rotation)), margins, violations


def solve_show(show: Show) -> ShowResult:
    """Solve a show: VRB spline, transitions, vehicle trajectories, flatness, checks."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    vrb = solve_vrb(show)
    timings["vrb_spline"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    phases, local = plan_phases(show, vrb)
    timings["transitions"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    samples, margins, violations = _sample_and_check(show, vrb, local)
    timings["sampling_flatness_and_checks"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    clearance = certify_clearance(local, show.clearance_m, list(show.vehicle_names))
    timings["clearance_certificate"] = time.perf_counter() - t0

    warnings = list(show.warnings)
    if show.floor_z_m is not None:
        z_min = float(np.min(samples.position[0, :, :, 2]))
        if z_min < show.floor_z_m - 1e-6:
            warnings.append(f"a vehicle goes below the VRB floor: z = {z_min:.4g} m < {show.floor_z_m:g} m")
    statuses = {"vrb_spline": f"{vrb.solution.backend}: {vrb.solution.status}"}
    for i, p in enumerate(phases):
        if p.phase.kind == "transition":
            statuses[f"phase[{i}]"] = f"{p.phase.method}: {p.status}"
    diagnostics = Diagnostics(
        clearance, margins, violations, _switch_jump(vrb, local, phases), statuses, timings, warnings
    )
    return ShowResult(show, vrb, phases, local, samples, diagnostics)
