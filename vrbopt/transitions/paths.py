"""The path basis the NLP methods share (``optimized``, ``scp``), and the re-check of a plan.

A vehicle's local path over a transition is ``r_i(tau) = a_i + s(tau)(b_i - a_i) + phi(tau) sum_m
C_im beta_m(tau)`` with ``phi = tau^5 (1 - tau)^5`` and ``beta_m`` the Bernstein basis: it starts
and ends at its slots with derivatives 1..4 zero whatever C is.
"""

from __future__ import annotations

from functools import lru_cache
from math import comb
from weakref import WeakKeyDictionary

import numpy as np

from ..certificate import WindowCertificate, certify_window
from ..checks import check_actuators, merge_episodes
from ..polynomial import PiecewisePolynomial
from ..sampling import evaluate
from .base import PROGRESS, TransitionRequest

P = np.polynomial.polynomial

#: Pairs whose seed or straight path comes within this factor of (s_i + s_j) get constraints.
PAIR_REACH = 1.5
#: Pieces the optimised paths are stored in (one polynomial of degree 16 over the window, split).
PIECES = 8
#: Vehicle-samples evaluated at once by the re-check (bounded memory for large teams).
CHECK_CHUNK_SAMPLES = 16_000
#: Vehicles with no constrained pair are solved in NLPs of this many (one build serves them all).
LONE_PER_NLP = 16


def groups(n: int, pairs) -> list[np.ndarray]:
    """The vehicles 0..n-1 split into groups that share no constrained pair: the connected
    components of the pairs, and the vehicles without a pair in runs of :data:`LONE_PER_NLP`.
    The objective is a sum over vehicles and every constraint is a vehicle's or a pair's, so the
    NLP of the whole team is the union of the groups' NLPs (each solved on its own, exactly)."""
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in sorted(pairs):
        a, b = root(i), root(j)
        if a != b:
            parent[max(a, b)] = min(a, b)
    members: dict[int, list[int]] = {}
    for i in range(n):
        members.setdefault(root(i), []).append(i)
    joined = [m for m in members.values() if len(m) > 1]
    lone = [m[0] for m in members.values() if len(m) == 1]
    joined += [lone[k : k + LONE_PER_NLP] for k in range(0, len(lone), LONE_PER_NLP)]
    return [np.array(m) for m in sorted(joined, key=lambda m: m[0])]


#: Share of the window over which the clearance pad fades in from a pair's start slots (and out
#: to its goal slots) when those sit closer than the padded clearance.
PAD_FADE = 0.25


def faded_pad(request: TransitionRequest, i, j, pad: float, tau: np.ndarray) -> np.ndarray:
    """The clearance pad of pairs (i, j) at the samples tau (one pair and (K,) samples, or (R,)
    pairs with a sample each): ``pad`` in the middle of the window, never more near an end than
    the pair's own slots there allow (their distance in the clearance metric over s_i + s_j,
    minus one), ramping linearly over ``PAD_FADE`` of the window. The padded constraint is then
    satisfiable wherever the unpadded one is, so the pad never makes a feasible transition
    infeasible."""
    s = request.clearance_m
    c = s if request.clearance_vertical_m is None else request.clearance_vertical_m
    lim = s[i] + s[j]  # as pair_limits() and vertical_limits(), without their (N, N) matrices
    squash = 1.0 - (lim / (c[i] + c[j])) ** 2
    ups = request.up(np.array([request.t0, request.t1]))
    rooms = []
    for x, u in zip((request.start, request.goal), ups):
        e = x[i] - x[j]
        metric = np.sqrt(np.maximum(np.sum(e * e, axis=-1) - squash * np.sum(e * u, axis=-1) ** 2, 0.0))
        rooms.append(np.clip(metric / lim - 1.0, 0.0, pad))
    return np.minimum.reduce([np.full_like(tau, pad), rooms[0] + pad * tau / PAD_FADE,
                              rooms[1] + pad * (1.0 - tau) / PAD_FADE])


@lru_cache(maxsize=256)
def _basis_polys(p: int, lo: float = 0.0, width: float = 1.0) -> np.ndarray:
    """(p+1, p+11) ascending coefficients of phi(tau) beta_m(tau), m = 0..p, in the local
    variable u of ``tau = lo + width u``.

    Built from the factors tau^(5+m) (1 - tau)^(5+p-m), each expanded in u, so that the
    coefficients on a short sub-interval are small and exact to rounding (expanding the degree-16
    product on [0, 1] first and re-expressing it would cancel huge terms).
    """
    tau = np.array([lo, width])
    rest = np.array([1.0 - lo, -width])
    out = np.zeros((p + 1, p + 11))
    for m in range(p + 1):
        c = comb(p, m) * P.polymul(P.polypow(tau, 5 + m), P.polypow(rest, 5 + p - m))
        out[m, : c.size] = c
    out.setflags(write=False)
    return out


@lru_cache(maxsize=256)
def _progress_on(lo: float, width: float) -> np.ndarray:
    """(10,) ascending coefficients in u of the progress s(lo + width u)."""
    out = np.zeros(PROGRESS.size)
    for j, c in enumerate(PROGRESS):
        term = c * P.polypow(np.array([lo, width]), j)
        out[: term.size] += term
    out.setflags(write=False)
    return out


def _integral_product(a: np.ndarray, b: np.ndarray) -> float:
    prod = P.polymul(a, b)
    return float(np.sum(prod / np.arange(1, prod.size + 1)))



#: The window certificates :func:`recheck` made of the plans it passed, by plan (gone with the
#: plan): the pipeline hands a chosen plan's to the show's certificate.
CERTIFIED: WeakKeyDictionary[PiecewisePolynomial, WindowCertificate] = WeakKeyDictionary()


def recheck(request: TransitionRequest, local: PiecewisePolynomial, clearance=None) -> list[str]:
    """Independent re-check of a transition: certified clearance and, when the request has a
    VRB and a vehicle, every actuator limit on the show's check grid over the window (screened
    first by the limit certificate over the window: where that holds, the grid cannot fail)."""
    names = request.vehicle_names()
    clearance = clearance or request.certify(local)  # reuse one made already
    problems = [v.message() for v in clearance.violations]
    if request.vrb is None or request.vehicle is None:
        return problems
    window = certify_window(request.vrb, local, request.vehicle, names, request.check_rate_hz, request.ground_z_m)
    if window is not None:  # no sample can fail: kept for the show's certificate, which skips the window
        CERTIFIED[local] = window
        return problems
    # the sampled check names what breaks (where the certificate holds it would find nothing, at
    # about three times the cost at 500 Hz, so the outcome is the same either way)
    n_t = max(int(np.ceil(request.duration_s * request.check_rate_hz)), 8) + 1
    t_all = np.linspace(request.t0, request.t1, n_t)
    chunk = max(1, CHECK_CHUNK_SAMPLES // request.n_vehicles)  # bounded memory for large teams
    violations = []
    for a in range(0, n_t, chunk):
        t = t_all[a : a + chunk]
        violations += check_actuators(t, evaluate(request.vrb, local, t, request.vehicle).flat,
                                      request.vehicle, names)[1]
    return problems + [v.message() for v in merge_episodes(violations, 1.5 * request.duration_s / (n_t - 1))]


def local_paths(request: TransitionRequest, coeffs: np.ndarray, degree: int) -> PiecewisePolynomial:
    """The paths of the coefficients C (N, 3, degree+1) over the window, as ``PIECES`` polynomial
    pieces (well-conditioned local coefficients for evaluation and the certificate)."""
    a, b = request.start, request.goal
    pieces = []
    for k in range(PIECES):
        lo, width = k / PIECES, 1.0 / PIECES
        poly = np.einsum("nam,mj->jna", coeffs, _basis_polys(degree, lo, width))
        poly[: PROGRESS.size] += _progress_on(lo, width)[:, None, None] * (b - a)[None]
        poly[0] += a
        pieces.append(poly)
    breaks = request.t0 + request.duration_s * np.arange(PIECES + 1) / PIECES
    return PiecewisePolynomial(breaks, np.array(pieces))
