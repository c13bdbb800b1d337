"""What a user reads agrees with the verdict, tolerances scale with what rounding leaves, and
awkward but legal inputs are read as typed or refused with a message, never a traceback."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import time
from fractions import Fraction

import numpy as np
import pytest
import yaml
from conftest import PROBLEMS, ROOT

from vrbopt import make_problem, pipeline, solve
from vrbopt.checks import TOLERANCE, distinct
from vrbopt.clearance import certify_clearance
from vrbopt.cli import _parser, main
from vrbopt.enclosure import IJet
from vrbopt.polynomial import PiecewisePolynomial

HOVER = {  # two vehicles hovering at 1.5 m: every limit is far, so only what a test adds can fail
    "format": "vrbopt-show/1", "name": "hover", "vehicle": {"preset": "hummingbird", "max_acceleration_mps2": 20.0},
    "team": [{"name": "a", "clearance_m": 0.1, "slot": 0}, {"name": "b", "clearance_m": 0.1, "slot": 1}],
    "formations": {"low": [[0, -0.3, 0], [0, 0.3, 0]], "high": [[0, -0.3, 0.005], [0, 0.3, 0.005]]},
    "keyframes": [{"t_s": 0, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]},
                  {"t_s": 12, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]}],
    "sequence": [{"hold": "low", "duration_s": 4}, {"transition": "high", "duration_s": 0.1, "method": "straight"},
                 {"hold": "high", "duration_s": 7.9}],
}


def write(tmp_path, data, name="spec.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


# ------------------------------------------------------------------ switch continuity
@pytest.mark.parametrize("climb_m, duration_s", [(0.005, 0.1), (0.001, 0.05)])
def test_short_flyable_transitions_pass(tmp_path, capsys, climb_m, duration_s):
    """5 mm in 0.1 s and 1 mm in 0.05 s: their end snap is zero analytically; what floating point
    leaves of it grows like distance / T^4 (1e-9 relative failed them before)."""
    data = copy.deepcopy(HOVER)
    data["formations"]["high"] = [[0, -0.3, climb_m], [0, 0.3, climb_m]]
    data["sequence"][1]["duration_s"] = duration_s
    data["sequence"][2]["duration_s"] = 8.0 - duration_s
    code = main(["solve", str(write(tmp_path, data)), "--out", str(tmp_path / "out"), "--workers", "1"])
    out = capsys.readouterr().out
    assert code == 0, out
    diag = json.loads((tmp_path / "out" / "diagnostics.json").read_text())
    assert not [v for v in diag["violations"] if v["quantity"].startswith("switch_jump")]


@pytest.mark.parametrize("order", [0, 4])
def test_a_one_percent_jump_at_a_switch_still_fails(paper_result, order):
    """A jump of 1 % of the transition's own scale (its travel, or its peak snap) in one vehicle's
    position or snap at the first switch is a violation naming that vehicle, order and time."""
    r = paper_result
    local = r.local
    switch = r.phases[1].phase.start_s
    s = int(local.piece_index(np.array([switch]))[0])  # the first piece of the transition
    h = local.durations[s]
    coeffs = local.coefficients.copy()
    end = r.phases[1].phase.end_s
    t = np.linspace(switch, end, 401)
    if order == 0:
        scale = float(np.max(np.linalg.norm(local(end, side="left") - local(switch), axis=-1)))
        coeffs[s, 0, 0, 0] += 0.01 * scale
    else:
        scale = float(np.max(np.abs(local(t, 4))))
        coeffs[s, 4, 0, 0] += 0.01 * scale * h**4 / 24.0  # snap at tau = 0 is 24 c_4 / h^4
    broken = PiecewisePolynomial(local.breaks, coeffs)
    _, violations = pipeline._switch_continuity(r.vrb, broken, r.phases, list(r.show.vehicle_names))
    names = {(v.vehicle, v.quantity, v.time_s) for v in violations}
    quantity = f"switch_jump_{pipeline._ORDERS[order]}"
    assert (r.show.vehicle_names[0], quantity, switch) in names, names
    _, clean = pipeline._switch_continuity(r.vrb, local, r.phases, list(r.show.vehicle_names))
    assert clean == []


# Time budgets below are this process's CPU time, not wall time: another job on the machine must
# not fail them (the work here runs in this process: --workers 1 or no workers started).


# ------------------------------------------------------------------ summaries and reports
def _failing_paper(tmp_path):
    text = (PROBLEMS / "paper_airshow.yaml").read_text()
    text = text.replace("{transition: tri_xy, duration_s: 3}", "{transition: tri_xy, duration_s: 0.3}")
    text = text.replace("{hold: line_y, duration_s: 8}", "{hold: line_y, duration_s: 10.7}")
    path = tmp_path / "fail.yaml"
    path.write_text(text)
    return path


def test_summary_extremes_include_the_violations(tmp_path, capsys):
    code = main(["solve", str(_failing_paper(tmp_path)), "--out", str(tmp_path / "out"), "--workers", "1"])
    out = capsys.readouterr().out
    assert code == 3 and out.startswith("CHECKS FAILED")
    diag = json.loads((tmp_path / "out" / "diagnostics.json").read_text())
    worst = {}
    for v in diag["violations"]:
        if v["quantity"] in diag["certified_between_samples"]:
            worst[v["quantity"]] = min(worst.get(v["quantity"], np.inf), -abs(v["value"] - v["limit"]))
    assert worst
    for q, margin in worst.items():  # the reported certified extreme is at least as bad as every violation
        assert diag["certified_between_samples"][q]["margin"] <= margin + 1e-12, q
    lines = [line for line in out.splitlines() if line.startswith("worst body_rate_radps")]
    assert lines and "BROKEN" in lines[0] and "above the upper limit" in lines[0]
    assert all(("above the" in line or "below the" in line) for line in out.splitlines() if line.startswith("violation:")
               and "free_fall" not in line and "heading_singular" not in line)


def test_a_lower_limit_is_named_as_such(tmp_path, capsys):
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    rotor = [line for line in capsys.readouterr().out.splitlines() if line.startswith("worst rotor_force_n")][0]
    assert "above the lower limit 0.05" in rotor and "margin" not in rotor  # 1.1 N is 1.06 N above 0.05 N


def test_figures_never_round_a_failing_value_onto_its_limit():
    a, b = distinct(0.19999985, 0.2, 4)
    assert a != b and float(a) < 0.2
    assert distinct(-3.9e-10, 0.0) == ("0", "0")  # within the tolerance: printed as its limit
    a, b = distinct(1.0 - 2e-9, 1.0)
    assert a != b


def test_every_report_of_a_failing_export_says_it_failed(tmp_path, capsys):
    spec = _failing_paper(tmp_path)
    for fmt, report in (("skybrush", "skybrush_report.json"), ("crazyflie", "crazyflie_report.json")):
        out = tmp_path / fmt
        assert main(["export", str(spec), "--format", fmt, "--out", str(out), "--workers", "1"]) == 3
        data = json.loads((out / report).read_text())
        assert data["passed"] is False and data["plan"]["passed"] is False
        assert data["violations"] and {v["source"] for v in data["violations"]} >= {"plan"}
    capsys.readouterr()


def test_clearance_episodes_are_when_the_pair_is_too_close():
    """Two vehicles pass through each other on one 10 s piece: d(t) = 2 |t - 5|, too close
    (under 0.6 m) for |t - 5| < 0.3 only, not for the whole piece."""
    coeffs = np.zeros((1, 2, 2, 3))
    coeffs[0, 0, 0, 0], coeffs[0, 1, 0, 0] = -5.0, 10.0  # x_a = t - 5 on tau = t / 10
    coeffs[0, 0, 1, 0], coeffs[0, 1, 1, 0] = 5.0, -10.0  # x_b = 5 - t
    local = PiecewisePolynomial(np.array([0.0, 10.0]), coeffs)
    rep = certify_clearance(local, np.array([0.3, 0.3]), ["a", "b"])
    (v,) = rep.violations
    exact = 0.5 * (0.6 - TOLERANCE)  # where 2 |t - 5| = limit - tolerance
    assert v.start_s == pytest.approx(5.0 - exact, abs=1e-9) and v.end_s == pytest.approx(5.0 + exact, abs=1e-9)
    assert v.value == pytest.approx(0.0, abs=1e-6)


# ------------------------------------------------------------------ inputs
def test_yaml_1_1_booleans_are_the_names_typed(tmp_path):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    text = yaml.safe_dump(data).replace("side_by_side", "off").replace("in_line", "yes")
    path = tmp_path / "bools.yaml"
    path.write_text(text)
    assert main(["validate", str(path)]) == 0
    from vrbopt import load_show

    show = load_show(path)
    assert set(show.formations) == {"off", "yes"} and {p.formation for p in show.phases} == {"off", "yes"}


def test_a_rate_that_leaves_a_phase_unsampled_is_refused(tmp_path, capsys):
    t0 = time.process_time()
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "o"), "--rate", "0.05"]) == 2
    assert "--rate: 0.05 Hz leaves fewer than 2 setpoint samples in sequence[1]" in capsys.readouterr().err
    data = copy.deepcopy(HOVER)
    data["sequence"][1]["duration_s"] = 1e-9
    data["sequence"][2]["duration_s"] = 8.0 - 1e-9
    assert main(["export", str(write(tmp_path, data)), "--format", "crazyflie", "--out", str(tmp_path / "o")]) == 2
    assert "lengthen the phase" in capsys.readouterr().err
    assert time.process_time() - t0 < 20.0 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("degree", [7, 9, 11, 13, 15])
def test_the_bounded_min_snap_solves_feasible_dips_at_every_degree(degree):
    """Keyframes that touch the floor between climbs: the unbounded spline sags below it; the
    bounded one never fails (Clarabel did at degree 9-15 in the monomial basis) and holds the floor
    and the keyframes to the checks' tolerance."""
    rng = np.random.default_rng(degree)
    for _ in range(6):
        t = np.cumsum(np.r_[0.0, rng.uniform(0.3, 5.0, 5)])
        z = np.abs(rng.normal(0.0, 1.0, 6))
        z[[0, -1]] = 0.0
        z[rng.integers(1, 5)] = 0.0
        traj = solve(make_problem(t, z[:, None], degree=degree, lower=np.array([0.0]))).trajectory
        tt = np.linspace(t[0], t[-1], 20001)
        assert traj(tt)[:, 0].min() >= -TOLERANCE
        assert np.max(np.abs(traj(t)[:, 0] - z)) <= TOLERANCE


def test_keyframes_the_floor_cannot_hold_are_bad_input(tmp_path, capsys):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["keyframes"][2]["position_m"][2] = -0.1
    assert main(["solve", str(write(tmp_path, data)), "--out", str(tmp_path / "o")]) == 2
    assert "keyframes[2].position_m: z = -0.1 m is below spline.floor_z_m" in capsys.readouterr().err
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["keyframes"][2]["position_m"][2] = 0.0
    data["keyframes"][2]["velocity"] = {"z": -0.5}
    assert main(["solve", str(write(tmp_path, data)), "--out", str(tmp_path / "o")]) == 2
    assert "keyframes[2].velocity.z" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_huge_angle_finishes_within_the_hostile_input_budget(tmp_path, capsys):
    text = (PROBLEMS / "two_vehicle.yaml").read_text().replace("euler_deg: [0, 0, 120]", "euler_deg: [0, 0, 999999]")
    path = tmp_path / "yaw.yaml"
    path.write_text(text)
    t0 = time.process_time()
    assert main(["solve", str(path), "--out", str(tmp_path / "o"), "--workers", "1"]) == 3
    assert time.process_time() - t0 < 20.0
    assert capsys.readouterr().out.startswith("CHECKS FAILED")


def test_names_differing_only_in_case_are_refused_for_every_format(tmp_path, capsys):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["team"][0]["name"], data["team"][1]["name"] = "UAV1", "uav1"
    spec = write(tmp_path, data)
    for fmt in ("skybrush", "crazyflie"):
        assert main(["export", str(spec), "--format", fmt, "--out", str(tmp_path / fmt)]) == 2
        assert "differs only in case" in capsys.readouterr().err


# ------------------------------------------------------------------ rigour
def test_interval_products_hold_the_exact_value_under_cancellation():
    """(x + t)(1 - y t) with x y = 1 - 2^-54 exactly: the t coefficient is 1 - x y = 2^-54, but the
    floating-point product rounds x y to 1 and the sum to 0. A radius scaled by the result (0)
    excluded the exact value; scaled by the operands it holds it."""
    x, y = 1 + 2.0**-27, 1 - 2.0**-27
    a = IJet(np.array([x, 1.0]), np.zeros(2))
    b = IJet(np.array([1.0, -y]), np.zeros(2))
    p = a * b
    exact = Fraction(x) * Fraction(-y) + 1
    assert p.c[1] == 0.0 and exact == Fraction(1, 2**54)
    assert abs(Fraction(p.c[1]) - exact) <= Fraction(p.r[1])


# ------------------------------------------------------------------ help
def test_every_option_has_help_and_help_shows_exit_codes():
    parser = _parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, command in sub.choices.items():
        for action in command._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{name} {action.option_strings[0]} has no help"
        text = command.format_help()
        assert "exit codes:" in text and "example:" in text and f"vrbopt {name}" in text
    assert "exit codes:" in parser.format_help()


# ------------------------------------------------------------------ caps (slow)
@pytest.mark.slow
def test_a_team_at_the_cap_validates_within_2_gb(tmp_path):
    from vrbopt.spec import MAX_VEHICLES

    n, side = MAX_VEHICLES - 1, 142
    data = {"format": "vrbopt-show/1", "name": "big", "vehicle": {"preset": "crazyflie"},
            "team": [{"name": f"v{i}", "clearance_m": 0.1, "slot": i} for i in range(n)],
            "formations": {"g": [[0.5 * (i % side), 0.5 * (i // side), 0.0] for i in range(n)],
                           "h": [[0.5 * (i % side), 0.0, 0.5 * (i // side)] for i in range(n)]},
            "keyframes": [{"t_s": 0, "position_m": [0, 0, 1], "euler_deg": [0, 0, 0]},
                          {"t_s": 10, "position_m": [0, 0, 1], "euler_deg": [0, 0, 0]}],
            "sequence": [{"hold": "g", "duration_s": 10}], "output": {"rate_hz": 10, "check_rate_hz": 10}}
    path = write(tmp_path, data)
    code = ("import resource, sys; from vrbopt.cli import main; c = main(['validate', sys.argv[1]]); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(c)")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=600,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.split()[-1]) * 1024 < 2e9


@pytest.mark.slow
def test_a_spec_at_the_size_cap_parses_and_validates_in_30_s(tmp_path):
    from vrbopt.spec import MAX_SPEC_BYTES

    def spec_text(n):
        kf = [{"t_s": 0.5 * i, "position_m": [0.001 * i, 0.5, 1.0 + 0.1 * (i % 7)],
               "euler_deg": [0, 0, 1.5 * (i % 11)], "velocity": {"x": 0.1, "y": 0.0}} for i in range(n)]
        data = copy.deepcopy(HOVER)
        data.update(keyframes=kf, sequence=[{"hold": "low", "duration_s": 0.5 * (n - 1)}],
                    output={"rate_hz": 2, "check_rate_hz": 10})
        return yaml.dump(data, Dumper=yaml.CSafeDumper, default_flow_style=None, width=200)

    per = len(spec_text(2000).encode()) / 2000  # bytes a keyframe
    n = int(MAX_SPEC_BYTES / per)
    text = spec_text(n)
    while len(text.encode()) > MAX_SPEC_BYTES:  # the largest such spec under the cap
        n = int(n * 0.99)
        text = spec_text(n)
    assert len(text.encode()) > 0.97 * MAX_SPEC_BYTES
    path = tmp_path / "big.yaml"
    path.write_text(text)
    t0 = time.process_time()
    assert main(["validate", str(path)]) == 0
    assert time.process_time() - t0 < 30.0


def test_only_the_bounded_axes_go_through_the_qp_solver():
    """With a floor on z that binds, x keeps the exact banded optimum (Clarabel meets equalities
    only to ~1e-9), and z holds the floor."""
    t = np.array([0.0, 5.0, 15.0, 20.0])
    values = np.array([[0.0, 0.0], [1.0, 3.0], [2.0, 3.0], [0.0, 0.0]])
    derivs = np.full((4, 1, 2), np.nan)
    derivs[1, 0, 1] = derivs[2, 0, 1] = 0.0  # level at 5 and 15 s: the unbounded z sags below 0
    lower = np.array([np.nan, 0.0])
    bounded = solve(make_problem(t, values, derivs, lower=lower))
    free = solve(make_problem(t, values, derivs), "banded")
    assert bounded.backend == "clarabel"
    assert np.array_equal(bounded.trajectory.coefficients[..., 0], free.trajectory.coefficients[..., 0])
    tt = np.linspace(0.0, 20.0, 20001)
    assert free.trajectory(tt)[:, 1].min() < -0.1 and bounded.trajectory(tt)[:, 1].min() >= -TOLERANCE
