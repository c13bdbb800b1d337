"""What every transition method takes and returns, and the typed outcome of a method.

A method takes a :class:`TransitionRequest` (start and goal local positions, the time window, the
clearance radii, the VRB and the vehicle model) and returns a :class:`TransitionPlan`: the local
positions ``r_i(t)`` as a piecewise polynomial with value shape (N, 3) that starts and ends exactly
at the slots with derivatives 1..4 zero at both ends (docs/mathematics.md, "Switches"), so the vehicles'
trajectories stay C^4 through both switches, and an :class:`Outcome` that says how it went.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict

from ..certificate import WindowCertificate
from ..clearance import certify_clearance
from ..polynomial import PiecewisePolynomial, smoothstep_coefficients
from ..vehicle import VehicleModel
from ..vrb import VrbTrajectory, euler_zyx_jet

#: Ascending coefficients of the rest-to-rest progress s(tau): derivatives 1..4 vanish at 0 and 1.
PROGRESS = smoothstep_coefficients(4)


def progress(tau: np.ndarray, k: int = 0) -> np.ndarray:
    """k-th derivative (in tau) of the progress polynomial s at tau in [0, 1]."""
    c = np.polynomial.polynomial.polyder(PROGRESS, k) if k else PROGRESS
    return np.polynomial.polynomial.polyval(tau, c)


class OutcomeKind(enum.Enum):
    """How a transition method ended."""

    OK = "ok"  # the method did what it promises (straight lines, a converged field, an optimum)
    FALLBACK = "fallback"  # the method failed, another method's plan passed its checks and is used
    STALLED = "stalled"  # the vector field arrived, but a vehicle was held back on its way
    FAILED = "failed"  # no plan of this method (nor a fallback) passes its checks


@dataclass(frozen=True)
class Outcome:
    """A method's outcome: its kind, a short label, why (when not OK) and the solver's own words.

    ``label`` is what an OK outcome is called (``solved``, ``optimal``); ``reason`` says why a
    plan fell back, stalled or failed; ``solver_status`` is the solver's own status (IPOPT's
    return status, the ODE integrator's message); ``iterations`` the solver's iteration count.
    """

    kind: OutcomeKind
    label: str = "solved"
    reason: str = ""
    solver_status: str = ""
    iterations: int | None = None

    @property
    def ok(self) -> bool:
        return self.kind is OutcomeKind.OK

    @property
    def name(self) -> str:
        """One word for tables and summaries: the label when OK, the kind otherwise."""
        return self.label if self.ok else self.kind.value

    def __str__(self) -> str:
        solver = ", ".join(x for x in (self.solver_status,
                                       "" if self.iterations is None else f"{self.iterations} iterations") if x)
        if self.ok:
            return f"{self.label} ({solver})" if solver else self.label
        return f"{self.kind.value}: {self.reason}"


@dataclass(frozen=True, eq=False)
class TransitionRequest:
    """Move N vehicles from ``start`` to ``goal`` ((N, 3) each, VRB frame, m) over [t0, t1] s.

    ``check_rate_hz`` is the show's check rate: a method that re-checks its own plan does so on
    that grid.
    """

    start: np.ndarray
    goal: np.ndarray
    t0: float
    t1: float
    clearance_m: np.ndarray  # (N,) radii s_i
    names: tuple[str, ...] = ()
    vrb: VrbTrajectory | None = None
    vehicle: VehicleModel | None = None
    check_rate_hz: float = 500.0
    clearance_vertical_m: np.ndarray | None = None  # (N,) vertical radii (None: spheres of clearance_m)
    ground_z_m: float | None = None  # the show's floor (a re-check's certificate includes it)

    @property
    def duration_s(self) -> float:
        return self.t1 - self.t0

    @property
    def n_vehicles(self) -> int:
        return self.start.shape[0]

    def pair_limits(self) -> np.ndarray:
        """(N, N) s_i + s_j, m."""
        return self.clearance_m[:, None] + self.clearance_m[None, :]

    def vertical_limits(self) -> np.ndarray:
        """(N, N) c_i + c_j, m: the pairs' vertical clearance (their horizontal one for spheres)."""
        c = self.clearance_m if self.clearance_vertical_m is None else self.clearance_vertical_m
        return c[:, None] + c[None, :]

    def up(self, t: np.ndarray) -> np.ndarray:
        """(T, 3) the world's up direction in the VRB frame at the times t (the third row of R_v;
        straight up without a VRB, whose frame is then the world's)."""
        if self.vrb is None:
            return np.tile([0.0, 0.0, 1.0], (t.size, 1))
        coords = self.vrb.coordinates
        return euler_zyx_jet(coords(np.clip(t, coords.start, coords.end))[None, :, 3:6])[0, :, 2, :]

    def certify(self, local: PiecewisePolynomial):
        """The certified clearance of local paths for this request (spheres or ellipsoids, in the
        world frame the VRB carries them to)."""
        return certify_clearance(local, self.clearance_m, self.vehicle_names(), self.clearance_vertical_m, self.vrb)

    def vehicle_names(self) -> list[str]:
        """The vehicles' names, or their indices when the request names none."""
        return list(self.names) or [str(i) for i in range(self.n_vehicles)]


@dataclass(frozen=True, eq=False)
class TransitionPlan:
    """Local positions over a transition and how they were found."""

    local: PiecewisePolynomial  # value shape (N, 3), m, over [t0, t1]
    method: str
    outcome: Outcome
    solve_time_s: float = 0.0
    info: dict = field(default_factory=dict)
    # the limits certified over the window by the method's re-check (the show's certificate takes
    # them); set by the pipeline, not by a method
    limit_window: WindowCertificate | None = None


class TransitionMethod(Protocol):
    @property
    def name(self) -> str: ...

    def plan(self, request: TransitionRequest) -> TransitionPlan: ...


def straight_plan(request: TransitionRequest) -> PiecewisePolynomial:
    """``r_i(t) = a_i + s(tau) (b_i - a_i)``: one degree-9 piece, rest to snap at both ends."""
    a, b = request.start, request.goal
    coeffs = PROGRESS[:, None, None] * (b - a)[None, :, :]
    coeffs[0] += a
    return PiecewisePolynomial(np.array([request.t0, request.t1]), coeffs[None])


# ------------------------------------------------------------------ registration (see registry.py)
class MethodOptions(BaseModel):
    """Base of a method's options model: strict, unknown keys refused, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


@dataclass(frozen=True)
class MethodEntry:
    """A registered transition method."""

    name: str
    options: type[MethodOptions]
    build: Callable[[dict[str, dict[str, Any]]], TransitionMethod]  # every method's options -> method
    summary: str
