"""Retiming against its anchors: TOPP-RA's time-optimal duration and MTG's heuristic scaling.

One vehicle flies a path of waypoints (a team of one at the VRB's origin) under the Crazyflie's
motion limits, 3 m/s horizontal and 5 m/s^2, with the actuator limits opened wide so that only
speed and acceleration bind. The same initial segment times (mav_trajectory_generation's
velocity-ramp estimate, ``computeTimeVelocityRamp``) go to:

- **vrbopt** ``retime --fastest``: the minimum-snap spline through the waypoints (C^4, certified
  between samples), its durations scaled down or up to the shortest that passes;
- **MTG's scaling** (``Trajectory::scaleSegmentTimesToMeetConstraints``): the same spline, all
  segment times multiplied by max(1, v/v_max, sqrt(a/a_max)) until both are within 1e-3 of their
  limits (it only ever stretches); the maxima are the spline's certified extremes;
- **TOPP-RA** (``toppra``): the time-optimal parameterisation of the geometric path vrbopt flies
  (its retimed spline, sampled), rest to rest, under the same limits. TOPP-RA bounds each axis
  on its own: along the x axis that is the same limit; for a planar path the norm is bracketed by
  per-axis bounds of v/sqrt(2) (inside the disc: a slower bound) and v (around it: faster).

Run: ``python benchmarks/bench_retime.py`` (needs ``toppra``, a benchmark-only dependency).
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from vrbopt.pipeline import solve_show  # noqa: E402
from vrbopt.retime import Search, retime  # noqa: E402
from vrbopt.spec import parse_show, parse_text  # noqa: E402

V_MAX, A_MAX = 3.0, 5.0  # the Crazyflie preset's horizontal speed and acceleration limits
HEIGHT_M = 1.0

CASES = {
    "line 4 m, rest to rest": [(0, 0), (4, 0)],
    "line 12 m, 4 segments": [(0, 0), (3, 0), (6, 0), (9, 0), (12, 0)],
    "line 30 m, 10 segments": [(3.0 * k, 0) for k in range(11)],
    "corner 3 m + 3 m (planar)": [(0, 0), (3, 0), (3, 3)],
    "zigzag 4 x 2.5 m (planar)": [(0, 0), (2, 1.5), (4, 0), (6, 1.5), (8, 0)],
}


def ramp_time(distance: float) -> float:
    """mav_trajectory_generation's computeTimeVelocityRamp: a trapezoid at v_max and a_max."""
    acc_time = V_MAX / A_MAX
    acc_distance = 0.5 * V_MAX * acc_time
    if distance < 2.0 * acc_distance:
        return 2.0 * math.sqrt(distance / A_MAX)
    return 2.0 * acc_time + (distance - 2.0 * acc_distance) / V_MAX


def spec_text(points: list, times: list[float]) -> str:
    """A one-vehicle spec through ``points`` (x, y) at ``times``, one hold."""
    frames = "\n".join(f"  - t_s: {t!r}\n    position_m: [{x!r}, {y!r}, {HEIGHT_M}]\n    euler_deg: [0, 0, 0]"
                       for t, (x, y) in zip(times, points))
    return f"""format: vrbopt-show/1
name: path
vehicle:
  preset: crazyflie
  max_body_rate_dps: 100000
  max_tilt_deg: 89
  rotor_force_max_n: 10
team:
  - {{name: solo, clearance_m: 0.1, slot: 0}}
formations:
  solo: [[0, 0, 0]]
keyframes:
{frames}
sequence:
  - {{hold: solo, duration_s: {times[-1] - times[0]!r}}}
"""


def initial_times(points: list) -> list[float]:
    d = [math.dist(a, b) for a, b in zip(points, points[1:])]
    return [0.0] + np.cumsum([ramp_time(x) for x in d]).tolist()


def extremes(result) -> tuple[float, float]:
    """The certified peak horizontal speed and acceleration."""
    e = result.diagnostics.extremes
    return e["speed_xy_mps"].value, e["acceleration_xy_mps2"].value


def mtg(points: list) -> tuple[float, int]:
    """MTG's scaling loop on vrbopt's spline: (duration, iterations)."""
    times = np.array(initial_times(points))
    for k in range(20):
        result = solve_show(parse_show(parse_text(spec_text(points, times.tolist()), "mtg")))
        v, a = extremes(result)
        if v / V_MAX <= 1.0 + 1e-3 and a / A_MAX <= 1.0 + 1e-3:
            return float(times[-1]), k
        times = times * max(1.0, v / V_MAX, math.sqrt(a / A_MAX))
    return float(times[-1]), 20


def toppra_duration(text: str, per_axis_v: float, per_axis_a: float) -> float:
    """TOPP-RA's time-optimal duration along the path vrbopt's spec ``text`` flies."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    result = solve_show(parse_show(parse_text(text, "toppra")))
    # the geometric path by arc length (the spline's own parameter stops at rest at both ends)
    xy = result.vrb.coordinates(np.linspace(result.vrb.start, result.vrb.end, 20001))[:, :2]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    s = np.linspace(0.0, arc[-1], 600)
    path = ta.SplineInterpolator(s, np.stack([np.interp(s, arc, xy[:, a]) for a in range(2)], axis=1))
    vlim = np.array([[-per_axis_v, per_axis_v]] * 2)
    alim = np.array([[-per_axis_a, per_axis_a]] * 2)
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(vlim), constraint.JointAccelerationConstraint(alim)],
                       path, gridpoints=np.linspace(0, s[-1], 1001), parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError("TOPP-RA found no parameterisation")
    return float(traj.duration)


def main() -> None:
    print(f"limits: {V_MAX:g} m/s horizontal, {A_MAX:g} m/s^2; initial times: MTG's velocity ramp")
    print(f"{'case':27s} {'TOPP-RA':>12s} {'vrbopt':>7s} {'ratio':>12s} {'MTG':>7s} {'vrb/MTG':>7s} "
          f"{'margins (v, a)':>18s} {'solves':>6s} {'time':>6s}")
    for name, points in CASES.items():
        text = spec_text(points, initial_times(points))
        t0 = time.perf_counter()
        found = retime(Search(text, name), fastest=True)
        wall = time.perf_counter() - t0
        assert found.passed, name
        new = found.new_times
        ours = float(new[-1] - new[0])
        e = found.chosen.result.diagnostics.extremes
        margins = f"{100 * e['speed_xy_mps'].margin / V_MAX:.2f}, {100 * e['acceleration_xy_mps2'].margin / A_MAX:.2f} %"
        if any(y for _, y in points):
            slow = toppra_duration(found.chosen.text, V_MAX / math.sqrt(2), A_MAX / math.sqrt(2))
            fast = toppra_duration(found.chosen.text, V_MAX, A_MAX)
            anchor, ratio = f"{fast:.2f}..{slow:.2f}", f"{ours / slow:.2f}..{ours / fast:.2f}"
        else:
            best = toppra_duration(found.chosen.text, V_MAX, A_MAX)
            anchor, ratio = f"{best:.3f}", f"{ours / best:.3f}"
        scaled, _ = mtg(points)
        print(f"{name:27s} {anchor:>12s} {ours:7.3f} {ratio:>12s} {scaled:7.3f} {ours / scaled:7.3f} {margins:>18s} "
              f"{found.trials:6d} {wall:5.1f}s", flush=True)


if __name__ == "__main__":
    main()
