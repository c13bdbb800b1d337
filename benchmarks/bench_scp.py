"""The hard transitions: SCP against the IPOPT NLP on 3-D swaps, a crowded cube and 1000 vehicles.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_scp.py [--repeat 5] [--quick]

Cases (held-out style, Crazyflie preset, 0.1 m clearance, the 0.15 m vertical radius):
8 vehicles at a 0.6 m cube's corners each to the opposite corner in 4 s; 16 on a 0.6 m sphere to
their antipodes in 6 s; 100 vehicles 10 x 10 grid -> ring -> grid at 45 deg -> 5 x 5 x 4 cube ->
grid (55 s, 5 s transitions: the 3-D one timed alone and the whole show's wall time); 1000
vehicles 40 x 25 grid -> sphere of 8 m in 25 s. Each method's transition is planned through the
pipeline (plan_transition: the same request the solve makes). Cold is the first run in this
process, warm the median of the others; BLAS pinned to one thread.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import itertools
import math
import statistics
import sys
import time

import numpy as np

from vrbopt import parse_show, solve_show
from vrbopt.pipeline import phase_walk, plan_transition, solve_vrb


def _level_keyframes(total: float, alt: float, climb: float, turn_deg: float) -> list[dict]:
    level = {name: {"z": 0} for name in ("velocity", "acceleration", "jerk", "snap")}
    kf = [{"t_s": 0, "position_m": [0, 0, 0], "euler_deg": [0, 0, 0]}]
    for t in np.linspace(climb, total - climb, max(2, int((total - 2 * climb) // 5) + 1)):
        kf.append({"t_s": float(round(t, 3)), "position_m": [0, 0, alt],
                   "euler_deg": [0, 0, float(round(turn_deg * (t - climb) / (total - 2 * climb), 3))], **level})
    kf.append({"t_s": total, "position_m": [0, 0, 0], "euler_deg": [0, 0, turn_deg]})
    return kf


def _show(name, n, formations, sequence, keyframes, rate=50, check=500) -> dict:
    return {"format": "vrbopt-show/1", "name": name, "vehicle": {"preset": "crazyflie"},
            "team": [{"name": f"cf{i + 1:04d}", "clearance_m": 0.1, "slot": i} for i in range(n)],
            "formations": formations, "keyframes": keyframes, "sequence": sequence, "spline": {"floor_z_m": 0.0},
            "output": {"rate_hz": rate, "check_rate_hz": check}}


def _swap(name, points, duration) -> dict:
    opposite = [int(np.argmin(np.linalg.norm(points + p, axis=1))) for p in points]
    hover = [{"t_s": 0, "position_m": [0, 0, 2.0], "euler_deg": [0, 0, 0]},
             {"t_s": 8 + duration, "position_m": [0, 0, 2.0], "euler_deg": [0, 0, 0]}]
    seq = [{"hold": "f", "duration_s": 4}, {"transition": "f", "duration_s": duration, "assignment": opposite},
           {"hold": "f", "duration_s": 4}]
    return _show(name, len(points), {"f": points.round(4).tolist()}, seq, hover)


def cube_swap() -> dict:
    return _swap("cube_swap", np.array(list(itertools.product((-0.3, 0.3), repeat=3))), 4.0)


def sphere_swap() -> dict:
    k = np.arange(8) + 0.5
    phi, theta = np.arccos(1 - k / 8), np.pi * (1 + 5**0.5) * k
    top = 0.6 * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return _swap("sphere_swap", np.concatenate([top, -top]), 6.0)


def hundred() -> dict:
    grid = [[(i - 4.5) * 0.5, (j - 4.5) * 0.5, 0.0] for j in range(10) for i in range(10)]
    ring = [[4.0 * math.cos(2 * math.pi * k / 100), 4.0 * math.sin(2 * math.pi * k / 100), 0.0] for k in range(100)]
    c = math.cos(math.pi / 4)
    grid45 = [[x * c - y * c, x * c + y * c, 0.0] for x, y, _ in grid]
    cube = [[(i - 2) * 0.5, (j - 2) * 0.5, (k - 1.5) * 0.5] for k in range(4) for j in range(5) for i in range(5)]
    seq = [{"hold": "grid", "duration_s": 8}, {"transition": "ring", "duration_s": 5}, {"hold": "ring", "duration_s": 5},
           {"transition": "grid45", "duration_s": 5}, {"hold": "grid45", "duration_s": 5},
           {"transition": "cube", "duration_s": 5}, {"hold": "cube", "duration_s": 6},
           {"transition": "grid", "duration_s": 5}, {"hold": "grid", "duration_s": 11}]
    return _show("hundred", 100, {"grid": grid, "ring": ring, "grid45": grid45, "cube": cube}, seq,
                 _level_keyframes(55.0, 3.0, 5.0, 90.0), rate=20, check=200)


def thousand() -> dict:
    grid = [[(i - 19.5) * 0.8, (j - 12) * 0.8, 0.0] for j in range(25) for i in range(40)]
    k = np.arange(1000) + 0.5
    phi, theta = np.arccos(1 - 2 * k / 1000), np.pi * (1 + 5**0.5) * k
    sphere = (8.0 * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)).round(4)
    seq = [{"hold": "grid", "duration_s": 43}, {"transition": "sphere", "duration_s": 25},
           {"hold": "sphere", "duration_s": 44}, {"transition": "grid", "duration_s": 25}, {"hold": "grid", "duration_s": 43}]
    return _show("thousand", 1000, {"grid": grid, "sphere": sphere.tolist()}, seq,
                 _level_keyframes(180.0, 10.0, 10.0, 180.0), rate=5, check=100)


def time_transition(spec: dict, index: int, method: str, repeat: int) -> tuple[float, float, str]:
    """(cold s, warm median s, outcome) of one transition of the spec planned with the method."""
    show = parse_show(spec)
    vrb, _ = solve_vrb(show)
    step = [s for s in phase_walk(show) if s.phase.kind == "transition"][index]
    times, outcome = [], ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        plan = plan_transition(show, vrb, step, method)
        times.append(time.perf_counter() - t0)
        outcome = str(plan.outcome)
    return times[0], statistics.median(times[1:] or times), outcome


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="skip the IPOPT runs of the slow cases")
    args = parser.parse_args()
    r = args.repeat
    cases = [("8 cube corners -> opposite, 4 s", cube_swap(), 0, ("scp", "optimized"), (r, 2)),
             ("16 on a sphere -> antipodes, 6 s", sphere_swap(), 0, ("scp", "optimized"), (r, 1)),
             ("100: grid at 45 deg -> 5x5x4 cube", hundred(), 2, ("scp", "optimized"), (r, 2)),
             ("100: 5x5x4 cube -> grid", hundred(), 3, ("scp", "optimized"), (r, 2)),
             ("1000: grid -> sphere (8 m), 25 s", thousand(), 0, ("scp",), (3,))]
    for label, spec, index, methods, repeats in cases:
        for method, n in zip(methods, repeats):
            if args.quick and method == "optimized" and n < r:
                continue
            cold, warm, outcome = time_transition(spec, index, method, n)
            print(f"{label:36} {method:9} cold {cold:8.2f} s  warm {warm:8.2f} s ({n} runs)  {outcome}", flush=True)
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        result = solve_show(parse_show(hundred()))
        walls.append(time.perf_counter() - t0)
    print(f"{'100-vehicle 55 s show, whole solve':36} {'default':9} cold {walls[0]:8.2f} s  warm "
          f"{statistics.median(walls[1:]):8.2f} s (3 runs)  passed={result.diagnostics.passed}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
