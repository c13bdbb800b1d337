"""Compare transition methods on every transition of a show (``vrbopt compare``).

Each transition is planned with every method from the same start and goal slots (the assignment
depends on the slots only), and measured the same way: certified minimum separation, integrated
squared snap of the local paths (VRB frame), and, in the world frame through Theorem 2 and the
flatness map on the show's check grid, peak collective thrust, rotor forces, body rate and tilt.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .checks import distinct
from .clearance import certify_clearance
from .pipeline import PhaseStep, phase_walk, plan_transition, solve_vrb
from .progress import progress
from .sampling import evaluate, sample_times
from .spec import Show
from .transitions import TransitionPlan, method_names


@dataclass(frozen=True)
class ComparisonRow:
    """One transition planned with one method (SI units)."""

    transition: int  # index in the sequence
    start_s: float
    end_s: float
    formation_from: str
    formation_to: str
    method: str
    outcome: str  # ok, fallback, stalled or failed
    status: str  # the outcome in words, with the solver's status
    solve_time_s: float
    min_separation_m: float  # certified lower bound at every time
    min_separation_time_s: float
    clearance_limit_m: float
    clearance_ok: bool
    snap_integral_m2ps7: float  # sum over vehicles of int |r''''|^2 dt, VRB frame
    peak_thrust_n: float
    thrust_max_n: float
    min_thrust_n: float
    thrust_min_n: float
    peak_rotor_force_n: float
    min_rotor_force_n: float
    rotor_force_max_n: float
    rotor_force_min_n: float
    peak_body_rate_radps: float
    max_body_rate_radps: float
    peak_tilt_rad: float
    max_tilt_rad: float
    iterations: int | None = None  # the solver's iterations (IPOPT's, or the SCP iterations)

    @property
    def feasible(self) -> bool:
        return (self.clearance_ok and self.peak_thrust_n <= self.thrust_max_n and self.min_thrust_n >= self.thrust_min_n
                and self.peak_rotor_force_n <= self.rotor_force_max_n and self.min_rotor_force_n >= self.rotor_force_min_n
                and self.peak_body_rate_radps <= self.max_body_rate_radps and self.peak_tilt_rad <= self.max_tilt_rad)

    def as_dict(self) -> dict:
        """JSON-ready (a lone vehicle has no pair: its separation is null)."""
        out = {**asdict(self), "feasible": self.feasible}
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


@dataclass(frozen=True, eq=False)
class TransitionComparison:
    index: int
    start_local: np.ndarray  # (N, 3)
    goal_local: np.ndarray
    plans: dict[str, TransitionPlan]
    rows: list[ComparisonRow]


def _measure(show: Show, vrb, step: PhaseStep, plan: TransitionPlan) -> ComparisonRow:
    names = list(show.vehicle_names)
    phase = step.phase
    rep = certify_clearance(plan.local, show.clearance_m, names, show.clearance_vertical_m, vrb)
    t = sample_times(phase.start_s, phase.end_s, show.check_rate_hz)
    st = evaluate(vrb, plan.local, t, show.vehicle).flat
    v = show.vehicle
    rate = np.linalg.norm(st.body_rate_radps, axis=-1)
    return ComparisonRow(
        step.index, phase.start_s, phase.end_s, step.from_formation, phase.formation, plan.method,
        plan.outcome.kind.value, str(plan.outcome),
        plan.solve_time_s, rep.certified_m, rep.time_s, rep.limit_m, not rep.violations,
        float(plan.local.cost(4).sum()),
        float(st.thrust_n.max()), v.thrust_max_n, float(st.thrust_n.min()), v.thrust_min_n,
        float(st.rotor_force_n.max()), float(st.rotor_force_n.min()), v.rotor_force_max_n, v.rotor_force_min_n,
        float(rate.max()), v.max_body_rate_radps, float(st.tilt_rad.max()), v.max_tilt_rad, plan.outcome.iterations,
    )


def compare_show(show: Show, methods: tuple[str, ...] | None = None) -> list[TransitionComparison]:
    """Plan every transition of the show with every method (the pipeline's own phase walk, so
    every method starts from the slots the show flies) and measure each."""
    methods = method_names() if methods is None else methods
    vrb, _ = solve_vrb(show)
    out = []
    for step in progress(list(phase_walk(show)), desc="transitions x methods"):
        if step.phase.kind == "hold":
            continue
        plans = {name: plan_transition(show, vrb, step, name) for name in methods}
        rows = [_measure(show, vrb, step, plan) for plan in plans.values()]
        out.append(TransitionComparison(step.index, step.start_local, step.end_local, plans, rows))
    return out


def table(comparisons: list[TransitionComparison]) -> list[str]:
    """A fixed-width text table, one line per transition and method."""
    head = (f"{'#':>3} {'transition':24} {'method':13} {'min sep m':>9} {'limit':>6} {'snap':>11} "
            f"{'thrust N':>9} {'rotor N':>8} {'rate r/s':>8} {'tilt deg':>8} {'time s':>7} {'iter':>5}  status")
    lines = [head]
    for c in comparisons:
        for r in c.rows:
            flag = "" if r.feasible else " *"
            # a lone vehicle has no pair; a failing separation is never printed as its limit
            sep = (f"{distinct(r.min_separation_m, r.clearance_limit_m, 4)[0]:>9}" if np.isfinite(r.min_separation_m)
                   else f"{'-':>9}")
            lines.append(
                f"{r.transition:>3} {r.formation_from + ' -> ' + r.formation_to:24.24} {r.method:13} "
                f"{sep} {r.clearance_limit_m:6.3f} {r.snap_integral_m2ps7:11.4g} "
                f"{r.peak_thrust_n:9.4g} {r.peak_rotor_force_n:8.4g} {r.peak_body_rate_radps:8.3f} "
                f"{np.degrees(r.peak_tilt_rad):8.2f} {r.solve_time_s:7.3f} "
                f"{'-' if r.iterations is None else r.iterations:>5}  {r.status}{flag}"
            )
    lines.append("* breaks a limit: clearance, thrust, rotor force, body rate or tilt")
    return lines
