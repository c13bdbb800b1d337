"""The Crazyflie export as the vehicles fly it: the firmware's float32 evaluation (pptraj.c), cflib's
packing, the Crazyswarm loaders, and the generated crazyflie_py script replayed on firmware
semantics (memory regions, start times, relative=False)."""

import json
import sys
import types

import numpy as np
import pytest
import yaml
from cflib.crazyflie.mem.trajectory_memory import Poly4D
from conftest import PROBLEMS, worst_ellipsoid

from vrbopt import load_show, parse_show, solve_show
from vrbopt.cli import main
from vrbopt.outputs.crazyflie import HEADER, csv_text
from vrbopt.outputs.crazyflie_export import REGION_PIECES, bundle, export_crazyflie
from vrbopt.sampling import evaluate

F32 = np.float32
MEMORY_PIECES = 4096 // 132  # the firmware's default trajectory memory
#: The high-level commander's rate (RATE_HL_COMMANDER in the firmware's stabilizer_types.h): the
#: last setpoint a relative start re-anchors on is at most one period old.
HL_COMMANDER_HZ = 100.0


# ------------------------------------------------------------------ consumers, from their sources
def crazyswarm_loadcsv(path):
    """crazyflie_py.uav_trajectory.Trajectory.loadcsv, as it reads a file (np.loadtxt, one row per
    piece, iterated row by row; data[:, 0] for the durations)."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=range(33))
    pieces = [(row[0], row[1:9], row[9:17], row[17:25], row[25:33]) for row in data]
    return pieces, float(np.sum(data[:, 0]))


def cflib_bytes(pieces) -> bytes:
    """What the Crazyflie server uploads: cflib's Poly4D.pack of every piece (float32)."""
    out = bytearray()
    for d, x, y, z, w in pieces:
        out += Poly4D(d, Poly4D.Poly(list(x)), Poly4D.Poly(list(y)), Poly4D.Poly(list(z)), Poly4D.Poly(list(w))).pack()
    return bytes(out)


def unpack(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Firmware memory -> (durations (P,), coefficients (P, 4, 8)) as float32 (struct poly4d)."""
    raw = np.frombuffer(data, dtype="<f4").reshape(-1, 33)
    return raw[:, 32].copy(), raw[:, :32].reshape(-1, 4, 8).copy()


def horner32(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    x = np.zeros(s.shape, F32)
    for ci in c[::-1]:
        x = (x * s + F32(ci)).astype(F32)
    return x


def piecewise_eval(durations: np.ndarray, coeffs: np.ndarray, t: np.ndarray) -> np.ndarray:
    """pptraj.c piecewise_eval (timescale 1, relative=False): subtract the float32 durations one
    after another from t - t_begin, Horner in float32, hold the last point after the end."""
    t = np.asarray(t, dtype=F32)
    out = np.zeros(t.shape + (3,), F32)
    done = np.zeros(t.shape, bool)
    for d, c in zip(durations, coeffs):
        here = ~done & (t <= d)
        for a in range(3):
            out[here, a] = horner32(c[a], t[here])
        done |= here
        t = np.where(done, t, (t - d).astype(F32)).astype(F32)
    for a in range(3):
        out[~done, a] = horner32(coeffs[-1, a], np.full((~done).sum(), durations[-1], F32))
    return out


class Firmware:
    """The high-level commander's trajectory memory and playback, for one vehicle."""

    def __init__(self):
        self.memory = [None] * MEMORY_PIECES
        self.trajectories = {}  # id -> (offset, count)
        self.active = None  # (id, t_begin)
        self.uploads_into_active = 0

    def upload(self, trajectory_id, offset, data: bytes):
        durations, coeffs = unpack(data)
        assert offset + durations.size <= MEMORY_PIECES, "the trajectory memory overflows"
        if self.active is not None:
            a_off, a_n = self.trajectories[self.active[0]]
            if offset < a_off + a_n and a_off < offset + durations.size:
                self.uploads_into_active += 1
        for k in range(durations.size):
            self.memory[offset + k] = (durations[k], coeffs[k])
        self.trajectories[trajectory_id] = (offset, durations.size)

    def start(self, trajectory_id, t, relative):
        assert relative is False, "a show in absolute coordinates needs relative=False"
        self.active = (trajectory_id, t)

    def position(self, t: np.ndarray, starts: list) -> np.ndarray:
        """Replay: at each time, the trajectory started last (starts: [(t_begin, id, offset, count)])."""
        out = np.zeros(t.shape + (3,))
        for k, (t0, _, _, n) in enumerate(starts):
            end = starts[k + 1][0] if k + 1 < len(starts) else np.inf
            sel = (t >= t0) & (t < end)
            d = np.array([self.snapshot[k][i][0] for i in range(n)])
            c = np.array([self.snapshot[k][i][1] for i in range(n)])
            out[sel] = piecewise_eval(d, c, t[sel] - t0)
        return out


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def paper():
    return solve_show(parse_show(yaml.safe_load((PROBLEMS / "paper_airshow.yaml").read_text())))


def plan_position(result, t):
    return evaluate(result.vrb, result.local, t).position[0]


# ------------------------------------------------------------------ tests
def test_the_paper_show_is_too_tight_for_crazyswarm2s_repeated_start(tmp_path, capsys):
    """By default the pieces are certified for Crazyswarm2's broadcast start: 15 repeats 1 ms apart,
    each restarting the show, so vehicles may start up to 14 ms apart. The paper show's 5 mm
    margin does not cover that: exit 3, saying what a synchronous start would keep."""
    code = main(["export", str(PROBLEMS / "paper_airshow.yaml"), "--format", "crazyflie", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "crazyflie_report.json").read_text())
    assert code == 3 and "starts up to 14 ms apart" in out and "with a synchronous start the flown separation" in out
    assert report["start_skew_s"] == pytest.approx(0.014) and report["synchronous_separation_m"] >= 0.6


def test_default_export_of_the_paper_show_flies_certified(paper, tmp_path, capsys):
    """With a synchronous start (``--start-skew-ms 0``) the pieces pass, and the placement the
    margin covers is stated and written into fly_show.py."""
    code = main(["export", str(PROBLEMS / "paper_airshow.yaml"), "--format", "crazyflie", "--out", str(tmp_path),
                 "--start-skew-ms", "0"])
    out = capsys.readouterr().out
    assert code == 0 and out.startswith("OK: paper_airshow: the plan and the exported Crazyflie pieces pass"), out
    report = json.loads((tmp_path / "crazyflie_report.json").read_text())
    assert report["passed"] and report["flown_separation"]["certified_m"] >= 0.6
    assert 0.0 < report["placement_m"] < 0.003 and f"PLACEMENT_M = {report['placement_m']!r}" in (
        tmp_path / "fly_show.py").read_text()
    assert any("planned for the vehicle model 'hummingbird'" in w for w in report["warnings"])
    # evaluated as the firmware does, from the bytes cflib uploads: within the tolerance of the plan
    t = np.linspace(paper.vrb.start, paper.vrb.end, 35501)
    plan = plan_position(paper, t)
    flown = []
    for n, name in enumerate(paper.show.vehicle_names):
        pieces, total = crazyswarm_loadcsv(tmp_path / f"{name}.csv")
        assert total == pytest.approx(71.0, abs=1e-5) and len(pieces) <= MEMORY_PIECES
        d, c = unpack(cflib_bytes(pieces))
        flown.append(piecewise_eval(d, c, t - paper.vrb.start))
        err = np.linalg.norm(flown[-1] - plan[:, n], axis=1).max()
        assert err <= report["tolerance_m"] + 1e-5, (name, err)
    flown = np.array(flown)  # (N, T, 3)
    gaps = [np.linalg.norm(flown[i] - flown[j], axis=1).min() for i in range(3) for j in range(i + 1, 3)]
    assert min(gaps) >= 0.6  # what the vehicles fly keeps the clearance


def test_a_tolerance_that_breaks_the_clearance_fails_naming_the_pair(tmp_path, capsys):
    code = main(["export", str(PROBLEMS / "paper_airshow.yaml"), "--format", "crazyflie", "--out", str(tmp_path),
                 "--tolerance-m", "0.01", "--start-skew-ms", "0"])
    first = capsys.readouterr().out.splitlines()[0]
    assert code == 3 and first.startswith("CHECKS FAILED") and "separation_m" in first
    report = json.loads((tmp_path / "crazyflie_report.json").read_text())
    bad = [v for v in report["violations"] if v["quantity"] == "separation_m"]
    assert bad and bad[0]["vehicle"] == "uav1-uav3" and bad[0]["value"] < 0.6
    assert main(["export", str(PROBLEMS / "paper_airshow.yaml"), "--format", "crazyflie", "--out",
                 str(tmp_path / "x"), "--tolerance-m", "10"]) == 2  # refused outright


def fake_crazyflie_py(calls, positions=None):
    """A stand-in for crazyflie_py with the real signatures (Crazyswarm2's crazyflie.py and
    uav_trajectory.py), recording every call with the simulated time; ``positions`` name -> the
    last pose received. As crazyflie.py does, a vehicle without one has an empty ``get_pose()``
    and ``get_position()`` reads [0, 0, 0]."""
    clock = {"t": 0.0}
    positions = positions if positions is not None else {}

    class TimeHelper:
        def time(self):
            return clock["t"]

        def sleep(self, duration):
            clock["t"] += duration

    class Crazyflie:
        def __init__(self, name):
            self.name = name

        def uploadTrajectory(self, trajectoryId, pieceOffset, trajectory):  # noqa: N802, N803
            calls.append(("upload", clock["t"], self.name, trajectoryId, pieceOffset, trajectory))

        def get_pose(self):
            return {"position": positions[self.name]} if self.name in positions else {}

        def startTrajectory(self, trajectoryId, timescale=1.0, reverse=False, relative=True, groupMask=0):  # noqa: N802, N803
            calls.append(("ustart", clock["t"], self.name, trajectoryId, timescale, reverse, relative))

        def get_position(self):
            return positions.get(self.name, [0.0, 0.0, 0.0])

    class Server:
        def __init__(self, names):
            self.crazyfliesByName = {n: Crazyflie(n) for n in names}  # noqa: N815

        def startTrajectory(self, trajectoryId, timescale=1.0, reverse=False, relative=True, groupMask=0):  # noqa: N802, N803
            calls.append(("start", clock["t"], trajectoryId, timescale, reverse, relative))

        def land(self, targetHeight, duration, groupMask=0):  # noqa: N803
            calls.append(("land", clock["t"], targetHeight, duration))

    class Trajectory:
        def __init__(self):
            self.pieces = None

        def loadcsv(self, filename):
            self.pieces, self.duration = crazyswarm_loadcsv(filename)

    names = []

    class Crazyswarm:
        def __init__(self):
            self.timeHelper = TimeHelper()  # noqa: N815
            self.allcfs = Server(names)

    package = types.ModuleType("crazyflie_py")
    package.Crazyswarm = Crazyswarm
    sub = types.ModuleType("crazyflie_py.uav_trajectory")
    sub.Trajectory = Trajectory
    return package, sub, names


def parts_show() -> dict:
    """Four Crazyflies, 60 s: a square hopping between keyframes every 0.75 s (up to 1.55 m/s),
    more pieces at a 0.1 mm tolerance than one upload holds."""
    team = [{"name": f"cf{i + 1}", "clearance_m": 0.1, "slot": i} for i in range(4)]
    kf = [{"t_s": 0, "position_m": [0, 0, 0], "euler_deg": [0, 0, 0]},
          {"t_s": 4, "position_m": [0, 0, 1.2], "euler_deg": [0, 0, 0]}]
    for k in range(1, 73):
        kf.append({"t_s": 4 + 0.75 * k, "euler_deg": [0, 0, 10 * k],
                   "position_m": [0.6 * np.sin(0.9 * k), 0.6 * np.cos(1.3 * k), 1.2 + 0.3 * np.sin(0.7 * k)]})
    kf.append({"t_s": 60, "position_m": [0, 0, 0], "euler_deg": [0, 0, 720]})
    return {"format": "vrbopt-show/1", "name": "hops", "vehicle": {"preset": "crazyflie"}, "team": team,
            "formations": {"square": [[0.3 * (1 if i % 2 else -1), 0.3 * (1 if i // 2 else -1), 0] for i in range(4)]},
            "keyframes": kf, "sequence": [{"hold": "square", "duration_s": 60}], "spline": {"floor_z_m": 0.0}}


def test_a_show_in_parts_replayed_through_the_servers_timing_keeps_its_certificate(tmp_path, monkeypatch):
    """A 60 s show that needs three uploads per vehicle, run by fly_show.py on a stand-in of
    crazyflie_py, then replayed on the firmware's memory and playback (pptraj, float32) with the
    cpp server's timing: every unicast start arrives 30 ms late plus up to the certified skew, some
    twice (a retried packet restarts the part again), the host up to 2 ms late. Memory is read as
    it is at every instant, so an upload into the flying region would show. Every vehicle stays
    within the fit tolerance plus its allowance of the plan, every pair keeps its clearance
    ellipsoid, no upload lands in the region a vehicle flies, and every switch finds the next
    part's piece in the part that flies (the overlap)."""
    from vrbopt.outputs.crazyflie_export import UPLOAD_GUARD_S
    result = solve_show(parse_show(parts_show()))
    x = export_crazyflie(result, tol_m=1e-4, storage="pieces")  # parts: only when asked for
    names = list(result.show.vehicle_names)
    assert len(x.parts) == 3 and x.start == "unicast" and x.certificate.passed
    for name, text in bundle(result, x, {}).items():
        (tmp_path / name).write_text(text)
    for p in x.parts:  # every part fits its memory region, the next part's first piece included
        for name in names:
            assert 2 <= x.part_pieces[name][p.index].pieces <= REGION_PIECES
    first = np.round(plan_position(result, np.array([result.vrb.start]))[0], 6)
    calls = []
    package, sub, fake_names = fake_crazyflie_py(calls, {n: first[k].tolist() for k, n in enumerate(names)})
    fake_names += names
    monkeypatch.setitem(sys.modules, "crazyflie_py", package)
    monkeypatch.setitem(sys.modules, "crazyflie_py.uav_trajectory", sub)
    code = compile((tmp_path / "fly_show.py").read_text(), str(tmp_path / "fly_show.py"), "exec")
    exec(code, {"__name__": "__main__", "__file__": str(tmp_path / "fly_show.py")})  # noqa: S102
    assert not [c for c in calls if c[0] == "start"]  # no broadcast: cpp would drop relative=False
    unicast = [c for c in calls if c[0] == "ustart"]
    assert all(c[6] is False for c in unicast) and len(unicast) == len(names) * len(x.parts)
    t0 = unicast[0][1]
    rng = np.random.default_rng(11)
    skew, latency = x.start_skew_s, 0.030
    # per vehicle: [(arrival time, (trajectory id, part))], the last arrival restarting the part
    arrivals = {n: [] for n in names}
    host_late = {c[1]: rng.uniform(0.0, 0.002) for c in unicast}
    for c in unicast:
        at = c[1] + host_late[c[1]] + latency + rng.uniform(0.0, skew - 0.002)
        part = len({p for _, (_, p) in arrivals[c[2]]})  # the vehicle's unicast starts so far
        arrivals[c[2]].append((at, (c[3], part)))
        if rng.random() < 0.3:  # a retry: the same start again, later within the window
            arrivals[c[2]].append((rng.uniform(at, c[1] + latency + skew), (c[3], part)))
    offsets = [a - c[1] for c in unicast for a, _ in arrivals[c[2]] if abs(a - c[1] - latency - skew / 2) <= skew]
    assert max(offsets) - min(offsets) <= skew  # every start within the certified window
    uploads = [c for c in calls if c[0] == "upload"]
    mid = latency + 0.5 * skew  # the plan's clock: the window's middle
    t = np.arange(t0 + latency + skew, t0 + (result.vrb.end - result.vrb.start), 1e-3)
    plan = plan_position(result, t - t0 - mid + result.vrb.start)
    flown = np.zeros((len(names), t.size, 3))
    for n, name in enumerate(names):
        memory = [None] * MEMORY_PIECES
        defined = {}
        events = sorted([(c[1], "upload", c) for c in uploads if c[2] == name]
                        + [(a, "start", i) for a, i in arrivals[name]], key=lambda e: e[0])
        active = None  # (t_begin, trajectory id)
        for k, (when, kind, what) in enumerate(events):
            if kind == "upload":
                d, cc = unpack(cflib_bytes(what[5].pieces))
                region = range(what[4], what[4] + d.size)
                if active is not None:  # the flying trajectory is not written to
                    off, cnt = defined[active[1]]
                    assert not set(region) & set(range(off, off + cnt)), (name, when)
                for j in range(d.size):
                    memory[what[4] + j] = (d[j], cc[j])
                defined[what[3]] = (what[4], d.size)
                if when > t0:  # an upload in flight waits out the latency of the last start
                    assert when - max(a for a, _ in arrivals[name] if a <= when) >= UPLOAD_GUARD_S - latency - skew
            else:
                active = (when, what[0], what[1])
            until = events[k + 1][0] if k + 1 < len(events) else np.inf
            sel = (t >= when) & (t < until)
            if active is not None and sel.any():
                off, cnt = defined[active[1]]
                d = np.array([memory[off + j][0] for j in range(cnt)])
                cc = np.array([memory[off + j][1] for j in range(cnt)])
                flown[n, sel] = piecewise_eval(d, cc, t[sel] - active[0])
                if active[2] + 1 < len(x.parts):
                    # a part is left before its end: no hold of its last point, velocity 0 (the overlap)
                    assert t[sel].max() - active[0] < float(np.sum(d, dtype=F32)), (name, when)
        err = np.linalg.norm(flown[n] - plan[:, n], axis=1).max()
        # relative=False: the setpoints do not move with where a vehicle stood (the placement)
        assert err <= x.tolerance_m + x.certificate.allowance_m[name] - x.placement_m + 1e-6, (name, err)
    q, pair = worst_ellipsoid(flown, result.show.clearance_m, result.show.clearance_vertical_m)
    assert q >= 1.0 - 1e-9, (pair, q)
    # continuous but for the switch jumps the skew allows: a 1 ms step at the top speed (1.55 m/s),
    # plus that speed times the skew
    top = float(np.linalg.norm(evaluate(result.vrb, result.local, t - t0 - mid + result.vrb.start).position[1],
                               axis=-1).max())
    step = np.linalg.norm(np.diff(flown, axis=1), axis=-1)
    assert step.max() < top * (1e-3 + skew)


def test_every_file_loads_in_the_crazyswarm_loader_even_a_short_show(tmp_path):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    result = solve_show(parse_show(data))
    x = export_crazyflie(result, tol_m=0.05)  # a loose fit: few pieces
    files = bundle(result, x, {"cf1": "radio://0/80/2M/E7E7E7E7AA"})
    for name, text in files.items():
        if name.endswith(".csv"):
            (tmp_path / name).write_text(text)
            pieces, _ = crazyswarm_loadcsv(tmp_path / name)
            assert len(pieces) >= 2 and text.splitlines()[0].split(",") == HEADER
    robots = yaml.safe_load(files["crazyflies.yaml"])["robots"]
    assert robots["cf1"]["uri"] == "radio://0/80/2M/E7E7E7E7AA" and robots["cf2"]["enabled"] is True
    first = result.samples.position[0, 0]
    assert np.allclose(robots["cf2"]["initial_position"], first[1], atol=1e-4)


def test_colliding_vehicle_file_names_are_bad_input(tmp_path, capsys):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["team"][1]["name"] = "CF1"  # the same file as cf1.csv on a case-insensitive file system
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(data))
    code = main(["export", str(spec), "--format", "crazyflie", "--out", str(tmp_path / "out")])
    assert code == 2 and "collide" in capsys.readouterr().err and not (tmp_path / "out").exists()


def loader_eval_at(path, t: float):
    """Both Crazyswarm loaders' Trajectory.eval (crazyflie_py/uav_trajectory.py in Crazyswarm2 and
    ros_ws/src/crazyswarm/scripts/uav_trajectory.py in Crazyswarm, the same code): it asserts
    ``t <= np.sum(durations)`` and walks the pieces adding durations in float64; None when no
    piece takes t (the loop falls through)."""
    pieces, duration = crazyswarm_loadcsv(path)
    assert 0 <= t <= duration, (t, duration)
    current = 0.0
    for d, *_ in pieces:
        if t <= current + d:
            return t - current
        current = current + d
    return None


@pytest.mark.parametrize("problem", ["two_vehicle", "fig8_transition", "paper_airshow",
                                     pytest.param("grid_25", marks=pytest.mark.slow)])
def test_the_loaders_evaluate_the_last_instant_of_every_vehicle(problem, tmp_path):
    """The float32 durations sum to at least the show's length however they are added, so
    ``Trajectory.eval(show_end)`` works for every vehicle (it raised for 1 of 3 paper vehicles and
    4 of 25 of grid_25 when the durations summed just under it)."""
    result = solve_show(load_show(PROBLEMS / f"{problem}.yaml"))
    x = export_crazyflie(result)
    end = result.vrb.end - result.vrb.start
    for name in result.show.vehicle_names:
        path = tmp_path / f"{name}.csv"
        path.write_text(csv_text(x.trajectories[name]))
        assert loader_eval_at(path, end) is not None
        d32 = np.float32(0.0)
        for d in x.trajectories[name].durations:
            d32 = np.float32(d32 + np.float32(d))
        assert float(d32) >= end  # the firmware: the last setpoint is the show's, not the end-of-trajectory hold


def test_the_float32_clock_at_the_stated_uptime_is_in_the_allowance():
    """The firmware's clock is float32 seconds since power-on: at uptime U its rounding is up to
    U 2^-24 for t and for t_begin. An independent replay: the paper show's fastest vehicle played at
    the float32 times of an uptime of 1 h and of 24 h, against exact times; the error is inside the
    allowance certified at that uptime and outside the one certified at 0 s for 24 h."""
    from vrbopt.outputs.crazyflie import CrazyflieFile
    from vrbopt.outputs.crazyflie_export import _allowance
    result = solve_show(load_show(PROBLEMS / "paper_airshow.yaml"))
    x = export_crazyflie(result)
    name = result.show.vehicle_names[0]
    tr = x.trajectories[name]
    show_s = result.vrb.end - result.vrb.start
    f = CrazyflieFile(tr.durations, tr.coefficients)
    t = np.linspace(0.0, show_s, 20001)
    exact = f.evaluate(t)[:, :3]
    speed = float(np.linalg.norm(f.evaluate(t, 1)[:, :3], axis=-1).max())
    for uptime in (3600.0, 86400.0):
        now = (np.float32(uptime) + t.astype(np.float32)).astype(np.float32)  # usecTimestamp() / 1e6 as float32
        begin = np.float32(uptime)
        elapsed = (now - begin).astype(float)
        err = np.linalg.norm(f.evaluate(np.clip(elapsed, 0, show_s))[:, :3] - exact, axis=-1).max()
        assert err <= _allowance(tr, show_s, 1.1 * speed, uptime)
    # after a day the clock's error is millimetres: outside what a fresh vehicle is certified for
    assert err > 1e-3 and err > _allowance(tr, show_s, 1.1 * speed, 0.0)


@pytest.mark.parametrize("where, refused", [(None, "no position known"), (0.01, "stands 10.0 mm from its initial position")])
def test_the_script_refuses_a_start_the_certificate_does_not_cover(paper, tmp_path, monkeypatch, where, refused):
    """fly_show.py checks, before the start, that every vehicle stands within the certified
    placement of its initial position (a start that keeps where a vehicle stands shifts its show
    that far): no pose, or a vehicle 1 cm off, and it refuses, having started nothing."""
    x = export_crazyflie(paper, start_skew_ms=0.0)
    for name, text in bundle(paper, x, {}).items():
        (tmp_path / name).write_text(text)
    first = np.round(plan_position(paper, np.array([paper.vrb.start]))[0], 6)
    positions = None
    if where is not None:  # every vehicle at its initial position but the first, `where` off along x
        positions = {n: (first[k] + [where if k == 0 else 0.0, 0.0, 0.0]).tolist()
                     for k, n in enumerate(paper.show.vehicle_names)}
    calls = []
    package, sub, names = fake_crazyflie_py(calls, positions)
    names += list(paper.show.vehicle_names)
    monkeypatch.setitem(sys.modules, "crazyflie_py", package)
    monkeypatch.setitem(sys.modules, "crazyflie_py.uav_trajectory", sub)
    code = compile((tmp_path / "fly_show.py").read_text(), str(tmp_path / "fly_show.py"), "exec")
    with pytest.raises(SystemExit, match=refused):
        exec(code, {"__name__": "__main__", "__file__": str(tmp_path / "fly_show.py")})  # noqa: S102
    assert not [c for c in calls if c[0] == "start"]


def test_a_one_upload_show_replayed_through_crazyswarm2s_start_keeps_its_clearance(tmp_path, monkeypatch):
    """The nine-vehicle, 3-minute show (one upload of pieces per vehicle) run by fly_show.py on a
    stand-in of crazyflie_py, then replayed on the firmware's playback as the cpp server delivers
    the start: a broadcast after 30 ms of latency, repeated 15 times 1 ms apart, each vehicle
    receiving a random subset and restarting at every repeat it receives (pptraj playback,
    float32). With relative = true (what cpp sends) each vehicle starts from where it stands, up to
    the certified placement from its initial position; with relative = false from its initial
    position. Either way every pair keeps its clearance ellipsoid, and every vehicle stays within
    the fit tolerance plus its allowance of the plan."""
    from test_crazyflie_compressed import nine_vehicles  # the same show as the compressed tests
    result = solve_show(parse_show(nine_vehicles()))
    x = export_crazyflie(result)
    assert x.storage == "pieces" and len(x.parts) == 1 and x.certificate.passed and x.placement_m > 0
    for name, text in bundle(result, x, {}).items():
        (tmp_path / name).write_text(text)
    first = np.round(plan_position(result, np.array([result.vrb.start]))[0], 6)
    names = list(result.show.vehicle_names)
    rng = np.random.default_rng(7)
    offsets = rng.normal(size=(len(names), 3))
    offsets *= x.placement_m * rng.uniform(0.5, 1.0, (len(names), 1)) / np.linalg.norm(offsets, axis=1, keepdims=True)
    calls = []
    package, sub, fake_names = fake_crazyflie_py(calls, {n: (first[k] + offsets[k]).tolist() for k, n in enumerate(names)})
    fake_names += names
    monkeypatch.setitem(sys.modules, "crazyflie_py", package)
    monkeypatch.setitem(sys.modules, "crazyflie_py.uav_trajectory", sub)
    code = compile((tmp_path / "fly_show.py").read_text(), str(tmp_path / "fly_show.py"), "exec")
    exec(code, {"__name__": "__main__", "__file__": str(tmp_path / "fly_show.py")})  # noqa: S102
    (start,) = [c for c in calls if c[0] == "start"]
    repeats = start[1] + 0.030 + 0.001 * np.arange(15)  # latency, then the server's repeats
    received = [np.sort(rng.choice(15, size=rng.integers(1, 16), replace=False)) for _ in names]
    begins = np.array([repeats[r[-1]] for r in received])  # the last repeat received restarts it
    assert np.ptp(begins) <= x.start_skew_s + 1e-12
    t = np.arange(begins.max(), begins.min() + (result.vrb.end - result.vrb.start), 1e-3)
    plan = plan_position(result, t - begins.mean() + result.vrb.start)
    vertical = result.show.clearance_vertical_m
    shifts = []  # relative = true: each repeat re-anchors on the last setpoint (planner.c)
    for k, name in enumerate(names):
        pieces, _ = crazyswarm_loadcsv(tmp_path / f"{name}.csv")
        d, c = unpack(cflib_bytes(pieces))
        ticks = start[1] + rng.uniform(0.0, 0.01) + np.arange(0, 0.1, 1.0 / HL_COMMANDER_HZ)  # 100 Hz setpoints
        last_sp, shift, begin = first[k] + offsets[k], None, None  # on the ground: the position estimate
        for when, kind in sorted([(repeats[r], "start") for r in received[k]] + [(u, "tick") for u in ticks]):
            if kind == "start":
                shift, begin = last_sp - piecewise_eval(d, c, np.zeros(1))[0].astype(float), when
            elif begin is not None:
                last_sp = piecewise_eval(d, c, np.array([when - begin]))[0].astype(float) + shift
        shifts.append(shift)
        drift = np.linalg.norm(shift - offsets[k])
        assert drift <= x.start_drift_m[name] + 1e-9, (name, drift)  # the repeats' shift is in the bound
    for relative in (True, False):
        flown = []
        for k, name in enumerate(names):
            pieces, _ = crazyswarm_loadcsv(tmp_path / f"{name}.csv")
            d, c = unpack(cflib_bytes(pieces))
            flown.append(piecewise_eval(d, c, t - begins[k]).astype(float) + (shifts[k] if relative else 0.0))
            err = np.linalg.norm(flown[-1] - plan[:, k], axis=1).max()
            assert err <= x.tolerance_m + x.certificate.allowance_m[name] + 1e-6, (relative, name, err)
        q, pair = worst_ellipsoid(np.array(flown), result.show.clearance_m, vertical)
        assert q >= 1.0 - 1e-9, (relative, pair, q)


def test_a_show_that_needs_parts_is_refused_unless_asked(paper, tmp_path, capsys):
    """Nothing fits one upload at 0.2 mm (pieces or compressed): the export refuses (exit 2,
    nothing written) and names the option that flies parts."""
    code = main(["export", str(PROBLEMS / "paper_airshow.yaml"), "--format", "crazyflie", "--out", str(tmp_path / "x"),
                 "--tolerance-m", "0.0002"])
    err = capsys.readouterr().err
    assert code == 2 and "--crazyflie-storage pieces" in err and not (tmp_path / "x").exists()
