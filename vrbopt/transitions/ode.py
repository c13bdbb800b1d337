"""The vector field's ODE integrator: adaptive Bogacki-Shampine 3(2) landing on every knot."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Tolerances of the vector-field integration (the flown curve is the spline through its samples,
#: and the clearance certificate checks that curve, not the integration).
ODE_RTOL, ODE_ATOL = 1e-4, 1e-6


@dataclass(frozen=True)
class OdeResult:
    y: np.ndarray  # (K, n) states at the knots
    nfev: int
    success: bool
    message: str


def integrate_to_knots(rhs, y0: np.ndarray, knots: np.ndarray, rtol: float = ODE_RTOL,
                       atol: float = ODE_ATOL, max_steps: int = 100_000) -> OdeResult:
    """Adaptive Bogacki-Shampine 3(2) integration of y' = rhs(t, y), landing on every knot.

    A small explicit pair with first-same-as-last: three field evaluations per step and no
    interpolation, so the samples at the knots are integration points (scipy's solve_ivp costs
    more in overhead than the field itself for a handful of vehicles).
    """
    y = np.array(y0, dtype=float)
    out = np.empty((knots.size, y.size))
    out[0] = y
    t, k = float(knots[0]), 1
    f1 = rhs(t, y)
    nfev = 1
    h = float(knots[1] - knots[0])
    for _ in range(max_steps):
        if k == knots.size:
            return OdeResult(out, nfev, True, "ok")
        h = min(h, float(knots[k]) - t)
        f2 = rhs(t + 0.5 * h, y + 0.5 * h * f1)
        f3 = rhs(t + 0.75 * h, y + 0.75 * h * f2)
        y_new = y + h * (2.0 * f1 + 3.0 * f2 + 4.0 * f3) / 9.0
        f4 = rhs(t + h, y_new)
        nfev += 3
        err_vec = (h * (-5.0 / 72.0 * f1 + f2 / 12.0 + f3 / 9.0 - 0.125 * f4)) / (atol + rtol * np.abs(y_new))
        err = math.sqrt(float(err_vec @ err_vec) / err_vec.size)
        if err <= 1.0:
            t, y, f1 = t + h, y_new, f4
            if abs(t - knots[k]) <= 1e-12:
                t = float(knots[k])
                out[k] = y
                k += 1
        if not np.isfinite(err):
            return OdeResult(out, nfev, False, "the field is not finite")
        h *= min(5.0, max(0.2, 0.9 * (err if err > 0 else 1e-10) ** (-1.0 / 3.0)))
        if h < 1e-12:
            return OdeResult(out, nfev, False, "step size underflow")
    return OdeResult(out, nfev, False, "too many steps")
