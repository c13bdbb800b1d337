"""Plan every transition of a show with every registered method and print how each does.

    python examples/compare_methods.py [SPEC]

The same as `vrbopt compare`, from Python: certified separation, snap, solve time and status.
"""

import sys
from pathlib import Path

from vrbopt import load_show
from vrbopt.compare import compare_show, table
from vrbopt.transitions import method_names

ROOT = Path(__file__).resolve().parents[1]


def main(spec: str) -> None:
    show = load_show(spec)
    comparisons = compare_show(show, method_names())
    print("\n".join(table(comparisons)))
    for c in comparisons:
        best = max((r for r in c.rows if r.feasible), key=lambda r: r.min_separation_m, default=None)
        print(f"transition {c.index}: widest certified separation by {best.method if best else 'no feasible method'}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "problems" / "two_vehicle.yaml"))
