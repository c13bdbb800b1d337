"""Speed of the transition methods, and how the optimised transition scales.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_transitions.py [--json] [--sizes 3,9,25,100]

Targets (issue "transitions"): a vector-field transition for 3 vehicles in under 5 ms (the
paper's C/MEX figure); an optimised transition for 3 vehicles in under 50 ms; a scaling table of
the optimised transition for 3, 9, 25 and 100 vehicles in a crossing reconfiguration (a square
grid in the VRB's x-y plane to the same grid in its x-z plane: straight lines bring neighbours to
0.495 m against a 0.6 m clearance), aiming at 25 vehicles under 10 s and 100 under 120 s.
Medians of repeated runs, alternating methods, BLAS pinned to one thread.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the timing helper beside this script

from timing import median_time  # noqa: E402

from vrbopt.clearance import certify_clearance  # noqa: E402
from vrbopt.formation import assign_slots  # noqa: E402
from vrbopt.polynomial import PiecewisePolynomial  # noqa: E402
from vrbopt.transitions import (  # noqa: E402
    OptimizedTransition,
    StraightTransition,
    TransitionRequest,
    VectorFieldTransition,
)
from vrbopt.transitions.optimized import clear_caches  # noqa: E402
from vrbopt.vehicle import preset  # noqa: E402
from vrbopt.vrb import VrbTrajectory  # noqa: E402

HOVER = VrbTrajectory(PiecewisePolynomial(np.array([0.0, 100.0]), np.array([[[0, 0, 2.0, 0, 0, 0]]], float)))


def grid(n: int, spacing: float, plane: str) -> np.ndarray:
    """n vehicles on a near-square grid (rows of ceil(sqrt(n))) in the 'xy' or 'xz' plane."""
    cols = int(np.ceil(np.sqrt(n)))
    pts = []
    for k in range(n):
        i, j = k % cols, k // cols
        u, v = (i - (cols - 1) / 2) * spacing, (j - (int(np.ceil(n / cols)) - 1) / 2) * spacing
        pts.append([u, v, 0.0] if plane == "xy" else [u, 0.0, v])
    return np.array(pts)


def crossing(n: int) -> TransitionRequest:
    a, b = grid(n, 0.7, "xy"), grid(n, 0.7, "xz")
    if n == 3:  # a line turning from y to z
        a = np.array([[0, -0.7, 0], [0, 0, 0], [0, 0.7, 0.0]])
        b = np.array([[0, 0, -0.7], [0, 0, 0], [0, 0, 0.7]])
    b = b[assign_slots(a, b)]
    return TransitionRequest(a, b, 1.0, 5.0, np.full(n, 0.3), tuple(f"v{i:03d}" for i in range(n)), HOVER, preset("hummingbird"))


def fig8() -> TransitionRequest:
    line = np.array([[0.0, -0.7, 0.0], [0.0, 0.0, 0.0], [0.0, 0.7, 0.0]])
    tri = np.array([[0.0, 0.404145, 0.0], [-0.35, -0.202073, 0.0], [0.35, -0.202073, 0.0]])
    return TransitionRequest(line, tri[assign_slots(line, tri)], 8.0, 11.0, np.full(3, 0.3), ("a", "b", "c"),
                             HOVER, preset("hummingbird"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=21)
    parser.add_argument("--sizes", default="3,9,25,100")
    args = parser.parse_args()

    req = fig8()
    vf, opt = VectorFieldTransition(influence_m=0.7), OptimizedTransition()
    opt.plan(req)  # build the NLP once (the cache keeps it for transitions of this shape)
    t_vf = median_time(lambda: vf.plan(req), args.repeat)
    t_opt = median_time(lambda: opt.plan(req), args.repeat)

    def cold():
        clear_caches()
        opt.plan(req)

    t_opt_cold = median_time(cold, max(3, args.repeat // 4))
    last = opt.plan(req)
    small = {"vector_field_3_s": t_vf, "optimized_3_s": t_opt, "optimized_3_new_shape_s": t_opt_cold,
             "optimized_3_rounds": last.info["rounds"]}

    scaling = []
    for n in [int(s) for s in args.sizes.split(",") if s]:
        req = crossing(n)
        names = list(req.names)
        row = {"vehicles": n}
        for m in (StraightTransition(), VectorFieldTransition(), opt):
            clear_caches()
            t0 = time.perf_counter()
            plan = m.plan(req)
            elapsed = time.perf_counter() - t0
            rep = certify_clearance(plan.local, req.clearance_m, names)
            entry = {"time_s": elapsed, "status": str(plan.outcome), "certified_min_m": rep.certified_m,
                     "snap": float(plan.local.cost(4).sum())}
            if m is opt:
                rounds = plan.info["rounds"]
                entry.update(iterations=sum(r["iterations"] for r in rounds), rounds=len(rounds),
                             pairs=rounds[-1]["pairs"], variables=rounds[-1]["variables"],
                             build_s=sum(r["build_s"] for r in rounds), ipopt_s=sum(r["solve_s"] for r in rounds),
                             function_s=sum(r["function_s"] for r in rounds))
            row[m.name] = entry
        scaling.append(row)
        if not args.json:
            o = row["optimized"]
            print(f"  {n:4d} vehicles: optimized {o['time_s']:8.3f} s ({o['status']}; {o['iterations']} iterations in "
                  f"{o['rounds']} round(s), {o['pairs']} pairs, {o['variables']} variables; build {o['build_s']:.2f} s, "
                  f"IPOPT {o['ipopt_s']:.2f} s of which functions {o['function_s']:.3f} s) min sep {o['certified_min_m']:.4f} m; "
                  f"vector field {row['vector_field']['time_s']:.3f} s, min sep {row['vector_field']['certified_min_m']:.4f} m "
                  f"({row['vector_field']['status']}); straight min sep {row['straight']['certified_min_m']:.4f} m",
                  flush=True)
    res = {"three_vehicles": small, "scaling": scaling, "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"vector field, 3 vehicles (Fig. 8): {t_vf * 1e3:.2f} ms (target < 5 ms)")
    print(f"optimized, 3 vehicles (Fig. 8): {t_opt * 1e3:.2f} ms with the NLP built (target < 50 ms); "
          f"{t_opt_cold * 1e3:.1f} ms for a shape not seen before (CasADi builds the NLP)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
