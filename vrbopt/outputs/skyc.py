"""Skybrush's compiled show format (.skyc), which Skybrush Live and its server load.

A .skyc file is a zip holding ``show.json`` (skybrush-io/skybrush.js, ``show-format/src/types.ts``):
``{"version": 1, "environment": {"type": "indoor"}, "meta": {...}, "settings": {"validation":
{...}}, "swarm": {"drones": [{"type": "generic", "settings": {"name", "home", "trajectory",
"lights", "yawControl"}}]}}``. Per drone:

- ``trajectory``: ``{"version": 1, "takeoffTime": 0, "points": [[t, [x, y, z], [c1, c2]], ...]}``:
  keypoints at times t (s, relative to the take-off time), each segment a Bézier curve through the
  previous keypoint, the control points and this one (Live's player takes linear, quadratic and
  cubic segments; the server rounds segment durations to milliseconds and its binary show file
  stores coordinates in millimetres). vrbopt writes cubic segments, the Hermite cubics of the
  exact positions and velocities at both ends (so the path is continuous in velocity), with every
  coordinate in whole millimetres and every time in whole milliseconds: what is written is
  exactly what is flown, and that is what is certified.
- ``yawControl``: ``{"version": 1, "autoYaw": false, "setpoints": [[t, yaw_deg], ...]}``, flown
  linearly between setpoints (skybrush-server, ``show/yaw.py``).
- ``lights``: ``{"version": 1, "data": base64}``: Skybrush's light bytecode; vrbopt writes one
  ``SET COLOR r g b duration`` (command 4, duration a varuint in 20 ms frames) and ``END`` (0).
  Colours are 8-bit sRGB values, as the spec's ``team[i].color`` gives them (no gamma applied).
"""

from __future__ import annotations

import base64
import io
import json
import math
import zipfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..certificate import FlownSource
from ..checks import TOLERANCE, ClearanceReport, Violation, tagged
from ..clearance import certify_clearance
from ..pipeline import ShowResult
from ..polynomial import PiecewisePolynomial
from ..progress import progress
from ..sampling import evaluate, sample_times
from .crazyflie import greedy_breaks
from .skybrush import _interpolation_error, choose_rate, csv_zip, studio_warnings

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: Fitting grid (Hz): a multiple of 1 kHz's divisors, so keypoints fall on whole milliseconds.
FIT_RATE_HZ = 200.0
VERIFY_FACTOR = 3
DEFAULT_COLOUR = (255, 255, 255)


def _cubic(p0, v0, p1, v1, h):
    """Bézier control points (4, ..., 3) of the Hermite cubic between two states over h seconds."""
    return np.stack([p0, p0 + v0 * h / 3.0, p1 - v1 * h / 3.0, p1])


def _bezier(points: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Cubic Bézier (4, 3) at tau (K,) in [0, 1] -> (K, 3)."""
    u = 1.0 - tau[:, None]
    t = tau[:, None]
    return u**3 * points[0] + 3 * u**2 * t * points[1] + 3 * u * t**2 * points[2] + t**3 * points[3]


def _mm(x: np.ndarray) -> np.ndarray:
    """Coordinates rounded to whole millimetres (what the show file stores)."""
    return np.round(np.asarray(x) * 1000.0) / 1000.0 + 0.0


def _fit_drone(t, pos, vel, fine, fine_pos, tol_m, ground_z_m):
    """Keypoints so that every rounded cubic stays within tol_m of the plan on the fine grid and
    its control points (whose hull holds the curve) above the floor."""
    def ok(a, b):
        h = t[b] - t[a]
        ctrl = _mm(_cubic(pos[a], vel[a], pos[b], vel[b], h))
        if ground_z_m is not None and ctrl[:, 2].min() < ground_z_m - TOLERANCE:
            return False
        sel = (fine >= t[a] - 1e-12) & (fine <= t[b] + 1e-12)
        return np.linalg.norm(_bezier(ctrl, (fine[sel] - t[a]) / h) - fine_pos[sel], axis=1).max() <= tol_m

    return greedy_breaks(t.size, ok)


def _yaw_setpoints(t, yaw, fine, fine_yaw, tol_rad):
    """Yaw setpoints so that linear interpolation between them stays within tol_rad."""
    def ok(a, b):
        sel = (fine >= t[a]) & (fine <= t[b])
        return np.abs(np.interp(fine[sel], [t[a], t[b]], [yaw[a], yaw[b]]) - fine_yaw[sel]).max() <= tol_rad

    return greedy_breaks(t.size, ok)


def _varuint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def light_program(colour: tuple[int, int, int], duration_s: float) -> str:
    """Base64 of Skybrush light bytecode: one colour for the whole show, then END."""
    frames = max(1, math.ceil(duration_s * 50.0))
    return base64.b64encode(bytes([4, *colour]) + _varuint(frames) + bytes([0])).decode("ascii")


def _build(result: ShowResult, tol_m: float, tol_yaw_deg: float = 1.0):
    """The .skyc bytes, a report, the flown trajectories (for the certificate) and the pieces."""
    show = result.show
    start, end = result.vrb.start, result.vrb.end
    t = sample_times(start, end, FIT_RATE_HZ)
    fine = np.unique(np.concatenate([sample_times(start, end, VERIFY_FACTOR * FIT_RATE_HZ), t]))
    fit, ver = evaluate(result.vrb, result.local, t), evaluate(result.vrb, result.local, fine)
    t_ms = np.round((t - start) * 1000.0).astype(np.int64)  # whole milliseconds on the 200 Hz grid
    drones: list[dict] = []
    pieces: list = []
    report: dict[str, Any] = {"drones": {}}
    for n, name in progress(list(enumerate(show.vehicle_names)), desc=".skyc segments"):
        keys = _fit_drone(t, fit.position[0, :, n], fit.position[1, :, n], fine, ver.position[0, :, n], tol_m,
                          show.ground_z_m)
        p, v = fit.position[0, keys, n], fit.position[1, keys, n]
        ctrl = _mm(_cubic(p[:-1], v[:-1], p[1:], v[1:], np.diff(t[keys])[:, None]))  # (4, S, 3)
        points = [[int(t_ms[keys[0]]) / 1000.0, ctrl[0, 0].tolist(), []]]
        points += [[int(t_ms[k]) / 1000.0, ctrl[3, s].tolist(), [ctrl[1, s].tolist(), ctrl[2, s].tolist()]]
                   for s, k in enumerate(keys[1:])]
        yk = _yaw_setpoints(t, fit.yaw[0, :, n], fine, ver.yaw[0, :, n], math.radians(tol_yaw_deg))
        yaw = [[int(t_ms[k]) / 1000.0, round(math.degrees(float(fit.yaw[0, k, n])), 3)] for k in yk]
        colour = tuple(show.colours.get(name, DEFAULT_COLOUR))
        drones.append({"type": "generic", "settings": {
            "name": name, "home": points[0][1],
            "trajectory": {"version": 1, "takeoffTime": 0.0, "points": points},
            "lights": {"version": 1, "data": light_program(colour, end - start)},
            "yawControl": {"version": 1, "autoYaw": False, "setpoints": yaw}}})
        pieces.append((np.array([pt[0] for pt in points]), ctrl))
        report["drones"][name] = {"segments": len(points) - 1, "yaw_setpoints": len(yaw)}
    limits = [float(show.clearance_m[i] + show.clearance_m[j]) for i in range(show.n_vehicles)
              for j in range(i + 1, show.n_vehicles)]
    spec = {"version": 1, "environment": {"type": "indoor"},
            "meta": {"title": show.name, "sources": ["vrbopt"]},
            "settings": {"validation": validation(show, float(ver.position[0][..., 2].max()), limits)},
            "swarm": {"drones": drones}}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        info = zipfile.ZipInfo("show.json", date_time=_ZIP_DATE)
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o644 << 16
        z.writestr(info, json.dumps(spec, separators=(",", ":"), allow_nan=False))
    return buf.getvalue(), report, flown_source(pieces, start), pieces


def validation(show, top_m: float, limits: list[float]) -> dict:
    """The show file's validation settings (Skybrush's names): the vehicle's motion limits where
    it has them, its ceiling (or 1 m above the show's highest point, rounded up) and the least
    horizontal clearance of a pair."""
    motion = show.vehicle.motion
    out: dict = {"maxAltitude": motion.ceiling_m if motion.ceiling_m is not None else math.ceil(top_m + 1.0),
                 "minDistance": min(limits) if limits else 0.0}
    for key, value in (("maxVelocityXY", motion.max_speed_xy_mps), ("maxVelocityZ", motion.max_descent_mps),
                       ("maxVelocityZUp", motion.max_climb_mps), ("maxAccelerationXY", motion.max_acceleration_mps2),
                       ("maxAccelerationZ", motion.max_acceleration_mps2)):
        if value is not None:
            out[key] = value
    return out


def flown_source(pieces: list[tuple[np.ndarray, np.ndarray]], start_s: float) -> FlownSource:
    """Every drone's cubic segments, as written, on the merged keypoint times (positions; yaw is
    linear between its setpoints and not part of this certificate, so it is held at zero)."""
    breaks = np.unique(np.concatenate([start_s + times for times, _ in pieces]))
    lo, hi = breaks[:-1], breaks[1:]
    coeffs = np.zeros((lo.size, 4, len(pieces), 3))
    to_mono = np.array([[1, 0, 0, 0], [-3, 3, 0, 0], [3, -6, 3, 0], [-1, 3, -3, 1]], dtype=float)  # Bézier -> tau^j
    for n, (times, ctrl) in enumerate(pieces):
        seg = np.clip(np.searchsorted(start_s + times, 0.5 * (lo + hi), side="right") - 1, 0, ctrl.shape[1] - 1)
        a, h = start_s + times[seg], times[seg + 1] - times[seg]
        mono = np.einsum("jk,ksa->sja", to_mono, ctrl[:, seg])  # (M, 4, 3) in the segment's tau
        # re-expand on [lo, hi]: tau = u0 + w u with u0 = (lo - a) / h, w = (hi - lo) / h
        u0, w = (lo - a) / h, (hi - lo) / h
        binom = np.array([[math.comb(j, i) for j in range(4)] for i in range(4)], dtype=float)
        powers = u0[:, None, None] ** np.maximum(np.arange(4)[None, :] - np.arange(4)[:, None], 0)[None]
        shift = binom[None] * np.where(np.arange(4)[None, :] >= np.arange(4)[:, None], powers, 0.0)
        coeffs[:, :, n, :] = np.einsum("mij,mja->mia", shift, mono) * (w[:, None] ** np.arange(4)[None, :])[:, :, None]
    return FlownSource(PiecewisePolynomial(breaks, coeffs), PiecewisePolynomial(breaks, np.zeros((lo.size, 1, len(pieces)))))


@dataclass(frozen=True, eq=False)
class SkybrushExport:
    """The .skyc and the Studio CSV zip (bytes), the report, and the certificate of the .skyc."""

    skyc: bytes
    csv_zip: bytes
    report: dict
    clearance: ClearanceReport
    violations: list[Violation]

    @property
    def passed(self) -> bool:
        return not self.violations


def _floor_violations(pieces, names, start_s: float, ground_z_m: float | None) -> list[Violation]:
    """A cubic Bézier stays within the hull of its control points: the lowest control point bounds
    the height from below (the landing at z = 0 is exact: control points are whole millimetres)."""
    out: list[Violation] = []
    if ground_z_m is None:
        return out
    for name, (times, ctrl) in zip(names, pieces):
        low = ctrl[..., 2].min(axis=0)  # (S,)
        for s in np.flatnonzero(low < ground_z_m - TOLERANCE):
            out.append(Violation(name, "height_m", float(start_s + 0.5 * (times[s] + times[s + 1])), float(low[s]),
                                 float(ground_z_m), float(start_s + times[s]), float(start_s + times[s + 1]), bound=True))
    return out


def export_skybrush(result: ShowResult, tol_m: float, tol_yaw_deg: float = 1.0,
                    rate_hz: float | None = None) -> SkybrushExport:
    """Build both Skybrush files and certify the .skyc's trajectories (clearance, floor)."""
    show = result.show
    data, report, source, pieces = _build(result, tol_m, tol_yaw_deg)
    names = list(show.vehicle_names)
    clearance = certify_clearance(source.position, show.clearance_m, names, show.clearance_vertical_m)
    violations = clearance.violations + _floor_violations(pieces, names, result.vrb.start, show.ground_z_m)
    if rate_hz is None:
        rate_hz, err = choose_rate(result, tol_m)
    else:
        fine = sample_times(result.vrb.start, result.vrb.end, 200.0)
        err = _interpolation_error(result, rate_hz, fine, evaluate(result.vrb, result.local, fine).position[0])
    zipped, t, pos = csv_zip(result, rate_hz)
    warnings = studio_warnings(result, t, pos)
    if err > tol_m:
        warnings.append(f"Studio's linear interpolation of the {rate_hz:g} Hz CSV leaves the plan by {err * 1e3:.1f} mm, "
                        f"more than the tolerance {tol_m * 1e3:.1f} mm (choose a higher --rate)")
    report.update({
        "tolerance_m": tol_m, "passed": not violations and result.diagnostics.passed,
        "flown_passed": not violations,
        "plan": result.diagnostics.verdict(),
        "skyc": {"file": "show.skyc", "flown_separation_m": clearance.certified_m if show.n_vehicles > 1 else None,
                 "pair": list(clearance.pair), "limit_m": clearance.limit_m},
        "csv": {"file": "skybrush.zip", "rate_hz": rate_hz, "samples": int(t.size),
                "interpolation_error_m": err, "colour_space": "sRGB, 8 bits per channel"},
        "violations": tagged(result.diagnostics.all_violations, violations),
        "warnings": warnings,
    })
    return SkybrushExport(data, zipped, report, clearance, violations)
