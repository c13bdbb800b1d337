"""The real vehicle in the verdict: clearance ellipsoids (downwash), motion limits, drag in the
feed-forward, the VRB kept in a box, and the plan flown in closed loop within its clearance."""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml

from vrbopt import parse_show, solve_show
from vrbopt.certificate import certify_limits
from vrbopt.checks import check_actuators
from vrbopt.cli import main
from vrbopt.flatness import GRAVITY_MPS2, flat_to_state
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.sampling import evaluate, sample_times
from vrbopt.sim.closed_loop import SimulationSettings, simulate
from vrbopt.sim.disturbances import Disturbances
from vrbopt.sim.metrics import summary
from vrbopt.vehicle import PRESETS, MotionLimits, preset
from vrbopt.vrb import VrbTrajectory


def pair(slots, keyframes=None, vehicle=None, sequence=None, team=None):
    """Two (or more) Crazyflies with horizontal radius 0.1 m holding ``slots`` for 20 s."""
    n = len(slots)
    return {
        "format": "vrbopt-show/1", "name": "real", "vehicle": vehicle or {"preset": "crazyflie"},
        "team": team or [{"name": f"cf{i + 1}", "clearance_m": 0.1, "slot": i} for i in range(n)],
        "formations": {"f": slots},
        "keyframes": keyframes or [{"t_s": 0, "position_m": [0, 0, 1.0], "euler_deg": [0, 0, 0]},
                                   {"t_s": 20, "position_m": [0, 0, 1.0], "euler_deg": [0, 0, 0]}],
        "sequence": sequence or [{"hold": "f", "duration_s": 20}],
    }


def run(tmp_path, data, capsys, name="spec.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    code = main(["solve", str(path), "--out", str(tmp_path / (name + ".out")), "--force"])
    return code, capsys.readouterr().out


def ellipsoid_ratio(p: np.ndarray, i: int, j: int, a: float, c: float) -> np.ndarray:
    """The independent oracle: (dx^2 + dy^2) / a^2 + dz^2 / c^2 of world positions p (T, N, 3)."""
    d = p[:, i] - p[:, j]
    return (d[:, 0] ** 2 + d[:, 1] ** 2) / a**2 + d[:, 2] ** 2 / c**2


# ------------------------------------------------------------------------------ clearance ellipsoids
def test_a_stack_breaks_the_vertical_radius_and_a_row_does_not(tmp_path, capsys):
    """Two Crazyflies 0.21 m apart vertically for 20 s break the downwash radius (0.15 m each:
    0.30 m for the pair); 0.21 m apart horizontally they keep the 0.2 m horizontal one."""
    code, out = run(tmp_path, pair([[0, 0, 0], [0, 0, 0.21]]), capsys, "stack.yaml")
    assert code == 3 and "separation_m = 0.21" in out and "limit 0.3" in out
    assert "0.21 m vertical: the vertical radius binds" in out and "from 0.000 s to 20.000 s" in out
    code, out = run(tmp_path, pair([[0, 0, 0], [0.21, 0, 0]]), capsys, "row.yaml")
    assert code == 0, out


def test_a_rolling_row_fails_where_it_stacks(tmp_path):
    """Four Crazyflies 0.25 m apart in a row along y; the VRB rolls 90 degrees (the row becomes a
    stack) and back. The episodes match, to the check resolution, the times where an oracle
    sampled densely from the world positions finds a pair inside its ellipsoid."""
    data = pair([[0, -0.375, 0], [0, -0.125, 0], [0, 0.125, 0], [0, 0.375, 0]],
                keyframes=[{"t_s": 0, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                           {"t_s": 10, "position_m": [0, 0, 1.5], "euler_deg": [90, 0, 0]},
                           {"t_s": 20, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]}])
    result = solve_show(parse_show(data))
    bad = result.diagnostics.clearance.violations
    assert {v.vehicle for v in bad} == {"cf1-cf2", "cf2-cf3", "cf3-cf4"}
    t = np.linspace(0.0, 20.0, 200_001)  # 0.1 ms
    p = evaluate(result.vrb, result.local, t).position[0]
    inside = ellipsoid_ratio(p, 0, 1, 0.2, 0.3) < 1.0
    first, last = t[np.argmax(inside)], t[inside.size - 1 - np.argmax(inside[::-1])]
    v = next(v for v in bad if v.vehicle == "cf1-cf2")
    assert v.start_s == pytest.approx(first, abs=2e-4) and v.end_s == pytest.approx(last, abs=2e-4)
    assert v.time_s == pytest.approx(10.0, abs=1e-3) and v.binds == "vertical"
    assert v.value == pytest.approx(0.25, abs=1e-9) and v.limit == pytest.approx(0.3, abs=1e-9)
    # the worst margin reported is the oracle's: 0.25 m against 0.30 m
    assert result.diagnostics.clearance.margin_m == pytest.approx(-0.05, abs=1e-6)


def test_a_graze_between_samples_of_the_ellipsoid_is_found():
    """A pair passing 1 mm inside its vertical clearance for a few milliseconds between check
    samples: the certificate names it, the samples alone would not."""
    # vehicle 2 swings vertically past vehicle 1 at 0.299 m: z(t) = 0.299 + 2000 (t - 1.0011)^2
    # on [0.9, 1.1] s (in the piece's tau: t = 0.9 + 0.2 tau)
    t_star, t0, h = 1.0011, 0.9, 0.2
    P = np.polynomial.polynomial
    z = P.polyadd([0.299], 2000.0 * P.polypow([t0 - t_star, h], 2))
    coeffs = np.zeros((1, 3, 2, 3))
    coeffs[0, :, 1, 2] = z
    local = PiecewisePolynomial(np.array([t0, t0 + h]), coeffs)
    from vrbopt.clearance import certify_clearance
    names = ["a", "b"]
    rep = certify_clearance(local, np.array([0.1, 0.1]), names, np.array([0.15, 0.15]))
    assert [v.vehicle for v in rep.violations] == ["a-b"]
    v = rep.violations[0]
    assert v.value == pytest.approx(0.299, abs=1e-9) and v.time_s == pytest.approx(t_star, abs=1e-6)
    grid = t0 + np.arange(101) / 500.0
    assert (np.abs(local(grid)[:, 1, 2]) >= 0.3 - 1e-9).all()  # every sample is outside
    # as a sphere of the horizontal radius the same flight is fine
    assert not certify_clearance(local, np.array([0.1, 0.1]), names).violations


def test_transitions_route_around_a_neighbour_instead_of_under_it(tmp_path, capsys):
    """cf1 crosses 0.25 m above cf2: straight lines keep the 0.2 m sphere but break the 0.3 m
    vertical clearance; the vector field and the NLP, in the ellipsoid's metric, go around."""
    base = pair([[-0.6, 0, 0.25], [0, 0, 0]])
    base["formations"]["b"] = [[0.6, 0, 0.25], [0, 0, 0]]
    base["keyframes"][1]["t_s"] = 8
    got = {}
    for method in ("straight", "vector_field", "optimized"):
        data = copy.deepcopy(base)
        data["sequence"] = [{"hold": "f", "duration_s": 2},
                            {"transition": "b", "duration_s": 4, "method": method, "assignment": "keep"},
                            {"hold": "b", "duration_s": 2}]
        got[method] = run(tmp_path, data, capsys, f"{method}.yaml")
    assert got["straight"][0] == 3 and "vertical radius binds" in got["straight"][1]
    assert got["vector_field"][0] == 0, got["vector_field"][1]
    assert got["optimized"][0] == 0 and "optimized: optimal" in got["optimized"][1], got["optimized"][1]
    # spheres (the vertical radius set to the horizontal one): the straight crossing passes
    sphere = copy.deepcopy(base)
    sphere["team"] = [{"name": f"cf{i + 1}", "clearance": {"horizontal_m": 0.1, "vertical_m": 0.1}, "slot": i}
                      for i in range(2)]
    sphere["sequence"] = [{"hold": "f", "duration_s": 2},
                          {"transition": "b", "duration_s": 4, "method": "straight", "assignment": "keep"},
                          {"hold": "b", "duration_s": 2}]
    assert run(tmp_path, sphere, capsys, "sphere.yaml")[0] == 0


def test_a_preset_without_a_downwash_radius_keeps_spheres():
    """The hummingbird has no vertical radius: ``clearance: {horizontal_m}`` and ``clearance_m``
    give one sphere and the same diagnostics, and a spec's vertical radius makes an ellipsoid."""
    team = [{"name": "u1", "clearance_m": 0.3, "slot": 0}, {"name": "u2", "clearance_m": 0.3, "slot": 1}]
    data = pair([[0, 0, 0], [0, 0, 0.7]], vehicle={"preset": "hummingbird"}, team=team)
    a = parse_show(data)
    data["team"] = [{"name": m["name"], "clearance": {"horizontal_m": 0.3}, "slot": m["slot"]} for m in team]
    b = parse_show(data)
    assert a.clearance_vertical_m is None and b.clearance_vertical_m is None
    ra, rb = solve_show(a), solve_show(b)
    assert ra.diagnostics.clearance == rb.diagnostics.clearance and ra.diagnostics.passed
    data["team"][1]["clearance"]["vertical_m"] = 0.5
    c = solve_show(parse_show(data))
    assert not c.diagnostics.passed and c.diagnostics.clearance.limit_m == pytest.approx(0.8)


def test_clearance_keys_are_checked():
    data = pair([[0, 0, 0], [1, 0, 0]])
    data["team"][0] = {"name": "cf1", "slot": 0}
    with pytest.raises(Exception, match="exactly one of 'clearance_m' or 'clearance"):
        parse_show(data)


# ------------------------------------------------------------------------------------ motion limits
def test_a_climb_the_keyframes_did_not_ask_for_fails_and_a_box_keeps_it_in(tmp_path, capsys):
    """Sparse hover keyframes (0, 4, 30, 34 s) make the min-snap VRB climb tens of metres between
    them: a warning used to be all; now the climb and descent speeds fail it. With
    ``spline.box_m`` the VRB stays inside (certified: the ceiling of a preset or a geofence at
    the box's top passes) and the show passes."""
    data = pair([[-0.3, 0, 0], [0.3, 0, 0]],
                keyframes=[{"t_s": t, "position_m": [0, 0, z], "euler_deg": [0, 0, 0]}
                           for t, z in ((0, 0), (4, 2), (30, 2), (34, 0))],
                sequence=[{"hold": "f", "duration_s": 34}])
    data["spline"] = {"floor_z_m": 0.0}
    code, out = run(tmp_path, data, capsys, "hover.yaml")
    assert code == 3 and "climb_mps" in out and "descent_mps" in out
    data["spline"]["box_m"] = {"min_m": [-1, -1, 0], "max_m": [1, 1, 2.5]}
    data["geofence"] = {"min_m": [-2, -2, -0.1], "max_m": [2, 2, 2.5]}
    code, out = run(tmp_path, data, capsys, "boxed.yaml")
    assert code == 0, out
    result = solve_show(parse_show(data))
    assert result.diagnostics.extremes["geofence_z_m"].value <= 2.5 + 1e-9


def test_a_keyframe_outside_the_box_is_refused():
    data = pair([[-0.3, 0, 0], [0.3, 0, 0]])
    data["spline"] = {"box_m": {"min_m": [-1, -1, 0], "max_m": [1, 1, 0.5]}}
    with pytest.raises(Exception, match=r"keyframes\[0\].position_m: z = 1 m is outside spline.box_m"):
        parse_show(data)


def test_the_ceiling_and_the_geofence_fail_the_show(tmp_path, capsys):
    data = pair([[-0.3, 0, 0], [0.3, 0, 0]], vehicle={"preset": "crazyflie", "ceiling_m": 0.9})
    code, out = run(tmp_path, data, capsys, "ceiling.yaml")
    assert code == 3 and "altitude_m = 1 at" in out and "above the upper limit 0.9" in out
    data = pair([[-0.3, 0, 0], [0.3, 0, 0]])
    data["geofence"] = {"min_m": [-0.2, -1, 0], "max_m": [1, 1, 3]}
    code, out = run(tmp_path, data, capsys, "fence.yaml")
    assert code == 3 and "cf1: geofence_x_m = -0.3" in out and "below the lower limit -0.2" in out


def test_a_speed_peak_between_samples_is_certified():
    """x(t) = V t - 100 (t - t*)^3 / 3 on [0, 20 ms]: the speed peaks at V = limit + 1e-5 m/s at
    t* = 10.7 ms, 0.7 ms from the nearest check sample, where it is 3.9e-5 m/s lower: the grid
    passes it, the certificate does not."""
    limit, t_star, h = 3.0, 0.0107, 0.02
    speed = limit + 1e-5
    P = np.polynomial.polynomial
    x = P.polysub([0.0, speed], (100.0 / 3.0) * P.polypow([-t_star, 1.0], 3))
    coeffs = np.zeros((1, 4, 6))
    coeffs[0, :, 0] = x * h ** np.arange(4)
    coeffs[0, 0, 2] = 1.0
    vrb = VrbTrajectory(PiecewisePolynomial(np.array([0.0, h]), coeffs))
    local = PiecewisePolynomial(np.array([0.0, h]), np.zeros((1, 1, 1, 3)))
    veh = replace(preset("crazyflie"), motion=MotionLimits(max_speed_xy_mps=limit), drag_nspm=0.0)
    t = sample_times(0.0, h, 500.0)
    s = evaluate(vrb, local, t, veh)
    _, on_grid = check_actuators(t, s.state, veh, ["a"], s.position)
    assert not [v for v in on_grid if v.quantity == "speed_xy_mps"]
    cert = certify_limits(vrb, local, veh, ["a"], 500.0, None)
    (v,) = [v for v in cert.violations if v.quantity == "speed_xy_mps"]
    assert v.time_s == pytest.approx(t_star, abs=1e-4) and v.value > limit


def test_every_preset_has_motion_limits_and_skybrush_gets_them(tmp_path):
    for name, veh in PRESETS.items():
        m = veh.motion
        assert None not in (m.max_speed_xy_mps, m.max_climb_mps, m.max_descent_mps, m.max_acceleration_mps2), name
    from vrbopt.outputs.skyc import validation
    show = parse_show(pair([[0, 0, 0], [1, 0, 0]]))
    got = validation(show, 2.0, [0.2])
    assert got == {"maxAltitude": 3, "minDistance": 0.2, "maxVelocityXY": 3.0, "maxVelocityZ": 1.5,
                   "maxVelocityZUp": 2.0, "maxAccelerationXY": 5.0, "maxAccelerationZ": 5.0}
    show = parse_show(pair([[0, 0, 0], [1, 0, 0]], vehicle={"preset": "hummingbird"}))
    assert validation(show, 2.0, [0.2])["maxAltitude"] == 120.0


# --------------------------------------------------------------------------------------------- drag
def test_the_thrust_carries_the_drag_and_drag_zero_is_the_old_map():
    """At constant velocity v the rotors hold m g e_z + d v (an independent oracle); with
    drag 0 the thrust is m |p'' + g e_z| to the last bit."""
    veh = preset("hummingbird")
    position = np.zeros((5, 1, 1, 3))
    position[1, 0, 0] = [4.0, -2.0, 1.0]
    state = flat_to_state(position, np.zeros((3, 1, 1)), veh)
    force = veh.mass_kg * np.array([0, 0, GRAVITY_MPS2]) + veh.drag_nspm * position[1, 0, 0]
    assert state.thrust_n[0, 0] == pytest.approx(np.linalg.norm(force), rel=1e-14)
    assert np.allclose(state.rotation[0, 0, :, 2], force / np.linalg.norm(force), rtol=0, atol=1e-15)
    rng = np.random.default_rng(3)
    position = rng.normal(size=(5, 40, 2, 3))
    still = replace(veh, drag_nspm=0.0)
    state = flat_to_state(position, rng.normal(size=(3, 40, 2)), still)
    acc = position[2] + np.array([0, 0, GRAVITY_MPS2])
    assert np.array_equal(state.thrust_n, still.mass_kg * np.sqrt(acc[..., 0] * acc[..., 0] + acc[..., 1] * acc[..., 1]
                                                                   + acc[..., 2] * acc[..., 2]))


FAST = {  # two Hummingbirds dashing 50 m in 16 s, 7.05 m/s at the peak (the limit is 8 m/s)
    "format": "vrbopt-show/1", "name": "dash", "vehicle": {"preset": "hummingbird"},
    "team": [{"name": "u1", "clearance_m": 0.3, "slot": 0}, {"name": "u2", "clearance_m": 0.3, "slot": 1}],
    "formations": {"f": [[0, -0.35, 0], [0, 0.35, 0]]},
    "keyframes": [{"t_s": 0, "position_m": [0, 0, 2], "euler_deg": [0, 0, 0]},
                  {"t_s": 16, "position_m": [50, 0, 2], "euler_deg": [0, 0, 0]}],
    "sequence": [{"hold": "f", "duration_s": 16}],
}


@pytest.mark.parametrize("case", ["fast", "rolling_stack_free", "over"])
def test_what_solve_passes_the_closed_loop_flies_within_its_clearance(case):
    """With the preset's drag in the plant and no other disturbance, a show that passes is flown
    within its clearance (ellipsoids included), millimetres from the plan; without drag in the
    plan the fast one strays 84 mm."""
    if case == "fast":
        data = copy.deepcopy(FAST)
    elif case == "rolling_stack_free":  # a row rolling 90 degrees with room for the downwash
        data = pair([[0, -0.5, 0], [0, 0, 0], [0, 0.5, 0]],
                    keyframes=[{"t_s": 0, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                               {"t_s": 6, "position_m": [1, 0, 1.5], "euler_deg": [90, 0, 0]},
                               {"t_s": 12, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]}],
                    sequence=[{"hold": "f", "duration_s": 12}])
    else:
        data = pair([[-0.6, 0, 0.25], [0, 0, 0]])
        data["formations"]["b"] = [[0.6, 0, 0.25], [0, 0, 0]]
        data["keyframes"][1]["t_s"] = 8
        data["sequence"] = [{"hold": "f", "duration_s": 2}, {"transition": "b", "duration_s": 4, "method": "optimized",
                                                               "assignment": "keep"}, {"hold": "b", "duration_s": 2}]
    result = solve_show(parse_show(data))
    assert result.diagnostics.passed
    sim = simulate(result, SimulationSettings(control_rate_hz=200.0, disturbances=Disturbances()))
    rep = summary(sim, result.show)
    assert rep["passed"], rep["failures"]
    assert sim.position_error_m.max() < 1e-3
    if case == "fast":  # the plan without drag, flown by the same vehicle: the error drag makes
        old = solve_show(replace(result.show, vehicle=replace(result.show.vehicle, drag_nspm=0.0)))
        strayed = simulate(old, SimulationSettings(control_rate_hz=200.0, disturbances=Disturbances(drag_nspm=0.15)))
        assert strayed.position_error_m.max() > 0.05


def test_diagnostics_name_the_offsets_and_the_binding_radius(tmp_path, capsys):
    code, _ = run(tmp_path, pair([[0, 0, 0], [0.05, 0, 0.2]]), capsys, "close.yaml")
    diag = json.loads((tmp_path / "close.yaml.out" / "diagnostics.json").read_text())
    (v,) = [v for v in diag["violations"] if v["quantity"] == "separation_m"]
    assert code == 3 and v["binding_radius"] == "vertical"
    assert v["horizontal_offset_m"] == pytest.approx(0.05) and v["vertical_offset_m"] == pytest.approx(0.2)
    # |d| = 0.2062 m against the ellipsoid's radius along d: 1 / sqrt((0.05/0.2)^2 + (0.2/0.3)^2) |d| / |d|...
    d = np.hypot(0.05, 0.2)
    radius = d / np.sqrt((0.05 / 0.2) ** 2 + (0.2 / 0.3) ** 2)
    assert v["value"] == pytest.approx(d, abs=1e-9) and v["limit"] == pytest.approx(radius, abs=1e-9)


def test_a_gap_of_50_ms_beside_gaps_of_100_s_fails_on_the_climb(tmp_path, capsys):
    """Keyframes at 2 m with one 0.05 s gap beside 100 s gaps: the min-snap VRB swings up tens of
    metres between them. It used to pass with a warning; now the climb (and descent) fail it."""
    data = pair([[-0.5, 0, 0], [0.5, 0, 0]], vehicle={"preset": "hummingbird"},
                team=[{"name": "u1", "clearance_m": 0.3, "slot": 0}, {"name": "u2", "clearance_m": 0.3, "slot": 1}],
                keyframes=[{"t_s": t, "position_m": [0, 0, z], "euler_deg": [0, 0, 0]}
                           for t, z in ((0, 2), (100, 2), (100.05, 2.2), (200, 2))],
                sequence=[{"hold": "f", "duration_s": 200}])
    code, out = run(tmp_path, data, capsys, "gap.yaml")
    assert code == 3 and "u1: climb_mps" in out and "above the upper limit 3" in out


def test_the_exports_certify_the_flown_pieces_against_the_ellipsoids(tmp_path, capsys):
    """Two Crazyflies 0.25 m apart vertically: both exports' flown trajectories break the
    vertical radius, and their reports say so."""
    path = tmp_path / "stack.yaml"
    path.write_text(yaml.safe_dump(pair([[0, 0, 0], [0, 0, 0.25]])))
    for fmt, report in (("skybrush", "skybrush_report.json"), ("crazyflie", "crazyflie_report.json")):
        out = tmp_path / fmt
        assert main(["export", str(path), "--format", fmt, "--out", str(out)]) == 3
        rep = json.loads((out / report).read_text())
        flown = [v for v in rep["violations"] if v["source"] == "flown" and v["quantity"] == "separation_m"]
        assert flown and flown[0]["binding_radius"] == "vertical", (fmt, rep["violations"][:2])
        assert flown[0]["vertical_offset_m"] == pytest.approx(0.25, abs=1e-3)
    capsys.readouterr()
