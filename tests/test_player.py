"""The 3-D player's data and its command: what the page embeds is what the folder holds, the two
series against brute-force oracles, and the folder rules of ``vrbopt view``."""

import base64
import csv
import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import PROBLEMS, failing_show, stalled_show

from vrbopt.checks import Violation
from vrbopt.cli import main
from vrbopt.outputs.files import verify_folder
from vrbopt.outputs.player import (
    MAX_POSITION_BYTES,
    actuator_margin,
    frame_indices,
    frame_stride,
    quantise,
    read_view,
    separation_margin,
)
from vrbopt.vehicle import MotionLimits


@pytest.fixture(scope="module")
def paper_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("player") / "paper"
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out), "--quiet", "--html"]) == 0
    return out


def table_rows(path):
    """The setpoint table read with the csv module: {(sample, vehicle): row dict}."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def embedded(html: str) -> dict:
    m = re.search(r'<script id="vrb-data" type="application/json">(.*?)</script>', html, re.S)
    return json.loads(m.group(1))


def test_frames_are_the_tables_rows(paper_folder):
    plan = json.loads((paper_folder / "plan.json").read_text())
    n, samples, rate = len(plan["vehicles"]), plan["samples"], plan["sample_rate_hz"]
    view = read_view(paper_folder)
    rows = table_rows(paper_folder / "setpoints.csv")
    stride = 4  # 100 Hz shown at 25 frames per second of show time
    want = list(range(0, samples, stride)) + ([samples - 1] if (samples - 1) % stride else [])
    assert rate == 100.0 and view.t_s.size == len(want)
    for f, s in enumerate(want):
        for v in range(n):
            r = rows[s * n + v]
            assert float(r["t_s"]) == view.t_s[f]
            assert [float(r[c]) for c in ("x_m", "y_m", "z_m")] == view.positions[f, v].tolist()
    # the page embeds them quantised within half a step of the table
    page = embedded((paper_folder / "player.html").read_text())
    q = np.frombuffer(base64.b64decode(page["q"]), dtype="<i2").reshape(view.t_s.size, n, 3)
    meta = page["meta"]
    back = np.array(meta["origin_m"]) + (q + 32768.0) * np.array(meta["step_m"])
    assert np.max(np.abs(back - view.positions)) <= meta["resolution_m"] * (1 + 1e-9)
    assert meta["resolution_m"] < 1e-4
    assert meta["names"] == [v["name"] for v in plan["vehicles"]] and meta["passed"] is True


def test_parquet_folder_gives_the_same_view(paper_folder, tmp_path):
    pytest.importorskip("pyarrow")
    out = tmp_path / "pq"
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out), "--quiet",
                 "--table-format", "parquet"]) == 0
    a, b = read_view(paper_folder), read_view(out)
    np.testing.assert_array_equal(a.t_s, b.t_s)
    for name in ("positions", "vrb", "separation_m", "actuator"):  # the CSV's 10 significant digits
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-8, err_msg=name)


def test_vrb_axes_are_the_rotation_of_its_angles(paper_folder):
    view = read_view(paper_folder)
    rows = table_rows(paper_folder / "vrb.csv")
    f = view.t_s.size // 2
    r = next(r for r in rows if float(r["t_s"]) == view.t_s[f])
    roll, pitch, yaw = (float(r[c]) for c in ("roll_rad", "pitch_rad", "yaw_rad"))
    rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    want = rz @ ry @ rx
    got = view.vrb[f, 3:].reshape(3, 3).T  # stored column by column
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert view.vrb[f, :3].tolist() == [float(r[c]) for c in ("x_m", "y_m", "z_m")]


def brute_separation(p, a, c):
    best = math.inf
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            d = p[j] - p[i]
            dist = math.sqrt(d @ d)
            e = math.sqrt((d[0] ** 2 + d[1] ** 2) / (a[i] + a[j]) ** 2 + d[2] ** 2 / (c[i] + c[j]) ** 2)
            best = min(best, dist - dist / e)
    return best


def test_separation_margin_against_every_pair():
    rng = np.random.default_rng(4)
    p = rng.uniform(-3, 3, size=(5, 60, 3))
    a, c = np.full(60, 0.15), np.full(60, 0.3)  # one shape for the team: exact
    got = separation_margin(p, a, c)
    want = [brute_separation(q, a, c) for q in p]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    spheres = separation_margin(p, a, a)
    d = [min(np.linalg.norm(q[i] - q[j]) for i in range(60) for j in range(i + 1, 60)) for q in p]
    np.testing.assert_allclose(spheres, np.array(d) - 0.3, rtol=1e-12)


def limits(**motion):
    return SimpleNamespace(rotor_force_min_n=0.0, rotor_force_max_n=1.0, thrust_min_n=0.0, thrust_max_n=4.0,
                           max_tilt_rad=math.radians(60), max_body_rate_radps=10.0, motion=MotionLimits(**motion))


def row(**values):
    cols = ["x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "ax_mps2", "ay_mps2", "az_mps2", "qx", "qy",
            "wx_radps", "wy_radps", "wz_radps", "thrust_n", "f1_n", "f2_n", "f3_n", "f4_n"]
    base = dict(z_m=1.0, thrust_n=2.0, f1_n=0.5, f2_n=0.5, f3_n=0.5, f4_n=0.5)
    base.update(values)
    return [base.get(c, 0.0) for c in cols]


def test_actuator_margin_is_the_worst_fraction_of_a_limit():
    # hover at half thrust: every rotor 0.5 of [0, 1] -> 0.5 of the range; tilt 0, rate 0 -> 1
    v = limits()
    rows = np.array([[row()], [row(f3_n=0.9)], [row(wz_radps=-7.0)], [row(f2_n=1.2)]])
    got = actuator_margin(v, rows)
    np.testing.assert_allclose(got, [0.5, 0.1, 0.3, -0.2], atol=1e-12)
    # a 45 degree tilt about x: q = (sin 22.5, 0, 0, cos 22.5) -> margin (60 - 45) / 60
    tilted = np.array([[row(qx=math.sin(math.radians(22.5)), f1_n=0.6, f2_n=0.6, f3_n=0.6, f4_n=0.6, thrust_n=2.4)]])
    np.testing.assert_allclose(actuator_margin(v, tilted), [0.25], atol=1e-12)
    # motion limits: 2.4 m/s horizontally of 3 -> 0.2
    fast = np.array([[row(vx_mps=2.4 * 0.6, vy_mps=2.4 * 0.8)]])
    np.testing.assert_allclose(actuator_margin(limits(max_speed_xy_mps=3.0), fast), [0.2], atol=1e-12)


def test_display_rate_and_size_budget():
    assert frame_stride(18001, 100.0, 1000) == 4  # 1000 vehicles x 3 minutes: 25 frames/s
    assert (math.ceil(18000 / 4) + 1) * 1000 * 6 < MAX_POSITION_BYTES
    s = frame_stride(60001, 100.0, 10000)  # 10,000 vehicles x 10 minutes: fewer frames
    assert s > 4 and (math.ceil(60000 / s) + 1) * 10000 * 6 <= MAX_POSITION_BYTES
    assert frame_stride(11, 5.0, 3) == 1
    assert frame_indices(11, 4).tolist() == [0, 4, 8, 10]


def test_quantisation_is_within_half_a_step():
    p = np.random.default_rng(1).normal(size=(7, 9, 3)) * [40, 20, 3]
    q, lo, step = quantise(p)
    back = lo + (q + 32768.0) * step
    assert np.max(np.abs(back - p) / step) <= 0.5 + 1e-9


def test_pair_violations_name_their_vehicles():
    v = Violation("a-b-c", "separation_m", 1.0, 0.1, 0.2, 0.9, 1.1, indices=(0, 2))
    assert v.as_dict()["vehicle_indices"] == [0, 2]
    assert "vehicle_indices" not in Violation("a", "thrust_n", 1.0, 5.0, 4.0, 1.0, 1.0).as_dict()


def test_view_adds_the_player_to_the_folder(paper_folder, tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "manifest.json"}
    assert main(["view", str(out)]) == 0
    assert "player.html" in capsys.readouterr().out
    assert verify_folder(out) == []
    assert {p.name for p in out.iterdir()} == set(before) | {"player.html", "manifest.json"}
    for name, data in before.items():
        assert (out / name).read_bytes() == data
    assert (out / "player.html").read_text() == (paper_folder / "player.html").read_text()  # solve --html: the same page
    assert [p.name for p in tmp_path.iterdir()] == ["paper"]  # nothing beside it


def test_view_to_a_file_and_its_refusals(paper_folder, tmp_path, capsys):
    page = tmp_path / "show.html"
    assert main(["view", str(paper_folder), "--html", str(page)]) == 0
    assert page.read_text() == (paper_folder / "player.html").read_text()
    assert main(["view", str(paper_folder), "--html", str(page)]) == 0  # its own page is replaced
    mine = tmp_path / "notes.html"
    mine.write_text("<p>mine</p>")
    assert main(["view", str(paper_folder), "--html", str(mine)]) == 2
    assert mine.read_text() == "<p>mine</p>"
    assert main(["view", str(paper_folder), "--html", str(paper_folder / "other.html")]) == 2
    err = capsys.readouterr().err
    assert "exists and is not a vrbopt player" in err and "inside the result folder" in err
    assert not (paper_folder / "other.html").exists() and verify_folder(paper_folder) == []


def test_view_refuses_a_changed_or_foreign_folder(tmp_path, capsys):
    out = tmp_path / "two"
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), "--quiet"]) == 0
    with open(out / "setpoints.csv", "a") as f:
        f.write("1,2,3\n")
    assert main(["view", str(out)]) == 2
    assert "setpoints.csv: size or checksum differs" in capsys.readouterr().err
    assert not (out / "player.html").exists()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "a.txt").write_text("x")
    assert main(["view", str(other)]) == 2
    assert [p.name for p in other.iterdir()] == ["a.txt"]


def test_failing_show_lists_its_violations(tmp_path):
    out = failing_show(tmp_path)
    diag = json.loads((out / "diagnostics.json").read_text())
    meta = embedded((out / "player.html").read_text())["meta"]
    assert meta["passed"] is False and len(meta["violations"]) == len(diag["violations"]) > 0
    names = meta["names"]
    for got, want in zip(meta["violations"], diag["violations"]):
        assert got["time_s"] == want["time_s"] and got["message"] == want["message"]
        assert [names[i] for i in got["vehicles"]] == want["vehicle"].split("-") if "vehicle_indices" in want \
            else [names[i] for i in got["vehicles"]] == [want["vehicle"]]
    assert min(read_view(out).actuator) < 0  # the broken limit shows in the plot


def test_compare_writes_a_player_per_method(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out), "--quiet", "--no-figures",
                 "--methods", "straight,scp", "--html"]) == 0
    straight = embedded((out / "player_straight.html").read_text())["meta"]
    scp = embedded((out / "player_scp.html").read_text())["meta"]
    assert scp["passed"] and not scp["violations"]
    # straight lines cut through the clearance (0.495 m against 0.6 m): pairs, named by index
    pairs = [v for v in straight["violations"] if v["quantity"] == "separation_m"]
    assert not straight["passed"] and pairs and all(len(v["vehicles"]) == 2 for v in pairs)
    assert {p["method"] for p in straight["phases"] if p["kind"] == "transition"} == {"straight"}
    assert verify_folder(out) == []


def test_names_cannot_break_out_of_the_page():
    from vrbopt.outputs.player import ViewData, player_html

    bad = "</script><script>alert(1)</script><!--"
    t = np.array([0.0, 1.0])
    meta = {"show": "<b>show</b>", "names": [bad, "b"], "colors": [[1, 2, 3], [4, 5, 6]], "clearance_m": [0.1, 0.1],
            "clearance_vertical_m": [0.1, 0.1], "passed": True, "table_rate_hz": 1.0,
            "display_rate_hz": 1.0, "decimated": False, "phases": [], "violations": [], "transitions": []}
    page = player_html(ViewData(t, np.zeros((2, 2, 3)) + [[[0, 0, 1], [1, 0, 1]]], np.zeros((2, 12)), np.zeros(2),
                                np.zeros(2), meta))
    assert page.count("</script>") == 2 and "<!--" not in page and "<b>" not in page
    assert embedded(page)["meta"]["names"][0] == bad


def test_a_stalled_transition_is_in_the_page(tmp_path):
    out = stalled_show(tmp_path)
    meta = embedded((out / "player.html").read_text())["meta"]
    want = [t for t in json.loads((out / "diagnostics.json").read_text())["transitions"] if t["outcome"] != "ok"]
    assert [t["outcome"] for t in want] == ["stalled"] and meta["transitions"] == want and not meta["passed"]
