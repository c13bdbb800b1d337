"""The paper's joint vector field (eq. 7-9) as a transition method."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from ..polynomial import PiecewisePolynomial
from ..spline import make_problem, solve
from .base import (
    PROGRESS,
    MethodEntry,
    MethodOptions,
    Outcome,
    OutcomeKind,
    TransitionPlan,
    TransitionRequest,
    progress,
    straight_plan,
)
from .ode import integrate_to_knots

#: A vehicle whose progress along its way falls behind s(tau) by more than this is stalled.
STALL_LAG = 0.45

#: Teams up to this size use dense pair matrices for the field; larger ones a k-d tree.
DENSE_TEAM = 48


@dataclass(frozen=True)
class VectorFieldTransition:
    """The paper's joint vector field (eq. 7-9), with the details it leaves open settled.

    Each vehicle follows ``r_i(tau) = n_i(tau) + (1 - s(tau)) q_i(tau)``, tau = (t - t0) / T, where
    ``n_i = a_i + s(tau) (b_i - a_i)`` is the transformation field's straight path with the
    rest-to-rest progress ``s`` (degree 9; the paper's sine does not zero the acceleration) and
    ``q_i`` collects the repulsion:

        dq_i/dtau = 4 T s(tau) v_Ri,   v_Ri = sum_{j: d_ij <= D} B ((D - d_ij)/(D - s_i - s_j))^2 (e_ij + c e_ij x z)

    with ``d_ij = |r_i - r_j|``, ``e_ij = (r_i - r_j)/d_ij`` and an optional swirl ``c`` that turns
    the push to the right about the VRB z axis (it breaks the symmetry of head-on swaps). This is
    the velocity field ``v_i = s'(b_i - r_i)/((1 - s) T) + 4 s (1 - s) v_Ri``: the transformation
    field steered at the goal plus the repelling field faded in and out by ``4 s (1 - s)``, so the
    repulsion vanishes at both ends, every derivative 1..4 of ``r_i`` does, and ``r_i(1) = b_i``
    exactly whatever the repulsion did. The field is integrated with an adaptive Runge-Kutta
    method (rtol 1e-4), and the flown curve is the C^4 min-snap spline through ``knots`` samples
    of it, with rest to snap at both ends.

    Neighbours come from a k-d tree once the team is larger than ``DENSE_TEAM`` (48) vehicles. A vehicle held back
    by more than 45 % of its way (progress behind s(tau) by ``STALL_LAG``) is reported as a
    stall: the symmetric head-on swap, where the push is along the way, is the typical case.
    """

    influence_m: float | None = None  # D; default 1.25 * max(s_i + s_j)
    repulsion_gain_mps: float = 1.0  # B
    swirl: float = 0.0
    knots: int = 33
    name: str = "vector_field"

    def influence(self, request: TransitionRequest) -> float:
        # max over pairs of s_i + s_j (the diagonal included, as before): twice the largest, exactly
        limit = 2.0 * float(np.max(request.clearance_m)) if request.n_vehicles > 1 else 0.0
        return self.influence_m if self.influence_m is not None else 1.25 * limit

    def repulsion_field(self, request: TransitionRequest):
        """The repelling velocity as a function of local positions and time: (r (N, 3), tau) ->
        (N, 3), m/s.

        With clearance ellipsoids the distance is the ellipsoid's, ``d^2 = |e|^2 - (1 - k^2)
        (u . e)^2`` for the offset e, the world's up direction u in the VRB frame at that time and
        k = (a_i + a_j) / (c_i + c_j), and the push is its gradient: the field keeps vehicles from
        stacking as the certificate measures it. Everything that does not depend on r is
        computed once here: the field is evaluated a few hundred times per transition.
        """
        n = request.n_vehicles
        d_inf = self.influence(request)
        gain = self.repulsion_gain_mps
        swirl = self.swirl
        s = request.clearance_m
        c = s if request.clearance_vertical_m is None else request.clearance_vertical_m

        def pair_terms(i, j):
            """1 / (D - s_i - s_j) and 1 - k^2 of the pairs (i, j) (index arrays or broadcasting
            ones): per pair, so a big team holds no (N, N) matrices."""
            lim = s[i] + s[j]
            return 1.0 / np.maximum(d_inf - lim, 1e-9), 1.0 - (lim / (c[i] + c[j])) ** 2

        # the least 1 - squash over all pairs (the diagonal included, as the (N, N) matrices had
        # it), a block of rows at a time; none differs from 0 when every vehicle's radii agree
        shaped, least, reach = False, np.inf, d_inf
        if np.any(s != c):
            rows = max(1, 4_000_000 // n)
            for a in range(0, n, rows):
                sq = pair_terms(np.arange(a, min(a + rows, n))[:, None], np.arange(n)[None, :])[1]
                shaped = shaped or bool(np.any(sq != 0.0))
                least = min(least, float(np.min(1.0 - sq)))
            if shaped:
                reach = d_inf / np.sqrt(max(least, 1e-12))
        t0, span = request.t0, request.duration_s

        def metric(diff, tau, sq):
            """Distances (...,) and unit pushes (..., 3) of offsets diff (..., 3)."""
            if not shaped:
                d = np.sqrt((diff * diff).sum(axis=-1))
                return d, diff
            u = request.up(np.array([t0 + float(tau) * span]))[0]
            along = diff @ u
            grad = diff - (sq * along)[..., None] * u
            return np.sqrt(np.maximum((diff * diff).sum(axis=-1) - sq * along * along, 0.0)), grad

        if n <= DENSE_TEAM:  # dense pair matrices are cheapest for small teams
            inv_band, squash = pair_terms(np.arange(n)[:, None], np.arange(n)[None, :])
            self_pairs = np.where(np.eye(n, dtype=bool), np.inf, 0.0)

            def dense(r, tau=0.0):
                diff = r[:, None, :] - r[None, :, :]
                d, grad = metric(diff, tau, squash)
                d = d + self_pairs
                x = np.maximum((d_inf - d) * inv_band, 0.0)
                mag = gain * x * x  # |v_R^j|, zero on the diagonal
                v = np.einsum("ij,ija->ia", mag / d, grad)
                if swirl:
                    v += swirl * np.einsum("ij,ija->ia", mag, _side(diff))
                return v

            return dense

        def field(r, tau=0.0):
            out = np.zeros_like(r)
            pairs = cKDTree(r).query_pairs(reach, output_type="ndarray")
            if pairs.size == 0:
                return out
            i, j = pairs[:, 0], pairs[:, 1]
            diff = r[i] - r[j]
            inv_band, squash = pair_terms(i, j)
            d, grad = metric(diff, tau, squash) if shaped else (np.linalg.norm(diff, axis=1), diff)
            x = np.maximum((d_inf - d) * inv_band, 0.0)
            push = grad / d[:, None]
            if swirl:
                push = push + swirl * _side(diff)
            v = (gain * x * x)[:, None] * push
            np.add.at(out, i, v)
            np.add.at(out, j, -v)  # e_ji = -e_ij and its side turns with it: the exact opposite push
            return out

        return field

    def field_samples(self, request: TransitionRequest) -> tuple[np.ndarray, np.ndarray | None, Any]:
        """Integrate the field; returns tau (K,), r (K, N, 3) and the ODE solver's result."""
        a, b = request.start, request.goal
        n = request.n_vehicles
        gain = 4.0 * request.duration_s
        field = self.repulsion_field(request)
        coeffs = PROGRESS[::-1].tolist()
        span = b - a

        def rhs(tau, q_flat):
            s = 0.0
            for c in coeffs:  # Horner on a Python float: the cheapest way to a scalar
                s = s * tau + c
            r = a + s * span + (1.0 - s) * q_flat.reshape(n, 3)
            return (gain * s) * field(r, tau).ravel()

        tau = np.linspace(0.0, 1.0, self.knots)
        sol = integrate_to_knots(rhs, np.zeros(n * 3), tau)
        if not sol.success:
            return tau, None, sol
        q = sol.y.reshape(-1, n, 3)
        s = progress(tau)[:, None, None]
        r = a[None] + s * span[None] + (1.0 - s) * q
        r[-1] = b  # (1 - s) = 0 at the end: exact arrival
        return tau, r, sol

    def plan(self, request: TransitionRequest) -> TransitionPlan:
        t_start = time.perf_counter()
        tau, r, sol = self.field_samples(request)
        if r is None:
            return TransitionPlan(straight_plan(request), self.name,
                                  Outcome(OutcomeKind.FAILED, reason=f"ODE solver: {sol.message}", solver_status=sol.message),
                                  time.perf_counter() - t_start)
        n = request.n_vehicles
        times = request.t0 + tau * request.duration_s
        spline = solve(make_problem(times, r.reshape(tau.size, n * 3), rest_order=4))
        coeffs = spline.trajectory.coefficients.reshape(tau.size - 1, -1, n, 3)
        local = PiecewisePolynomial(times, coeffs)
        info = {"ode_evaluations": int(sol.nfev)}
        stall = _stall(request, tau, r)
        # the field's promise is separation: a plan that breaks it (certified) has failed
        clearance = request.certify(local)
        if stall:
            outcome = Outcome(OutcomeKind.STALLED, reason=stall)
        elif clearance.violations:
            worst = min(clearance.violations, key=lambda v: v.margin)
            outcome = Outcome(OutcomeKind.FAILED, reason=f"the field's paths break the clearance: {worst.message()}")
        else:
            outcome = Outcome(OutcomeKind.OK)
        return TransitionPlan(local, self.name, outcome, time.perf_counter() - t_start, info)


def _side(e: np.ndarray) -> np.ndarray:
    """Unit vectors to the right of directions e (..., 3) about the VRB z axis, e x z (about x,
    e x x, when e is along z); zero where e is zero."""
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    horizontal = np.hypot(ex, ey)
    along_z = horizontal < 1e-6 * (np.abs(ez) + 1e-300)
    side = np.where(along_z[..., None], np.stack([np.zeros_like(ez), ez, -ey], axis=-1),
                    np.stack([ey, -ex, np.zeros_like(ez)], axis=-1))
    norm = np.where(along_z, np.hypot(ez, ey), horizontal)[..., None]
    return np.divide(side, norm, out=np.zeros_like(side), where=norm > 0)


def _stall(request: TransitionRequest, tau: np.ndarray, r: np.ndarray) -> str:
    """Name the vehicle held back the most, if any fell behind its progress by more than STALL_LAG."""
    a, b = request.start, request.goal
    span = b - a
    length2 = np.sum(span**2, axis=1)
    moving = length2 > 1e-12
    if not np.any(moving):
        return ""
    p = np.einsum("kna,na->kn", r - a[None], span) / np.where(moving, length2, 1.0)[None]
    lag = progress(tau)[:, None] - p
    lag[:, ~moving] = 0.0
    k, i = np.unravel_index(np.argmax(lag), lag.shape)
    if lag[k, i] <= STALL_LAG:
        return ""
    name = request.names[i] if request.names else f"vehicle {i}"
    t = request.t0 + tau[k] * request.duration_s
    return f"{name} held back by {lag[k, i]:.2f} of its way at t = {t:.3f} s"


Positive = Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]


class VectorFieldOptions(MethodOptions):
    """``transitions.vector_field``: the field's influence distance D (m; default 1.25 x the
    largest s_i + s_j), the repulsion gain B (m/s), the swirl c, and the knots of the flown spline."""

    influence_m: Positive | None = None
    repulsion_gain_mps: Positive = 1.0
    swirl: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)] = 0.0
    knots: Annotated[int, Field(ge=3, le=1000)] = 33


ENTRY = MethodEntry("vector_field", VectorFieldOptions, lambda options: VectorFieldTransition(**options["vector_field"]),
                    "the paper's joint vector field (eq. 7-9), rest to snap at both ends")
