import numpy as np
import yaml
from conftest import PROBLEMS, assert_ulp_close

from vrbopt import parse_show, solve_show
from vrbopt.formation import assign_slots


def test_rigid_during_holds(paper_result):
    r = paper_result
    p = r.samples.position[0]  # (T, N, 3)
    t = r.samples.t
    for ph in r.phases:
        if ph.phase.kind != "hold":
            continue
        inside = (t >= ph.phase.start_s) & (t <= ph.phase.end_s)
        d = np.linalg.norm(p[inside][:, :, None] - p[inside][:, None, :], axis=-1)
        assert np.max(np.abs(d - d[0])) < 1e-9
        slots = ph.step.start_local
        assert np.allclose(d[0], np.linalg.norm(slots[:, None] - slots[None], axis=-1), atol=1e-9)


def test_world_position_is_vrb_plus_rotated_slot(paper_result):
    r = paper_result
    s = r.samples
    local = r.local(s.t)  # (T, N, 3)
    expected = s.vrb.position[0][:, None, :] + np.einsum("tij,tnj->tni", s.vrb.rotation[0], local)
    assert np.max(np.abs(s.position[0] - expected)) < 1e-9


def test_vehicle_derivatives_against_finite_differences(paper_result):
    """Theorem 2 through a transition (r moving) and a hold, every order to snap."""
    from vrbopt.sampling import evaluate

    r = paper_result
    tr = next(p for p in r.phases if p.phase.kind == "transition")
    t = np.linspace(tr.phase.start_s + 0.1, tr.phase.end_s - 0.1, 9)
    t = np.concatenate([t, [3.3, 5.7]])
    h = 1e-4
    pc = evaluate(r.vrb, r.local, t).position
    pp = evaluate(r.vrb, r.local, t + h).position
    pm = evaluate(r.vrb, r.local, t - h).position
    for k in range(1, 5):
        fd = (pp[k - 1] - pm[k - 1]) / (2 * h)
        assert np.max(np.abs(fd - pc[k])) < 1e-5 * (1 + np.max(np.abs(pc[k]))), k


def test_c4_through_every_switch(paper_result):
    assert paper_result.diagnostics.switch_jump < 1e-10
    # and the local plan's derivatives 1..4 vanish at both ends of each transition
    for ph in paper_result.phases:
        if ph.phase.kind == "transition":
            for t in (ph.phase.start_s, ph.phase.end_s):
                for k in range(1, 5):
                    for side in ("left", "right"):
                        assert np.max(np.abs(paper_result.local(t, k, side=side))) < 1e-9


def test_assignment_ignores_listing_order():
    rng = np.random.default_rng(0)
    current = rng.normal(size=(12, 3))
    goal = rng.normal(size=(12, 3))
    slot = assign_slots(current, goal)
    perm = rng.permutation(12)
    slot_p = assign_slots(current[perm], goal)
    assert np.array_equal(slot_p, slot[perm])
    # a symmetric tie (square to the same square) resolves the same way in any order
    sq = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]], float)
    rot = sq @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float).T  # rotated by 90 degrees
    base = rot[assign_slots(sq, rot)]
    for _ in range(5):
        p = rng.permutation(4)
        assert np.array_equal(rot[assign_slots(sq[p], rot)], base[p])


def test_same_flight_with_vehicles_listed_in_another_order():
    data = yaml.safe_load((PROBLEMS / "paper_airshow.yaml").read_text())
    a = solve_show(parse_show(data))
    data["team"] = data["team"][::-1]
    b = solve_show(parse_show(data))
    names_a, names_b = a.show.vehicle_names, b.show.vehicle_names
    order = [names_b.index(n) for n in names_a]
    # the same flight to a few ulps (conftest.ULPS), not bit for bit: the vehicles sit at other
    # places of the arrays, and matrix products round by position on some CPUs
    assert_ulp_close(a.samples.position[:, :, :, :], b.samples.position[:, :, order, :], "position")
