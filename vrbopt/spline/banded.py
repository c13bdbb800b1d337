"""The banded back-end: equality-constrained min-snap through its banded KKT system.

The KKT system, ordered knot by knot (multipliers of knot 0, coefficients of segment 0,
multipliers of knot 1, ...), is banded with a half-bandwidth independent of the number of
segments, so LAPACK's banded LU (``dgbsv``) solves it in time linear in the number of segments.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgbsv as _gbsv

from ..errors import SolverError
from .constraints import EqualitySystem, axis_groups, constraint_values, residual, structure_for
from .problem import MinSnapProblem, segment_weights


def solve_banded(problem: MinSnapProblem) -> tuple[np.ndarray, float]:
    """Solve every axis group's KKT system by banded LU (bounds are not looked at).

    Returns x ``(S*(d+1), D)`` and the largest relative constraint residual.
    """
    n_seg, n = problem.n_segments, problem.degree + 1
    w = segment_weights(problem)
    w_pad = np.concatenate([[np.inf], w, [np.inf]])
    w_knot = np.minimum(w_pad[:-1], w_pad[1:])
    x = np.zeros((n_seg * n, problem.n_axes))
    worst = 0.0
    for axes in axis_groups(problem):
        st = structure_for(problem, axes)
        vals, rhs = constraint_values(st, problem, axes)
        eq = EqualitySystem(st.rows, st.cols, vals, rhs, st.row_start, n_seg * n)
        # Scaling: the stationarity rows of segment s are divided by w_s * max|Qhat|; the
        # multipliers of knot j are measured in units of min(w_{j-1}, w_j) * max|Qhat|, so every
        # entry of the scaled matrix is at most 1 in magnitude whatever the segment lengths.
        kv = np.concatenate([st.q_vals, vals, vals * (w_knot[st.knot] / w[st.seg])])
        # LAPACK storage with kl extra rows for fill-in, in Fortran order so nothing is copied
        ab = np.zeros((2 * st.kl + st.ku + 1, st.size), order="F")
        ab[st.ab_index] = kv
        b = np.zeros((st.size, axes.size), order="F")
        b[st.lam_rows] = rhs
        _, _, z, info = _gbsv(st.kl, st.ku, ab, b, overwrite_ab=True, overwrite_b=True)
        if info != 0:
            raise SolverError(
                "min-snap: the keyframe conditions are inconsistent or too many for degree "
                f"{problem.degree} (singular KKT system, LAPACK gbsv info={info})"
            )
        xg = z[st.seg_rows]
        x[:, axes] = xg
        worst = max(worst, residual(eq, xg, st))
    return x, worst
