"""The verdict: OK only when every vehicle, at every instant, stays above the floor, within every
limit and every pair's clearance, continuous through the switches, with every transition solved.
Each test is a case that used to pass or fail wrongly."""

import copy
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml
from conftest import PROBLEMS

from vrbopt import parse_show, solve_show
from vrbopt.certificate import certify_limits
from vrbopt.checks import TOLERANCE
from vrbopt.clearance import certify_clearance
from vrbopt.cli import main
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.sampling import sample_times
from vrbopt.vehicle import MotionLimits, preset
from vrbopt.vrb import VrbTrajectory

#: The hummingbird without motion limits or drag: the synthetic flights below fall and dip on
#: purpose, built where the thrust without drag vanishes.
STILL = replace(preset("hummingbird"), motion=MotionLimits(), drag_nspm=0.0)

#: Two 0.5 kg vehicles on a line, 0.6 m clearance, a hover at 1.5 m between take-off and landing.
PAIR = {
    "format": "vrbopt-show/1", "name": "pair", "vehicle": {"preset": "hummingbird"},
    "team": [{"name": "a", "clearance_m": 0.3, "slot": 0}, {"name": "b", "clearance_m": 0.3, "slot": 1}],
    "formations": {"line": [[-1.0, 0, 0], [1.0, 0, 0]], "turned": [[0, -1.0, 0], [0, 1.0, 0]]},
    "keyframes": [{"t_s": 0, "position_m": [0, 0, 0], "euler_deg": [0, 0, 0]},
                  {"t_s": 3, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                  {"t_s": 9, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                  {"t_s": 12, "position_m": [0, 0, 0], "euler_deg": [0, 0, 0]}],
    "sequence": [{"hold": "line", "duration_s": 4}, {"transition": "turned", "duration_s": 4},
                 {"hold": "turned", "duration_s": 4}],
}


def spec(change=None) -> dict:
    data = copy.deepcopy(PAIR)
    if change:
        change(data)
    return data


def run(tmp_path, data, command="solve"):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    return main([command, str(path), "--out", str(out)]), out


def test_the_pair_show_passes(tmp_path, capsys):
    code, out = run(tmp_path, spec())
    assert code == 0 and capsys.readouterr().out.startswith("OK: pair: every check passed")


def test_a_vehicle_below_the_ground_fails_naming_vehicle_time_and_depth(tmp_path, capsys):
    def below(d):  # vehicle a's slot hangs 0.5 m under the VRB, which starts and ends on the ground
        d["formations"]["line"][0][2] = -0.5
        d["formations"]["turned"][0][2] = -0.5
    code, out = run(tmp_path, spec(below))
    first = capsys.readouterr().out.splitlines()[0]
    assert code == 3 and first.startswith("CHECKS FAILED") and "height_m" in first
    v = [v for v in json.loads((out / "diagnostics.json").read_text())["violations"] if v["quantity"] == "height_m"]
    assert {x["vehicle"] for x in v} == {"a"} and v[0]["limit"] == 0.0
    assert min(x["value"] for x in v) == pytest.approx(-0.5, abs=1e-6)  # the depth: 0.5 m below
    # the floor can be moved or turned off explicitly
    assert run(tmp_path, spec(lambda d: (below(d), d.update(ground_z_m=-0.6))))[0] == 0
    assert run(tmp_path, spec(lambda d: (below(d), d.update(ground_z_m=None))))[0] == 0


def test_a_dip_below_the_floor_between_samples_is_found():
    """A VRB that dips 1 um below the floor for 1.4 ms, between two 500 Hz samples."""
    t_star, h, depth, curve = 1.001, 2.0, 1e-6, 2.0  # midway between the samples at 1.000 and 1.002 s
    # z(t) = curve (t - t*)^2 - depth, in tau = t / h: the samples see +1 um, the minimum is -1 um
    coeffs = np.zeros((1, 3, 6))
    coeffs[0, :, 2] = [curve * t_star**2 - depth, -2 * curve * t_star * h, curve * h**2]
    vrb = VrbTrajectory(PiecewisePolynomial(np.array([0.0, h]), coeffs))
    local = PiecewisePolynomial(np.array([0.0, h]), np.zeros((1, 1, 1, 3)))
    t = sample_times(0.0, h, 500.0)
    assert vrb.state(t).position[0][:, 2].min() >= depth * 0.99  # the grid sees no problem
    cert = certify_limits(vrb, local, STILL, ["a"], 500.0, 0.0)
    assert [v.quantity for v in cert.violations] == ["height_m"] and cert.violations[0].vehicle == "a"
    dip = cert.violations[0]
    assert dip.value == pytest.approx(-depth, rel=1e-3) and abs(dip.time_s - t_star) < 1e-5


def test_a_one_millisecond_transition_is_a_named_violation(tmp_path, capsys):
    def fast(d):  # 0.28 m in 1 ms: setpoints at 2 kHz (two samples in the phase, the least accepted)
        d["formations"]["turned"] = [[-1.0, 0, 0.28], [1.0, 0, 0.28]]
        d["output"] = {"rate_hz": 2000, "check_rate_hz": 2000}
        d["sequence"] = [{"hold": "line", "duration_s": 5.0005}, {"transition": "turned", "duration_s": 0.001,
                                                                   "method": "straight"},
                         {"hold": "turned", "duration_s": 6.9985}]
    code, out = run(tmp_path, spec(fast))
    assert code == 3 and capsys.readouterr().out.startswith("CHECKS FAILED")
    diag = json.loads((out / "diagnostics.json").read_text())
    inside = [v for v in diag["violations"] if 5.0005 - 1e-9 <= v["time_s"] <= 5.0015 + 1e-9]
    assert {v["vehicle"] for v in inside} == {"a", "b"}
    # thrust breaks its limit, and where the thrust direction passes through zero (free fall) the
    # attitude and rotor forces are undefined: named as such
    quantities = {v["quantity"] for v in inside}
    assert "thrust_n" in quantities and quantities & {"rotor_force_n", "free_fall"}, quantities


def test_a_stalled_transition_fails_the_show_and_is_named_first(tmp_path, capsys):
    def swap(d):  # head-on swap through the vector field: it stalls
        d["sequence"][1] = {"transition": "line", "duration_s": 4, "method": "vector_field", "assignment": [1, 0]}
        d["sequence"][2] = {"hold": "line", "duration_s": 4}
    code, _ = run(tmp_path, spec(swap))
    first = capsys.readouterr().out.splitlines()[0]
    assert code == 3 and first.startswith("CHECKS FAILED") and "transition 1 (vector_field) stalled" in first
    code, _ = run(tmp_path, spec(swap), command="compare")
    assert code == 3 and capsys.readouterr().out.startswith("CHECKS FAILED")


def test_a_head_on_swap_can_be_asked_for_and_is_solved(tmp_path):
    def swap(d):
        d["sequence"][1] = {"transition": "line", "duration_s": 4, "assignment": [1, 0]}
        d["sequence"][2] = {"hold": "line", "duration_s": 4}
    show = parse_show(spec(swap))
    result = solve_show(show)
    step = result.phases[1].step
    assert np.allclose(step.end_local, show.formations["line"][[1, 0]])  # a and b really swap
    assert result.phases[1].outcome.ok, result.phases[1].outcome
    assert result.diagnostics.passed and result.diagnostics.clearance.certified_m >= 0.6 - TOLERANCE
    # the default assignment would have made it a no-op, and "keep" keeps the slot indices
    swap_default = spec(lambda d: (swap(d), d["sequence"][1].pop("assignment")))
    assert np.allclose(solve_show(parse_show(swap_default)).phases[1].step.end_local, show.formations["line"])


def test_a_line_can_fly_through_itself(tmp_path):
    def line(d):
        d["team"] = [{"name": f"v{i}", "clearance_m": 0.3, "slot": i} for i in range(4)]
        d["formations"] = {"line": [[x, 0, 0] for x in (-1.5, -0.5, 0.5, 1.5)]}
        d["sequence"] = [{"hold": "line", "duration_s": 3}, {"transition": "line", "duration_s": 6, "assignment": [3, 2, 1, 0]},
                         {"hold": "line", "duration_s": 3}]
    result = solve_show(parse_show(spec(line)))
    assert result.phases[1].outcome.ok, result.phases[1].outcome
    assert result.diagnostics.passed, result.diagnostics.all_violations[:3]


def test_slots_exactly_at_the_clearance_are_valid_and_fly(tmp_path, capsys):
    def tight(d):  # 0.75 m apart for a 0.375 + 0.375 m clearance, one of them by a rounding hair
        d["team"][0]["clearance_m"] = d["team"][1]["clearance_m"] = 0.375
        d["formations"] = {"line": [[-0.375, 0, 0], [0.37499999999999994, 0, 0]],
                           "turned": [[-0.375, 0, 0.0], [0.375, 0, 0.0]]}
        d["sequence"][1]["method"] = "straight"
    code, out = run(tmp_path, spec(tight))
    assert code == 0, capsys.readouterr().out
    diag = json.loads((out / "diagnostics.json").read_text())
    assert diag["min_separation"]["certified_m"] == pytest.approx(0.75, abs=1e-12) and diag["violations"] == []


def test_the_pad_does_not_break_a_pair_at_its_clearance():
    """A pair 0.6 m apart (exactly its clearance) turning through 90 degrees: the padded NLP still
    solves it, with a modest detour, and the pair never comes closer than 0.6 m."""
    def at_clearance(d):
        d["formations"] = {"line": [[-0.3, 0, 0], [0.3, 0, 0]], "turned": [[0, -0.3, 0], [0, 0.3, 0]]}
    result = solve_show(parse_show(spec(at_clearance)))
    assert result.phases[1].outcome.ok and result.diagnostics.passed
    t = np.linspace(4.0, 8.0, 401)
    r = result.local(t)
    radius = np.linalg.norm(r[..., :2], axis=-1)  # the pair turns about the middle
    assert radius.max() < 0.3 + 0.15  # a modest detour, not a swing of metres
    assert result.diagnostics.clearance.certified_m >= 0.6 - TOLERANCE


def test_the_report_names_the_worst_margin_not_the_closest_pair():
    """a-b and a-c are both 0.6 m apart; a-c's limit is 0.5 m (fine), a-b's 0.7 m (broken)."""
    slots = np.array([[0.0, 0, 0], [0.6, 0, 0], [-0.6, 0, 0]])
    local = PiecewisePolynomial(np.array([0.0, 1.0]), slots[None, None])
    rep = certify_clearance(local, np.array([0.2, 0.5, 0.3]), ["a", "b", "c"])
    assert rep.pair == ("a", "b") and rep.limit_m == pytest.approx(0.7) and rep.margin_m == pytest.approx(-0.1)
    assert [v.vehicle for v in rep.violations] == ["a-b"]


def test_a_flip_in_free_fall_between_samples_is_named():
    """The thrust acceleration passes through zero 0.7 ms after a sample: the attitude flips,
    which the grid cannot see; the certificate names free fall or the body rate there."""
    t_star, h = 1.0007, 2.0
    # z'' = -g + 10 (t - t*): z = -g t^2 / 2 + 10 (t - t*)^3 / 6 + 5 (a smooth cubic in t)
    p = np.polynomial.polynomial
    z = p.polyadd(p.polyadd([5.0, 0.0, -9.81 / 2], p.polymul([10.0 / 6.0], p.polypow([-t_star, 1.0], 3))), [0.0])
    coeffs = np.zeros((1, 4, 6))
    coeffs[0, : z.size, 2] = z * h ** np.arange(z.size)
    vrb = VrbTrajectory(PiecewisePolynomial(np.array([0.0, h]), coeffs))
    local = PiecewisePolynomial(np.array([0.0, h]), np.zeros((1, 1, 1, 3)))
    cert = certify_limits(vrb, local, STILL, ["a"], 500.0, None)
    near = [v for v in cert.violations if abs(v.time_s - t_star) < 2e-3]
    assert near and {v.quantity for v in near} & {"free_fall", "body_rate_radps"}


def test_the_shipped_problems_keep_their_exit_codes():
    for name in ("paper_airshow", "two_vehicle", "fig8_transition"):
        assert main(["validate", str(PROBLEMS / f"{name}.yaml")]) == 0


def test_a_fallback_that_passes_is_ok_with_a_warning(tmp_path, capsys):
    def capped(d):  # one IPOPT iteration: the NLP cannot converge, its seed (the SCP paths) is flown
        d["transitions"] = {"optimized": {"max_iterations": 1}, "default_method": "optimized"}
    code, out = run(tmp_path, spec(capped))
    text = capsys.readouterr().out
    assert code == 0 and text.startswith("OK: pair: every check passed (transition 1 (optimized) fallback")
    assert "warning: transition 1 (optimized) fell back: to scp (IPOPT Maximum_Iterations_Exceeded)" in text
    diag = json.loads((out / "diagnostics.json").read_text())
    assert diag["transitions"][0]["outcome"] == "fallback" and diag["passed"]


def test_an_infeasible_vrb_floor_raises_the_degree_and_says_so(monkeypatch):
    """When the bounded QP is infeasible at the spec's degree, the next degrees are tried."""
    import vrbopt.pipeline as pipeline
    from vrbopt.errors import SolverError

    real = pipeline.solve

    def infeasible_below_9(problem):
        if problem.degree < 9:
            raise SolverError("min-snap (clarabel), axis 2: solver status infeasible")
        return real(problem)

    monkeypatch.setattr(pipeline, "solve", infeasible_below_9)
    data = spec(lambda d: d.update(spline={"floor_z_m": 0.0, "degree": 7}))
    result = solve_show(parse_show(data))
    assert result.vrb.coordinates.degree == 9
    assert any("degree raised from 7 to 9" in w for w in result.diagnostics.warnings)
    monkeypatch.setattr(pipeline, "solve", lambda p: (_ for _ in ()).throw(SolverError("infeasible")))
    with pytest.raises(SolverError):
        solve_show(parse_show(data))


def test_pinned_hover_keyframes_leave_the_spline_freedom_and_a_swing_is_named():
    """Velocity pinned at two hover keyframes 6 s apart: degree 7 has no free coefficient (the
    plain interpolant dips to -4.5 m between them); the default degree keeps freedom (less snap,
    a smaller dip), the excursion is warned about and the vehicles under the ground fail the show.
    Bounding the VRB (spline.floor_z_m) makes it fly."""
    from dataclasses import replace

    from vrbopt.spline import solve

    def pinned(d):
        for j in (1, 2):
            d["keyframes"][j]["velocity"] = {"x": 0, "y": 0, "z": 0, "roll": 0, "pitch": 0, "yaw": 0}
    show = parse_show(spec(pinned))
    assert show.vrb_problem.degree == 9
    result = solve_show(show)
    interpolant = solve(replace(show.vrb_problem, degree=7))
    assert result.vrb.solution.cost[2] < interpolant.cost[2]
    assert interpolant.trajectory(np.array([6.0]))[0, 2] < -4.0  # the swing the old default flew
    d = result.diagnostics
    assert d.vrb_excursion_m > 0.5 and any("bounding box" in w for w in d.warnings)
    assert not d.passed and {v.quantity for v in d.violations} >= {"height_m"}
    bounded = solve_show(parse_show(spec(lambda x: (pinned(x), x.update(spline={"floor_z_m": 0.0})))))
    assert bounded.diagnostics.passed, bounded.diagnostics.all_violations[:2]


@pytest.mark.parametrize("excess, broken", [(0.2 * TOLERANCE, False), (10 * TOLERANCE, True)])
def test_sampled_limits_use_the_one_tolerance(excess, broken):
    """A hovering vehicle whose rotors are each asked ``excess`` N beyond their maximum (the thrust 4x that): within the
    tolerance it passes, beyond it the rotor force and the thrust are named."""
    from dataclasses import replace

    from vrbopt.checks import check_actuators
    from vrbopt.flatness import flat_to_state

    veh = preset("hummingbird")
    veh = replace(veh, rotor_force_max_n=veh.mass_kg * 9.81 / 4 - excess)
    position = np.zeros((5, 1, 1, 3))
    state = flat_to_state(position, np.zeros((3, 1, 1)), veh)
    assert np.allclose(state.rotor_force_n, veh.mass_kg * 9.81 / 4, rtol=0, atol=1e-12)
    _, violations = check_actuators(np.zeros(1), state, veh, ["a"])
    assert sorted(v.quantity for v in violations) == (["rotor_force_n", "thrust_n"] if broken else [])


def test_a_team_failing_together_costs_the_sum_of_its_vehicles_and_gets_their_verdicts():
    """40 vehicles accelerate from rest at 1 .. 1.975 m/s^2, so each crosses the Crazyflie's 3 m/s
    horizontal speed limit at its own time (3 / a s): the team's certificate is the union of the
    certificates of each vehicle alone (same episodes, same values), and it evaluates exactly as
    many interval-vehicles as they do together (refining one vehicle does not re-evaluate the
    others; it used to cost pairs x team)."""
    h, n = 4.0, 40
    accel = 1.0 + np.arange(n) / n
    vrb_c = np.zeros((1, 1, 6))
    vrb_c[0, 0, 2] = 1.0
    vrb = VrbTrajectory(PiecewisePolynomial(np.array([0.0, h]), vrb_c))
    local_c = np.zeros((1, 3, n, 3))
    local_c[0, 2, :, 0] = 0.5 * accel * h**2  # x = a t^2 / 2 in tau = t / h
    local = PiecewisePolynomial(np.array([0.0, h]), local_c)
    cf = preset("crazyflie")
    names = [f"v{k:02d}" for k in range(n)]
    team = certify_limits(vrb, local, cf, names, 500.0, None)
    alone = [certify_limits(vrb, PiecewisePolynomial(local.breaks, local_c[:, :, k : k + 1]), cf, [names[k]], 500.0, None)
             for k in range(n)]
    want = sorted((v for c in alone for v in c.violations), key=lambda v: (v.vehicle, v.start_s))
    got = sorted(team.violations, key=lambda v: (v.vehicle, v.start_s))
    assert [(v.vehicle, v.quantity, v.bound) for v in got] == [(m, "speed_xy_mps", False) for m in names]
    for g, w, a in zip(got, want, accel):
        assert (g.vehicle, g.start_s, g.end_s) == (w.vehicle, w.start_s, w.end_s)
        assert g.value == pytest.approx(w.value, rel=1e-12) and g.value == pytest.approx(a * h, rel=1e-9)
        assert abs(g.start_s - 3.0 / a) < 4e-2  # the episode starts on the interval where it crosses
    assert team.intervals == sum(c.intervals for c in alone)


def test_the_windows_the_transitions_certified_are_the_show_certificates_own(paper_result):
    """The show's certificate takes the intervals of a transition that its method's re-check
    certified from that re-check: the same certificate as computing them again, the same
    intervals and violations, the worst margins at the same times and to rounding (the re-check
    evaluates its window in other row counts, which BLAS rounds differently on some CPUs: an ulp
    apart on an AMD EPYC with AVX-512)."""
    from vrbopt.certificate import certify_limits

    r = paper_result
    windows = [p.limit_window for p in r.phases if p.limit_window is not None]
    assert len(windows) == sum(p.outcome is not None for p in r.phases) == 5  # every transition's
    again = certify_limits(r.vrb, r.local, r.show.vehicle, list(r.show.vehicle_names), r.show.check_rate_hz,
                           r.show.ground_z_m)
    got = r.diagnostics.limits
    assert got.intervals == again.intervals and got.violations == again.violations
    assert got.worst.keys() == again.worst.keys()
    for name, m in got.worst.items():
        a = again.worst[name]
        assert (m.time_s, m.limit) == (a.time_s, a.limit), name
        assert m.value == pytest.approx(a.value, rel=1e-12, abs=1e-12) and m.margin == pytest.approx(a.margin, rel=1e-12,
                                                                                                     abs=1e-12), name
