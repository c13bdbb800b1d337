"""Solve a show and plot its vehicles' paths and the closest pair over time.

    python examples/solve_and_plot.py [SPEC] [OUT.png]

The library's whole pipeline is one call: load_show validates the spec, solve_show plans the VRB,
the transitions and every vehicle's feed-forward, and certifies them (the same as `vrbopt solve`).
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vrbopt import evaluate, load_show, solve_show  # noqa: E402
from vrbopt.sampling import sample_times  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(spec: str, out: str) -> None:
    result = solve_show(load_show(spec))
    d = result.diagnostics
    print(f"{result.show.name}: passed {d.passed}; certified minimum separation {d.clearance.certified_m:.4f} m "
          f"({d.clearance.pair[0]} and {d.clearance.pair[1]}, limit {d.clearance.limit_m:.3f} m)")
    t = sample_times(result.vrb.start, result.vrb.end, 50.0)
    s = evaluate(result.vrb, result.local, t)  # positions and derivatives, (5, T, N, 3)
    p = s.position[0]
    fig = plt.figure(figsize=(10, 4))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for i, name in enumerate(result.show.vehicle_names):
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], label=name)
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    n = p.shape[1]
    iu, ju = np.triu_indices(n, 1)
    ax2.plot(t, np.linalg.norm(p[:, iu] - p[:, ju], axis=-1).min(axis=1), label="closest pair")
    ax2.axhline(d.clearance.limit_m, color="k", ls="--", label="clearance")
    ax2.set_xlabel("t (s)"), ax2.set_ylabel("distance (m)"), ax2.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "problems" / "two_vehicle.yaml"),
         sys.argv[2] if len(sys.argv) > 2 else "paths.png")
