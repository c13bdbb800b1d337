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

from timing import median_time  # noqa: E402

from vrbopt import load_show, make_problem, solve, solve_show  # noqa: E402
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
    from rotorpy.trajectories.minsnap import MinSnap

    points = waypoints(30)
    yaw = np.linspace(0.0, 3.0, 30)
    ref, problem = rotorpy_problem(points, yaw)
    banded = solve(problem, "banded")
    clarabel = solve(problem, "clarabel")
    t = np.linspace(ref.t_keyframes[0], ref.t_keyframes[-1], 500)
    ours = banded.trajectory(t)
    theirs = np.array([np.r_[ref.update(ti)["x"], ref.update(ti)["yaw"]] for ti in t])
    scale = np.max(np.abs(ours))
    agree_rotorpy = float(np.max(np.abs(ours - theirs)) / scale)
    agree_clarabel = float(np.max(np.abs(ours - clarabel.trajectory(t))) / scale)
    assert agree_clarabel < 1e-6, agree_clarabel
    assert agree_rotorpy < 1e-4, agree_rotorpy  # cvxopt's interior-point tolerance

    def run_rotorpy():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            MinSnap(points, yaw_angles=yaw, v_max=1e6, v_avg=1.0, yaw_rate_max=1e6, verbose=False)

    # the banded solve starts from the same raw inputs as the others (problem set-up included)
    def run_banded():
        solve(make_problem(ref.t_keyframes, np.column_stack([points, yaw]), cost_order=4, rest_order=3,
                           degree=7, continuity=4), "banded")

    def run_banded_cold():
        clear_caches()  # a problem shape never seen before: build the structure too
        run_banded()

    # interleaved, so that a change of load on the shared machine hits every side alike
    samples = {"banded": [], "new_shape": [], "clarabel": [], "rotorpy": []}
    for _ in range(repeat):
        samples["banded"].append(median_time(run_banded, 20))
        samples["new_shape"].append(median_time(run_banded_cold, 3))
        samples["clarabel"].append(median_time(lambda: solve(problem, "clarabel"), 1))
        samples["rotorpy"].append(median_time(run_rotorpy, 1))
    t_banded, t_banded_cold, t_clarabel, t_rotorpy = (statistics.median(samples[k]) for k in samples)
    return {
        "keyframes": 30, "axes": 4,
        "banded_s": t_banded, "banded_new_shape_s": t_banded_cold, "clarabel_s": t_clarabel, "rotorpy_s": t_rotorpy,
        "speedup_vs_clarabel": t_clarabel / t_banded, "speedup_vs_rotorpy": t_rotorpy / t_banded,
        "max_rel_diff_vs_clarabel": agree_clarabel, "max_rel_diff_vs_rotorpy": agree_rotorpy,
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
    print("min-snap, 30 keyframes, 4 axes (medians)")
    print(f"  banded          {m['banded_s'] * 1e3:9.3f} ms   ({m['banded_new_shape_s'] * 1e3:.3f} ms for a shape not seen before: structure not cached)")
    print(f"  cvxpy+Clarabel  {m['clarabel_s'] * 1e3:9.3f} ms   banded is {m['speedup_vs_clarabel']:7.1f}x faster (target >= 40x); max rel diff {m['max_rel_diff_vs_clarabel']:.1e}")
    print(f"  rotorpy MinSnap {m['rotorpy_s'] * 1e3:9.3f} ms   banded is {m['speedup_vs_rotorpy']:7.1f}x faster (target >= 250x); max rel diff {m['max_rel_diff_vs_rotorpy']:.1e}")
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
