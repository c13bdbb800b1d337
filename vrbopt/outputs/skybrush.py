"""Skybrush CSV export (a zip of one CSV per drone), its reader, and Skybrush's default checks.

Skybrush imports a zip of CSV files, one per drone, named after the drone, with the header
``Time [msec],x [m],y [m],z [m],Red,Green,Blue``: integer milliseconds from the start of the show,
positions in metres rounded to the millimetre, colours 0..255. The zip's members carry a fixed
date, so the same show gives the same bytes.

Skybrush Studio's safety checks, with their defaults (skybrush-io/studio-blender, safety_check.py):
minimum distance 3 m between drones, horizontal speed 10 m/s, vertical speed 2 m/s (up and down),
acceleration 4 m/s^2, altitude 150 m. The exporter measures all of them on the exact trajectory
(check grid) and warns, with the values, where the show breaks them.
"""

from __future__ import annotations

import csv
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sampling import evaluate, sample_times
from .files import write_atomic

HEADER = ["Time [msec]", "x [m]", "y [m]", "z [m]", "Red", "Green", "Blue"]
DEFAULT_RATE_HZ = 4.0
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


def show_limits(result, check_rate_hz: float | None = None) -> list[str]:
    """Warnings for every Skybrush default check the show breaks (on the exact trajectory)."""
    show = result.show
    t = sample_times(result.vrb.start, result.vrb.end, check_rate_hz or show.check_rate_hz)
    pos = evaluate(result.vrb, result.local, t).position
    p, v, a = pos[0], pos[1], pos[2]
    names = show.vehicle_names
    warnings = []

    def where(values: np.ndarray) -> tuple[float, int, int]:
        k, n = np.unravel_index(np.argmax(values), values.shape)
        return float(values[k, n]), int(k), int(n)

    checks = [
        ("horizontal speed", np.linalg.norm(v[..., :2], axis=-1), "max_velocity_xy_mps", "m/s"),
        ("vertical speed", np.abs(v[..., 2]), "max_velocity_z_mps", "m/s"),
        ("acceleration", np.linalg.norm(a, axis=-1), "max_acceleration_mps2", "m/s^2"),
        ("altitude", p[..., 2], "max_altitude_m", "m"),
    ]
    for label, values, key, unit in checks:
        value, k, n = where(values)
        if value > SKYBRUSH_LIMITS[key]:
            warnings.append(f"{label} {value:.3f} {unit} of {names[n]} at t = {t[k]:.3f} s exceeds Skybrush's "
                            f"default {SKYBRUSH_LIMITS[key]:g} {unit}")
    c = result.diagnostics.clearance  # distances are the same in the VRB frame: certified there
    if len(names) > 1 and c.achieved_m < SKYBRUSH_LIMITS["min_distance_m"]:
        warnings.append(f"distance {c.achieved_m:.3f} m between {c.pair[0]} and {c.pair[1]} at t = {c.time_s:.3f} s "
                        f"is below Skybrush's default minimum {SKYBRUSH_LIMITS['min_distance_m']:g} m")
    return warnings


def export(result, path: str | Path, rate_hz: float = DEFAULT_RATE_HZ) -> dict:
    """Write the Skybrush zip (colours from the spec's ``team[i].color``); returns a report."""
    show = result.show
    t = sample_times(result.vrb.start, result.vrb.end, rate_hz)
    pos = evaluate(result.vrb, result.local, t).position
    t_ms = np.round((t - t[0]) * 1000.0).astype(np.int64)
    colours = result.show.colours
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, name in enumerate(show.vehicle_names):
            info = zipfile.ZipInfo(f"{name}.csv", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, drone_csv(t_ms, pos[0, :, n], tuple(colours.get(name, DEFAULT_COLOUR))))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buf.getvalue())
    return {"file": path.name, "drones": len(show.vehicle_names), "rate_hz": rate_hz, "samples": int(t.size),
            "warnings": show_limits(result)}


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
