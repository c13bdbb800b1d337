"""The firmware's compressed trajectories: bytes as cflib lays them out, the decoder as the firmware
computes it, one upload per vehicle, and the cflib script replayed against cflib's own classes."""

from __future__ import annotations

import struct
import sys
import types
from math import comb

import numpy as np
import pytest
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.mem.trajectory_memory import CompressedSegment, CompressedStart

from vrbopt import parse_show, solve_show
from vrbopt.outputs import crazyflie_compressed as cc
from vrbopt.outputs.crazyflie import CrazyflieFile
from vrbopt.outputs.crazyflie_export import bundle, export_crazyflie
from vrbopt.sampling import evaluate


def nine_vehicles() -> dict:
    """Nine Crazyflies, 3 minutes: a 3 x 3 grid zig-zagging 16 m at up to 2.7 m/s (the preset's
    limit is 3 m/s), into a line and back."""
    team = [{"name": f"cf{i + 1}", "clearance_m": 0.1, "slot": i} for i in range(9)]
    keyframes = [{"t_s": 0, "position_m": [0, 0, 0], "euler_deg": [0, 0, 0]},
                 {"t_s": 5, "position_m": [0, 0, 1.5], "euler_deg": [0, 0, 0]}]
    for k in range(1, 17):
        keyframes.append({"t_s": 5 + 10 * k, "position_m": [8.0 if k % 2 else -8.0, 2.0 * (k % 4), 1.5 + 0.5 * ((k // 2) % 2)],
                          "euler_deg": [0, 0, 20 * k]})
    keyframes.append({"t_s": 180, "position_m": [0, 0, 0], "euler_deg": [0, 0, 340]})
    return {"format": "vrbopt-show/1", "name": "nine_3min", "vehicle": {"preset": "crazyflie"}, "team": team,
            "formations": {"grid": [[0.5 * (i % 3 - 1), 0.5 * (i // 3 - 1), 0] for i in range(9)],
                           "line": [[0.5 * (i - 4), 0, 0] for i in range(9)]},
            "keyframes": keyframes,
            "sequence": [{"hold": "grid", "duration_s": 40}, {"transition": "line", "duration_s": 10},
                         {"hold": "line", "duration_s": 60}, {"transition": "grid", "duration_s": 10},
                         {"hold": "grid", "duration_s": 60}],
            "spline": {"floor_z_m": 0.0}}


@pytest.fixture(scope="module")
def nine():
    result = solve_show(parse_show(nine_vehicles()))
    return result, export_crazyflie(result, tol_m=0.003, storage="compressed")


def cflib_value(k: int, scale: float) -> float:
    """A value cflib's encoder (``int(value * scale)``: truncation) maps to the stored int k."""
    return (k + (0.25 if k >= 0 else -0.25)) / scale


def test_the_bytes_are_cflibs_layout(nine):
    """Our packing and cflib's CompressedStart / CompressedSegment give the same bytes for the same
    stored numbers (cflib truncates, so it is handed values inside each stored unit)."""
    _, x = nine
    ct = next(iter(x.compressed.values()))
    theirs = bytearray(CompressedStart(*(cflib_value(v, 1000.0) for v in ct.start[:3]),
                                       float(np.radians(cflib_value(ct.start[3], 10.0)))).pack())
    for ms, piece in zip(ct.durations_ms, ct.points):
        axes = [[cflib_value(v, 1000.0) for v in a] for a in piece[:3]]
        yaw = [float(np.radians(cflib_value(v, 10.0))) for v in piece[3]]  # cflib: int(degrees(yaw) * 10)
        theirs += CompressedSegment((ms + 0.25) / 1000.0, *axes, yaw).pack()
    ours = ct.pack()
    assert ours == bytes(theirs) + struct.pack("<BH", 0, 0)  # and the terminating header cflib does not add
    assert len(ours) == ct.nbytes() <= 4096


def test_the_decoder_is_the_bezier_curve_of_the_stored_points(nine):
    """An independent oracle: each piece is the Bezier curve of its control points (the previous
    piece's decoded end first, then the stored ints in their units), evaluated by de Casteljau in
    float64. The firmware's float32 conversion to monomials cancels binomial sums of the points
    (up to 2^7 times their size), so it agrees to about 1e-5 of the coordinates, not to one ulp;
    what is certified is the float32 coefficients themselves."""
    _, x = nine
    ct = next(iter(x.compressed.values()))
    decoded, starts = cc.decode(ct)
    f = CrazyflieFile(decoded.durations, decoded.coefficients)
    for k, piece in enumerate(ct.points):
        h = float(decoded.durations[k])
        u = np.linspace(0.0, 1.0, 33)
        got = f.evaluate(f.breaks[k] + u * h * (1 - 1e-9))
        for a in range(4):
            unit = 1000.0 if a < 3 else float(cc.ANGLE_SCALE)
            pts = [float(starts[k, a])] + [v / unit for v in piece[a]]
            n = len(pts) - 1
            curve = sum(comb(n, i) * u**i * (1 - u) ** (n - i) * p for i, p in enumerate(pts)) if n else pts[0] + 0 * u
            # the monomial coefficients in u of the curve, sum_i (-1)^(j-i) C(n,j) C(j,i) x_i: float32
            # rounds each of them (a few operations), the powers of 1/h (up to 7 more) and Horner's
            # rule at t (8 more): 2^8 units of 2^-24 of their sum bound it
            mono = [abs(sum((-1) ** (j - i) * comb(n, j) * comb(j, i) * pts[i] for i in range(j + 1))) for j in range(n + 1)]
            bound = 256 * 2.0**-24 * (sum(mono) + max(abs(v) for v in pts))
            assert np.abs(got[:, a] - curve).max() <= bound, (k, a, np.abs(got[:, a] - curve).max(), bound)


def test_a_three_minute_nine_vehicle_show_flies_in_one_upload(nine):
    """The compressed show fits 4096 bytes per vehicle, its decoded pieces stay within the fit
    tolerance of the plan and pass the certificate (start skew included), and the joins step by
    millimetres per second, not metres."""
    result, x = nine
    assert x.storage == "compressed" and len(x.parts) == 1 and x.certificate.passed
    assert max(ct.nbytes() for ct in x.compressed.values()) <= 4096
    assert max(r.max_position_error_m for r in x.reports) <= 0.003
    for name, tr in x.trajectories.items():
        f = CrazyflieFile(tr.durations, tr.coefficients)
        joins = f.breaks[1:-1]
        step = np.abs(f.evaluate(joins - 1e-6, 1)[:, :3] - f.evaluate(joins + 1e-6, 1)[:, :3]).max()
        assert step < 0.05, (name, step)  # m/s


def test_the_cflib_script_uploads_the_certified_bytes_and_starts_once(nine, tmp_path, monkeypatch):
    """fly_show.py run against stand-ins with cflib's signatures: each link gets its NAME.bin
    bytes as they are, one compressed trajectory definition, one start with relative_position
    False, then a landing."""
    result, x = nine
    files = bundle(result, x, {})
    for name, data in files.items():
        (tmp_path / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    calls = []

    class Memory:
        def __init__(self, uri):
            self.uri, self.trajectory = uri, []

        def write_data_sync(self, start_addr=0):
            calls.append(("write", self.uri, start_addr, b"".join(e.pack() for e in self.trajectory)))
            return True

    class Commander:
        def __init__(self, uri):
            self.uri = uri

        def define_trajectory(self, trajectory_id, offset, n_pieces, type=0):
            calls.append(("define", self.uri, trajectory_id, offset, n_pieces, type))

        def start_trajectory(self, trajectory_id, time_scale=1.0, relative_position=False, relative_yaw=False,
                             reversed=False, group_mask=0):
            calls.append(("start", self.uri, trajectory_id, time_scale, relative_position, reversed))

        def land(self, absolute_height_m, duration_s, group_mask=0, yaw=0.0):
            calls.append(("land", self.uri))

    class Scf:
        def __init__(self, uri):
            mem = Memory(uri)
            self.cf = types.SimpleNamespace(link_uri=uri, high_level_commander=Commander(uri),
                                            mem=types.SimpleNamespace(get_mems=lambda kind: [mem]),
                                            platform=types.SimpleNamespace())

    class Swarm:
        def __init__(self, uris, factory=None):
            self.scfs = [Scf(u) for u in uris]

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def parallel_safe(self, fn):
            for scf in self.scfs:
                fn(scf)

    fake_swarm = types.ModuleType("cflib.crazyflie.swarm")
    fake_swarm.Swarm, fake_swarm.CachedCfFactory = Swarm, lambda rw_cache=None: None
    monkeypatch.setitem(sys.modules, "cflib.crazyflie.swarm", fake_swarm)
    monkeypatch.setattr("cflib.crtp.init_drivers", lambda: None)
    first = evaluate(result.vrb, result.local, np.array([result.vrb.start])).position[0, 0]
    estimate = {f"radio://0/80/2M/E7E7E7E7{n + 1:02X}": [round(float(v), 6) for v in first[n]] for n in range(9)}

    class SyncLogger:  # cflib.crazyflie.syncLogger.SyncLogger: entries (timestamp, data, config)
        def __init__(self, scf, config):
            self.uri, self.names = scf.cf.link_uri, [v.name for v in config.variables]

        def __enter__(self):
            return iter([(0, dict(zip(self.names, estimate[self.uri])), None)])

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr("cflib.crazyflie.syncLogger.SyncLogger", SyncLogger)
    script = types.ModuleType("fly_show")
    script.__file__ = str(tmp_path / "fly_show.py")
    monkeypatch.setattr("time.sleep", lambda s: None)
    exec(compile((tmp_path / "fly_show.py").read_text(), script.__file__, "exec"), script.__dict__)
    script.main()
    names = {f"radio://0/80/2M/E7E7E7E7{n + 1:02X}": name for n, name in enumerate(result.show.vehicle_names)}
    writes = [c for c in calls if c[0] == "write"]
    assert {names[c[1]]: c[3] for c in writes} == {n: x.compressed[n].pack() for n in result.show.vehicle_names}
    assert all(c[2] == 0 for c in writes)
    defines = [c for c in calls if c[0] == "define"]
    assert {c[5] for c in defines} == {HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED}
    starts = [c for c in calls if c[0] == "start"]
    assert len(starts) == 9 and {(c[2], c[3], c[4], c[5]) for c in starts} == {(1, 1.0, False, False)}
    # the firmware reading the uploaded bytes decodes the certified pieces
    for _, uri, _, data in writes:
        flown, _ = cc.decode(cc.parse(data))
        certified = x.trajectories[names[uri]]
        assert np.array_equal(flown.coefficients, certified.coefficients)
        assert np.array_equal(flown.durations, certified.durations)
