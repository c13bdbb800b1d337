"""The SCP transition method: hard 3-D swaps solved and certified, the convexification sound, the
objective the integrated squared snap, the boundary conditions exact, failures named."""

import itertools

import numpy as np
import pytest
import yaml
from conftest import worst_ellipsoid

from vrbopt import parse_show, solve_show
from vrbopt.cli import main
from vrbopt.compare import compare_show, table
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.transitions import OutcomeKind, ScpTransition, TransitionRequest
from vrbopt.transitions.paths import local_paths
from vrbopt.transitions.scp import _Basis
from vrbopt.vehicle import preset
from vrbopt.vrb import VrbTrajectory

HOVER = VrbTrajectory(PiecewisePolynomial(np.array([0.0, 100.0]), np.array([[[0, 0, 2.0, 0, 0, 0]]], float)))


def cube_corners(side: float = 0.6) -> np.ndarray:
    return np.array(list(itertools.product((-side / 2, side / 2), repeat=3)))


def cube_swap_spec(method: str | None = None) -> dict:
    """8 Crazyflies at a cube's corners (0.6 m), each to the opposite corner in 4 s: every straight
    line meets the others at the centre."""
    corners = cube_corners().tolist()
    opposite = [corners.index([-c for c in p]) for p in corners]
    move = {"transition": "cube", "duration_s": 4, "assignment": opposite}
    if method:
        move["method"] = method
    return {"format": "vrbopt-show/1", "name": "cube_swap", "vehicle": {"preset": "crazyflie"},
            "team": [{"name": f"cf{i + 1}", "clearance_m": 0.1, "slot": i} for i in range(8)],
            "formations": {"cube": corners},
            "keyframes": [{"t_s": 0, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                          {"t_s": 12, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]}],
            "sequence": [{"hold": "cube", "duration_s": 4}, move, {"hold": "cube", "duration_s": 4}]}


def world_separation(request: TransitionRequest, local: PiecewisePolynomial, n: int = 20001) -> float:
    """The smallest pair value of the clearance metric as a fraction of the pair's clearance,
    sampled densely in the world frame (the hover VRB does not turn, so world offsets are local
    offsets): >= 1 keeps every ellipsoid."""
    flown = local(np.linspace(request.t0, request.t1, n)).transpose(1, 0, 2)  # (N, T, 3)
    c = request.clearance_m if request.clearance_vertical_m is None else request.clearance_vertical_m
    return float(np.sqrt(worst_ellipsoid(flown, request.clearance_m, c)[0]))


def crazyflie_request(a: np.ndarray, b: np.ndarray, duration: float) -> TransitionRequest:
    n = a.shape[0]
    return TransitionRequest(a, b, 1.0, 1.0 + duration, np.full(n, 0.1), tuple(f"v{i}" for i in range(n)), HOVER,
                             preset("crazyflie"), 500.0, np.full(n, 0.15))


def assert_boundary(request: TransitionRequest, local: PiecewisePolynomial) -> None:
    for t, slots in ((request.t0, request.start), (request.t1, request.goal)):
        assert np.allclose(local(np.array([t]))[0], slots, atol=1e-12)
        for k in range(1, 5):
            assert np.abs(local(np.array([t]), k)[0]).max() < 1e-7 * 10**k, k


def test_the_cube_corner_swap_solves_and_is_certified_exit_0(tmp_path, capsys):
    """The case nothing in vrbopt solved: the default method (scp) flies it, exit 0."""
    path = tmp_path / "cube.yaml"
    path.write_text(yaml.safe_dump(cube_swap_spec()))
    assert main(["solve", str(path), "--out", str(tmp_path / "out")]) == 0
    assert capsys.readouterr().out.startswith("OK: cube_swap: every check passed")


@pytest.mark.parametrize("case", ["cube", "sphere16", "head_on", "line4"])
def test_hard_swaps_keep_every_ellipsoid(case):
    if case == "cube":
        a = cube_corners()
        b, duration = -a, 4.0
    elif case == "sphere16":  # 16 points on a 0.6 m sphere, each to its antipode in 6 s
        k = np.arange(8) + 0.5
        phi, theta = np.arccos(1 - k / 8), np.pi * (1 + 5**0.5) * k
        top = 0.6 * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
        a = np.concatenate([top, -top])
        b, duration = -a, 6.0
    elif case == "head_on":
        a = np.array([[-0.5, 0, 0], [0.5, 0, 0]])
        b, duration = a[::-1].copy(), 4.0
    else:  # a line of 4 through itself
        a = np.array([[0.4 * (i - 1.5), 0, 0] for i in range(4)])
        b, duration = a[::-1].copy(), 4.0
    req = crazyflie_request(a, b, duration)
    plan = ScpTransition().plan(req)
    assert plan.outcome.kind is OutcomeKind.OK and plan.outcome.label == "converged", plan.outcome
    assert plan.outcome.iterations is not None and plan.outcome.iterations <= 15  # 4-12 measured, the cap 40
    assert world_separation(req, plan.local) >= 1.0 - 1e-9  # every pair outside its ellipsoid
    assert_boundary(req, plan.local)
    assert not req.certify(plan.local).violations


def test_a_linearised_row_implies_the_clearance():
    """The convexification is sound: any relative position on the kept side of a row's half-space
    keeps the metric's clearance (Cauchy-Schwarz in the ellipsoid's metric), for random
    linearisation points, directions of up and radii."""
    rng = np.random.default_rng(3)
    req = crazyflie_request(np.zeros((2, 3)), np.zeros((2, 3)), 4.0)
    method = ScpTransition()
    basis = _Basis.make(method.basis_degree, np.array([0.5]))
    for _ in range(200):
        e_bar = rng.normal(size=3) * rng.uniform(0.01, 1.0)
        up = rng.normal(size=3)
        up /= np.linalg.norm(up)
        paths = np.array([[e_bar, np.zeros(3)]])  # (K=1, N=2, 3)
        metric = (up[None, :], 1.0 - (req.pair_limits() / req.vertical_limits()) ** 2)
        k, i, j, normal, bound, _ = method._rows_at(req, basis, paths, metric, np.array([0]), np.array([0]), np.array([1]))
        m = np.eye(3) - metric[1][0, 1] * np.outer(up, up)
        for _ in range(20):  # points on or beyond the row's plane
            e = rng.normal(size=3)
            e += (bound[0] - normal[0] @ e + rng.uniform(0, 0.1)) * normal[0] / (normal[0] @ normal[0])
            assert np.sqrt(e @ m @ e) >= bound[0] * (1 - 1e-12)


def test_the_objective_is_the_integrated_squared_snap():
    """Against the trapezoid rule on the paths' own fourth derivative (an oracle that does not use
    the Gram matrix), for random coefficients."""
    rng = np.random.default_rng(1)
    req = TransitionRequest(rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), 0.0, 1.0, np.full(3, 0.1))
    method = ScpTransition()
    basis = _Basis.make(method.basis_degree, np.array([0.5]))
    coeffs = rng.normal(size=(3, 3, method.basis_degree + 1)) * 200.0
    t = np.linspace(0.0, 1.0, 400001)
    snap = lambda c: np.trapezoid(np.sum(local_paths(req, c, method.basis_degree)(t, 4) ** 2, axis=(1, 2)), t)  # noqa: E731
    assert method._objective(req, basis, coeffs) == pytest.approx(snap(coeffs) / snap(0 * coeffs), rel=1e-6)
    assert np.linalg.eigvalsh(basis.gram).min() > 0  # positive definite (exact quadrature)
    # the lone vehicle's closed form is the minimum: no perturbation lowers the objective
    best = -(req.goal - req.start)[:, :, None] * basis.free[None, None, :]
    for _ in range(20):
        assert method._objective(req, basis, best + rng.normal(size=best.shape)) > method._objective(req, basis, best)


def test_a_transition_too_fast_for_the_vehicle_is_a_named_failure():
    """Two 0.5 kg vehicles swapping head-on in 0.4 s with 0.6 m between them (Hummingbird)."""
    a = np.array([[-0.35, 0, 0], [0.35, 0, 0]])
    req = TransitionRequest(a, a[::-1].copy(), 1.0, 1.4, np.full(2, 0.3), ("v0", "v1"), HOVER, preset("hummingbird"))
    plan = ScpTransition().plan(req)
    assert plan.outcome.kind is OutcomeKind.FAILED and "thrust and tilt limits" in plan.outcome.reason, plan.outcome
    # ... and says how long the swap must last: at that duration the method succeeds, certified
    shortest = plan.info["shortest_duration_s"]
    assert shortest is not None and f"it succeeds in {shortest:.3g} s" in plan.outcome.reason
    slower = TransitionRequest(a, a[::-1].copy(), 1.0, 1.0 + shortest, np.full(2, 0.3), ("v0", "v1"), HOVER,
                               preset("hummingbird"))
    done = ScpTransition(estimate_duration=False).plan(slower)
    assert done.outcome.ok and not slower.certify(done.local).violations


def test_compare_shows_scp_beside_the_others():
    rows = compare_show(parse_show(cube_swap_spec()), ("straight", "scp"))
    text = "\n".join(table(rows))
    assert " iter " in text.splitlines()[0]
    scp = next(r for r in rows[0].rows if r.method == "scp")
    straight = next(r for r in rows[0].rows if r.method == "straight")
    assert scp.clearance_ok and not straight.clearance_ok and scp.iterations and scp.iterations > 0
    assert straight.iterations is None


def test_the_same_show_gives_the_same_paths():
    spec = cube_swap_spec("scp")
    one, two = solve_show(parse_show(spec)), solve_show(parse_show(spec))
    assert np.array_equal(one.local.coefficients, two.local.coefficients)


def test_a_hundred_vehicles_from_a_turned_grid_into_a_cube():
    """100 Crazyflies, a 10 x 10 grid (0.5 m) turned 45 degrees into a 5 x 5 x 4 cube (0.5 m) in
    5 s, Hungarian assignment: converged, certified, and every pair outside its ellipsoid on a
    dense independent check (z scaled by a / c makes the ellipsoid metric Euclidean)."""
    from scipy.spatial.distance import pdist

    from vrbopt.formation import assign_slots
    c45 = np.cos(np.pi / 4)
    grid = np.array([[(i - 4.5) * 0.5, (j - 4.5) * 0.5, 0.0] for j in range(10) for i in range(10)])
    grid = grid @ np.array([[c45, c45, 0], [-c45, c45, 0], [0, 0, 1.0]])
    cube = np.array([[(i - 2) * 0.5, (j - 2) * 0.5, (k - 1.5) * 0.5] for k in range(4) for j in range(5) for i in range(5)])
    req = crazyflie_request(grid, cube[assign_slots(grid, cube)], 5.0)
    plan = ScpTransition().plan(req)
    assert plan.outcome.ok, plan.outcome
    assert not req.certify(plan.local).violations
    assert_boundary(req, plan.local)
    t = np.linspace(req.t0, req.t1, 2001)
    r = plan.local(t) * np.array([1.0, 1.0, 0.1 / 0.15])  # equal radii: one scale for every pair
    assert min(pdist(x).min() for x in r) >= 0.2 * (1 - 1e-9)


def test_the_rows_pad_is_the_faded_pad():
    """paths.faded_pad for all rows at once equals the pad written out pair by pair here
    (ellipsoids, slots closer than the padded clearance at one end)."""
    from vrbopt.transitions.paths import PAD_FADE, faded_pad

    def one_pair(req, i, j, pad, tau):  # the definition, one pair at a time
        lim = req.clearance_m[i] + req.clearance_m[j]
        squash = 1.0 - (lim / req.vertical_limits()[i, j]) ** 2
        ups = req.up(np.array([req.t0, req.t1]))
        room = [float(np.clip(np.sqrt(max(e @ e - squash * (e @ u) ** 2, 0.0)) / lim - 1.0, 0.0, pad))
                for e, u in ((x[i] - x[j], u) for x, u in zip((req.start, req.goal), ups))]
        return np.minimum.reduce([np.full_like(tau, pad), room[0] + pad * tau / PAD_FADE,
                                  room[1] + pad * (1.0 - tau) / PAD_FADE])

    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 3)) * 0.3
    b = rng.normal(size=(6, 3)) * 0.3
    b[1] = b[0] + [0.2, 0.0, 0.0]  # at the horizontal clearance, inside the pad
    req = crazyflie_request(a, b, 4.0)
    tau = rng.uniform(0, 1, 40)
    for i, j in itertools.combinations(range(6), 2):
        got = faded_pad(req, np.full(tau.size, i), np.full(tau.size, j), 0.05, tau)
        assert np.allclose(got, one_pair(req, i, j, 0.05, tau), rtol=0, atol=1e-15)
        assert np.array_equal(faded_pad(req, i, j, 0.05, tau), got)  # one pair, many samples: the same
