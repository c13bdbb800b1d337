"""The 3-D web player: one self-contained HTML file made from a result folder (``vrbopt view``).

The player shows what was written, read back from the folder: the setpoint table's positions at
a display rate (every k-th sample, the last one included), the VRB's frame from its table, the
phases from ``plan.json`` and the verdict's violations from ``diagnostics.json``. Two series are
computed here from the same rows, one value per displayed frame:

- the **separation margin** (m): for the pair closest to its clearance, its distance minus the
  extent of its clearance shape along their offset, ``d (1 - 1/e)`` where
  ``e^2 = (dx^2 + dy^2) / (a_i + a_j)^2 + dz^2 / (c_i + c_j)^2`` (for spheres, ``d - s_i - s_j``).
  Candidate pairs are each vehicle's nearest neighbours in coordinates where the team's common
  clearance shape is a sphere (exact when the team shares one radius pair);
- the **worst actuator margin** as a fraction of its limit's scale, over every vehicle and every
  limit the checks apply (rotor forces, thrust, tilt, body rate, the motion limits), by the
  checks' own margin functions.

Both are values at the displayed frames; the verdict (certified between samples) is what the
timeline's markers show. The page's JavaScript (``player/player.js``) is this project's own and
draws with plain WebGL; the data is embedded as base64 int16 positions quantised on the show's
bounding box (its resolution is stated in the page), so the file opens from ``file://`` with no
network. Past :data:`MAX_POSITION_BYTES` of positions the display rate is lowered, and the page
says so.
"""

from __future__ import annotations

import base64
import io
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

from ..checks import limit_margins, limit_scales, motion_margins
from ..errors import UsageError
from ..vehicle import MotionLimits
from .columns import vrb_columns
from .parquet import require_pyarrow

#: Most frames per second of show time embedded in the page.
DISPLAY_RATE_HZ = 25.0
#: Most bytes of quantised positions (int16 x 3 per vehicle and frame) before base64: the page
#: stays under 60 MB with its other data.
MAX_POSITION_BYTES = 42e6
#: Vehicle-frames whose actuator margins are computed at once.
ACTUATOR_CHUNK = 200_000
#: Neighbours per vehicle searched for the separation margin.
NEIGHBOURS = 6
#: The marker in the page's head by which an existing file is known as a vrbopt player.
GENERATOR = '<meta name="generator" content="vrbopt player">'
#: Vehicles' default colours (r, g, b) 0..255 where the spec gives none, by team order.
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (23, 190, 207), (188, 189, 34), (127, 127, 127)]

_TABLE_COLUMNS = ["x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "ax_mps2", "ay_mps2", "az_mps2",
                  "qx", "qy", "wx_radps", "wy_radps", "wz_radps", "thrust_n", "f1_n", "f2_n", "f3_n", "f4_n"]


@dataclass(frozen=True)
class ViewData:
    """What the page embeds.

    t_s (F,) frame times; positions (F, N, 3) m; vrb (F, 12): the VRB's origin (m) then the
    columns of R_v; separation_m (F,); actuator (F,) the worst margin as a fraction of its limit's
    scale (1 where no limit applies); meta: everything else, JSON-ready.
    """

    t_s: np.ndarray
    positions: np.ndarray
    vrb: np.ndarray
    separation_m: np.ndarray
    actuator: np.ndarray
    meta: dict


def frame_stride(samples: int, rate_hz: float, n_vehicles: int) -> int:
    """Every how many table samples a frame is shown: at most :data:`DISPLAY_RATE_HZ`, and the
    positions under :data:`MAX_POSITION_BYTES`."""
    stride = max(1, math.ceil(rate_hz / DISPLAY_RATE_HZ - 1e-9))
    while (math.ceil((samples - 1) / stride) + 1) * n_vehicles * 6 > MAX_POSITION_BYTES and stride < samples:
        stride *= 2
    return stride


def frame_indices(samples: int, stride: int) -> np.ndarray:
    """The table samples shown: every ``stride``-th, and the last."""
    idx = np.arange(0, samples, stride)
    return idx if idx[-1] == samples - 1 else np.append(idx, samples - 1)


def _read_csv_rows(path: Path, columns: list[str], wanted: np.ndarray, n_vehicles: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (F,), values (F, N, C)) of the wanted samples (sorted indices) of a time-major CSV table
    with ``n_vehicles`` rows per sample (1 for the VRB table); the other rows are skipped unparsed."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split(",")
        missing = [c for c in ["t_s", *columns] if c not in header]
        if missing:
            raise UsageError([f"{path}: no column {c!r}" for c in missing])
        use = [header.index(c) for c in ["t_s", *columns]]
        out = np.empty((wanted.size, n_vehicles, len(use)))
        k, sample = 0, 0
        while k < wanted.size:
            if sample == wanted[k]:
                block = [f.readline() for _ in range(n_vehicles)]
                if not block[-1]:
                    break
                out[k] = np.loadtxt(io.StringIO("".join(block)), delimiter=",", usecols=use, ndmin=2)
                k += 1
            else:
                for _ in range(n_vehicles):
                    f.readline()
            sample += 1
    if k < wanted.size:
        raise UsageError([f"{path}: ends at sample {sample} of the {wanted[-1] + 1} that plan.json announces"])
    return out[:, 0, 0], out[..., 1:]


def _read_parquet_rows(path: Path, columns: list[str], wanted: np.ndarray, n_vehicles: int) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_read_csv_rows`, from a Parquet table: only the row groups that hold a wanted
    sample are read, one at a time."""
    pa, pq = require_pyarrow()
    table = pq.ParquetFile(path, memory_map=True)
    out = np.empty((wanted.size, n_vehicles, len(columns) + 1))
    row, filled = 0, 0
    for g in range(table.metadata.num_row_groups):
        n_rows = table.metadata.row_group(g).num_rows
        first, last = row // n_vehicles, (row + n_rows - 1) // n_vehicles
        lo, hi = np.searchsorted(wanted, [first, last + 1])
        if hi > lo:
            part = table.read_row_group(g, columns=["t_s", *columns])
            rows = np.column_stack([part.column(i).to_numpy() for i in range(part.num_columns)])
            sample = (row + np.arange(n_rows)) // n_vehicles
            keep = np.isin(sample, wanted[lo:hi])
            k = np.searchsorted(wanted, sample[keep])
            out[k, (row + np.flatnonzero(keep)) % n_vehicles] = rows[keep]
            filled += int(keep.sum())
            del part
            pa.default_memory_pool().release_unused()
        row += n_rows
    if filled != out.shape[0] * n_vehicles:
        raise UsageError([f"{path}: holds {row} rows, fewer than the samples plan.json announces"])
    return out[:, 0, 0], out[..., 1:]


def _table(folder: Path, stem: str) -> tuple[Path, str]:
    for ext in ("csv", "parquet"):
        if (folder / f"{stem}.{ext}").is_file():
            return folder / f"{stem}.{ext}", ext
    raise UsageError([f"{folder}: no {stem}.csv or {stem}.parquet (is it the folder of vrbopt solve?)"])


def _limits(model: dict) -> SimpleNamespace:
    """The vehicle's limits from plan.json's ``vehicle_model``, as the checks' margin functions read them."""
    lim = model["limits"]
    motion = dict(model.get("motion_limits") or {})
    fence = motion.pop("geofence_m", None)
    return SimpleNamespace(
        rotor_force_min_n=lim["rotor_force_min_n"], rotor_force_max_n=lim["rotor_force_max_n"],
        thrust_min_n=lim["thrust_min_n"], thrust_max_n=lim["thrust_max_n"], max_tilt_rad=lim["max_tilt_rad"],
        max_body_rate_radps=lim["max_body_rate_radps"],
        motion=MotionLimits(**motion, geofence_m=None if fence is None else (tuple(fence["min"]), tuple(fence["max"]))))


def actuator_margin(v: SimpleNamespace, rows: np.ndarray) -> np.ndarray:
    """(F,) the worst margin over vehicles and limits as a fraction of its scale; rows (F, N, C) in
    the order of ``_TABLE_COLUMNS``."""
    col = {c: rows[..., i] for i, c in enumerate(_TABLE_COLUMNS)}
    f1 = _TABLE_COLUMNS.index("f1_n")
    rotor = rows[..., f1: f1 + 4]
    thrust = col["thrust_n"]
    # tilt: the angle of the body z axis from the world's, 1 - 2 (qx^2 + qy^2) its z component
    tilt = np.arccos(np.clip(1.0 - 2.0 * (col["qx"] ** 2 + col["qy"] ** 2), -1.0, 1.0))
    rate = np.sqrt(col["wx_radps"] ** 2 + col["wy_radps"] ** 2 + col["wz_radps"] ** 2)
    margins = limit_margins(v, (rotor, rotor), (thrust, thrust), tilt, rate)  # type: ignore[arg-type]
    p, vel, acc = rows[..., 0:3], rows[..., 3:6], rows[..., 6:9]
    margins.update(motion_margins(v, (p, p), (vel, vel), (acc, acc)))  # type: ignore[arg-type]
    scales = limit_scales(v)  # type: ignore[arg-type]
    worst = np.ones(rows.shape[0])
    for q, (margin, _, _) in margins.items():
        worst = np.minimum(worst, (margin / scales.get(q, 1.0)).min(axis=1))
    return worst


def separation_margin(positions: np.ndarray, a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(F,) the least separation margin (m) at each frame; positions (F, N, 3), a and c (N,) the
    horizontal and vertical clearance radii."""
    n = positions.shape[1]
    if n < 2:
        return np.zeros(positions.shape[0])
    squash = float(np.median(a) / np.median(c))  # the common shape becomes a sphere
    k = min(NEIGHBOURS, n - 1) + 1
    out = np.empty(positions.shape[0])
    for f, p in enumerate(positions):
        q = p * np.array([1.0, 1.0, squash])
        _, nb = cKDTree(q).query(q, k=k)
        i = np.repeat(np.arange(n), k - 1)
        j = nb[:, 1:].ravel()
        d = p[j] - p[i]
        dist = np.sqrt(np.einsum("pk,pk->p", d, d))
        e = np.sqrt((d[:, 0] ** 2 + d[:, 1] ** 2) / (a[i] + a[j]) ** 2 + d[:, 2] ** 2 / (c[i] + c[j]) ** 2)
        out[f] = np.min(dist - dist / np.maximum(e, 1e-300))
    return out


def _rotation_columns(angles: np.ndarray) -> np.ndarray:
    """(F, 9) the columns of R = Rz(yaw) Ry(pitch) Rx(roll) for angles (F, 3) (roll, pitch, yaw)."""
    cr, sr = np.cos(angles[:, 0]), np.sin(angles[:, 0])
    cp, sp = np.cos(angles[:, 1]), np.sin(angles[:, 1])
    cy, sy = np.cos(angles[:, 2]), np.sin(angles[:, 2])
    r = np.stack([
        np.stack([cy * cp, sy * cp, -sp], axis=1),
        np.stack([cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr], axis=1),
        np.stack([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr], axis=1),
    ], axis=1)  # (F, column, row)
    return r.reshape(-1, 9)


def read_view(folder: str | Path) -> ViewData:
    """The player's data from a result folder of ``vrbopt solve`` (see the module docstring)."""
    folder = Path(folder)
    try:
        plan = json.loads((folder / "plan.json").read_text())
        diag = json.loads((folder / "diagnostics.json").read_text())
    except (OSError, ValueError) as exc:
        raise UsageError([f"{folder}: not a result of vrbopt solve ({exc})"]) from None
    names = [v["name"] for v in plan["vehicles"]]
    n, samples, rate = len(names), int(plan["samples"]), float(plan["sample_rate_hz"])
    stride = frame_stride(samples, rate, n)
    wanted = frame_indices(samples, stride)
    path, ext = _table(folder, "setpoints")
    reader = _read_csv_rows if ext == "csv" else _read_parquet_rows
    t, rows = reader(path, _TABLE_COLUMNS, wanted, n)
    vrb_path, vrb_ext = _table(folder, "vrb")
    vrb_reader = _read_csv_rows if vrb_ext == "csv" else _read_parquet_rows
    vrb_cols = [c for c in vrb_columns() if c in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")]
    _, vrb_rows = vrb_reader(vrb_path, vrb_cols, wanted, 1)
    vrb = np.concatenate([vrb_rows[:, 0, :3], _rotation_columns(vrb_rows[:, 0, 3:])], axis=1)
    a = np.array([v["clearance_m"] for v in plan["vehicles"]])
    c = np.array([v.get("clearance_vertical_m", v["clearance_m"]) for v in plan["vehicles"]])
    positions = rows[..., 0:3]
    limits = _limits(plan["vehicle_model"])
    index = {name: k for k, name in enumerate(names)}
    violations = []
    for v in diag.get("violations", []):
        ids = v.get("vehicle_indices") or ([index[v["vehicle"]]] if v["vehicle"] in index else [])
        violations.append({"time_s": v["time_s"], "start_s": v["start_s"], "end_s": v["end_s"], "vehicles": ids,
                           "quantity": v["quantity"], "message": v["message"]})
    colours = [tuple(v.get("color") or PALETTE[k % len(PALETTE)]) for k, v in enumerate(plan["vehicles"])]
    meta = {
        "show": plan["show"], "names": names, "colors": colours, "clearance_m": a.tolist(), "clearance_vertical_m": c.tolist(),
        "passed": bool(diag.get("passed")),
        "table_rate_hz": rate, "display_rate_hz": rate / stride, "decimated": rate / stride < min(rate, DISPLAY_RATE_HZ) - 1e-9,
        "phases": [{"kind": p["kind"], "start_s": p["start_s"], "end_s": p["end_s"], "formation": p["formation"],
                    "method": p.get("method")} for p in plan["phases"]],
        # the verdict also fails on a failed or stalled transition, and names a fallback
        "violations": violations, "transitions": [t for t in diag.get("transitions", []) if t["outcome"] != "ok"],
    }
    step = max(1, int(ACTUATOR_CHUNK // n))  # frames at a time: the margins' temporaries stay small
    actuator = np.concatenate([actuator_margin(limits, rows[f: f + step]) for f in range(0, rows.shape[0], step)])
    return ViewData(t, np.ascontiguousarray(positions), vrb, separation_margin(positions, a, c), actuator, meta)


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode("ascii")


def quantise(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q int16 (F, N, 3), lo (3,), step (3,)) with positions = lo + (q + 32768) * step, within step/2."""
    lo = positions.min(axis=(0, 1))
    hi = positions.max(axis=(0, 1))
    step = np.maximum(hi - lo, 1e-9) / 65535.0
    q = np.rint((positions - lo) / step) - 32768.0
    return np.clip(q, -32768, 32767).astype(np.int16), lo, step


def player_html(view: ViewData) -> str:
    """The whole page: template, style, script and data."""
    q, lo, step = quantise(view.positions)
    meta = dict(view.meta, frames=int(view.t_s.size), origin_m=lo.tolist(), step_m=step.tolist(),
                resolution_m=float(step.max() / 2))
    data = {"meta": meta, "t": _b64(view.t_s, "f8"), "q": _b64(q, "i2"), "vrb": _b64(view.vrb, "f4"),
            "sep": _b64(view.separation_m, "f4"), "act": _b64(view.actuator, "f4")}
    files = resources.files("vrbopt.outputs") / "player"
    page = (files / "player.html").read_text(encoding="utf-8")
    # JSON inside <script>: no "<" at all, so that no "</script" or "<!--" in a name can end it
    payload = json.dumps(data, allow_nan=False, separators=(",", ":")).replace("<", "\\u003c")
    return (page.replace("/*STYLE*/", (files / "player.css").read_text(encoding="utf-8"))
                .replace("{{TITLE}}", _escape(f"{view.meta['show']}: vrbopt player"))
                .replace("/*DATA*/", payload)
                .replace("/*SCRIPT*/", (files / "player.js").read_text(encoding="utf-8")))


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def is_player(path: Path) -> bool:
    """Whether the file at ``path`` is a page this module wrote (its head carries :data:`GENERATOR`)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return GENERATOR in f.read(4096)
    except OSError:
        return False
