"""Crazyflie and Skybrush exports, read back by their own readers."""

import json
import zipfile

import numpy as np
import pytest
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.outputs import crazyflie as cf
from vrbopt.outputs import skybrush as sb
from vrbopt.outputs.crazyflie_export import bundle, export_crazyflie
from vrbopt.sampling import evaluate


@pytest.fixture(scope="module")
def crazyflie_files(paper_result, tmp_path_factory):
    out = tmp_path_factory.mktemp("cf")
    x = export_crazyflie(paper_result, tol_m=0.01)
    for name, text in bundle(paper_result, x, {}).items():
        (out / name).write_text(text)
    return out, x.reports


def test_crazyflie_round_trip_within_tolerance(paper_result, crazyflie_files):
    out, reports = crazyflie_files
    t = np.linspace(paper_result.vrb.start, paper_result.vrb.end, 71001)  # 1 kHz
    s = evaluate(paper_result.vrb, paper_result.local, t)
    pos, yaw = s.position, s.yaw
    bounds = [0.01, 0.05, 0.2, 1.0]  # m, m/s, m/s^2, m/s^3 for a 1 cm tolerance
    for n, name in enumerate(paper_result.show.vehicle_names):
        f = cf.read_csv(out / f"{name}.csv")
        assert f.breaks[-1] == pytest.approx(71.0, abs=1e-5)
        err = np.linalg.norm(f.evaluate(t)[:, :3] - pos[0, :, n], axis=1).max()
        assert err <= 0.01 + 1e-5
        for k in range(1, 4):
            assert np.abs(f.evaluate(t, k)[:, :3] - pos[k, :, n]).max() < bounds[k], (name, k)
        assert np.degrees(np.abs(f.evaluate(t)[:, 3] - yaw[0, :, n]).max()) <= 1.0 + 1e-4
        assert reports[n].max_position_error_m <= 0.01


def test_crazyflie_continuity_through_jerk(crazyflie_files, paper_result):
    out, _ = crazyflie_files
    for name in paper_result.show.vehicle_names:
        f = cf.read_csv(out / f"{name}.csv")
        inner = f.breaks[1:-1]
        for k in range(4):  # float32 coefficients: continuous to their rounding
            left = np.array([f.evaluate(np.array([b - 1e-9]), k)[0, :3] for b in inner])
            right = f.evaluate(inner, k)[:, :3]
            assert np.abs(left - right).max() < 1e-5 * 10**k, k
        for k in range(3):
            left = np.array([f.evaluate(np.array([b - 1e-9]), k)[0, 3] for b in inner])
            assert np.abs(left - f.evaluate(inner, k)[:, 3]).max() < 1e-5 * 10**k


def test_budget_report_when_it_fits(crazyflie_files):
    _, reports = crazyflie_files
    for r in reports:
        assert r.bytes == r.pieces * 132 and r.fits_memory and r.part_pieces == [r.pieces]


def test_budget_report_when_it_does_not_fit(paper_result, tmp_path):
    x = export_crazyflie(paper_result, tol_m=5e-5, storage="pieces")  # parts: only when asked for
    r = x.reports[0]
    assert r.pieces > 31 and not r.fits_memory and r.bytes == r.pieces * 132 > 4096
    # every part but the last also holds the next part's first piece
    assert len(r.part_pieces) == len(x.parts) >= 2 and sum(r.part_pieces) == r.pieces + len(x.parts) - 1
    for name, text in bundle(paper_result, x, {}).items():
        (tmp_path / name).write_text(text)
    whole = cf.read_csv(tmp_path / f"{r.vehicle}.csv")
    for p in x.parts:  # each part plays the same trajectory from its start time
        part = cf.read_csv(tmp_path / f"{r.vehicle}.part{p.index + 1:02d}.csv")
        assert part.durations.size == r.part_pieces[p.index] <= 15
        s = np.linspace(0, part.breaks[-1], 50)
        assert np.allclose(part.evaluate(s), whole.evaluate(s + p.start_s - paper_result.vrb.start), atol=1e-5)


def test_one_piece_file_loads(tmp_path):
    traj = cf.CrazyflieTrajectory(np.array([2.0]), np.arange(32, dtype=float).reshape(1, 4, 8) * 0.01)
    path = tmp_path / "one.csv"
    path.write_text(cf.csv_text(traj))
    f = cf.read_csv(path)
    assert f.durations.tolist() == [2.0]
    x = f.evaluate(np.array([1.5]))[0, 0]
    assert x == pytest.approx(sum(0.01 * j * 1.5**j for j in range(8)))
    assert path.read_text().splitlines()[0].split(",") == cf.HEADER and len(cf.HEADER) == 33


def test_hermite_pieces_match_end_derivatives():
    rng = np.random.default_rng(0)
    d0, d1 = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    c = cf.hermite_coefficients(d0, d1, 1.7, 4)
    P = np.polynomial.polynomial
    for k in range(4):
        ck = np.array([P.polyder(c[:, a], k) if k else c[:, a] for a in range(3)], dtype=object)
        assert np.allclose([P.polyval(0.0, x) for x in ck], d0[k])
        assert np.allclose([P.polyval(1.7, x) for x in ck], d1[k])


def test_skybrush_csv_round_trip_within_the_tolerance(paper_result, tmp_path):
    data, t, pos = sb.csv_zip(paper_result, 10.0)
    (tmp_path / "show.zip").write_bytes(data)
    drones = sb.read_zip(tmp_path / "show.zip")
    assert sorted(drones) == sorted(paper_result.show.vehicle_names)
    with zipfile.ZipFile(tmp_path / "show.zip") as z:
        first = z.read("uav1.csv").decode().splitlines()
    assert first[0] == "Time [msec],x [m],y [m],z [m],Red,Green,Blue"
    assert first[2].split(",")[0] == "100"  # 10 Hz, integer milliseconds
    fine = np.linspace(paper_result.vrb.start, paper_result.vrb.end, 14201)
    exact = evaluate(paper_result.vrb, paper_result.local, fine).position[0]
    for n, name in enumerate(paper_result.show.vehicle_names):
        d = drones[name]
        ts = paper_result.vrb.start + d.t_ms / 1000.0
        lin = np.stack([np.interp(fine, ts, d.position_m[:, a]) for a in range(3)], axis=-1)  # as Studio interpolates
        assert np.linalg.norm(lin - exact[:, n], axis=1).max() <= 0.0015 + 1e-9
        assert np.all(d.colour == 255)
    rate, err = sb.choose_rate(paper_result, 0.0015)
    assert rate == 10.0 and err <= 0.0015


def test_skybrush_same_bytes_and_colours_from_spec(tmp_path, capsys):
    import yaml

    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["team"][0]["color"] = [255, 0, 0]
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(data))
    assert main(["export", str(spec), "--format", "skybrush", "--out", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().out.startswith("OK: two_vehicle: the plan and the exported Skybrush files pass")
    assert main(["export", str(spec), "--format", "skybrush", "--out", str(tmp_path / "b")]) == 0
    for f in ("skybrush.zip", "show.skyc"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    drones = sb.read_zip(tmp_path / "a" / "skybrush.zip")
    assert drones["cf1"].colour[0].tolist() == [255, 0, 0] and drones["cf2"].colour[0].tolist() == [255, 255, 255]
    rep = json.loads((tmp_path / "a" / "skybrush_report.json").read_text())
    assert rep["passed"] and rep["csv"]["colour_space"].startswith("sRGB")


def test_export_cli_crazyflie(tmp_path, capsys):
    assert main(["export", str(PROBLEMS / "two_vehicle.yaml"), "--format", "crazyflie", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "crazyflie_report.json").read_text())
    assert [v["vehicle"] for v in rep["vehicles"]] == ["cf1", "cf2"]
    assert "fits in 4096 bytes" in capsys.readouterr().out
    assert main(["export", str(PROBLEMS / "two_vehicle.yaml"), "--format", "crazyflie", "--out", str(tmp_path / "x"),
                 "--tolerance-m", "0"]) == 2
