"""The .skyc export read back by a reader written from Skybrush's format (skybrush.js show-format:
types.ts, trajectory.ts, lights.ts; skybrush-server show/trajectory.py and show/yaw.py), not by
vrbopt's own code: Bézier keypoints, linear yaw setpoints, the light bytecode."""

import base64
import io
import json
import zipfile

import numpy as np
import pytest
import yaml
from conftest import PROBLEMS

from vrbopt import parse_show, solve_show
from vrbopt.outputs.skyc import export_skybrush
from vrbopt.sampling import evaluate


def read_skyc(data: bytes) -> dict:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        show = json.loads(z.read("show.json"))
    assert show["version"] == 1 and show["environment"]["type"] in ("indoor", "outdoor")
    return show


def de_casteljau(points, tau):
    points = [np.asarray(p, float) for p in points]
    while len(points) > 1:
        points = [(1 - tau) * a + tau * b for a, b in zip(points[:-1], points[1:])]
    return points[0]


def trajectory_at(trajectory: dict, t: float) -> np.ndarray:
    """The player of trajectory.ts: segments between keypoints, Bézier through the previous
    keypoint, the control points and this keypoint; times relative to takeoffTime."""
    assert trajectory["version"] == 1
    t = t - trajectory.get("takeoffTime", 0.0)
    pts = trajectory["points"]
    assert pts[0][2] == []  # the first keypoint has no control points
    if t <= pts[0][0]:
        return np.asarray(pts[0][1], float)
    for (t0, p0, _), (t1, p1, ctrl) in zip(pts[:-1], pts[1:]):
        assert 0 <= len(ctrl) <= 2  # Live plays linear, quadratic and cubic segments only
        if t <= t1:
            return de_casteljau([p0, *ctrl, p1], (t - t0) / (t1 - t0))
    return np.asarray(pts[-1][1], float)


def yaw_at(yaw_control: dict, t: float) -> float:
    assert yaw_control["version"] == 1 and not yaw_control["autoYaw"]
    sp = np.array(yaw_control["setpoints"], float)
    return float(np.radians(np.interp(t, sp[:, 0], sp[:, 1])))


def light_colour(lights: dict) -> tuple[tuple[int, int, int], float]:
    """Decode SET COLOR (4) r g b varuint-frames; END (0) (lights.ts)."""
    assert lights["version"] == 1
    code = base64.b64decode(lights["data"])
    assert code[0] == 4
    colour = tuple(code[1:4])
    frames, shift, i = 0, 0, 4
    while True:
        frames |= (code[i] & 0x7F) << shift
        shift += 7
        i += 1
        if code[i - 1] < 128:
            break
    assert code[i] == 0
    return colour, frames * 0.02


@pytest.mark.parametrize("name", ["paper_airshow", "grid_25"])
def test_skyc_round_trips_within_the_tolerance_with_yaw(name):
    data = yaml.safe_load((PROBLEMS / f"{name}.yaml").read_text())
    result = solve_show(parse_show(data))
    tol = 0.01
    x = export_skybrush(result, tol, 1.0)
    show = read_skyc(x.skyc)
    drones = show["swarm"]["drones"]
    assert [d["settings"]["name"] for d in drones] == list(result.show.vehicle_names)
    t = np.linspace(result.vrb.start, result.vrb.end, 2001)
    s = evaluate(result.vrb, result.local, t)
    for n, d in enumerate(drones):
        st = d["settings"]
        for ms in [p[0] * 1000 for p in st["trajectory"]["points"]]:
            assert abs(ms - round(ms)) < 1e-6  # whole milliseconds
        for p in st["trajectory"]["points"]:
            for c in [p[1], *p[2]]:
                assert np.allclose(np.round(np.array(c) * 1000), np.array(c) * 1000, atol=1e-6)  # whole millimetres
        pos = np.array([trajectory_at(st["trajectory"], tk - result.vrb.start) for tk in t])
        assert np.linalg.norm(pos - s.position[0][:, n], axis=1).max() <= tol + 1e-9
        yaw = np.array([yaw_at(st["yawControl"], tk - result.vrb.start) for tk in t])
        assert np.degrees(np.abs(yaw - s.yaw[0][:, n]).max()) <= 1.0 + 2e-3  # setpoints rounded to 0.001 deg
        colour, duration = light_colour(st["lights"])
        assert colour == (255, 255, 255) and duration >= result.vrb.end - result.vrb.start
        assert np.allclose(st["home"], s.position[0][0, n], atol=5e-4)
    assert show["settings"]["validation"]["minDistance"] == pytest.approx(float(2 * result.show.clearance_m.min()))
    assert x.passed  # the segments as written keep the clearance and the ground


def test_paper_show_skyc_turns_through_its_yaw():
    result = solve_show(parse_show(yaml.safe_load((PROBLEMS / "paper_airshow.yaml").read_text())))
    x = export_skybrush(result, 0.0015, 1.0)
    sp = np.array(read_skyc(x.skyc)["swarm"]["drones"][0]["settings"]["yawControl"]["setpoints"])
    assert sp[:, 1].max() - sp[:, 1].min() > 1000.0  # the show turns through more than 1000 degrees
    assert x.report["skyc"]["flown_separation_m"] >= 0.6


def test_studio_resamples_the_csv_before_its_acceleration_check():
    """Studio's import resamples to the scene's frame rate (arange(first, last, 1/fps), numpy.interp)
    and differentiates frame to frame: a CSV corner where the velocity steps by 1 m/s shows up as an
    acceleration of about 1 m/s x fps, whatever the flight did between the samples."""
    from vrbopt.outputs.skybrush import studio_resample
    t = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    pos = np.zeros((5, 1, 3))
    pos[:, 0, 0] = [0.0, 0.0, 0.0, 0.25, 0.5]  # at rest, then 1 m/s from t = 0.5 s
    times, p = studio_resample(t, pos, 24.0)
    assert np.array_equal(times, np.arange(0.0, 1.0, 1 / 24.0)) and times[-1] < 1.0
    a = np.diff(np.diff(p[:, 0, 0]) * 24.0) * 24.0
    # frame 12 is exactly on the corner at t = 0.5 s: the velocity jumps from 0 to 1 m/s in one frame
    assert a.max() == pytest.approx(24.0, rel=1e-9)


@pytest.mark.slow
def test_grid_25_warns_on_studios_acceleration_check_at_every_scene_rate(tmp_path, capsys):
    from vrbopt.cli import main
    code = main(["export", str(PROBLEMS / "grid_25.yaml"), "--format", "skybrush", "--out", str(tmp_path / "sky")])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code == 0
    for fps in (24, 25, 30):
        assert f"acceleration (resampled to {fps} fps)" in text
    assert "the show turns its yaw" in text
    spec = json.loads(zipfile.ZipFile(tmp_path / "sky" / "show.skyc").read("show.json"))
    assert spec["settings"]["validation"]["maxVelocityXY"] == 3.0


def test_the_yaw_warning_is_for_shows_that_turn():
    """A show held at a constant 30 degree heading does not rely on yawControl; one that turns does."""
    from vrbopt.outputs.skybrush import studio_warnings
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    for kf in data["keyframes"]:
        kf["euler_deg"] = [0, 0, 30]
        kf.pop("velocity", None)
    still = solve_show(parse_show(data))
    turning = solve_show(parse_show(yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())))
    for result, warned in ((still, False), (turning, True)):
        t = np.linspace(result.vrb.start, result.vrb.end, 49)
        pos = result.local(t) + 0.0  # any positions: only the yaw is judged here
        assert any("turns its yaw" in w for w in studio_warnings(result, t, pos)) is warned
