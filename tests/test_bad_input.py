"""Hostile and careless input: every case ends in exit 2 with one message per problem naming its
place, no traceback, nothing written, in bounded time (each case is timed)."""

import copy
import time

import pytest
import yaml
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.spec import MAX_VEHICLES

BASE = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())


def changed(fn):
    data = copy.deepcopy(BASE)
    fn(data)
    return data


def anchors(levels: int, width: int) -> str:
    """A short YAML whose aliases expand to width**levels values (a "billion laughs")."""
    lines = ["a0: &a0 [1.0, 2.0, 3.0]"]
    for k in range(1, levels + 1):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * width) + "]")
    return "\n".join(lines) + "\nformat: vrbopt-show/1\n"


def spins(d):
    d["vehicle"] = {"preset": "crazyflie", "spins": [1, 1, -1, -1]}  # yaw torque aligned with pitch: singular


CASES = {
    # (spec data or text, extra CLI arguments, expected text on stderr)
    "rate far too high": (BASE, ["--rate", "20000"], "--rate"),
    "rate absurd": (BASE, ["--rate", "999999"], "--rate"),
    "check rate work": (changed(lambda d: d["output"].update(check_rate_hz=100000.0, rate_hz=100.0)
                                or d["keyframes"][-1].update(t_s=3000.0) or d["sequence"][-1].update(duration_s=2993)),
                        [], "output.check_rate_hz"),
    "show of 1e6 s": (changed(lambda d: d["keyframes"][-1].update(t_s=1e6) or d["sequence"][-1].update(duration_s=1e6 - 7)),
                      [], "keyframes"),
    "a team past the cap": (changed(lambda d: d.update(team=[{"name": f"v{i}", "clearance_m": 0.1, "slot": i}
                                                              for i in range(MAX_VEHICLES + 1)])), [],
                            f"team: {MAX_VEHICLES + 1} entries, more than the {MAX_VEHICLES} supported"),
    "alias bomb": (anchors(8, 10), [], "expands to more than"),
    "deep nesting": ("a: " + "[" * 20000 + "]" * 20000 + "\n", [], "nest"),  # libyaml: "exceeded maximum nesting depth"
    "one bad value 3000 times": (changed(lambda d: d.update(team=[{"name": f"v{i}", "clearance_m": "x", "slot": i}
                                                                 for i in range(3000)])), [], "more problems"),
    "optimized samples 2000": (changed(lambda d: d.update(transitions={"optimized": {"samples": 2000}})), [],
                               "transitions.optimized.samples"),
    "unhashable key": ("format: vrbopt-show/1\n? [a, b]\n: 1\n", [], "unhashable"),
    "tiny arm": (changed(lambda d: d["vehicle"].update(arm_length_m=1e-12)), [], "mixer singular"),
    "spins making the mixer singular": (changed(spins), [], "mixer singular"),
    "degree too low": (changed(lambda d: d["spline"].update(degree=3)), [], "spline: degree 3 is too low"),
    "epoch times": (changed(lambda d: [k.update(t_s=k["t_s"] + 1.7e9) for k in d["keyframes"]]), [], "keyframes[0].t_s"),
    "name dot": (changed(lambda d: d["team"][0].update(name=".")), [], "team[0].name"),
    "name dot dot": (changed(lambda d: d["team"][0].update(name="..")), [], "team[0].name"),
    "1e3 read as a string": ("", [], "write it with a decimal point"),
}


def write(tmp_path, data):
    spec = tmp_path / "spec.yaml"
    if data == "":  # YAML 1.1: 1e3 without a decimal point is a string
        spec.write_text((PROBLEMS / "two_vehicle.yaml").read_text().replace("rate_hz: 100", "rate_hz: 1e3"))
    else:
        spec.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return spec


#: Cases that take seconds of parsing (a 20,000-vehicle spec): with the slow tests.
SLOW_CASES = {"a team past the cap"}


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CASES else c for c in sorted(CASES)])
def test_bad_input_is_named_and_writes_nothing(case, tmp_path, capsys):
    data, extra, expected = CASES[case]
    spec = write(tmp_path, data)
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code = main(["solve", str(spec), "--out", str(out), *extra])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2, (case, err[:500])
    assert expected in err, (case, err[:500])
    assert "Traceback" not in err and len(err) < 20_000  # capped, one line per problem
    assert not out.exists()
    assert elapsed < 20.0, (case, elapsed)
    if not extra:  # validate rejects what solve rejects
        assert main(["validate", str(spec)]) == 2
        capsys.readouterr()


def test_a_spec_read_from_dev_zero_is_refused_quickly(capsys):
    t0 = time.perf_counter()
    assert main(["validate", "/dev/zero"]) == 2
    assert time.perf_counter() - t0 < 10.0 and "larger than" in capsys.readouterr().err


@pytest.mark.parametrize("flags", [["--offset", "1e300"], ["--mass-error", "100"], ["--wind", "1e6,0,0"],
                                   ["--seed", "-1"], ["--gust", "nan"]])
def test_closed_loop_options_have_ranges(flags, tmp_path, capsys):
    code = main(["simulate", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "o"), *flags])
    err = capsys.readouterr().err
    assert code == 2 and flags[0] in err and not (tmp_path / "o").exists()


def test_a_show_far_from_the_origin_draws_a_warning(tmp_path, capsys):
    data = changed(lambda d: [k.update(position_m=[40000.0 + k["position_m"][0]] + k["position_m"][1:])
                              for k in d["keyframes"]])
    spec = write(tmp_path, data)
    assert main(["validate", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "float32" in out and "mm" in out


def strict_json(path):
    import json

    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_one_vehicle_works_everywhere_with_valid_json(tmp_path, capsys):
    one = changed(lambda d: d.update(team=d["team"][:1], formations={k: v[:1] for k, v in d["formations"].items()}))
    spec = write(tmp_path, one)
    for command, extra in (("solve", []), ("compare", []), ("simulate", ["--control-rate", "100"]),
                           ("report", ["--control-rate", "100"]), ("export", ["--format", "crazyflie"]),
                           ("export", ["--format", "skybrush"])):
        out = tmp_path / f"{command}{len(extra)}{extra[-1] if extra else ''}"
        assert main([command, str(spec), "--out", str(out), *extra]) == 0, command
        for path in out.glob("*.json"):
            strict_json(path)
        printed = capsys.readouterr().out
        assert "inf" not in printed and "nan" not in printed, (command, printed)  # a lone vehicle has no pair


def test_memory_does_not_grow_with_the_check_rate(tmp_path):
    """The check grid is evaluated in chunks that are not kept alive: peak memory at 25 kHz is
    within 60 MB of that at 500 Hz (two vehicles, 12 s)."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    code = ("import resource, sys; from vrbopt import load_show, solve_show; from dataclasses import replace; "
            "s = load_show(sys.argv[1]); solve_show(replace(s, check_rate_hz=float(sys.argv[2]))); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    peak = [int(subprocess.run([sys.executable, "-c", code, str(PROBLEMS / "two_vehicle.yaml"), rate], env=env,
                               capture_output=True, text=True, check=True).stdout) for rate in ("500", "25000")]
    assert peak[1] - peak[0] < 60_000, peak  # kB



def test_a_far_show_exports_in_a_local_frame_when_asked(tmp_path, capsys):
    import json

    far = changed(lambda d: [k.update(position_m=[40000.0 + k["position_m"][0], 30000.0 + k["position_m"][1],
                                                  k["position_m"][2]]) for k in d["keyframes"]])
    spec = write(tmp_path, far)
    assert main(["export", str(spec), "--format", "crazyflie", "--out", str(tmp_path / "cf"), "--local-origin"]) == 0
    out = capsys.readouterr().out
    assert "relative to (40000.000, 30000.000, 0) m" in out
    rows = (tmp_path / "cf" / "cf1.csv").read_text().splitlines()[1:]
    assert abs(float(rows[0].split(",")[1])) < 10.0  # x^0 of the first piece: near the local origin
    report = json.loads((tmp_path / "cf" / "crazyflie_report.json").read_text())
    assert report["passed"] and report["flown_separation"]["certified_m"] >= 0.2


def test_a_closed_loop_beyond_its_budget_is_refused_before_it_starts(tmp_path, capsys):
    t0 = time.perf_counter()
    code = main(["simulate", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "o"), "--control-rate", "100000"])
    assert code == 2 and "control steps" in capsys.readouterr().err and time.perf_counter() - t0 < 5.0


def test_random_mutations_of_a_spec_never_end_in_a_traceback(tmp_path):
    """200 specs with 1-3 entries replaced by extreme or wrong values (1e300, NaN, strings, lists)
    or removed: validate and solve end in 0, 2 or 3 (1 only for a solver that reports failure)."""
    import contextlib
    import io
    import random

    rng = random.Random(5)
    values = [0, -1, 1e300, -1e300, float("nan"), float("inf"), "x", None, [], {}, [1, 2], True, 1e-300, 10**12, "1e3"]

    def paths(d, prefix=()):
        items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else []
        for k, v in items:
            yield prefix + (k,)
            yield from paths(v, prefix + (k,))

    every = list(paths(BASE))
    for trial in range(200):
        data = copy.deepcopy(BASE)
        for _ in range(rng.randint(1, 3)):
            place = rng.choice(every)
            obj = data
            try:
                for k in place[:-1]:
                    obj = obj[k]
                if rng.random() < 0.2 and isinstance(obj, dict):
                    obj.pop(place[-1], None)
                else:
                    obj[place[-1]] = copy.deepcopy(rng.choice(values))
            except (KeyError, IndexError, TypeError):
                pass
        spec = write(tmp_path, data)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = main(["validate", str(spec)])
            if code == 0:
                code = main(["solve", str(spec), "--out", str(tmp_path / "out"), "--quiet"])
        assert code in (0, 1, 2, 3), (trial, data)


def test_a_team_too_big_for_this_machines_memory_is_refused(tmp_path, capsys, monkeypatch):
    import vrbopt.cli as cli

    data = changed(lambda d: None)
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(data))
    need, assign = cli.solve_memory(cli.load_show(spec))
    # the estimate: 250 kB a vehicle and the assignment's 2 x 2 costs (two vehicles)
    assert need == 2 * 250e3 + 9.0 * 4 and assign == 36.0
    monkeypatch.setattr(cli, "available_memory", lambda: need - 1)
    out = tmp_path / "out"
    assert main(["solve", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "team: 2 vehicles need about" in err and "available here" in err
    assert not out.exists() and main(["validate", str(spec)]) == 0  # validating needs no memory
    monkeypatch.setattr(cli, "available_memory", lambda: need)
    assert main(["solve", str(spec), "--out", str(out), "--quiet"]) == 0
