"""Template of a transition method: copy this file, rename, fill in ``plan``, register it.

A method turns a :class:`~.base.TransitionRequest` (start and goal slots in the VRB frame, the
time window, the clearance radii, the VRB and the vehicle) into a :class:`~.base.TransitionPlan`:
the local paths ``r_i(t)`` as a :class:`~vrbopt.polynomial.PiecewisePolynomial` of value shape
(N, 3) that

- starts at ``request.start`` at ``request.t0`` and ends exactly at ``request.goal`` at
  ``request.t1``, with derivatives 1..4 zero at both ends (so every vehicle stays C^4 through the
  switches: the pipeline checks it and fails the show otherwise), and
- comes with an :class:`~.base.Outcome`: ``OK`` when the method did what it promises, ``FAILED``
  or ``STALLED`` with a reason (they fail the show, named on the first line of the summary).

The plan is re-certified downstream whatever the method claims (clearance between samples,
actuator limits between samples), so a method may be approximate, but never silently wrong about
its outcome.

To add it: give it a module here and one ``register`` line in ``registry.py`` (or call
``registry.register(ENTRY)`` from your own code). Its options model becomes the spec's
``transitions.NAME`` block, and its name is accepted by ``sequence[k].method``,
``transitions.default_method`` and ``vrbopt compare --methods``, with no edit elsewhere.
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np
from pydantic import Field

from ..polynomial import PiecewisePolynomial
from .base import MethodEntry, MethodOptions, Outcome, OutcomeKind, TransitionPlan, TransitionRequest, straight_plan


class TemplateOptions(MethodOptions):
    """``transitions.template``: the options of the method, with their defaults and ranges (the
    spec validates them; the spec reference in docs/ is generated from this model)."""

    lift_m: Annotated[float, Field(ge=0.0, le=10.0, allow_inf_nan=False)] = 0.0


class TemplateTransition:
    """Straight lines, lifted by ``lift_m`` at mid-way along the VRB z axis (a bump that is zero
    with derivatives 1..4 at both ends: ``s^5 (1 - s)^5`` scaled to peak at ``lift_m``)."""

    name = "template"

    def __init__(self, lift_m: float = 0.0):
        self.lift_m = lift_m

    def plan(self, request: TransitionRequest) -> TransitionPlan:
        t0 = time.perf_counter()
        local = straight_plan(request)  # degree 9, rest to snap at both ends
        if self.lift_m:
            # tau^5 (1 - tau)^5 peaks at 1/1024 at tau = 1/2; its derivatives 1..4 vanish at 0 and 1
            bump = [0.0] * 5 + [1.0, -5.0, 10.0, -10.0, 5.0, -1.0]
            coeffs = local.with_degree(10).coefficients.copy()
            coeffs[0, :, :, 2] += 1024.0 * self.lift_m * np.array(bump)[:, None]
            local = PiecewisePolynomial(local.breaks, coeffs)
        return TransitionPlan(local, self.name, Outcome(OutcomeKind.OK), time.perf_counter() - t0)


ENTRY = MethodEntry("template", TemplateOptions, lambda options: TemplateTransition(**options["template"]),
                    "template: straight lines lifted mid-way (an example of a method)")
