"""Optimised transitions: a CasADi + IPOPT NLP seeded by the vector field (the only casadi importer).

Each vehicle's local path is ``r_i(tau) = a_i + s(tau)(b_i - a_i) + phi(tau) sum_m C_im beta_m(tau)``
with ``phi = tau^5 (1 - tau)^5`` and ``beta_m`` the Bernstein basis of degree ``basis_degree``:
every candidate meets the boundary conditions (slots at both ends, derivatives 1..4 zero) by
construction, so the NLP has no equality constraints. Variables: the coefficients C (N, 3, p+1).

- Objective: the integrated squared snap of r_i in the VRB frame, summed over vehicles,
  normalised by the straight-line value (1.0 = straight lines).
- Clearance: ``|r_i - r_j|^2 >= ((s_i + s_j)(1 + clearance_pad))^2`` at ``samples`` interior times
  (with clearance ellipsoids ``|e|^2 - (1 - k^2)(u . e)^2``, e = r_i - r_j, u the world's up in the
  VRB frame at the sample, k = (a_i + a_j) / (c_i + c_j): the certificate's metric), only for
  pairs that come within reach (pruned on the seed and the straight paths). The result is
  certified between samples with Bernstein bounds; a pair or an inter-sample dip the samples
  missed adds that pair or doubles the samples, and the NLP is solved again (warm-started).
- Limits, in the world frame through Theorem 2: the thrust acceleration
  ``a_i = p_v'' + R_v'' r_i + 2 R_v' r_i' + R_v r_i'' + g e_z + (d/m) p_i'`` (with the linear drag d) obeys
  ``(f_min/m)^2 <= |a_i|^2 <= (f_max/m)^2`` and the tilt ``a_z >= cos(tilt_max) |a_i|``.
  (Rotor forces and body rates are checked afterwards by the flatness map, not constrained.)

IPOPT's status is read every time. When it fails, the vector-field seed is used if it passes the
transition's checks (outcome ``fallback``); otherwise the failure is reported (outcome ``failed``).
This is the only module that imports CasADi (lazily, when an NLP is first built).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Annotated, Any

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from ..flatness import GRAVITY_MPS2
from ..polynomial import PiecewisePolynomial
from .base import (
    PROGRESS,
    MethodEntry,
    MethodOptions,
    Outcome,
    OutcomeKind,
    TransitionPlan,
    TransitionRequest,
    straight_plan,
)
from .paths import PAIR_REACH, _basis_polys, _integral_product, faded_pad, groups, local_paths, recheck
from .scp import ScpTransition
from .vector_field import VectorFieldTransition

P = np.polynomial.polynomial

#: Options of the vector-field seeds tried, in order, when the configured seed stalls (a swirl
#: about the VRB z axis and a stronger push turn head-on encounters aside).
SWIRL_SEEDS = ({"swirl": 0.5, "repulsion_gain_mps": 3.0}, {"swirl": 1.0, "repulsion_gain_mps": 3.0})
#: Rounds of "solve, certify, add what was missed".
MAX_ROUNDS = 4
#: Most vehicles one NLP takes: a larger group of vehicles that come near each other falls back
#: to the vector field (the build grows with the group).
MAX_GROUP_VEHICLES = 300


def _subset(request: TransitionRequest, members: np.ndarray) -> TransitionRequest:
    """The request for some of its vehicles."""
    names = tuple(request.names[i] for i in members) if request.names else ()
    return TransitionRequest(request.start[members], request.goal[members], request.t0, request.t1,
                             request.clearance_m[members], names, request.vrb, request.vehicle, request.check_rate_hz,
                             None if request.clearance_vertical_m is None else request.clearance_vertical_m[members])


@dataclass(frozen=True, eq=False)
class _Nlp:
    """A built NLP, reused for every transition of the same shape (vehicles, constrained pairs,
    samples, basis, limits): all numbers enter as parameters.

    Variables z = [C (coefficients, N*3*(p+1)); D (pair differences at the samples, P*K*3);
    A (thrust accelerations at the samples, N*K*3)]. D and A are tied to C by linear equalities,
    so every inequality is a simple quadratic of a few lifted variables and the Hessian of the
    Lagrangian is block-diagonal: cheap for IPOPT's linear solver and for CasADi to build.
    """

    solver: Any  # a CasADi nlpsol
    n_coeff: int
    lift_fn: Any  # a CasADi Function
    n_samples: int
    with_limits: bool
    shaped: bool = False  # clearance ellipsoids: the pair constraint in the ellipsoid's metric

    def parameters(self, request: TransitionRequest, pairs: tuple, pad: float):
        """The parameter vector and the constraint bounds (lbg, ubg) for a request; the clearance
        constraint is ``|r_i - r_j| >= (1 + pad_ij(tau))(s_i + s_j)`` at the samples, the pad
        faded (:func:`faded_pad`) where a pair's own slots sit closer than the padded clearance."""
        n = request.n_vehicles
        tau = np.arange(1, self.n_samples) / self.n_samples
        k = tau.size
        limits = request.pair_limits()
        pair_lim = np.array([(limits[i, j] * (1.0 + faded_pad(request, i, j, pad, tau))) ** 2 for i, j in pairs])
        shape_parts: list[Any] = []
        if self.shaped:  # the world's up direction in the VRB frame at the samples, and 1 - k^2 per pair
            squash = 1.0 - (limits / request.vertical_limits()) ** 2
            shape_parts = [request.up(request.t0 + tau * request.duration_s),
                           [squash[i, j] for i, j in pairs]]
        parts: list[Any] = [request.start.ravel(), request.goal.ravel(), [request.duration_s]]
        n_eq = len(pairs) * k * 3 + (n * k * 3 if self.with_limits else 0)
        lbg = [np.zeros(n_eq), pair_lim.ravel()]
        ubg = [np.zeros(n_eq), np.full(len(pairs) * k, np.inf)]
        if self.with_limits:
            veh = request.vehicle
            assert veh is not None and request.vrb is not None  # with_limits needs both
            st = request.vrb.state(request.t0 + tau * request.duration_s)
            acc_v = st.position[2] + np.array([0.0, 0.0, GRAVITY_MPS2])
            parts += [st.rotation[0].reshape(k, 9), st.rotation[1].reshape(k, 9), st.rotation[2].reshape(k, 9),
                      acc_v, st.position[1], [np.cos(veh.max_tilt_rad) ** 2, veh.drag_nspm / veh.mass_kg]]
            lo, hi = (veh.thrust_min_n / veh.mass_kg) ** 2, (veh.thrust_max_n / veh.mass_kg) ** 2
            lbg += [np.full(n * k, lo), np.zeros(n * k), np.zeros(n * k)]
            ubg += [np.full(n * k, hi), np.full(n * k, np.inf), np.full(n * k, np.inf)]
        parts += shape_parts
        return np.concatenate([np.ravel(x) for x in parts]), (np.concatenate(lbg), np.concatenate(ubg))

    def lift(self, coeffs: np.ndarray, params: np.ndarray) -> np.ndarray:
        """A starting point for all variables from the coefficients (D and A consistent with C)."""
        return np.array(self.lift_fn(coeffs, params)).ravel()


class _Symbols:
    """The NLP's decision variables C and parameters (start, goal, duration, VRB samples) as CasADi
    symbols, with the paths they define at the K interior sample times."""

    def __init__(self, ca, n: int, n_samples: int, p: int, with_limits: bool):
        self.ca, self.n, self.p = ca, n, p
        basis = _basis_polys(p)
        self.basis = basis
        tau = np.arange(1, n_samples) / n_samples
        self.k = tau.size
        self.phi_b = [ca.DM(np.stack([P.polyval(tau, P.polyder(basis[m], d) if d else basis[m])
                                      for m in range(p + 1)], axis=1)) for d in range(3)]  # (K, p+1)
        self.s_k = [ca.DM(P.polyval(tau, P.polyder(PROGRESS, d) if d else PROGRESS)) for d in range(3)]  # (K, 1)
        self.n_coeff = n * 3 * (p + 1)
        self.c = ca.SX.sym("c", self.n_coeff)
        self.par = ca.SX.sym("p", 6 * n + 1 + (33 * self.k + 2 if with_limits else 0))
        self.a = ca.reshape(self.par[: 3 * n], 3, n).T  # (N, 3), numpy row-major order
        self.b = ca.reshape(self.par[3 * n: 6 * n], 3, n).T
        self.big_t = self.par[6 * n]
        self.off = 6 * n + 1  # where the VRB samples start in the parameters

    def coeff(self, i: int, ax: int):
        start = (i * 3 + ax) * (self.p + 1)
        return self.c[start: start + self.p + 1]

    def path(self, i: int, d: int):
        """(K, 3): d-th tau-derivative of r_i at the samples."""
        cols = []
        for ax in range(3):
            base = self.s_k[d] * (self.b[i, ax] - self.a[i, ax]) + (self.a[i, ax] if d == 0 else 0)
            cols.append(base + self.ca.mtimes(self.phi_b[d], self.coeff(i, ax)))
        return self.ca.horzcat(*cols)

    def objective(self):
        """Integrated squared snap (in tau) summed over vehicle-axes, over the straight lines'."""
        ca, p = self.ca, self.p
        d4 = [P.polyder(self.basis[m], 4) for m in range(p + 1)]
        gram = ca.DM([[_integral_product(d4[m], d4[q]) for q in range(p + 1)] for m in range(p + 1)])
        s4 = P.polyder(PROGRESS, 4)
        lin = ca.DM([_integral_product(s4, d4[m]) for m in range(p + 1)])
        straight = _integral_product(s4, s4) * ca.sumsqr(self.b - self.a)
        obj = straight
        for i in range(self.n):
            for ax in range(3):
                cc = self.coeff(i, ax)
                obj += ca.bilin(gram, cc, cc) + 2.0 * (self.b[i, ax] - self.a[i, ax]) * ca.dot(lin, cc)
        return obj / ca.fmax(straight, 1e-12)

    def thrust_acceleration(self, i: int, r0):
        """(K*3, 1) sample-major thrust acceleration of vehicle i in the world frame (Theorem 2),
        with the linear drag as the flatness map has it: p_v'' + g e_z + R_v'' r + 2 R_v' r' +
        R_v r'' + (d / m) (p_v' + R_v' r + R_v r')."""
        ca, k, off = self.ca, self.k, self.off
        rot = [ca.reshape(self.par[off + o * 9 * k: off + (o + 1) * 9 * k], 9, k).T for o in range(3)]  # (K, 9)
        acc_v = ca.reshape(self.par[off + 27 * k: off + 30 * k], 3, k).T  # (K, 3)
        vel_v = ca.reshape(self.par[off + 30 * k: off + 33 * k], 3, k).T  # (K, 3)
        drag = self.par[off + 33 * k + 1]  # d / m: the rotors also push against the linear drag
        r, dr, ddr = r0, self.path(i, 1) / self.big_t, self.path(i, 2) / self.big_t**2
        rows = []
        for row in range(3):
            acc, vel = acc_v[:, row], vel_v[:, row]
            for col in range(3):
                e = row * 3 + col
                acc = acc + rot[2][:, e] * r[:, col] + 2.0 * rot[1][:, e] * dr[:, col] + rot[0][:, e] * ddr[:, col]
                vel = vel + rot[1][:, e] * r[:, col] + rot[0][:, e] * dr[:, col]
            rows.append(acc + drag * vel)
        return ca.reshape(ca.horzcat(*rows).T, -1, 1)


@lru_cache(maxsize=16)
def _build_nlp(n: int, pairs: tuple, n_samples: int, p: int, with_limits: bool,
               max_iterations: int, max_time_s: float, shaped: bool = False) -> _Nlp:
    import casadi as ca

    sym = _Symbols(ca, n, n_samples, p, with_limits)
    shape_par = ca.SX.sym("e", (3 * sym.k + len(pairs)) if shaped else 0)
    k = sym.k
    obj = sym.objective()
    r0 = [sym.path(i, 0) for i in range(n)]
    d_var = ca.SX.sym("d", len(pairs) * k * 3)
    a_var = ca.SX.sym("a", n * k * 3 if with_limits else 0)
    eq, lifted = [], []
    for q, (i, j) in enumerate(pairs):
        diff = ca.reshape((r0[i] - r0[j]).T, -1, 1)  # sample-major (x, y, z per sample)
        lifted.append(diff)
        eq.append(d_var[q * k * 3:(q + 1) * k * 3] - diff)
    if with_limits:
        for i in range(n):
            acc_i = sym.thrust_acceleration(i, r0[i])
            lifted.append(acc_i)
            eq.append(a_var[i * k * 3:(i + 1) * k * 3] - acc_i)
    g = list(eq)
    if pairs:
        d3 = ca.reshape(d_var, 3, -1)
        if shaped:  # |d|^2 - (1 - k^2) (u . d)^2: the ellipsoid's metric, u the world's up at the sample
            up = ca.repmat(ca.reshape(shape_par[: 3 * k], 3, k), 1, len(pairs))
            squash = ca.kron(shape_par[3 * k:], ca.DM.ones(k, 1))
            along = ca.sum1(d3 * up).T
            g.append(ca.sum1(d3 * d3).T - squash * along * along)
        else:
            g.append(ca.sum1(d3 * d3).T)
    if with_limits:
        a3 = ca.reshape(a_var, 3, -1)
        norm2 = ca.sum1(a3 * a3).T
        cos2 = sym.par[sym.off + 33 * k]
        g += [norm2, a3[2, :].T, (a3[2, :] * a3[2, :]).T - cos2 * norm2]
    par = ca.vertcat(sym.par, shape_par)
    problem = {"x": ca.vertcat(sym.c, d_var, a_var), "f": obj, "p": par}
    if g:
        problem["g"] = ca.vertcat(*g)
    options: dict[str, Any] = {
        "print_time": False,
        "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iterations, "max_cpu_time": max_time_s,
                  "tol": 1e-8},
    }
    solver = ca.nlpsol("transition", "ipopt", problem, options)
    lift_fn = ca.Function("lift", [sym.c, par], [ca.vertcat(sym.c, *lifted)])
    return _Nlp(solver, sym.n_coeff, lift_fn, n_samples, with_limits, shaped)


def clear_caches() -> None:
    """Forget every built NLP (the next transition of any shape builds its NLP again)."""
    _build_nlp.cache_clear()


@dataclass(frozen=True)
class OptimizedTransition:
    """See the module docstring. Options are the spec's ``transitions.optimized`` keys."""

    basis_degree: int = 6
    samples: int = 16
    max_iterations: int = 300
    max_time_s: float = 60.0
    limits: bool = True
    clearance_pad: float = 0.01  # relative margin on s_i + s_j at the samples (room for tracking errors)
    seed: dict = field(default_factory=dict)  # options of the vector-field seed
    name: str = "optimized"

    # ------------------------------------------------------------------ pieces
    def _seed_coeffs(self, request: TransitionRequest, seed: PiecewisePolynomial) -> np.ndarray:
        """Least-squares fit of the seed's deviation from the straight path in the basis."""
        p = self.basis_degree
        tau = np.linspace(0.0, 1.0, 8 * (p + 1) + 2)[1:-1]
        t = request.t0 + tau * request.duration_s
        basis = _basis_polys(p)
        phi_b = np.stack([P.polyval(tau, basis[m]) for m in range(p + 1)], axis=1)  # (K, p+1)
        dev = seed(t) - straight_plan(request)(t)  # (K, N, 3)
        sol, *_ = np.linalg.lstsq(phi_b, dev.reshape(tau.size, -1), rcond=None)
        return sol.reshape(p + 1, request.n_vehicles, 3).transpose(1, 2, 0)

    def check(self, request: TransitionRequest, local: PiecewisePolynomial, clearance=None) -> list[str]:
        """Independent re-check of a transition (:func:`.paths.recheck`)."""
        return recheck(request, local, clearance)

    # ------------------------------------------------------------------ the NLP
    def _candidate_pairs(self, request: TransitionRequest, paths: list[PiecewisePolynomial]) -> set[tuple[int, int]]:
        """Pairs that come within PAIR_REACH (s_i + s_j) on any of the paths at 65 times (a k-d
        tree per time: the work grows with the pairs that come near, not N^2)."""
        tau = np.linspace(0.0, 1.0, 65)
        t = request.t0 + tau * request.duration_s
        radii = request.clearance_m
        reach = PAIR_REACH * 2.0 * float(np.max(radii))
        pairs: set[tuple[int, int]] = set()
        for path in paths:
            for r in path(t):  # (N, 3) at one time
                near = cKDTree(r).query_pairs(reach, output_type="ndarray")
                if near.size:
                    i, j = near[:, 0], near[:, 1]
                    keep = np.linalg.norm(r[i] - r[j], axis=1) < PAIR_REACH * (radii[i] + radii[j])
                    pairs |= {(int(a), int(b)) if a < b else (int(b), int(a)) for a, b in zip(i[keep], j[keep])}
        return pairs

    def _solve_groups(self, request, pairs, parts, n_samples, x0):
        """Solve the team's NLP group by group (``parts``: :func:`groups` of the pairs) from x0
        (the coefficients, flattened). Returns the coefficients, the groups' statistics summed
        (IPOPT's status: the first that is not a success, else the last) and the objective
        (relative to the team's straight lines)."""
        n, width = request.n_vehicles, 3 * (self.basis_degree + 1)
        x0 = x0.reshape(n, width)
        x = x0.copy()
        total = {"success": True, "iter_count": 0, "solve_wall_s": 0.0, "build_s": 0.0, "function_wall_s": 0.0,
                 "n_variables": 0, "n_constraints": 0, "groups": 0, "largest_group": 0}
        snap = straight = 0.0
        for members in parts:
            where = {int(v): k for k, v in enumerate(members)}
            local_pairs = {(where[i], where[j]) for i, j in pairs if i in where}
            sub = _subset(request, members)
            xs, stats, obj = self._solve_nlp(sub, local_pairs, n_samples, x0[members].ravel())
            x[members] = xs.reshape(members.size, width)
            for key in ("iter_count", "solve_wall_s", "build_s", "function_wall_s", "n_variables", "n_constraints"):
                total[key] += stats.get(key, 0)
            total["groups"] += 1
            total["largest_group"] = max(total["largest_group"], int(members.size))
            if total["success"]:
                total["return_status"] = stats.get("return_status", "unknown")
                total["success"] = bool(stats.get("success", False))
            lines = float(np.sum((sub.goal - sub.start) ** 2))
            snap += obj * lines
            straight += lines
        return x.ravel(), total, snap / max(straight, 1e-12)

    def _solve_nlp(self, request, pairs, n_samples, x0):
        """Solve the NLP for the given pairs and samples from x0 (the coefficients, flattened).

        Returns the coefficients, IPOPT's statistics and the objective.
        """
        with_limits = bool(self.limits and request.vrb is not None and request.vehicle is not None)
        pairs = tuple(sorted(pairs))
        t0 = time.perf_counter()
        shaped = bool(np.any(request.pair_limits() != request.vertical_limits()))
        nlp = _build_nlp(request.n_vehicles, pairs, n_samples, self.basis_degree, with_limits,
                         self.max_iterations, self.max_time_s, shaped)
        build_s = time.perf_counter() - t0
        params, (lbg, ubg) = nlp.parameters(request, pairs, self.clearance_pad)
        t0 = time.perf_counter()
        sol = nlp.solver(x0=nlp.lift(x0, params), p=params, lbg=lbg, ubg=ubg)
        stats = dict(nlp.solver.stats())
        stats["solve_wall_s"] = time.perf_counter() - t0
        stats["build_s"] = build_s
        stats["function_wall_s"] = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp"))
        stats["n_variables"] = int(nlp.solver.size_in(0)[0])
        stats["n_constraints"] = int(nlp.solver.size_out(1)[0]) if nlp.solver.n_out() > 1 else 0
        z = np.array(sol["x"]).ravel()
        return z[: nlp.n_coeff], stats, float(sol["f"])

    # ------------------------------------------------------------------ the method
    def plan(self, request: TransitionRequest) -> TransitionPlan:
        t_start = time.perf_counter()
        # the SCP method's converged paths seed the NLP (feasible at its samples, near a local
        # optimum; not certified: the NLP's result is); when it gives up, the vector field as the
        # paper has it, swirled if it stalls
        seed_plan = ScpTransition(basis_degree=self.basis_degree, clearance_pad=self.clearance_pad, limits=self.limits,
                                  estimate_duration=False, seed_only=True).plan(request)
        scp_failed = "" if seed_plan.outcome.ok else f" (scp {seed_plan.outcome})"
        if not seed_plan.outcome.ok:
            seed_plan = VectorFieldTransition(**self.seed).plan(request)
        if seed_plan.outcome.kind is OutcomeKind.STALLED:  # e.g. a head-on swap: break the symmetry
            for extra in SWIRL_SEEDS:  # the first swirled field whose paths keep the clearance
                swirled = VectorFieldTransition(**{**self.seed, **extra}).plan(request)
                if not request.certify(swirled.local).violations:
                    seed_plan = swirled
                    break
        seed = seed_plan.local
        seed_name = seed_plan.method
        x0 = self._seed_coeffs(request, seed).ravel()
        pairs = self._candidate_pairs(request, [seed, straight_plan(request)])
        n_samples = self.samples
        history = []
        status_text, result, problems, too_big = "", None, [], ""
        for _ in range(MAX_ROUNDS):
            parts = groups(request.n_vehicles, pairs)
            largest = max(m.size for m in parts)
            if largest > MAX_GROUP_VEHICLES:
                status_text, result = "not run", None
                too_big = f"{largest} vehicles come near each other, more than the {MAX_GROUP_VEHICLES} one NLP takes"
                break
            x, stats, obj = self._solve_groups(request, pairs, parts, n_samples, x0)
            ret = stats.get("return_status", "unknown")
            history.append({"status": ret, "iterations": int(stats.get("iter_count", -1)),
                            "pairs": len(pairs), "samples": n_samples, "objective": obj,
                            "groups": stats["groups"], "largest_group": stats["largest_group"],
                            "variables": stats["n_variables"], "build_s": stats["build_s"],
                            "solve_s": stats["solve_wall_s"], "function_s": stats["function_wall_s"]})
            if not stats.get("success", False) or not np.all(np.isfinite(x)):
                status_text = ret
                result = None
                break
            result = local_paths(request, x.reshape(request.n_vehicles, 3, self.basis_degree + 1), self.basis_degree)
            report = request.certify(result)
            missed = {v.indices for v in report.violations}
            if not missed:
                status_text = ret
                break
            if missed <= pairs:
                n_samples *= 2  # a dip between the samples of a constrained pair
            pairs |= missed
            x0 = x
            status_text = ret
        info = {"rounds": history, "seed_outcome": str(seed_plan.outcome), "pairs": len(pairs)}
        elapsed = time.perf_counter() - t_start
        if result is not None:
            problems = self.check(request, result, report)
            if not problems:
                it = history[-1]["iterations"]
                return TransitionPlan(result, self.name, Outcome(OutcomeKind.OK, "optimal", solver_status=f"IPOPT {status_text}",
                                                                 iterations=it), elapsed, info)
        seed_problems = self.check(request, seed)
        why = (too_big or f"IPOPT {status_text}") if result is None else f"its result fails a check: {problems[0]}"
        if not seed_problems and seed_plan.outcome.ok:
            return TransitionPlan(seed, self.name, Outcome(OutcomeKind.FALLBACK, reason=f"to {seed_name} ({why})",
                                                           solver_status=f"IPOPT {status_text}"), elapsed, info)
        seed_why = seed_problems[0] if seed_problems else str(seed_plan.outcome)
        return TransitionPlan(result if result is not None else seed, self.name,
                              Outcome(OutcomeKind.FAILED, reason=f"{why}; the {seed_name.replace('_', ' ')} seed fails too: {seed_why}{scp_failed}",
                                      solver_status=f"IPOPT {status_text}"), elapsed, info)


class OptimizedOptions(MethodOptions):
    """``transitions.optimized``: the basis degree of each vehicle's local path, the clearance
    samples, IPOPT's iteration and time caps, whether the actuator limits enter the NLP, and the
    relative clearance pad at the samples. The seed is the vector field with its own options."""

    basis_degree: Annotated[int, Field(ge=1, le=12)] = 6
    samples: Annotated[int, Field(ge=4, le=200)] = 16
    max_iterations: Annotated[int, Field(ge=1, le=10000)] = 300
    max_time_s: Annotated[float, Field(gt=0, le=600, allow_inf_nan=False)] = 60.0
    limits: bool = True
    clearance_pad: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.01


ENTRY = MethodEntry(
    "optimized", OptimizedOptions,
    lambda options: OptimizedTransition(**options["optimized"], seed=dict(options.get("vector_field", {}))),
    "CasADi/IPOPT NLP seeded by the vector field: pairwise clearance, actuator limits, least snap")
