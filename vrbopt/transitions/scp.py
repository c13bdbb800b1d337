"""Sequential convex programming transitions: one sparse QP per iteration, solved by Clarabel.

The paths have the optimised method's form (its basis, so the same boundary conditions hold by
construction): ``r_i(tau) = a_i + s(tau)(b_i - a_i) + phi(tau) sum_m C_im beta_m(tau)``, with
``phi = tau^5 (1 - tau)^5`` and ``beta_m`` the Bernstein basis of degree ``basis_degree``. Every
candidate starts and ends at its slots with derivatives 1..4 zero.

Each iteration (Augugliaro, Schoellig and D'Andrea, IROS 2012; only pairs that can come near, as
in Chen, Cutler and How, ICRA 2015):

- **Separation, convexified.** For a pair (i, j) at a sample tau_k, with the current relative
  position e_bar, the certificate's metric ``|e|_M^2 = |e|^2 - (1 - k^2)(u . e)^2`` (u the world's
  up in the VRB frame at the sample, k = (a_i + a_j)/(c_i + c_j); M = I for spheres) gives by
  Cauchy-Schwarz ``|e|_M >= (M e_bar) . e / |e_bar|_M``: the half-space
  ``(M e_bar / |e_bar|_M) . e >= (1 + pad)(a_i + a_j)`` lies inside the feasible set, so any point
  that meets it keeps the clearance at that sample. A row the iterate breaks gets a slack,
  penalised linearly (an exact penalty, raised tenfold whenever the iterations settle with a
  slack left), so every QP is feasible from any start, e.g. straight lines through one another;
  a pair on top of another is pushed sideways to its relative motion.
- **Only pairs that come near.** Rows for the pair-samples within half the largest clearance sum
  of their padded clearance at the iterate (a k-d tree per sample); a pair the step brings inside
  its clearance gets its rows and the QP is solved again. Vehicles that share no row are solved
  apart (connected components), a vehicle with no row in closed form.
- **Trust region** on the coefficients, doubled after a step that lowers the true (nonlinear)
  merit, halved after one that does not.
- **Limits**: the thrust acceleration is affine in C (Theorem 2, with the drag), so the upper
  thrust bound and the tilt are second-order cones and the lower thrust bound a linearised
  half-space; they enter for the vehicle-samples within ``LIMIT_NEAR`` of a bound.

Converged when the rows hold at the new iterate (to ``FEASIBLE``) and the merit changes by less
than ``tolerance``. Then the result is certified between samples (branch and bound) and on the
check grid; a dip between samples adds samples where it is and the iterations go on. Every
Clarabel status is read: a QP that is not solved ends the method, named, as does the iteration
cap; a failure then says the shortest duration at which the method succeeds, when it finds one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Annotated

import clarabel
import numpy as np
import scipy.sparse as sp
from pydantic import Field
from scipy.spatial import cKDTree

from ..flatness import GRAVITY_MPS2
from .base import (
    PROGRESS,
    MethodEntry,
    MethodOptions,
    Outcome,
    OutcomeKind,
    TransitionPlan,
    TransitionRequest,
)
from .paths import PIECES, _basis_polys, _progress_on, faded_pad, groups, local_paths, recheck

P = np.polynomial.polynomial

#: phi's largest value (tau = 1/2): a coefficient step of rho moves a path by at most rho / 1024.
PHI_MAX = 1.0 / 1024.0
#: The trust region's first radius, in times the largest clearance sum (as a path displacement).
TRUST_START = 2.0
#: Penalty on a separation row's slack (relative to the clearance), per unit of the objective
#: (squared snap over the straight lines').
PENALTY = 1e3
#: The largest penalty tried (raised tenfold whenever the iterations settle with a slack left).
MAX_PENALTY = 1e9
#: Vehicle-samples whose thrust or tilt is within this share of a bound get the limit rows.
LIMIT_NEAR = 0.2
#: The rows' summed relative shortfall that counts as feasible: Clarabel meets a row to about
#: 1e-9 of its bound, far inside the clearance pad (the certificate judges the clearance itself).
FEASIBLE = 1e-6
#: Pair-samples within the clearance plus this many times the largest clearance sum get rows.
NEAR = 0.5
#: Times a QP is solved again with the rows of pairs its step brought near.
ADD_ROUNDS = 4
#: The largest team whose failed transition is retried at other durations (each retry a solve).
ESTIMATE_MAX_VEHICLES = 100
#: Rounds of "converge, certify, add samples".
MAX_ROUNDS = 4


class QpError(RuntimeError):
    """Clarabel did not solve a QP (its status is the message)."""


@dataclass(frozen=True)
class _Basis:
    """The basis on the samples: phi beta_m and the progress, with tau-derivatives 0..2, the snap
    Gram matrix and its coupling to the straight part."""

    p: int
    tau: np.ndarray  # (K,)
    phi_b: tuple  # 3 x (K, p+1)
    s: tuple  # 3 x (K,)
    gram: np.ndarray  # (p+1, p+1) integral of (phi beta_m)'''' (phi beta_q)'''' over [0, 1]
    lin: np.ndarray  # (p+1,) integral of s'''' (phi beta_m)''''
    straight: float  # integral of s''''^2
    free: np.ndarray  # (p+1,) G^-1 lin: a vehicle-axis's unconstrained minimiser is -delta free

    @staticmethod
    def make(p: int, tau: np.ndarray) -> _Basis:
        """The basis at the interior samples ``tau`` (sorted, in (0, 1))."""
        basis = _basis_polys(p)
        phi_b = tuple(np.stack([P.polyval(tau, P.polyder(basis[m], d) if d else basis[m]) for m in range(p + 1)], axis=1)
                      for d in range(3))
        s = tuple(P.polyval(tau, P.polyder(PROGRESS, d) if d else PROGRESS) for d in range(3))
        gram, lin, straight = _snap_gram(p)
        return _Basis(p, tau, phi_b, s, gram, lin, straight, np.linalg.solve(gram, lin))


def _refined(tau: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    """The samples with three more in every sample interval that meets one of the spans (the
    episodes of a dip the certificate found between samples, in tau)."""
    edges = np.concatenate([[0.0], tau, [1.0]])
    extra = []
    for lo, hi in spans:
        for a, b in zip(edges[:-1], edges[1:]):
            if b >= lo and a <= hi:
                extra += [a + 0.25 * (b - a), a + 0.5 * (b - a), a + 0.75 * (b - a)]
    return np.unique(np.concatenate([tau, extra]))


@lru_cache(maxsize=16)
def _snap_gram(p: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The snap Gram matrix of phi beta_m, its coupling to s and s^2, integrated over
    [0, 1] by Gauss-Legendre on ``PIECES`` sub-intervals, each from its own well-conditioned
    local coefficients (products of the degree-(p+6) snaps expanded on [0, 1] lose the
    matrix's positive definiteness to cancellation from p = 8 on)."""
    nodes, weights = np.polynomial.legendre.leggauss(p + 8)
    u, w = 0.5 * (nodes + 1.0), 0.5 * weights
    gram, lin, straight = np.zeros((p + 1, p + 1)), np.zeros(p + 1), 0.0
    for k in range(PIECES):
        lo, width = k / PIECES, 1.0 / PIECES
        local = _basis_polys(p, lo, width)
        snaps = np.stack([P.polyval(u, P.polyder(local[m], 4)) for m in range(p + 1)]) / width**4  # (p+1, Q)
        s4 = P.polyval(u, P.polyder(_progress_on(lo, width), 4)) / width**4
        gram += width * (snaps * w) @ snaps.T
        lin += width * (snaps * w) @ s4
        straight += width * float(np.sum(w * s4 * s4))
    gram = 0.5 * (gram + gram.T)
    gram.setflags(write=False)
    lin.setflags(write=False)
    return gram, lin, straight


@dataclass(frozen=True)
class ScpTransition:
    """See the module docstring. Options are the spec's ``transitions.scp`` keys."""

    basis_degree: int = 8
    samples: int = 16
    max_iterations: int = 40
    clearance_pad: float = 0.01
    limits: bool = True
    tolerance: float = 1e-3  # the merit's relative change that counts as converged
    estimate_duration: bool = True  # a failure says the shortest duration that succeeds
    seed_only: bool = False  # return the paths converged at the samples, uncertified (a seed for another method)
    name: str = "scp"

    @staticmethod
    def _paths(request: TransitionRequest, basis: _Basis, coeffs: np.ndarray, d: int = 0) -> np.ndarray:
        """(K, N, 3) the d-th tau-derivative of the paths at the samples."""
        out = np.einsum("km,nam->kna", basis.phi_b[d], coeffs)
        out += basis.s[d][:, None, None] * (request.goal - request.start)[None]
        if d == 0:
            out += request.start[None]
        return out

    def _objective(self, request: TransitionRequest, basis: _Basis, coeffs: np.ndarray) -> float:
        """Integrated squared snap (in tau) over the straight lines' (1.0 = straight lines)."""
        delta = request.goal - request.start  # (N, 3)
        quad = np.einsum("nam,mq,naq->", coeffs, basis.gram, coeffs)
        cross = 2.0 * np.einsum("na,m,nam->", delta, basis.lin, coeffs)
        straight = basis.straight * float(np.sum(delta**2))
        return float((straight + quad + cross) / max(straight, 1e-12))

    # ------------------------------------------------------------------ rows
    def _pair_rows(self, request: TransitionRequest, basis: _Basis, paths: np.ndarray, reach_m: float,
                   metric: tuple[np.ndarray, np.ndarray]):
        """The rows (:meth:`_rows_at`) of the pair-samples whose separation in the metric is within
        ``reach_m`` of the padded clearance at the iterate (a k-d tree per sample)."""
        lim = request.pair_limits()
        big = np.maximum(lim, request.vertical_limits())  # |e|_M <= |e|: spheres of the larger radius
        ks, iis, jjs = [], [], []
        far = reach_m + float(np.max(big)) * (1.0 + self.clearance_pad)
        for k in range(basis.tau.size):
            near = cKDTree(paths[k]).query_pairs(far, output_type="ndarray")
            if near.size:
                i, j = np.minimum(near[:, 0], near[:, 1]), np.maximum(near[:, 0], near[:, 1])
                at = np.full(i.size, k)
                d = self._separation(paths, at, i, j, metric)
                keep = d < lim[i, j] * (1.0 + self.clearance_pad) + reach_m
                ks.append(at[keep])
                iis.append(i[keep])
                jjs.append(j[keep])
        if not ks:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool)
        return self._rows_at(request, basis, paths, metric, np.concatenate(ks), np.concatenate(iis), np.concatenate(jjs))

    def _rows_at(self, request, basis, paths, metric, k, i, j):
        """The rows of the pair-samples (k, i, j), linearised at ``paths``: unit normals in the
        metric (R, 3), bounds (1 + pad)(a_i + a_j) and which the paths break (they get a slack)."""
        ups, squash = metric
        lim = request.pair_limits()
        e = paths[k, i] - paths[k, j]  # (R, 3)
        u = ups[k]
        sq = squash[i, j]
        me = e - (sq * np.sum(u * e, axis=1))[:, None] * u  # M e
        norm_m = np.sqrt(np.maximum(np.sum(me * e, axis=1), 0.0))
        small = norm_m < 1e-9 * lim[i, j]
        if np.any(small):  # on top of each other: push sideways to the relative motion, one way
            rel = (request.goal[i] - request.start[i]) - (request.goal[j] - request.start[j])
            side = np.cross(rel, np.array([0.0, 0.0, 1.0]))
            flat = np.linalg.norm(side, axis=1) < 1e-9
            side[flat] = np.cross(rel[flat], np.array([1.0, 0.0, 0.0]))
            side[np.linalg.norm(side, axis=1) < 1e-9] = [1.0, 0.0, 0.0]
            me[small] = side[small]
            me[small] -= (sq[small] * np.sum(u[small] * me[small], axis=1))[:, None] * u[small]
            norm_m[small] = np.sqrt(np.sum(me[small] * side[small], axis=1))
        normal = me / norm_m[:, None]
        bound = lim[i, j] * (1.0 + faded_pad(request, i, j, self.clearance_pad, basis.tau[k]))
        return k, i, j, normal, bound, norm_m < bound * (1.0 - 1e-12)

    def _metric(self, request: TransitionRequest, basis: _Basis) -> tuple[np.ndarray, np.ndarray]:
        squash = 1.0 - (request.pair_limits() / request.vertical_limits()) ** 2
        ups = request.up(request.t0 + basis.tau * request.duration_s) if np.any(squash) else np.tile([0.0, 0.0, 1.0], (basis.tau.size, 1))
        return ups, squash

    @staticmethod
    def _separation(paths, k, i, j, metric):
        """(R,) |e|_M at the rows."""
        ups, squash = metric
        e = paths[k, i] - paths[k, j]
        along = np.sum(ups[k] * e, axis=1)
        return np.sqrt(np.maximum(np.sum(e * e, axis=1) - squash[i, j] * along**2, 0.0))

    # ------------------------------------------------------------------ limits
    def _thrust_model(self, request: TransitionRequest, basis: _Basis) -> tuple[np.ndarray, np.ndarray]:
        """The thrust acceleration at the samples as an affine map of each vehicle's coefficients
        (Theorem 2 with the drag): a_i(tau_k) = a0[k, i] + sum J[k, row, ax, m] C_i[ax, m], with a0
        (K, N, 3) the straight part's and J (K, 3, 3, p+1). Made once per set of samples."""
        assert request.vrb is not None and request.vehicle is not None  # limits need both
        st = request.vrb.state(request.t0 + basis.tau * request.duration_s)
        big_t = request.duration_s
        drag = request.vehicle.drag_nspm / request.vehicle.mass_kg
        r0, r1, r2 = st.rotation[:3]  # (K, 3, 3) R, R', R''
        # d/dt = (1/T) d/dtau: r' = r_tau / T, r'' = r_tautau / T^2
        maps = (r2 + drag * r1, (2.0 * r1 + drag * r0) / big_t, r0 / big_t**2)  # on r, r_tau, r_tautau
        jac = sum(np.einsum("kra,km->kram", mp, basis.phi_b[d]) for d, mp in enumerate(maps))
        straight = [self._paths(request, basis, np.zeros((request.n_vehicles, 3, basis.p + 1)), d) for d in range(3)]
        acc_v = st.position[2] + np.array([0.0, 0.0, GRAVITY_MPS2]) + drag * st.position[1]  # (K, 3)
        a0 = acc_v[:, None, :] + sum(np.einsum("kra,kna->knr", mp, straight[d]) for d, mp in enumerate(maps))
        return a0, jac

    # ------------------------------------------------------------------ one QP
    def _qp(self, request, basis, members, coeffs, rows, rho, weight, limit_rows):
        """Solve the convexified problem for the vehicles ``members`` (indices into the request)
        within the trust region rho around the iterate ``coeffs`` (N, 3, p+1). Returns the new
        coefficients of the members (M, 3, p+1) and Clarabel's iterations; raises QpError when
        Clarabel does not solve it."""
        p1 = basis.p + 1
        m = members.size
        nv = m * 3 * p1
        where = -np.ones(request.n_vehicles, int)
        where[members] = np.arange(m)
        k, i, j, normal, bound, soft = rows
        nr, ns = k.size, int(np.sum(soft))
        delta = (request.goal - request.start)[members]
        scale = basis.straight * float(np.sum((request.goal - request.start) ** 2))
        scale = max(scale, 1e-12)
        # objective (1/scale)(c' G c + 2 delta lin' c) per vehicle-axis, plus weight * sum(slack)
        # the QP's variables are y = C PHI_MAX (metres at mid-window: well scaled for Clarabel)
        hess = sp.kron(sp.identity(m * 3), sp.csc_matrix(2.0 * basis.gram / (scale * PHI_MAX**2)))
        hess = sp.block_diag([hess, sp.csc_matrix((ns, ns))], format="csc")
        q = np.concatenate([(2.0 * delta[:, :, None] * basis.lin[None, None, :] / (scale * PHI_MAX)).ravel(),
                            np.full(ns, weight)])
        a_blocks, b_blocks, cones = [], [], []
        if nr:
            # normal . (r_i - r_j) + bound slack >= bound, written as s = b - A x >= 0; a slack only
            # on the rows the iterate breaks (the others hold at the iterate: the QP is feasible)
            phi = basis.phi_b[0][k]  # (R, p+1)
            straight_e = ((request.start[i] - request.start[j])
                          + basis.s[0][k][:, None] * ((request.goal[i] - request.start[i]) - (request.goal[j] - request.start[j])))
            rhs = np.sum(normal * straight_e, axis=1) - bound
            rows_idx = np.repeat(np.arange(nr), 2 * 3 * p1)
            vals, cols = [], []
            for who, sign in ((i, 1.0), (j, -1.0)):
                col = (where[who][:, None, None] * 3 + np.arange(3)[None, :, None]) * p1 + np.arange(p1)[None, None, :]
                val = sign * normal[:, :, None] * phi[:, None, :] / PHI_MAX
                cols.append(col.reshape(nr, -1))
                vals.append(val.reshape(nr, -1))
            cols_a = np.concatenate(cols, axis=1).ravel()
            vals_a = -np.concatenate(vals, axis=1).ravel()
            sep = sp.csc_matrix((vals_a, (rows_idx, cols_a)), shape=(nr, nv))
            slack = sp.csc_matrix((-bound[soft], (np.nonzero(soft)[0], np.arange(ns))), shape=(nr, ns))
            a_blocks.append(sp.hstack([sep, slack]))
            b_blocks.append(rhs)
            cones.append(clarabel.NonnegativeConeT(nr))
        if ns:  # slack >= 0
            a_blocks.append(sp.hstack([sp.csc_matrix((ns, nv)), -sp.identity(ns)]))
            b_blocks.append(np.zeros(ns))
            cones.append(clarabel.NonnegativeConeT(ns))
        # trust region |c - c_prev| <= rho
        c_prev = coeffs[members].ravel() * PHI_MAX
        eye = sp.hstack([sp.identity(nv), sp.csc_matrix((nv, ns))])
        a_blocks += [eye, -eye]
        b_blocks += [c_prev + rho * PHI_MAX, rho * PHI_MAX - c_prev]
        cones.append(clarabel.NonnegativeConeT(2 * nv))
        for row in limit_rows:  # (A (rows, nv) on the members' coefficients, b, cone)
            mat, rhs, cone = row
            a_blocks.append(sp.hstack([mat / PHI_MAX, sp.csc_matrix((mat.shape[0], ns))]))
            b_blocks.append(rhs)
            cones.append(cone)
        a_mat = sp.vstack(a_blocks, format="csc")
        b_vec = np.concatenate(b_blocks)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.max_iter = 200
        solver = clarabel.DefaultSolver(sp.triu(hess, format="csc"), q, a_mat, b_vec, cones, settings)
        sol = solver.solve()
        status = str(sol.status)
        if status not in ("Solved", "AlmostSolved"):
            raise QpError(f"Clarabel {status}")
        x = np.asarray(sol.x)
        return x[:nv].reshape(m, 3, p1) / PHI_MAX, int(sol.iterations)

    def _limit_rows(self, request, basis, members, acc, thrust):
        """Second-order cone rows of the thrust and tilt for the members' vehicle-samples near a
        bound: |a| <= f_max/m, a_z >= cos(tilt) |a|, and a_hat . a >= f_min/m. ``acc`` (K, N, 3):
        the iterate's thrust accelerations; ``thrust``: :meth:`_thrust_model`."""
        veh = request.vehicle
        a0, jac = thrust
        lo, hi = veh.thrust_min_n / veh.mass_kg, veh.thrust_max_n / veh.mass_kg
        cos_t = float(np.cos(veh.max_tilt_rad))
        width = 3 * (basis.p + 1)
        nv = members.size * width
        out = []
        norm = np.linalg.norm(acc[:, members], axis=-1)  # (K, M)
        tilt_room = acc[:, members, 2] - cos_t * norm
        near = (norm > (1.0 - LIMIT_NEAR) * hi) | (norm < (1.0 + LIMIT_NEAR) * lo) | (tilt_room < LIMIT_NEAR * norm)
        for k, loc in zip(*np.nonzero(near)):
            n = int(members[loc])
            # a = a0 + J c on this vehicle's columns only; s = b - A x with s = (t; a)
            block = jac[k].reshape(3, width)
            const = a0[k, n]

            def rows(dense: np.ndarray, first: int = loc * width) -> sp.csc_matrix:
                """``dense`` (R, width) on this vehicle's columns of an (R, nv) matrix."""
                r, c = np.indices(dense.shape)
                return sp.csc_matrix((dense.ravel(), (r.ravel(), first + c.ravel())), shape=(dense.shape[0], nv))

            out.append((rows(np.vstack([np.zeros((1, width)), -block])), np.concatenate([[hi], const]),
                        clarabel.SecondOrderConeT(4)))  # |a| <= hi
            out.append((rows(np.vstack([-block[2:3] / cos_t, -block])), np.concatenate([[const[2] / cos_t], const]),
                        clarabel.SecondOrderConeT(4)))  # |a| <= a_z / cos(tilt)
            a_hat = acc[k, n] / max(np.linalg.norm(acc[k, n]), 1e-12)
            out.append((rows(-(a_hat @ block)[None, :]), np.array([a_hat @ const - lo]),
                        clarabel.NonnegativeConeT(1)))  # a_hat . a >= lo
        return out

    # ------------------------------------------------------------------ merit
    def _merit(self, request, basis, coeffs, rows_idx, metric, weight):
        paths = self._paths(request, basis, coeffs)
        k, i, j, _, bound = rows_idx[:5]
        viol = 0.0
        if k.size:
            sep = self._separation(paths, k, i, j, metric)
            viol = float(np.sum(np.maximum(0.0, 1.0 - sep / bound)))
        return self._objective(request, basis, coeffs) + weight * viol, viol

    # ------------------------------------------------------------------ the method
    def plan(self, request: TransitionRequest) -> TransitionPlan:
        t_start = time.perf_counter()
        p1 = self.basis_degree + 1
        # straight lines first (pairs on top of each other are pushed apart by the first QP)
        coeffs = np.zeros((request.n_vehicles, 3, p1))
        tau = np.arange(1, self.samples) / self.samples
        with_limits = bool(self.limits and request.vrb is not None and request.vehicle is not None)
        history: list[dict] = []
        iterations = 0
        reason = ""
        result = None
        rho = TRUST_START * float(np.max(request.pair_limits())) / PHI_MAX
        for _round in range(MAX_ROUNDS):
            basis = _Basis.make(self.basis_degree, tau)
            try:
                coeffs, its, converged, rho = self._iterate(request, basis, coeffs, with_limits, history, rho)
            except QpError as exc:
                reason = str(exc)
                break
            iterations += its
            if not converged:
                reason = f"iteration limit ({self.max_iterations} iterations) reached before the separation converged"
                break
            result = local_paths(request, coeffs, self.basis_degree)
            if self.seed_only:
                return TransitionPlan(result, self.name, Outcome(OutcomeKind.OK, "converged at the samples (a seed)",
                                                                 solver_status="Clarabel", iterations=iterations),
                                      time.perf_counter() - t_start, {"iterations": history, "samples": tau.size})
            report = request.certify(result)
            if not report.violations:
                break
            result = None
            reason = f"a dip between {tau.size} samples: {report.violations[0].message()}"
            tau = _refined(tau, [((v.start_s - request.t0) / request.duration_s, (v.end_s - request.t0) / request.duration_s)
                                 for v in report.violations])
        info = {"iterations": history, "samples": tau.size}
        elapsed = time.perf_counter() - t_start
        if result is not None:
            problems = recheck(request, result, report)  # the clearance just certified
            if not problems:
                return TransitionPlan(result, self.name, Outcome(OutcomeKind.OK, "converged", solver_status="Clarabel",
                                                                 iterations=iterations), elapsed, info)
            reason = f"its result fails a check: {problems[0]}"
        local = result if result is not None else local_paths(request, coeffs, self.basis_degree)
        if self.estimate_duration and request.n_vehicles <= ESTIMATE_MAX_VEHICLES:
            shortest = self.shortest_duration(request)
            info["shortest_duration_s"] = shortest
            if shortest is not None:
                reason += (f"; it succeeds in {shortest:.3g} s instead of {request.duration_s:.3g} s (the same "
                           "start, the VRB as it flies on)")
            elapsed = time.perf_counter() - t_start
        return TransitionPlan(local, self.name, Outcome(OutcomeKind.FAILED, reason=reason, solver_status="Clarabel",
                                                        iterations=iterations), elapsed, info)

    def shortest_duration(self, request: TransitionRequest) -> float | None:
        """The shortest duration (s, to within 1/16 of the bracket) at which this method succeeds
        for the same slots and start time: doubled until it does (up to 8 times the request's,
        within the VRB's time), then bisected. None when no such duration was found."""
        quiet = replace(self, estimate_duration=False)

        def works(duration: float) -> bool:
            return quiet.plan(replace(request, t1=request.t0 + duration)).outcome.ok

        end = request.vrb.coordinates.end if request.vrb is not None else np.inf
        lo, hi = request.duration_s, None
        for _ in range(3):
            trial = 2.0 * lo
            if request.t0 + trial > end:
                break
            if works(trial):
                hi = trial
                break
            lo = trial
        if hi is None:
            return None
        for _ in range(4):
            mid = 0.5 * (lo + hi)
            if works(mid):
                hi = mid
            else:
                lo = mid
        return hi

    def _iterate(self, request, basis, coeffs, with_limits, history, rho):
        """SCP iterations from ``coeffs`` with the trust region ``rho``: returns the coefficients,
        the iterations, whether they converged (true separation at the samples, zero slack, merit
        settled) and the trust region reached."""
        metric = self._metric(request, basis)
        lim_max = float(np.max(request.pair_limits()))
        weight = PENALTY
        thrust = self._thrust_model(request, basis) if with_limits else None
        n = request.n_vehicles
        for it in range(1, self.max_iterations + 1):
            paths = self._paths(request, basis, coeffs)
            rows = self._pair_rows(request, basis, paths, NEAR * lim_max, metric)
            merit0, viol0 = self._merit(request, basis, coeffs, rows, metric, weight)
            acc = thrust[0] + np.einsum("kram,nam->knr", thrust[1], coeffs) if thrust is not None else None
            qp_its, clipped = 0, False
            for _ in range(ADD_ROUNDS):  # pairs the step brings near get rows too, and the QP again
                k, i, j, normal, bound, soft = rows
                parts = groups(n, set(zip(i.tolist(), j.tolist())))
                new = coeffs.copy()
                for members in parts:
                    inside = np.isin(i, members)
                    sub_rows = tuple(x[inside] for x in rows)
                    limit_rows = self._limit_rows(request, basis, members, acc, thrust) if thrust is not None else []
                    if not inside.any() and not limit_rows:
                        # no row: the model is the exact objective, and its minimiser is taken
                        # within the trust region like any step (a rejected step shrinks it: a
                        # vehicle jumping there would otherwise bring the same new pairs every time)
                        best = -(request.goal - request.start)[members][:, :, None] * basis.free[None, None, :]
                        # (scaled along the segment, on which the snap only falls)
                        gap = best - coeffs[members]
                        reach = np.abs(gap).max(axis=(1, 2), initial=0.0)
                        clipped = clipped or bool(np.any(reach > rho))
                        new[members] = coeffs[members] + gap * np.minimum(1.0, rho / np.maximum(reach, 1e-300))[:, None, None]
                        continue
                    try:
                        c, its = self._qp(request, basis, members, coeffs, sub_rows, rho, weight, limit_rows)
                    except QpError as exc:
                        if not limit_rows:
                            raise
                        raise QpError(f"no step within the trust region meets the thrust and tilt limits at "
                                      f"{len(limit_rows) // 3} vehicle-samples ({exc}): the transition may be too "
                                      "fast for the vehicle") from exc
                    new[members] = c
                    qp_its += its
                missed = self._pair_rows(request, basis, self._paths(request, basis, new), 0.0, metric)
                have = set(zip(k.tolist(), i.tolist(), j.tolist()))
                add = np.array([(kk, ii, jj) not in have for kk, ii, jj in zip(*(x.tolist() for x in missed[:3]))], bool)
                if not add.any():
                    break
                extra = self._rows_at(request, basis, paths, metric, *(x[add] for x in missed[:3]))
                rows = tuple(np.concatenate([x, y]) for x, y in zip(rows, extra))
            k = rows[0]
            merit1, viol1 = self._merit(request, basis, new, rows, metric, weight)
            step = float(np.max(np.abs(new - coeffs))) if new.size else 0.0
            history.append({"iteration": it, "rows": int(k.size), "groups": len(parts), "merit": merit1,
                            "violation": viol1, "trust": rho * PHI_MAX, "step": step * PHI_MAX,
                            "qp_iterations": qp_its})
            # within the QP solver's own accuracy (its gap tolerance 1e-8) a step that does not raise the merit
            accepted = merit1 <= merit0 + 1e-8 * max(1.0, abs(merit0)) or viol1 < viol0
            if accepted:
                coeffs = new
                if step > 0.5 * rho:
                    rho *= 2.0
            else:
                rho *= 0.5
            settled = abs(merit0 - merit1) <= self.tolerance * max(1.0, abs(merit1)) or step * PHI_MAX < 1e-6 * lim_max
            settled = settled and not clipped  # a vehicle still on its way to its minimiser
            if settled and viol1 > FEASIBLE and weight < MAX_PENALTY:
                # the slack is cheaper than the snap it would take to remove it: an exact penalty
                # needs a weight above the rows' multipliers, so raise it and go on
                weight *= 10.0
                continue
            if accepted and viol1 <= FEASIBLE and settled:
                # confirm on the rows of the new iterate (pairs may have come near)
                rows2 = self._pair_rows(request, basis, self._paths(request, basis, coeffs), 0.0, metric)
                _, v2 = self._merit(request, basis, coeffs, rows2, metric, weight)
                if v2 <= FEASIBLE:
                    return coeffs, it, True, rho
            if rho * PHI_MAX < 1e-9 * lim_max:  # the trust region collapsed: no step improves
                return coeffs, it, False, rho
        return coeffs, self.max_iterations, False, rho


class ScpOptions(MethodOptions):
    """``transitions.scp``: the basis degree of each vehicle's local path, the separation samples
    (more are added where the certificate finds a dip), the iteration cap, the relative clearance
    pad, whether thrust and tilt limits enter, and the merit's relative change that counts as
    converged."""

    basis_degree: Annotated[int, Field(ge=1, le=16)] = 8
    samples: Annotated[int, Field(ge=4, le=400)] = 16
    max_iterations: Annotated[int, Field(ge=1, le=1000)] = 40
    clearance_pad: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.01
    limits: bool = True
    tolerance: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 1e-3


ENTRY = MethodEntry(
    "scp", ScpOptions,
    lambda options: ScpTransition(**options["scp"]),
    "sequential convex programming (Clarabel QPs): linearised pairwise clearance, trust region, thrust and tilt cones")
