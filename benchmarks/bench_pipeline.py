"""Speed of the min-snap back-ends, sampling and the whole paper show, as ratios in one process.

Run from the repository root (rotorpy is a benchmark-only dependency: ``pip install ".[bench]"``):

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_pipeline.py [--json] [--repeat N]

Every comparison first checks that the solutions agree, then times each side ``--repeat`` times
alternately and quotes medians. Targets (issue "pipeline"): banded >= 40x cvxpy+Clarabel and
>= 250x rotorpy MinSnap on 30 keyframes; 3000 keyframes <= 12x the cost of 300; sampling >= 500x
rotorpy's per-sample ``update``; the paper show (spline, vehicles, flatness, checks) < 0.5 s.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the machine is shared

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the timing helper beside this script

import minsnap_baselines  # noqa: E402
from timing import median_time  # noqa: E402

from vrbopt import load_show, make_problem, solve, solve_show  # noqa: E402
from vrbopt.polynomial import PiecewisePolynomial  # noqa: E402
from vrbopt.spline import clear_caches  # noqa: E402


def waypoints(n: int, seed: int = 0) -> np.ndarray:
    """n waypoints of a random walk with steps of 0.5..2 m (all farther apart than rotorpy's 0.1 m)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n - 1, 3))
    steps *= rng.uniform(0.5, 2.0, (n - 1, 1)) / np.linalg.norm(steps, axis=1, keepdims=True)
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


def rotorpy_problem(points: np.ndarray, yaw: np.ndarray):
    """rotorpy's MinSnap on the points, and our equivalent problem on its keyframe times.

    rotorpy: degree 7, snap cost, v, a, j zero at both ends (v_start = v_end = 0), v..s continuous
    at interior waypoints, a midpoint speed bound that we make inactive (v_max = 1e6).
    """
    from rotorpy.trajectories.minsnap import MinSnap

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = MinSnap(points, yaw_angles=yaw, v_max=1e6, v_avg=1.0, yaw_rate_max=1e6, verbose=False)
    problem = make_problem(ref.t_keyframes, np.column_stack([points, yaw]), cost_order=4, rest_order=3,
                           degree=7, continuity=4)
    return ref, problem


def bench_min_snap(repeat: int) -> dict:
    """30 keyframes x 4 axes (rotorpy's problem): our back-ends against the reduced floor, a plain
    cvxpy + Clarabel formulation built fresh, and rotorpy, after checking that all agree."""
    from rotorpy.trajectories.minsnap import MinSnap

    from vrbopt.spline.reduced import _tables, solve_reduced

    points = waypoints(30)
    yaw = np.linspace(0.0, 3.0, 30)
    ref, problem = rotorpy_problem(points, yaw)
    t_key, values = ref.t_keyframes, np.column_stack([points, yaw])
    reduced = solve(problem, "reduced")
    banded = solve(problem, "banded")
    clarabel = solve(problem, "clarabel")
    assert solve(problem).backend == "reduced"
    t = np.linspace(t_key[0], t_key[-1], 500)
    ours = reduced.trajectory(t)
    theirs = np.array([np.r_[ref.update(ti)["x"], ref.update(ti)["yaw"]] for ti in t])
    scale = np.max(np.abs(ours))

    def diff(other):
        return float(np.max(np.abs(ours - other)) / scale)

    floor_pp = PiecewisePolynomial(t_key, minsnap_baselines.floor(t_key, values))
    fresh_pp = PiecewisePolynomial(t_key, minsnap_baselines.cvxpy_clarabel(t_key, values))
    agree = {"banded": diff(banded.trajectory(t)), "clarabel": diff(clarabel.trajectory(t)),
             "floor": diff(floor_pp(t)), "fresh_cvxpy_clarabel": diff(fresh_pp(t)), "rotorpy": diff(theirs)}
    assert agree["banded"] < 1e-12 and agree["floor"] < 1e-9, agree  # the floor's tables are in floats
    assert agree["clarabel"] < 1e-6 and agree["fresh_cvxpy_clarabel"] < 1e-6, agree
    assert agree["rotorpy"] < 1e-4, agree  # cvxopt's interior-point tolerance

    def make():
        return make_problem(t_key, values, cost_order=4, rest_order=3, degree=7, continuity=4)

    def cold(fn):
        def run():
            clear_caches()  # a problem shape never seen before (the reduced back-end keeps none)
            fn()
        return run

    def run_rotorpy():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            MinSnap(points, yaw_angles=yaw, v_max=1e6, v_avg=1.0, yaw_rate_max=1e6, verbose=False)

    t0 = time.perf_counter()
    _tables.cache_clear()
    solve_reduced(problem)
    first_degree = time.perf_counter() - t0  # the exact tables of a degree, once per process
    runs = {
        "floor": (lambda: minsnap_baselines.floor(t_key, values), 50),
        "reduced_backend": (lambda: solve_reduced(problem), 50),
        "reduced_backend_cold": (cold(lambda: solve_reduced(problem)), 50),
        "reduced_call": (lambda: solve(make(), "reduced"), 30),
        "reduced_call_cold": (cold(lambda: solve(make(), "reduced")), 30),
        "banded_call": (lambda: solve(make(), "banded"), 20),
        "banded_call_cold": (cold(lambda: solve(make(), "banded")), 5),
        "fresh_cvxpy_clarabel": (lambda: minsnap_baselines.cvxpy_clarabel(t_key, values), 1),
        "clarabel_backend": (lambda: solve(problem, "clarabel"), 1),
        "rotorpy": (run_rotorpy, 1),
    }
    # interleaved, so that a change of load on the shared machine hits every side alike
    samples = {k: [] for k in runs}
    for _ in range(repeat):
        for k, (fn, n) in runs.items():
            samples[k].append(median_time(fn, n))
    med = {f"{k}_s": statistics.median(v) for k, v in samples.items()}
    fl = med["floor_s"]
    return {
        "keyframes": 30, "axes": 4, **med, "first_solve_of_degree_s": first_degree,
        "backend_over_floor_warm": med["reduced_backend_s"] / fl,
        "backend_over_floor_cold": med["reduced_backend_cold_s"] / fl,
        "call_over_floor_warm": med["reduced_call_s"] / fl,
        "call_over_floor_cold": med["reduced_call_cold_s"] / fl,
        "fresh_cvxpy_over_call_cold": med["fresh_cvxpy_clarabel_s"] / med["reduced_call_cold_s"],
        "banded_over_reduced_call": med["banded_call_s"] / med["reduced_call_s"],
        "rotorpy_over_call": med["rotorpy_s"] / med["reduced_call_s"],
        "max_rel_diff": agree,
    }


def bench_scaling(repeat: int) -> dict:
    problems = {}
    for n in (300, 3000):
        pts = waypoints(n, seed=1)
        t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        problems[n] = (t, pts)
    samples = {300: [], 3000: []}
    for _ in range(repeat):  # interleaved, so a change of load hits both sizes alike
        for n, (t, pts) in problems.items():
            samples[n].append(median_time(lambda t=t, pts=pts: solve(make_problem(t, pts), "banded"), 3))
    small, large = statistics.median(samples[300]), statistics.median(samples[3000])
    return {"banded_300_s": small, "banded_3000_s": large, "ratio_3000_over_300": large / small}


def bench_sampling(repeat: int) -> dict:
    points = waypoints(30, seed=2)
    yaw = np.linspace(0.0, 1.0, 30)
    ref, problem = rotorpy_problem(points, yaw)
    pp = solve(problem, "banded").trajectory
    # 71 s at 100 Hz, mapped onto the trajectory's own span
    t = np.linspace(ref.t_keyframes[0], ref.t_keyframes[-1], 7101)
    ours = pp.derivatives(t, 4)
    theirs = [ref.update(ti) for ti in t[:200]]
    assert np.allclose(ours[4, :200, :3], [f["x_ddddot"] for f in theirs], rtol=1e-3, atol=1e-3 * np.max(np.abs(ours[4])))
    t_ours = median_time(lambda: pp.derivatives(t, 4), repeat * 5)
    t_theirs = median_time(lambda: [ref.update(ti) for ti in t], max(3, repeat // 2))
    return {"samples": int(t.size), "vrbopt_s": t_ours, "rotorpy_s": t_theirs, "speedup": t_theirs / t_ours}


def bench_paper_show(repeat: int) -> dict:
    show = load_show(ROOT / "problems" / "paper_airshow.yaml")
    t0 = time.perf_counter()
    solve_show(show)  # the first solve also imports casadi and builds the transitions' NLP
    first = time.perf_counter() - t0
    stages = []

    def run():
        stages.append(solve_show(show).diagnostics.timings_s)

    total = median_time(run, repeat)
    return {"solve_s": total, "first_solve_s": first,
            "stages_s": {k: statistics.median(s[k] for s in stages) for k in stages[0]}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    res = {
        "min_snap_30": bench_min_snap(args.repeat),
        "scaling": bench_scaling(max(5, args.repeat // 3)),
        "sampling": bench_sampling(args.repeat),
        "paper_show": bench_paper_show(args.repeat),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    m, s, sa, p = res["min_snap_30"], res["scaling"], res["sampling"], res["paper_show"]
    us = 1e6
    print("min-snap, 30 keyframes, 4 axes (medians; cold = a shape not seen before)")
    print(f"  reduced floor (benchmarks/minsnap_baselines.py)  {m['floor_s'] * us:8.1f} us")
    print(f"  reduced back-end   warm {m['reduced_backend_s'] * us:8.1f} us = {m['backend_over_floor_warm']:.2f}x floor, "
          f"cold {m['reduced_backend_cold_s'] * us:8.1f} us = {m['backend_over_floor_cold']:.2f}x floor (target <= 1.5x)")
    print(f"  solve(make_problem(...)) warm {m['reduced_call_s'] * us:8.1f} us = {m['call_over_floor_warm']:.2f}x floor, "
          f"cold {m['reduced_call_cold_s'] * us:8.1f} us = {m['call_over_floor_cold']:.2f}x floor (validation, cost, trajectory object)")
    print(f"  banded back-end call warm {m['banded_call_s'] * us:8.1f} us, cold {m['banded_call_cold_s'] * us:8.1f} us "
          f"({m['banded_over_reduced_call']:.2f}x the reduced call warm)")
    print(f"  fresh cvxpy+Clarabel {m['fresh_cvxpy_clarabel_s'] * 1e3:8.3f} ms = {m['fresh_cvxpy_over_call_cold']:.0f}x the reduced call cold (target >= 40x); "
          f"our clarabel back-end {m['clarabel_backend_s'] * 1e3:.3f} ms")
    print(f"  rotorpy MinSnap {m['rotorpy_s'] * 1e3:8.3f} ms = {m['rotorpy_over_call']:.0f}x the reduced call (target >= 250x)")
    print(f"  first solve of degree 7 in a process (exact tables) {m['first_solve_of_degree_s'] * 1e3:.2f} ms")
    print("  max relative difference from the reduced solution: "
          + ", ".join(f"{k} {v:.1e}" for k, v in m["max_rel_diff"].items()))
    print("scaling of the banded back-end")
    print(f"  300 keyframes {s['banded_300_s'] * 1e3:8.3f} ms, 3000 keyframes {s['banded_3000_s'] * 1e3:8.3f} ms: ratio {s['ratio_3000_over_300']:.2f} (target <= 12)")
    print(f"sampling {sa['samples']} samples, derivatives 0..4")
    print(f"  vrbopt {sa['vrbopt_s'] * 1e3:8.3f} ms, rotorpy update loop {sa['rotorpy_s'] * 1e3:8.1f} ms: {sa['speedup']:.0f}x (target >= 500x)")
    print(f"paper show end to end (spline, vehicles, flatness, checks): {p['solve_s']:.3f} s (target < 0.5 s); "
          f"the first solve in a process {p['first_solve_s']:.3f} s (imports casadi, builds the NLP once)")
    for k, v in p["stages_s"].items():
        print(f"  {k:32s} {v * 1e3:8.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
