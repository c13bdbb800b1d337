"""Template of an export format: copy this file, rename, fill in, register it.

A format answers three questions (see :class:`~.formats.ExportFormat`):

1. **What it writes**: ``Exported.files``, name -> text or bytes, published whole into ``--out``.
2. **What its consumer flies, certified**: the trajectories as the consumer evaluates them (its
   number type, its interpolation, its timing), checked against the plan's clearance (and, where
   the format carries derivatives, the limits). Their violations go in ``flown_violations``: any
   violation makes the command exit 3.
3. **Its report**: ``report_name`` and ``report`` (JSON), with ``passed`` false whenever the plan
   or the flown trajectories fail, and the violations listed with their ``source``.

This template writes ``positions.csv``: every vehicle's position at a fixed rate, which a consumer
flies by linear interpolation. The certificate is exact for that consumer: between two samples
each vehicle moves on a straight segment, so a pair's distance is the distance of a point moving
linearly to the origin, whose minimum over the segment has a closed form.

To add a format: a module like this one and one ``register(...)`` line (``formats.py`` registers
the built-in ones); ``--format NAME`` and the format's options then appear on the command line.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..checks import TOLERANCE, Violation, tagged
from ..pipeline import ShowResult
from ..sampling import evaluate, sample_times
from .formats import Exported, Option


def linear_clearance(t: np.ndarray, pos: np.ndarray, radii: np.ndarray, names: list[str],
                     vertical: np.ndarray | None = None) -> list[Violation]:
    """Violations of ``|p_i - p_j| >= r_i + r_j`` along the piecewise-linear flight through the
    samples ``pos`` (T, N, 3) at times ``t`` (T,): exact at every instant (per segment, the closest
    point of the relative motion d0 + s (d1 - d0), s in [0, 1]). With ``vertical`` radii (N,) the
    clearance ellipsoids: z scaled by (r_i + r_j) / (c_i + c_j) makes each a sphere (reported in
    the scaled metric)."""
    out = []
    n = pos.shape[1]
    c = radii if vertical is None else vertical
    for i in range(n):
        for j in range(i + 1, n):
            scale = np.array([1.0, 1.0, (radii[i] + radii[j]) / (c[i] + c[j])])
            d0 = (pos[:-1, i] - pos[:-1, j]) * scale
            dd = (pos[1:, i] - pos[1:, j]) * scale - d0
            den = np.einsum("ka,ka->k", dd, dd)
            s = np.clip(np.where(den > 0, -np.einsum("ka,ka->k", d0, dd) / np.where(den > 0, den, 1.0), 0.0), 0.0, 1.0)
            dist = np.linalg.norm(d0 + s[:, None] * dd, axis=1)
            limit = float(radii[i] + radii[j])
            for k in np.flatnonzero(dist < limit - TOLERANCE):
                when = float(t[k] + s[k] * (t[k + 1] - t[k]))
                out.append(Violation(f"{names[i]}-{names[j]}", "separation_m", when, float(dist[k]), limit,
                                     float(t[k]), float(t[k + 1]), (i, j)))
    return out


class PositionsCsv:
    """Every vehicle's position at ``--template-rate`` Hz, flown by linear interpolation."""

    name = "template"
    summary = "positions.csv at a fixed rate, flown by linear interpolation (an example of a format)"
    options = (Option("--template-rate", {"type": float, "default": 10.0, "metavar": "HZ",
                                          "help": "template: sample rate of positions.csv (default 10 Hz)"}, 0.1, 1000.0),)

    def export(self, result: ShowResult, tolerance_m: float | None, yaw_tolerance_deg: float, args: Any) -> Exported:
        show = result.show
        names = list(show.vehicle_names)
        t = sample_times(result.vrb.start, result.vrb.end, float(getattr(args, "template_rate", 10.0)))
        pos = evaluate(result.vrb, result.local, t).position[0]  # (T, N, 3)
        lines = ["t_s,vehicle,x_m,y_m,z_m"] + [f"{tk:.6f},{name},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}"
                                                for k, tk in enumerate(t) for name, p in zip(names, pos[k])]
        # certify what the consumer reads: the printed numbers, parsed back
        printed = np.array([[float(x) for x in row.split(",")[2:]] for row in lines[1:]]).reshape(pos.shape)
        flown = linear_clearance(t, printed, show.clearance_m, names, show.clearance_vertical_m)
        report = {"show": show.name, "passed": result.diagnostics.passed and not flown,
                  "violations": tagged(result.diagnostics.all_violations, flown)}
        return Exported({"positions.csv": "\n".join(lines) + "\n"}, "template_report.json", report,
                        "positions", "linearly interpolated positions", flown,
                        [f"positions.csv: {t.size} samples per vehicle; flown by linear interpolation, certified"])
