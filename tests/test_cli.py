"""The command line and the spec: bad input classes, outputs, exit codes, reproducibility."""

import csv
import json

import numpy as np
import pytest
import yaml
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.outputs import SETPOINT_COLUMNS, vrb_columns

SMALL = PROBLEMS / "two_vehicle.yaml"


def small_spec() -> dict:
    return yaml.safe_load(SMALL.read_text())


def run(tmp_path, data_or_text, *extra, command="solve"):
    spec = tmp_path / "spec.yaml"
    spec.write_text(data_or_text if isinstance(data_or_text, str) else yaml.safe_dump(data_or_text))
    out = tmp_path / "out"
    args = [command, str(spec)] + (["--out", str(out)] if command == "solve" else []) + list(extra)
    return main(args), out


def mutate(fn):
    data = small_spec()
    fn(data)
    return data


BAD = {
    "unknown key": (lambda d: d["vehicle"].update(colour="red"), "vehicle.colour: unknown key"),
    "unknown top key": (lambda d: d.update(extra=1), "extra: unknown key"),
    "wrong type": (lambda d: d["team"][0].update(clearance_m="0.1"), "team[0].clearance_m"),
    "nan": (lambda d: d["keyframes"][1].update(position_m=[float("nan"), 0, 1]), "keyframes[1].position_m[0]"),
    "infinity": (lambda d: d["formations"]["in_line"][0].__setitem__(0, float("inf")), "formations.in_line[0][0]"),
    "non-increasing times": (lambda d: d["keyframes"][2].update(t_s=2.0), "keyframes[2].t_s"),
    "formation size": (lambda d: d["formations"]["in_line"].append([1, 1, 1]), "formations.in_line: has 3 slots"),
    "formation clearance": (lambda d: d["formations"].update(in_line=[[0, 0, 0], [0.15, 0, 0]]),
                            "formations.in_line: slots 0 and 1 are 0.15 m apart, clearance needs 0.2 m"),
    "unknown formation": (lambda d: d["sequence"][1].update(transition="nowhere"), "sequence[1].transition: unknown formation 'nowhere'"),
    "non-positive duration": (lambda d: d["sequence"][0].update(duration_s=0), "sequence[0].duration_s"),
    "span mismatch": (lambda d: d["sequence"][2].update(duration_s=4), "sequence: durations add up to 11 s, the keyframes span 12 s"),
    "duplicate vehicle": (lambda d: d["team"][1].update(name="cf1"), "team[1].name"),
    "slot taken": (lambda d: d["team"][1].update(slot=0), "team[1].slot"),
    "missing key": (lambda d: d.pop("keyframes"), "keyframes: missing"),
    "bad method": (lambda d: d["sequence"][1].update(method="teleport"), "sequence[1].method"),
    "unknown coordinate": (lambda d: d["keyframes"][1].update(velocity={"w": 1.0}), "keyframes[1].velocity.w: unknown key"),
    "wrong format": (lambda d: d.update(format="vrbopt-show/9"), "format"),
    "inertia shape": (lambda d: d["vehicle"].update(inertia_kgm2=[1e-5, 2e-5]), "vehicle.inertia_kgm2: give [Ixx, Iyy, Izz]"),
    "vehicle limits": (lambda d: d["vehicle"].update(rotor_force_max_n=0.01, rotor_force_min_n=0.02), "vehicle.rotor_force_max_n"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_names_the_place_and_writes_nothing(case, tmp_path, capsys):
    fn, expected = BAD[case]
    code, out = run(tmp_path, mutate(fn))
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err, err
    assert not out.exists()


def test_several_problems_are_all_reported_one_per_line(tmp_path, capsys):
    def fn(d):
        d["keyframes"][2]["t_s"] = 2.0
        d["sequence"][1]["transition"] = "nowhere"
        d["team"][1]["slot"] = 0
    code, _ = run(tmp_path, mutate(fn))
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and lines[0].startswith("invalid spec: ") and len(lines) >= 4


def test_duplicate_yaml_keys(tmp_path, capsys):
    text = SMALL.read_text().replace("name: two_vehicle", "name: two_vehicle\nname: again")
    code, out = run(tmp_path, text)
    err = capsys.readouterr().err
    assert code == 2 and "duplicate key 'name'" in err and not out.exists()


def test_missing_file(tmp_path, capsys):
    code = main(["solve", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "out")])
    assert code == 2 and "no such file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_bad_rate_flag(tmp_path, capsys):
    code, out = run(tmp_path, small_spec(), "--rate", "-5")
    assert code == 2 and "--rate" in capsys.readouterr().err and not out.exists()


def test_validate_ok(tmp_path, capsys):
    code, _ = run(tmp_path, small_spec(), command="validate")
    assert code == 0 and capsys.readouterr().out.startswith("OK:")


def test_solve_writes_the_four_outputs(tmp_path, capsys):
    code, out = run(tmp_path, small_spec())
    assert code == 0
    stdout = capsys.readouterr().out
    assert stdout.startswith("OK: two_vehicle: every check passed")
    assert sorted(p.name for p in out.iterdir()) == ["diagnostics.json", "manifest.json", "plan.json", "setpoints.csv", "vrb.csv"]
    with open(out / "setpoints.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == SETPOINT_COLUMNS
    body = np.array([[float(x) for i, x in enumerate(r) if i != 1] for r in rows[1:]])
    names = [r[1] for r in rows[1:]]
    assert len(rows) - 1 == 1201 * 2
    assert names[:4] == ["cf1", "cf2", "cf1", "cf2"]
    t = body[:, 0]
    assert np.all(np.diff(t) >= 0) and t[-1] == pytest.approx(12.0)
    # the first sample sits at rest on the ground: identity attitude, thrust = m g, equal rotors
    first = dict(zip([c for c in SETPOINT_COLUMNS if c != "vehicle"], body[0]))
    assert first["qw"] == pytest.approx(1.0) and first["qz"] == pytest.approx(0.0, abs=1e-12)
    assert first["thrust_n"] == pytest.approx(0.027 * 9.81, rel=1e-9)
    for f_ in ("f1_n", "f2_n", "f3_n", "f4_n"):
        assert first[f_] == pytest.approx(0.027 * 9.81 / 4, rel=1e-9)
    with open(out / "vrb.csv") as f:
        header = next(csv.reader(f))
    assert header == vrb_columns() and header[:7] == ["t_s", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad"]
    plan = json.loads((out / "plan.json").read_text())
    assert [p["kind"] for p in plan["phases"]] == ["hold", "transition", "hold"]
    assert plan["vehicle_model"]["mass_kg"] == 0.027 and len(plan["vehicle_model"]["rotors"]) == 4
    assert set(plan["phases"][1]["slots"]) == {"cf1", "cf2"}
    diag = json.loads((out / "diagnostics.json").read_text())
    assert diag["passed"] and diag["min_separation"]["certified_m"] >= 0.2
    assert set(diag["timings_s"]) >= {"vrb_spline", "transitions", "sampling_flatness_and_checks"}


def test_same_spec_gives_byte_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    assert run(a, small_spec(), "--no-timings")[0] == 0
    assert run(b, small_spec(), "--no-timings")[0] == 0
    for name in ("setpoints.csv", "vrb.csv", "plan.json", "diagnostics.json"):
        assert (a / "out" / name).read_bytes() == (b / "out" / name).read_bytes(), name


def test_actuator_violation_is_named_and_exit_code_3(tmp_path, capsys):
    def fn(d):  # a far, fast hop for a Crazyflie: its rotors cannot deliver it
        d["keyframes"][2]["position_m"] = [60.0, 40.0, 1.2]
    code, out = run(tmp_path, mutate(fn))
    stdout = capsys.readouterr().out
    assert code == 3 and stdout.startswith("CHECKS FAILED")
    diag = json.loads((out / "diagnostics.json").read_text())
    assert not diag["passed"]
    v = next(v for v in diag["violations"] if v["quantity"] == "rotor_force_n")
    assert v["vehicle"] in ("cf1", "cf2") and v["limit"] in (0.0, 0.144)
    assert (v["value"] > v["limit"]) if v["limit"] > 0 else (v["value"] < v["limit"])
    assert v["start_s"] <= v["time_s"] <= v["end_s"]
    assert "violation: " + v["message"] in stdout or len(diag["violations"]) > 20


def test_paper_show_outputs(tmp_path):
    out = tmp_path / "paper"
    code = main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out)])
    diag = json.loads((out / "diagnostics.json").read_text())
    assert code == 0 and diag["passed"]  # the shipped demo is a show that flies
    # an independent look at what was written: the hummingbird preset's limits (0.05..5 N per
    # rotor, 60 deg tilt) and the 0.6 m clearance hold on every row
    with open(out / "setpoints.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 7101 * 3
    forces = np.array([[float(r[f"f{i}_n"]) for i in range(1, 5)] for r in rows])
    assert forces.min() >= 0.05 and forces.max() <= 5.0
    quat = np.array([[float(r[c]) for c in ("qx", "qy", "qz", "qw")] for r in rows])
    tilt = np.arccos(np.clip(1.0 - 2.0 * (quat[:, 0] ** 2 + quat[:, 1] ** 2), -1.0, 1.0))  # angle of body z from world z
    assert tilt.max() <= np.radians(60.0)
    pos = np.array([[float(r[c]) for c in ("x_m", "y_m", "z_m")] for r in rows]).reshape(7101, 3, 3)
    gaps = [np.linalg.norm(pos[:, i] - pos[:, j], axis=1).min() for i, j in ((0, 1), (0, 2), (1, 2))]
    assert min(gaps) >= 0.6
    # every violation names a vehicle or pair, a time, a quantity, a value and a limit
    for v in diag["violations"]:
        assert {"vehicle", "time_s", "quantity", "value", "limit"} <= set(v)
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["phases"]) == 11 and sum(p["kind"] == "transition" for p in plan["phases"]) == 5


def test_readme_example_is_the_shipped_two_vehicle_show():
    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    assert yaml.safe_load(block) == yaml.safe_load(SMALL.read_text())


def test_compare_on_the_fig8_problem(tmp_path, capsys):
    """Straight < 0.6 m <= vector field and optimised; optimised snap below the vector field's."""
    out = tmp_path / "cmp"
    code = main(["compare", str(PROBLEMS / "fig8_transition.yaml"), "--out", str(out)])
    assert code == 0
    rows = {r["method"]: r for r in json.loads((out / "comparison.json").read_text())["rows"]}
    assert rows["straight"]["min_separation_m"] < 0.6 <= rows["vector_field"]["min_separation_m"]
    assert rows["optimized"]["min_separation_m"] >= 0.6
    assert rows["optimized"]["snap_integral_m2ps7"] < rows["vector_field"]["snap_integral_m2ps7"]
    assert rows["optimized"]["outcome"] == "ok" and rows["optimized"]["feasible"]
    assert not rows["straight"]["feasible"]
    for name in ("comparison.csv", "comparison.txt", "transition_01_paths.png", "transition_01_distance.png"):
        assert (out / name).stat().st_size > 0
    assert "optimized" in capsys.readouterr().out


def test_compare_rejects_unknown_methods(tmp_path, capsys):
    code = main(["compare", str(SMALL), "--out", str(tmp_path / "c"), "--methods", "straight,teleport"])
    assert code == 2 and "teleport" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_progress_shows_on_a_terminal_only_and_never_with_quiet(tmp_path, capsys, monkeypatch):
    import io

    from vrbopt import progress

    code, _ = run(tmp_path, small_spec())  # not a terminal here: nothing on stderr
    assert code == 0 and capsys.readouterr().err == ""

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    list(progress.progress(range(3), desc="stage"))
    assert "stage" in term.getvalue()
    term.truncate(0)
    progress.QUIET = True
    try:
        list(progress.progress(range(3), desc="stage"))
        assert term.getvalue().strip("\x00") == ""
    finally:
        progress.QUIET = False
    assert main(["validate", str(SMALL), "--quiet"]) == 0


def test_a_big_csv_table_is_announced_before_the_solve(tmp_path, capsys, monkeypatch):
    """The 1000-vehicle, 3-minute show at 100 Hz: about 9 GB of CSV (18 million rows), said with
    Parquet's bound and a rate that stays under 1 GB; a small show says nothing."""
    import vrbopt.cli as cli
    from vrbopt.spec import load_show, output_rows

    show = load_show(PROBLEMS / "show_1000.yaml")
    rows = output_rows(show)
    text = cli.big_table_warning(show, rows)
    assert rows == 1000 * 18001 and "about 9 GB" in text and "at most 4.9 GB" in text and "--rate 10 Hz" in text
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "a")]) == 0
    assert "setpoints.csv will be" not in capsys.readouterr().err
    monkeypatch.setattr(cli, "BIG_TABLE_BYTES", 1e5)  # the two-vehicle table (2402 rows) passes it
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "warning: setpoints.csv will be about 0.0012 GB (2.4e+03 rows" in err, err


def test_the_record_show_generator_writes_a_valid_ten_thousand_vehicle_show(tmp_path):
    """problems/make_problems.py --record: 10,000 vehicles, three formations whose nearest
    neighbours (a k-d tree, not the validator) are 1 m (grid), 0.6 m (text) and at least 0.5 m
    (sphere) apart, 10 minutes; the spec validates (exit 0)."""
    import sys

    from scipy.spatial import cKDTree

    sys.path.insert(0, str(PROBLEMS))
    import make_problems

    path = tmp_path / "record.yaml"
    make_problems.record_show(path)
    assert main(["validate", str(path), "--quiet"]) == 0
    data = yaml.safe_load(path.read_text())
    assert len(data["team"]) == 10_000 and sum(s["duration_s"] for s in data["sequence"]) == 600
    nearest = {name: float(cKDTree(np.array(p)).query(np.array(p), k=2)[0][:, 1].min())
               for name, p in data["formations"].items()}
    assert nearest["grid"] == pytest.approx(1.0) and nearest["text"] == pytest.approx(0.6) and nearest["sphere"] > 0.5
