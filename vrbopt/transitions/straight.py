"""Straight lines in the VRB frame, all vehicles on one rest-to-rest profile."""

from __future__ import annotations

import time

from .base import MethodEntry, MethodOptions, Outcome, OutcomeKind, TransitionPlan, TransitionRequest, straight_plan


class StraightTransition:
    """Straight lines on the degree-9 rest-to-rest progress. No clearance is enforced: the
    certificate in :mod:`vrbopt.checks` reports what it achieves."""

    name = "straight"

    def plan(self, request: TransitionRequest) -> TransitionPlan:
        t0 = time.perf_counter()
        local = straight_plan(request)
        return TransitionPlan(local, self.name, Outcome(OutcomeKind.OK), time.perf_counter() - t0)


class StraightOptions(MethodOptions):
    """``straight`` takes no options."""


ENTRY = MethodEntry("straight", StraightOptions, lambda options: StraightTransition(),
                    "straight lines in the VRB frame on a rest-to-rest profile; no clearance enforced")
