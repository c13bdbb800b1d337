"""Closed-loop simulation speed, and how it scales with the team.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_simulation.py [--json]

Target (issue "fly the plan"): the paper show (3 vehicles, 71 s) at a control rate of at least
500 Hz in under 10 s. Also the 25- and 100-vehicle shows (48 s), same rate, to see how the cost
grows with N (the loop is vectorised over vehicles, so mostly it does not).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from vrbopt import load_show, solve_show  # noqa: E402
from vrbopt.sim import Disturbances, SimulationSettings, simulate  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--problems", default="paper_airshow,grid_25,grid_100")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each path (the median is quoted)")
    args = parser.parse_args()
    rows = []
    from dataclasses import replace

    from vrbopt.sim._kernel import compiled
    paths = ("numpy", "compiled") if compiled() is not None else ("numpy",)
    if "compiled" in paths:  # compile (or load the cache) once, outside the timings
        warm = solve_show(load_show(ROOT / "problems" / "two_vehicle.yaml"))
        simulate(warm, SimulationSettings(control_rate_hz=50.0, compiled=True))
    for name in args.problems.split(","):
        result = solve_show(load_show(ROOT / "problems" / f"{name}.yaml"))
        for label, settings in (("perfect", SimulationSettings()),
                                ("standard disturbances", SimulationSettings(disturbances=Disturbances.standard()))):
            walls = {}
            for path in paths:  # side by side in this process: the NumPy loop is the baseline
                times = []
                for _ in range(args.repeat):
                    sim = simulate(result, replace(settings, compiled=path == "compiled"))
                    times.append(sim.wall_time_s)
                walls[path] = statistics.median(times)
            steps = sim.t.size
            best = walls[paths[-1]]
            rows.append({"problem": name, "vehicles": result.show.n_vehicles, "duration_s": float(sim.t[-1] - sim.t[0]),
                         "case": label, "control_rate_hz": settings.control_rate_hz, "wall_s": walls,
                         "us_per_step": best / steps * 1e6,
                         "max_position_error_m": float(sim.position_error_m.max())})
            if not args.json:
                r = rows[-1]
                ratio = f", {walls['numpy'] / best:.0f}x the NumPy loop's {walls['numpy']:.2f} s" if len(paths) > 1 else ""
                print(f"{name:14s} {r['vehicles']:4d} vehicles {r['duration_s']:5.0f} s {label:22s} "
                      f"{best:7.2f} s {paths[-1]} ({r['us_per_step']:.0f} us per 2 ms step){ratio}, max position error "
                      f"{r['max_position_error_m'] * 1e3:.3f} mm", flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
