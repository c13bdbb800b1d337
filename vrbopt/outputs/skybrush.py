"""Skybrush Studio's CSV import (a zip of one CSV per drone), its reader, and Studio's checks.

Skybrush imports a zip of CSV files, one per drone, named after the drone, with the header
``Time [msec],x [m],y [m],z [m],Red,Green,Blue``: integer milliseconds from the start of the show,
positions in metres rounded to the millimetre, colours 0..255. The zip's members carry a fixed
date, so the same show gives the same bytes.

Skybrush Studio's safety checks, with their defaults (skybrush-io/studio-blender, safety_check.py):
minimum distance 3 m between drones, horizontal speed 10 m/s, vertical speed 2 m/s (up and down),
acceleration 4 m/s^2, altitude 150 m; proximity is checked only for drones above the minimum
navigation altitude (2.5 m). Studio interpolates the samples linearly: the sample rate is chosen
so that this stays within the export's tolerance, and the warnings are computed as Studio will
compute them, from the samples. (Skybrush Live takes the compiled .skyc format: :mod:`.skyc`.)
"""

from __future__ import annotations

import csv
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sampling import evaluate, sample_times

HEADER = ["Time [msec]", "x [m]", "y [m]", "z [m]", "Red", "Green", "Blue"]
DEFAULT_COLOUR = (255, 255, 255)
SKYBRUSH_LIMITS = {
    "min_distance_m": 3.0,
    "max_velocity_xy_mps": 10.0,
    "max_velocity_z_mps": 2.0,
    "max_acceleration_mps2": 4.0,
    "max_altitude_m": 150.0,
}
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def drone_csv(t_ms: np.ndarray, pos: np.ndarray, colour: tuple[int, int, int]) -> str:
    """CSV text for one drone: t_ms (T,) integer ms, pos (T, 3) m."""
    lines = [",".join(HEADER)]
    r, g, b = colour
    for ms, (x, y, z) in zip(t_ms, np.round(pos, 3) + 0.0):
        lines.append(f"{int(ms)},{x:.3f},{y:.3f},{z:.3f},{r},{g},{b}")
    return "\n".join(lines) + "\n"


#: Skybrush Studio's defaults for its checks on imported CSV shows.
MIN_NAVIGATION_ALTITUDE_M = 2.5  # its proximity check looks only at drones above this height
#: Sample rates offered for the CSV (Studio's timestamps are whole milliseconds).
RATES_HZ = (1.0, 2.0, 4.0, 5.0, 8.0, 10.0, 20.0, 25.0, 40.0, 50.0, 100.0)


def _interpolation_error(result, rate_hz: float, fine: np.ndarray, exact: np.ndarray) -> float:
    """Largest distance (m) between Studio's linear interpolation of the samples and the plan."""
    t = sample_times(result.vrb.start, result.vrb.end, rate_hz)
    if t[-1] < result.vrb.end - 1e-9:
        t = np.append(t, result.vrb.end)
    samples = np.round(evaluate(result.vrb, result.local, t).position[0], 3)  # as written, in mm
    lin = np.stack([np.stack([np.interp(fine, t, samples[:, n, a]) for a in range(3)], axis=-1)
                    for n in range(samples.shape[1])], axis=1)
    return float(np.linalg.norm(lin - exact, axis=-1).max())


def choose_rate(result, tol_m: float) -> tuple[float, float]:
    """The lowest offered rate whose linear interpolation stays within tol_m (and its error)."""
    fine = sample_times(result.vrb.start, result.vrb.end, 200.0)
    exact = evaluate(result.vrb, result.local, fine).position[0]
    for rate in RATES_HZ:
        err = _interpolation_error(result, rate, fine, exact)
        if err <= tol_m:
            return rate, err
    return RATES_HZ[-1], err


#: Scene frame rates at which Studio's safety check is computed (Blender's usual ones), besides
#: the CSV's own rate.
STUDIO_FPS = (24.0, 25.0, 30.0)


def studio_resample(t: np.ndarray, pos: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """What Studio's CSV import makes of the samples (studio-blender, ``Trajectory.resample_in_place``
    in ``sbstudio/model/trajectory.py``): times ``arange(first, last, 1 / fps)`` and the positions
    linearly interpolated there (``numpy.interp``), per drone and axis. Returns (F,) and (F, N, 3)."""
    target = np.arange(t[0], t[-1], 1.0 / fps)
    out = np.empty((target.size,) + pos.shape[1:])
    for n in range(pos.shape[1]):
        for a in range(3):
            out[:, n, a] = np.interp(target, t, pos[:, n, a])
    return target, out


def studio_warnings(result, t: np.ndarray, pos: np.ndarray) -> list[str]:
    """What Skybrush Studio will report on the CSV, computed as it estimates: the CSV resampled
    to the scene's frame rate (24, 25 and 30 fps, and the CSV's own rate), then speeds and
    accelerations from frame-to-frame differences (``estimate_derivatives_at_frame`` in
    ``sbstudio/plugin/tasks/safety_check.py``: backward differences over 1 / fps; the 3-D norm
    of the acceleration), proximity only between drones above the minimum navigation altitude.
    Linear interpolation turns the CSV's corners into velocity steps, so the acceleration Studio
    sees grows with the frame rate while the flight's does not."""
    names = result.show.vehicle_names
    warnings = []
    own = round(1.0 / float(np.median(np.diff(t))), 6) if t.size > 1 else 1.0
    for fps in sorted(set(STUDIO_FPS) | {own}):
        resampled = fps != own
        times, p = studio_resample(t, pos, fps) if resampled else (t, pos)
        dt = np.full(times.size - 1, 1.0 / fps) if resampled else np.diff(t)
        v = np.diff(p, axis=0) / dt[:, None, None]
        a = np.diff(v, axis=0) / dt[1:, None, None]
        at = f"resampled to {fps:g} fps" if resampled else "at the CSV's own rate"
        checks = [("horizontal speed", np.linalg.norm(v[..., :2], axis=-1), "max_velocity_xy_mps", "m/s", times[1:]),
                  ("vertical speed", np.abs(v[..., 2]), "max_velocity_z_mps", "m/s", times[1:]),
                  ("acceleration", np.linalg.norm(a, axis=-1), "max_acceleration_mps2", "m/s^2", times[2:]),
                  ("altitude", p[..., 2], "max_altitude_m", "m", times)]
        for label, values, key, unit, when in checks:
            if values.size == 0:
                continue
            k, n = np.unravel_index(np.argmax(values), values.shape)
            if values[k, n] > SKYBRUSH_LIMITS[key]:
                why = (" (linear interpolation of the CSV turns its corners into velocity steps: a higher --rate "
                       "smooths them)" if label == "acceleration" and resampled else "")
                warnings.append(f"Studio's frame-by-frame {label} ({at}) {values[k, n]:.3f} {unit} of {names[n]} at "
                                f"t = {when[k] - t[0]:.3f} s exceeds its default {SKYBRUSH_LIMITS[key]:g} {unit}{why}")
    yaw = result.vrb.coordinates.coefficients[..., 5]  # (S, degree + 1): every vehicle flies the VRB's yaw
    if np.ptp(yaw[:, 0]) > 1e-9 or np.any(np.abs(yaw[:, 1:]) > 1e-9):
        warnings.append("the show turns its yaw: skybrush-server's Crazyflie driver does not fly show.skyc's yawControl "
                        "(a TODO in flockwave/server/ext/crazyflie/driver.py) and its MAVLink driver drops it without "
                        "the show_pro extension; the positions still fly as certified, each drone keeping its heading")
    if len(names) > 1:
        d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) + np.eye(len(names)) * 1e9
        above = (pos[..., 2] >= MIN_NAVIGATION_ALTITUDE_M)
        seen = np.where(above[:, :, None] & above[:, None, :], d, np.inf)
        if np.isfinite(seen).any() and seen.min() < SKYBRUSH_LIMITS["min_distance_m"]:
            k, i, j = np.unravel_index(np.argmin(seen), seen.shape)
            warnings.append(f"Studio's proximity check: {names[i]} and {names[j]} {seen[k, i, j]:.3f} m apart at "
                            f"t = {t[k] - t[0]:.3f} s, below its default {SKYBRUSH_LIMITS['min_distance_m']:g} m")
        low = d[~(above[:, :, None] & above[:, None, :])]
        if low.size and low.min() < SKYBRUSH_LIMITS["min_distance_m"]:
            warnings.append(f"Studio checks proximity only above {MIN_NAVIGATION_ALTITUDE_M:g} m: pairs closer than "
                            f"{SKYBRUSH_LIMITS['min_distance_m']:g} m below it (down to {low.min():.3f} m) are not "
                            "checked there; vrbopt certified every pair at every height")
    return warnings


def csv_zip(result, rate_hz: float) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The zipped CSV for Skybrush Studio at rate_hz, with its sample times and positions."""
    show = result.show
    t = sample_times(result.vrb.start, result.vrb.end, rate_hz)
    if t[-1] < result.vrb.end - 1e-9:
        t = np.append(t, result.vrb.end)
    pos = np.round(evaluate(result.vrb, result.local, t).position[0], 3) + 0.0
    t_ms = np.round((t - t[0]) * 1000.0).astype(np.int64)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, name in enumerate(show.vehicle_names):
            info = zipfile.ZipInfo(f"{name}.csv", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, drone_csv(t_ms, pos[:, n], tuple(show.colours.get(name, DEFAULT_COLOUR))))
    return buf.getvalue(), t, pos


# ------------------------------------------------------------------------------------- reader
@dataclass(frozen=True, eq=False)
class SkybrushDrone:
    name: str
    t_ms: np.ndarray  # (T,) int
    position_m: np.ndarray  # (T, 3)
    colour: np.ndarray  # (T, 3) int


def read_zip(path: str | Path) -> dict[str, SkybrushDrone]:
    """Read a Skybrush zip back: drone name -> samples (checks the header of every file)."""
    out = {}
    with zipfile.ZipFile(path) as z:
        for member in sorted(z.namelist()):
            if not member.endswith(".csv"):
                continue
            rows = list(csv.reader(io.StringIO(z.read(member).decode("utf-8"))))
            if rows[0] != HEADER:
                raise ValueError(f"{member}: unexpected header {rows[0]}")
            body = rows[1:]
            name = member[:-4]
            out[name] = SkybrushDrone(
                name,
                np.array([int(r[0]) for r in body]),
                np.array([[float(r[1]), float(r[2]), float(r[3])] for r in body]),
                np.array([[int(r[4]), int(r[5]), int(r[6])] for r in body]),
            )
    return out
