"""Export a show for Crazyflies and check what the firmware will fly.

    python examples/export_and_check.py [SPEC]

The pieces are certified as the firmware evaluates them (float32 polynomials): the flown
separation, the limits and the floor, between samples. Writing the files is `vrbopt export`.
"""

import sys
from pathlib import Path

from vrbopt import load_show, solve_show
from vrbopt.outputs.crazyflie_export import export_crazyflie

ROOT = Path(__file__).resolve().parents[1]


def main(spec: str) -> int:
    result = solve_show(load_show(spec))
    x = export_crazyflie(result)
    c = x.certificate
    print(f"{len(x.reports)} vehicles, {sum(r.pieces for r in x.reports)} pieces, fit tolerance "
          f"{x.tolerance_m * 1e3:.2f} mm; flown separation {c.separation_m:.4f} m (certified, limit "
          f"{c.clearance.limit_m:.3f} m); {len(c.violations)} violations of the flown pieces")
    for v in c.violations[:10]:
        print("violation:", v.message())
    return 0 if c.passed and result.diagnostics.passed else 3


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "problems" / "two_vehicle.yaml")))
