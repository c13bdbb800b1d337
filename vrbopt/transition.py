"""Transitions between formations: the seam every transition method plugs into.

A method takes the vehicles' start and goal local positions and the time window and returns a
:class:`TransitionPlan`: the local positions ``r_i(t)`` as a piecewise polynomial with value shape
(N, 3) whose derivatives 1..4 vanish at both ends (vrb-math.md eq. 4-6), so the vehicles'
trajectories stay C^4 through both switches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .polynomial import PiecewisePolynomial, smoothstep_coefficients


@dataclass(frozen=True, eq=False)
class TransitionPlan:
    """Local positions over a transition and how they were found."""

    local: PiecewisePolynomial  # value shape (N, 3), m, over [t0, t1]
    method: str
    status: str
    solve_time_s: float = 0.0


class TransitionMethod(Protocol):
    """A way to move N vehicles from ``start`` to ``goal`` (both (N, 3), VRB frame, m)."""

    name: str

    def plan(
        self, start: np.ndarray, goal: np.ndarray, t0: float, t1: float, clearance_m: np.ndarray
    ) -> TransitionPlan: ...


class StraightTransition:
    """Straight lines in the VRB frame, all vehicles on one rest-to-rest profile.

    ``r_i(t) = a_i + s(tau) (b_i - a_i)`` with ``s`` the degree-9 polynomial whose derivatives
    1..4 vanish at tau = 0 and 1. No clearance is enforced: the certificate in
    :mod:`vrbopt.checks` reports what it achieves.
    """

    name = "straight"

    def plan(self, start, goal, t0, t1, clearance_m):
        s = smoothstep_coefficients(4)  # (10,)
        coeffs = s[:, None, None] * (goal - start)[None, :, :]
        coeffs[0] += start
        return TransitionPlan(PiecewisePolynomial(np.array([t0, t1]), coeffs[None]), self.name, "solved")


#: Transition methods by the name a spec uses.
METHODS: dict[str, TransitionMethod] = {"straight": StraightTransition()}
