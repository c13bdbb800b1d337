"""Transitions: boundary conditions, exact arrival, certified clearance, the NLP re-checked."""

import numpy as np
import pytest

from vrbopt.clearance import certify_clearance
from vrbopt.formation import assign_slots
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.transitions import (
    OptimizedTransition,
    OutcomeKind,
    ScpTransition,
    StraightTransition,
    TransitionRequest,
    VectorFieldTransition,
)
from vrbopt.vehicle import preset
from vrbopt.vrb import VrbTrajectory

HOVER = VrbTrajectory(PiecewisePolynomial(np.array([0.0, 100.0]), np.array([[[0, 0, 2.0, 0, 0, 0]]], float)))
LINE = np.array([[0.0, -0.7, 0.0], [0.0, 0.0, 0.0], [0.0, 0.7, 0.0]])
TRIANGLE = np.array([[0.0, 0.404145, 0.0], [-0.35, -0.202073, 0.0], [0.35, -0.202073, 0.0]])
METHODS = [StraightTransition(), VectorFieldTransition(), OptimizedTransition()]


def request(start, goal, radius=0.3, t0=1.0, t1=4.0, vrb=HOVER, vehicle="hummingbird"):
    goal = goal[assign_slots(start, goal)]
    n = len(start)
    return TransitionRequest(start, goal, t0, t1, np.full(n, radius), tuple(f"v{i}" for i in range(n)),
                             vrb, preset(vehicle) if vehicle else None)


FIG8 = request(LINE, TRIANGLE)
SWAP = request(np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 1.5, 0]]), np.array([[1.0, 0.1, 0], [-1.0, -0.1, 0], [0, 1.5, 0]]))


@pytest.mark.parametrize("m", METHODS, ids=lambda m: m.name)
@pytest.mark.parametrize("req", [FIG8, SWAP], ids=["fig8", "crossing"])
def test_boundary_conditions_and_exact_arrival(m, req):
    local = m.plan(req).local
    assert local.start == req.t0 and local.end == req.t1
    assert np.max(np.abs(local(req.t0) - req.start)) < 1e-12
    assert np.max(np.abs(local(req.t1, side="left") - req.goal)) < 1e-9
    for k in range(1, 5):
        for t in (req.t0, req.t1):
            assert np.max(np.abs(local(t, k, side="left" if t == req.t1 else "right"))) < 1e-6, (k, t)


def test_fig8_straight_breaks_clearance_the_others_keep_it():
    """The paper's Fig. 8 in spirit: s_i + s_j = 0.6 m, D = 0.7 m."""
    names = ["v0", "v1", "v2"]
    d = {}
    for m in [StraightTransition(), VectorFieldTransition(influence_m=0.7), OptimizedTransition()]:
        plan = m.plan(FIG8)
        d[m.name] = certify_clearance(plan.local, FIG8.clearance_m, names).certified_m
        assert plan.outcome.ok, plan.outcome
    assert d["straight"] < 0.6 <= d["vector_field"] and 0.6 <= d["optimized"]
    snap = {m.name: float(m.plan(FIG8).local.cost(4).sum()) for m in [VectorFieldTransition(influence_m=0.7), OptimizedTransition()]}
    assert snap["optimized"] < snap["vector_field"]


def test_closest_approach_between_samples_is_caught_and_optimised_away():
    """A crossing whose straight-line closest approach falls between the NLP's sample times."""
    a = np.array([[-3.0, 0.0, 0.0], [0.4, -3.0, 0.05]])
    b = np.array([[3.0, 0.0, 0.0], [0.4, 3.0, 0.05]])
    req = TransitionRequest(a, b, 0.0, 3.0, np.full(2, 0.15), ("v0", "v1"), HOVER, preset("hummingbird"))
    straight = StraightTransition().plan(req).local
    samples = np.arange(1, 16) / 16 * 3.0  # the NLP's default sample times
    p = straight(samples)
    assert np.min(np.linalg.norm(p[:, 0] - p[:, 1], axis=1)) > 0.4  # the samples see no problem
    assert certify_clearance(straight, req.clearance_m, ["v0", "v1"]).certified_m < 0.28  # but there is one
    for m in (VectorFieldTransition(), OptimizedTransition()):
        plan = m.plan(req)
        rep = certify_clearance(plan.local, req.clearance_m, ["v0", "v1"])
        assert rep.certified_m >= 0.3 - 1e-9, (m.name, rep)


def test_optimised_solution_satisfies_its_constraints_on_a_dense_grid():
    from vrbopt.flatness import flat_to_state
    from vrbopt.formation import vehicle_positions

    req = SWAP
    plan = OptimizedTransition().plan(req)
    assert plan.outcome.ok and plan.outcome.label == "optimal", plan.outcome
    t = np.linspace(req.t0, req.t1, 20001)
    r = plan.local(t)
    d = np.linalg.norm(r[:, :, None] - r[:, None, :], axis=-1) + np.eye(3) * 1e9
    assert d.min() >= 0.6 - 1e-9
    st = req.vrb.state(t)
    pos = vehicle_positions(st, plan.local)
    state = flat_to_state(pos, np.zeros((3,) + pos.shape[1:3]), req.vehicle)
    veh = req.vehicle
    assert np.all(state.thrust_n <= veh.thrust_max_n + 1e-9) and np.all(state.thrust_n >= veh.thrust_min_n - 1e-9)
    assert np.all(state.tilt_rad <= veh.max_tilt_rad + 1e-9)


def test_head_on_swap_is_reported_not_frozen():
    req = request(np.array([[-1.0, 0, 0], [1.0, 0, 0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]]), vehicle=None)
    req = TransitionRequest(req.start, req.start[::-1].copy(), req.t0, req.t1, req.clearance_m, req.names)
    plan = VectorFieldTransition().plan(req)
    rep = certify_clearance(plan.local, req.clearance_m, list(req.names))
    assert plan.outcome.kind is OutcomeKind.STALLED, plan.outcome
    assert plan.outcome.reason.split(" held back by ")[0] in req.names
    assert rep.violations  # and the collision it leads to is named by the certificate
    # the swirl breaks the symmetry
    swirl = VectorFieldTransition(swirl=0.5, repulsion_gain_mps=3.0).plan(req)
    assert swirl.outcome.ok, swirl.outcome
    assert certify_clearance(swirl.local, req.clearance_m, list(req.names)).certified_m >= 0.6


def test_infeasible_transition_is_a_named_failure():
    """Two 0.5 kg vehicles swapping head-on in 0.4 s with 0.6 m between them: no plan keeps the
    clearance within the thrust limits, and neither method pretends it does."""
    a = np.array([[-0.35, 0, 0], [0.35, 0, 0]])
    req = TransitionRequest(a, a[::-1].copy(), 1.0, 1.4, np.full(2, 0.3), ("v0", "v1"), HOVER, preset("hummingbird"))
    plan = OptimizedTransition(max_iterations=200).plan(req)
    assert plan.outcome.kind is OutcomeKind.FAILED, plan.outcome
    assert plan.outcome.solver_status.startswith("IPOPT ") and "vector field seed fails too" in plan.outcome.reason
    assert "(scp failed: " in plan.outcome.reason  # its first seed gave up, and says why
    scp = ScpTransition().plan(req)
    assert scp.outcome.kind is OutcomeKind.FAILED and scp.outcome.reason, scp.outcome


def test_vector_field_speed_and_progress():
    plan = VectorFieldTransition().plan(FIG8)
    assert plan.info["ode_evaluations"] < 2000
    tau = np.linspace(0, 1, 101)
    t = FIG8.t0 + tau * (FIG8.t1 - FIG8.t0)
    r = plan.local(t)
    # everyone ends where it should and the paths stay near the straight ones (repulsion is local)
    dev = np.linalg.norm(r - StraightTransition().plan(FIG8).local(t), axis=-1)
    assert dev.max() < 0.5


def test_clearance_pad_buys_margin():
    plan = OptimizedTransition(clearance_pad=0.05).plan(FIG8)
    rep = certify_clearance(plan.local, FIG8.clearance_m, ["v0", "v1", "v2"])
    assert plan.outcome.ok and rep.certified_m >= 0.6 * 1.05 - 1e-3


def reference_field(r, limits, d_inf, gain, swirl):
    """The repelling field of the docstring, pair by pair: sum_j B x^2 (e_ij + c side(e_ij))."""
    n = r.shape[0]
    v = np.zeros_like(r)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            diff = r[i] - r[j]
            d = np.linalg.norm(diff)
            x = max((d_inf - d) / (d_inf - limits[i, j]), 0.0)
            e = diff / d
            side = np.array([e[1], -e[0], 0.0]) / np.hypot(e[0], e[1])  # e x z, normalised
            v[i] += gain * x * x * (e + swirl * side)
    return v


@pytest.mark.parametrize("n", [12, 60])  # dense pair matrices (<= 48) and the k-d tree
def test_repulsion_field_against_the_pairwise_formula(n):
    rng = np.random.default_rng(n)
    r = rng.uniform(-1.5, 1.5, size=(n, 3)) * [1, 1, 0.2]
    radii = rng.uniform(0.05, 0.15, size=n)
    req = TransitionRequest(r, r, 0.0, 1.0, radii)
    vf = VectorFieldTransition(swirl=0.3, repulsion_gain_mps=1.7)
    d_inf = vf.influence(req)
    got = vf.repulsion_field(req)(r)
    want = reference_field(r, req.pair_limits(), d_inf, 1.7, 0.3)
    assert np.abs(want).max() > 0.1  # pairs do interact here
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


def test_groups_are_the_components_of_the_pairs_and_lone_vehicles_in_runs():
    from vrbopt.transitions import paths

    got = [g.tolist() for g in paths.groups(40, {(3, 7), (7, 9), (20, 21)})]
    lone = [i for i in range(40) if i not in (3, 7, 9, 20, 21)]
    assert [3, 7, 9] in got and [20, 21] in got
    runs = [g for g in got if g not in ([3, 7, 9], [20, 21])]
    assert [v for g in runs for v in g] == lone and all(len(g) <= paths.LONE_PER_NLP for g in runs)
    assert sorted(v for g in got for v in g) == list(range(40))


def test_solving_group_by_group_is_solving_the_whole_nlp(monkeypatch):
    """Two crossings 20 m apart and two vehicles alone: the groups' NLPs give the optimum of the
    team's NLP (to IPOPT's tolerance), and both pass the checks."""
    from vrbopt.transitions import optimized

    cross = [[-1.0, 0, 0], [1.0, 0, 0]], [[1.0, 0.1, 0], [-1.0, -0.1, 0]]
    start = np.array(cross[0] + [[x + 20.0, y, z] for x, y, z in cross[0]] + [[0, 8.0, 0], [20.0, 8.0, 0]])
    goal = np.array(cross[1] + [[x + 20.0, y, z] for x, y, z in cross[1]] + [[0.5, 8.5, 0], [20.5, 8.0, 0.3]])
    req = TransitionRequest(start, goal, 1.0, 4.0, np.full(6, 0.3), tuple(f"v{i}" for i in range(6)), HOVER,
                            preset("hummingbird"))
    split = OptimizedTransition().plan(req)
    assert split.outcome.ok, split.outcome
    assert split.info["rounds"][0]["groups"] == 3 and split.info["rounds"][0]["largest_group"] == 2
    monkeypatch.setattr(optimized, "groups", lambda n, pairs: [np.arange(n)])
    whole = OptimizedTransition().plan(req)
    assert whole.outcome.ok and whole.info["rounds"][0]["groups"] == 1
    t = np.linspace(1.0, 4.0, 301)
    assert np.max(np.abs(split.local(t) - whole.local(t))) < 1e-5  # m
    assert split.info["rounds"][-1]["objective"] == pytest.approx(whole.info["rounds"][-1]["objective"], rel=1e-6)


def test_a_group_too_large_for_one_nlp_falls_back_by_name(monkeypatch):
    from vrbopt.transitions import optimized

    monkeypatch.setattr(optimized, "MAX_GROUP_VEHICLES", 1)
    plan = OptimizedTransition().plan(FIG8)
    assert plan.outcome.kind is OutcomeKind.FALLBACK, plan.outcome
    assert "come near each other, more than the 1 one NLP takes" in plan.outcome.reason


def test_the_recheck_screens_by_the_certificate_and_samples_only_where_it_fails(monkeypatch):
    """The limit certificate over the window stands in for the sampled re-check only where no
    sample could fail: with the body-rate limit above the peak (found on a dense grid, an oracle
    independent of both) the grid is not sampled and nothing is reported; below it, the sampled
    check names the breach as before."""
    import dataclasses

    from vrbopt.certificate import certify_window
    from vrbopt.checks import TOLERANCE, check_actuators
    from vrbopt.flatness import flat_to_state
    from vrbopt.formation import vehicle_positions
    from vrbopt.transitions import paths

    req = SWAP
    local = OptimizedTransition().plan(req).local
    t = np.linspace(req.t0, req.t1, 30001)
    state = flat_to_state(vehicle_positions(req.vrb.state(t), local), np.zeros((3, t.size, 3)), req.vehicle)
    peak = float(np.max(np.linalg.norm(state.body_rate_radps, axis=-1)))
    assert peak > 100 * TOLERANCE  # the swap turns the vehicles: the limits below bind

    def with_limit(radps):
        return dataclasses.replace(req, vehicle=dataclasses.replace(req.vehicle, max_body_rate_radps=radps))

    # sound: wherever the certificate holds, the dense grid stays within the limit
    for factor in (0.9, 0.99, 1.0, 1.01, 1.05, 1.2):
        r = with_limit(factor * peak)
        if certify_window(r.vrb, local, r.vehicle, r.vehicle_names(), r.check_rate_hz, None) is not None:
            assert peak <= factor * peak + TOLERANCE, factor
    holds = with_limit(1.2 * peak)
    assert certify_window(holds.vrb, local, holds.vehicle, holds.vehicle_names(), holds.check_rate_hz, None) is not None

    def no_sampling(*a, **k):
        raise AssertionError("the grid was sampled where the certificate holds")

    monkeypatch.setattr(paths, "check_actuators", no_sampling)
    assert paths.recheck(holds, local) == []
    monkeypatch.setattr(paths, "check_actuators", check_actuators)

    breaks = with_limit(0.9 * peak)
    problems = paths.recheck(breaks, local)
    grid = np.linspace(breaks.t0, breaks.t1, int(np.ceil(breaks.duration_s * breaks.check_rate_hz)) + 1)
    sampled = flat_to_state(vehicle_positions(req.vrb.state(grid), local), np.zeros((3, grid.size, 3)), breaks.vehicle)
    over = np.linalg.norm(sampled.body_rate_radps, axis=-1) > 0.9 * peak + TOLERANCE  # (T, N)
    named = {p.split(":")[0] for p in problems if "body_rate_radps" in p}
    assert named == {breaks.names[n] for n in np.flatnonzero(over.any(axis=0))} and named
