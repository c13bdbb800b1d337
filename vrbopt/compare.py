"""Compare transition methods on every transition of a show (``vrbopt compare``).

Each transition is planned with every method from the same start and goal slots (the assignment
depends on the slots only), and measured the same way: certified minimum separation, integrated
squared snap of the local paths (VRB frame), and, in the world frame through Theorem 2 and the
flatness map on the show's check grid, peak collective thrust, rotor forces, body rate and tilt.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .checks import certify_clearance
from .flatness import flat_to_state
from .formation import assign_slots
from .show import flat_outputs, plan_transition, sample_times, solve_vrb
from .spec import Show
from .transition import TransitionPlan

METHOD_NAMES = ("straight", "vector_field", "optimized")


@dataclass(frozen=True)
class ComparisonRow:
    """One transition planned with one method (SI units)."""

    transition: int  # index in the sequence
    start_s: float
    end_s: float
    formation_from: str
    formation_to: str
    method: str
    status: str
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

    @property
    def feasible(self) -> bool:
        return (self.clearance_ok and self.peak_thrust_n <= self.thrust_max_n and self.min_thrust_n >= self.thrust_min_n
                and self.peak_rotor_force_n <= self.rotor_force_max_n and self.min_rotor_force_n >= self.rotor_force_min_n
                and self.peak_body_rate_radps <= self.max_body_rate_radps and self.peak_tilt_rad <= self.max_tilt_rad)

    def as_dict(self) -> dict:
        return {**asdict(self), "feasible": self.feasible}


@dataclass(frozen=True, eq=False)
class TransitionComparison:
    index: int
    start_local: np.ndarray  # (N, 3)
    goal_local: np.ndarray
    plans: dict[str, TransitionPlan]
    rows: list[ComparisonRow]


def _measure(show: Show, vrb, index: int, phase, plan: TransitionPlan, from_name: str) -> ComparisonRow:
    names = list(show.vehicle_names)
    rep = certify_clearance(plan.local, show.clearance_m, names)
    t = sample_times(phase.start_s, phase.end_s, show.check_rate_hz)
    _, pos, yaw = flat_outputs(vrb, plan.local, t)
    st = flat_to_state(pos, yaw, show.vehicle)
    v = show.vehicle
    rate = np.linalg.norm(st.body_rate_radps, axis=-1)
    return ComparisonRow(
        index, phase.start_s, phase.end_s, from_name, phase.formation, plan.method, plan.status,
        plan.solve_time_s, rep.certified_m, rep.time_s, rep.limit_m, not rep.violations,
        float(plan.local.cost(4).sum()),
        float(st.thrust_n.max()), v.thrust_max_n, float(st.thrust_n.min()), v.thrust_min_n,
        float(st.rotor_force_n.max()), float(st.rotor_force_n.min()), v.rotor_force_max_n, v.rotor_force_min_n,
        float(rate.max()), v.max_body_rate_radps, float(st.tilt_rad.max()), v.max_tilt_rad,
    )


def compare_show(show: Show, methods: tuple[str, ...] = METHOD_NAMES) -> list[TransitionComparison]:
    """Plan every transition of the show with every method and measure each."""
    vrb = solve_vrb(show)
    local_now = show.formations[show.phases[0].formation][show.initial_slots]
    current = show.phases[0].formation
    out = []
    for index, phase in enumerate(show.phases):
        if phase.kind == "hold":
            current = phase.formation
            continue
        formation = show.formations[phase.formation]
        goal = formation[assign_slots(local_now, formation)]
        plans, rows = {}, []
        for name in methods:
            plan = plan_transition(show, vrb, local_now, goal, phase, name)
            plans[name] = plan
            rows.append(_measure(show, vrb, index, phase, plan, current))
        out.append(TransitionComparison(index, local_now, goal, plans, rows))
        local_now, current = goal, phase.formation
    return out


def table(comparisons: list[TransitionComparison]) -> list[str]:
    """A fixed-width text table, one line per transition and method."""
    head = (f"{'#':>3} {'transition':24} {'method':13} {'min sep m':>9} {'limit':>6} {'snap':>11} "
            f"{'thrust N':>9} {'rotor N':>8} {'rate r/s':>8} {'tilt deg':>8} {'time s':>7}  status")
    lines = [head]
    for c in comparisons:
        for r in c.rows:
            flag = "" if r.feasible else " *"
            lines.append(
                f"{r.transition:>3} {r.formation_from + ' -> ' + r.formation_to:24.24} {r.method:13} "
                f"{r.min_separation_m:9.4f} {r.clearance_limit_m:6.3f} {r.snap_integral_m2ps7:11.4g} "
                f"{r.peak_thrust_n:9.4g} {r.peak_rotor_force_n:8.4g} {r.peak_body_rate_radps:8.3f} "
                f"{np.degrees(r.peak_tilt_rad):8.2f} {r.solve_time_s:7.3f}  {r.status}{flag}"
            )
    lines.append("* breaks a limit: clearance, thrust, rotor force, body rate or tilt")
    return lines
