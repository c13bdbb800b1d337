"""Retiming: the time warp and its spec rewrite, the smallest stretch on certified verdicts, pins,
--fastest, the shortest feasible transition, and the command's outputs and exit codes."""

import csv
import json

import numpy as np
import pytest
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.flatness import flat_to_state
from vrbopt.formation import vehicle_positions
from vrbopt.pipeline import solve_show
from vrbopt.retime import MAX_STRETCH, STRETCH_TOL, Search, Timeline, changes, retime, rewrite
from vrbopt.spec import load_show, parse_show, parse_text

#: Two Crazyflies swap rows in 1 s while hovering: the swap turns them faster than 90 deg/s (its
#: peak is about 132 deg/s), nothing else comes near a limit.
QUICK = """\
# Two Crazyflies swap rows quickly while hovering: too fast for the body-rate limit
format: vrbopt-show/1
name: quick_swap
vehicle:
  preset: crazyflie
  max_body_rate_dps: 90   # the limit under test
team:
  - {name: a, clearance_m: 0.1, slot: 0}
  - {name: b, clearance_m: 0.1, slot: 1}
formations:
  row: [[0, -0.3, 0], [0, 0.3, 0]]
  column: [[-0.3, 0, 0], [0.3, 0, 0]]
keyframes:
  - t_s: 0
    position_m: [0, 0, 1]
    euler_deg: [0, 0, 0]
  - t_s: 5     # on the beat
    position_m: [0, 0, 1]
    euler_deg: [0, 0, 0]
  - t_s: 9
    position_m: [0, 0, 1]
    euler_deg: [0, 0, 0]
sequence:
  - {hold: row, duration_s: 1.5}
  - {transition: column, duration_s: 1.0, method: optimized}   # too quick
  - {hold: column, duration_s: 6.5}
"""
PINNED = QUICK.replace("  - t_s: 5     # on the beat\n", "  - t_s: 5     # on the beat\n    pin: true\n")
LIMIT_RADPS = np.radians(90.0)
#: The bisection's tolerance on a factor, as it shows in a margin: a quantity that scales with at
#: most the 4th power of the time (rotor forces follow the snap) moves by 4x the relative step.
MARGIN_TOL = 4 * STRETCH_TOL


def peak_body_rate(text: str, n: int = 40001) -> float:
    """The largest body rate of a solved spec on a dense grid: the flatness map at n instants, an
    oracle beside the certificate (which bounds it between samples)."""
    result = solve_show(parse_show(parse_text(text, "spec")))
    t = np.linspace(result.vrb.start, result.vrb.end, n)
    pos = vehicle_positions(result.vrb.state(t), result.local)
    state = flat_to_state(pos, np.zeros((3,) + pos.shape[1:3]), result.show.vehicle)
    return float(np.max(np.linalg.norm(state.body_rate_radps, axis=-1)))


def test_the_warp_moves_events_keeps_pins_and_scales_derivatives_by_the_power_of_their_order():
    data = parse_text(PINNED, "spec")
    line = Timeline.of(data)
    assert line.t.tolist() == [0, 1.5, 2.5, 5, 9] and line.pinned.tolist() == [True, False, False, True, False]
    # the transition (segment 1) twice as long: between the pins the others give back 1 s alike
    f = line.layout({1: 2.0})
    assert f[1] == 2.0 and f[3] == 1.0 and f[0] == f[2] == pytest.approx(1 - 1.0 / 4.0)
    assert line.warp(f).tolist() == pytest.approx([0, 1.125, 3.125, 5, 9])
    assert line.warp(f)[3] == 5.0  # a pin keeps its exact time
    assert line.layout({0: 3.0, 1: 3.0}) is None  # 7.5 s of 5 s between the pins: no room
    # after the last pin the show grows: nothing before it moves
    assert line.warp(line.layout({3: 1.5})).tolist() == [0, 1.5, 2.5, 5, 11]
    # a keyframe's derivatives: order k over s^k, s the geometric mean of its segments' factors
    data = parse_text(QUICK, "spec")
    data["keyframes"][1]["velocity"] = {"x": 1.0, "yaw": 8.0}
    data["keyframes"][1]["acceleration"] = {"z": 0.5}
    edits = changes(data, Timeline.of(data), np.array([1.0, 1.0, 4.0, 1.0]))  # s = sqrt(4 * 1) = 2 at keyframe 1
    assert edits[("keyframes", 1, "velocity", "x")] == "0.5" and edits[("keyframes", 1, "velocity", "yaw")] == "4"
    assert edits[("keyframes", 1, "acceleration", "z")] == "0.125"
    assert edits[("keyframes", 1, "t_s")] == "12.5" and edits[("keyframes", 2, "t_s")] == "16.5"
    assert edits[("sequence", 2, "duration_s")] == "14"  # 2.5 s stretched 4x, then the 4 s after it
    assert ("sequence", 0, "duration_s") not in edits and ("keyframes", 0, "t_s") not in edits


def test_the_rewrite_changes_only_the_edited_numbers():
    text = PINNED
    out = rewrite(text, {("sequence", 1, "duration_s"): "1.25", ("keyframes", 2, "t_s"): "9.25"})
    old, new = text.splitlines(), out.splitlines()
    assert len(old) == len(new)
    differ = [(a, b) for a, b in zip(old, new) if a != b]
    assert differ == [("  - t_s: 9", "  - t_s: 9.25"),
                      ("  - {transition: column, duration_s: 1.0, method: optimized}   # too quick",
                       "  - {transition: column, duration_s: 1.25, method: optimized}   # too quick")]


def test_a_body_rate_breach_in_one_transition_is_retimed_by_the_smallest_stretch_of_that_transition():
    assert peak_body_rate(QUICK) > 1.3 * LIMIT_RADPS  # it breaks the limit as given
    search = Search(QUICK, "quick.yaml")
    found = retime(search)
    assert not found.original.passed and found.passed and not found.reason
    f = found.chosen.factors
    # only the transition's segment changed; the holds keep their durations
    assert f[1] > 1.0 and np.all(f[[0, 2, 3]] == 1.0), f
    data = parse_text(found.chosen.text, "retimed")
    assert [s["duration_s"] for s in data["sequence"]][::2] == [1.5, 6.5]
    # certified: the binding limit is the body rate, at or above zero and within the tolerance
    limits = found.chosen.result.diagnostics.extremes
    margin = limits["body_rate_radps"].margin
    assert 0.0 <= margin <= MARGIN_TOL * LIMIT_RADPS, margin
    # the oracle agrees: within the limit on a dense grid, and a slightly shorter swap breaks it
    assert peak_body_rate(found.chosen.text) <= LIMIT_RADPS + 1e-9
    shorter = QUICK.replace("duration_s: 1.0,", f"duration_s: {(f[1] / (1 + 2 * STRETCH_TOL)):.6f},").replace(
        "- {hold: column, duration_s: 6.5}", f"- {{hold: column, duration_s: {7.5 - f[1] / (1 + 2 * STRETCH_TOL):.6f}}}")
    assert peak_body_rate(shorter) > LIMIT_RADPS
    # the failed transition's own shortest duration: about the same stretch
    (t,) = found.transitions
    assert t.phase == 1 and t.outcome.startswith("failed") and t.shortest_s is not None
    assert abs(t.shortest_s / f[1] - 1.0) <= 2 * STRETCH_TOL


def test_pinned_keyframes_keep_their_times_and_the_others_between_the_pins_give_the_time_back():
    found = retime(Search(PINNED, "pinned.yaml"))
    assert found.passed
    data = parse_text(found.chosen.text, "retimed")
    assert [k["t_s"] for k in data["keyframes"]] == [0, 5, 9]
    durations = [s["duration_s"] for s in data["sequence"]]
    assert durations[1] > 1.0 and durations[0] < 1.5 and durations[2] < 6.5
    assert sum(durations) == pytest.approx(9.0, abs=1e-9)
    assert found.chosen.factors[3] == 1.0  # after the pin: untouched


def test_fastest_shrinks_a_show_with_slack_until_a_limit_binds(tmp_path):
    slack = QUICK.replace("max_body_rate_dps: 90", "max_body_rate_dps: 200")
    spec = tmp_path / "slack.yaml"
    spec.write_text(slack)
    out = tmp_path / "fast"
    assert main(["retime", str(spec), "--fastest", "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "retime.json").read_text())
    assert report["passed"] and report["duration_s"]["new"] < 9.0
    assert 0.0 <= report["binding"]["fraction_of_scale"] <= MARGIN_TOL
    assert json.loads((out / "diagnostics.json").read_text())["passed"]
    with open(out / "retime.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["field"] for r in rows][:3] == ["keyframes[0].t_s", "keyframes[1].t_s", "keyframes[2].t_s"]
    assert float(rows[2]["new"]) == pytest.approx(report["duration_s"]["new"])
    assert load_show(out / "retimed.yaml").keyframe_times_s[-1] == pytest.approx(report["duration_s"]["new"])


def test_fastest_on_the_paper_show_is_shorter_passes_and_binds(tmp_path):
    out = tmp_path / "fastest"
    assert main(["retime", str(PROBLEMS / "paper_airshow.yaml"), "--fastest", "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "retime.json").read_text())
    assert report["duration_s"]["new"] < 0.9 * 71.0
    assert 0.0 <= report["binding"]["fraction_of_scale"] <= MARGIN_TOL
    diagnostics = json.loads((out / "diagnostics.json").read_text())
    assert diagnostics["passed"]


def test_no_stretch_fixes_a_show_below_the_floor_exit_3_naming_what_fails(tmp_path, capsys):
    spec = tmp_path / "low.yaml"
    spec.write_text(QUICK.replace("max_body_rate_dps: 90", "max_body_rate_dps: 1000")
                    .replace("  - t_s: 5     # on the beat\n    position_m: [0, 0, 1]",
                             "  - t_s: 5     # on the beat\n    position_m: [0, 0, -0.5]"))
    out = tmp_path / "low"
    assert main(["retime", str(spec), "--out", str(out), "--quiet"]) == 3
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("RETIME FAILED: quick_swap: no stretch up to") and "height_m" in first, first
    report = json.loads((out / "retime.json").read_text())
    assert not report["passed"] and max(s["factor"] for s in report["segments"]) == MAX_STRETCH


def test_solve_retime_of_a_passing_show_is_its_solve(tmp_path):
    spec = PROBLEMS / "two_vehicle.yaml"
    assert main(["solve", str(spec), "--out", str(tmp_path / "plain"), "--quiet", "--no-timings"]) == 0
    assert main(["solve", str(spec), "--retime", "--out", str(tmp_path / "re"), "--quiet", "--no-timings"]) == 0
    for name in ("setpoints.csv", "vrb.csv", "plan.json", "diagnostics.json"):
        assert (tmp_path / "plain" / name).read_bytes() == (tmp_path / "re" / name).read_bytes(), name
    assert (tmp_path / "re" / "retimed.yaml").read_text() == spec.read_text()


def test_bad_input_to_retime_is_exit_2_and_writes_nothing(tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    spec.write_text(QUICK.replace("duration_s: 6.5", "duration_s: 7.5"))
    out = tmp_path / "never"
    assert main(["retime", str(spec), "--out", str(out)]) == 2
    assert "sequence: durations add up to 10 s" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_fastest_with_a_pin_shrinks_only_after_it():
    slack = PINNED.replace("max_body_rate_dps: 90", "max_body_rate_dps: 400")
    found = retime(Search(slack, "slack.yaml"), fastest=True)
    assert found.original.passed and found.passed
    data = parse_text(found.chosen.text, "retimed")
    assert [k["t_s"] for k in data["keyframes"]][:2] == [0, 5] and data["keyframes"][2]["t_s"] < 9
    assert found.chosen.factors[:3].tolist() == [1.0, 1.0, 1.0] and found.chosen.factors[3] < 1.0


def test_a_spec_with_problems_is_refused_before_any_solve():
    from vrbopt.errors import SpecError

    with pytest.raises(SpecError, match="durations add up"):
        Search(QUICK.replace("duration_s: 6.5", "duration_s: 7.5"), "bad.yaml")
