"""Output tables and reports of a solved show, written atomically and reproducibly.

Every file is first written to a temporary file in the output folder and then renamed into place,
so a reader never sees half a file. Numbers are printed with ``%.10g`` after mapping -0.0 to 0.0,
so the same spec gives the same bytes.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .show import ShowResult

SETPOINT_COLUMNS = (
    "t_s,vehicle,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,ax_mps2,ay_mps2,az_mps2,jx_mps3,jy_mps3,jz_mps3,"
    "sx_mps4,sy_mps4,sz_mps4,yaw_rad,yaw_rate_radps,yaw_acc_radps2,qx,qy,qz,qw,wx_radps,wy_radps,"
    "wz_radps,thrust_n,tau_x_nm,tau_y_nm,tau_z_nm,f1_n,f2_n,f3_n,f4_n"
).split(",")

_VRB_BASE = ["x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad"]
_SUFFIX = ["", "_d1", "_d2", "_d3", "_d4"]
_UNIT_PER_S = ["", "ps", "ps2", "ps3", "ps4"]


def vrb_columns() -> list[str]:
    """``t_s``, then the six coordinates, then their derivatives 1..4 (units per s^k)."""
    cols = ["t_s"] + _VRB_BASE
    for k in range(1, 5):
        for name in _VRB_BASE:
            coord, unit = name.rsplit("_", 1)
            cols.append(f"{coord}_d{k}_{unit}{_UNIT_PER_S[k]}")
    return cols


def _fmt(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=float) + 0.0  # -0.0 -> 0.0


def _rows_to_text(header: list[str], columns: list[np.ndarray | list[str]]) -> str:
    """CSV text from column arrays of equal length (strings or floats)."""
    n = len(columns[0])
    fmt_parts, data = [], []
    for col in columns:
        if isinstance(col, np.ndarray) and col.dtype.kind == "f":
            fmt_parts.append("%.10g")
            data.append(_fmt(col).tolist())
        else:
            fmt_parts.append("%s")
            data.append(list(col))
    line = ",".join(fmt_parts)
    rows = [line % row for row in zip(*data)]
    assert len(rows) == n
    return ",".join(header) + "\n" + "\n".join(rows) + "\n"


def setpoints_csv(result: ShowResult) -> str:
    """Long-format setpoint table: one row per sample time and vehicle, time then vehicle order."""
    s = result.samples
    n_t, n_v = s.t.size, len(result.show.vehicle_names)
    flat = lambda a: a.reshape(n_t * n_v, *a.shape[2:])  # noqa: E731  (T, N, ...) -> rows
    p = s.position
    st = s.state
    cols: list = [np.repeat(s.t, n_v), list(result.show.vehicle_names) * n_t]
    for k in range(5):
        for a in range(3):
            cols.append(flat(p[k])[:, a])
    for k in range(3):
        cols.append(flat(s.yaw[k]))
    for a in range(4):
        cols.append(flat(s.quaternion)[:, a])
    for a in range(3):
        cols.append(flat(st.body_rate_radps)[:, a])
    cols.append(flat(st.thrust_n))
    for a in range(3):
        cols.append(flat(st.torque_nm)[:, a])
    for a in range(4):
        cols.append(flat(st.rotor_force_n)[:, a])
    return _rows_to_text(SETPOINT_COLUMNS, cols)


def vrb_csv(result: ShowResult) -> str:
    s = result.samples
    cols = [s.t]
    coords = np.concatenate([s.vrb.position, s.vrb.angles], axis=-1)  # (5, T, 6)
    for k in range(5):
        for c in range(6):
            cols.append(coords[k, :, c])
    return _rows_to_text(vrb_columns(), cols)


def _vec(a: np.ndarray) -> list[float]:
    return [float(x) + 0.0 for x in a]


def plan_dict(result: ShowResult) -> dict:
    show = result.show
    return {
        "show": show.name,
        "vehicle_model": show.vehicle.as_dict(),
        "vehicles": [
            {"name": n, "clearance_m": float(r)} for n, r in zip(show.vehicle_names, show.clearance_m)
        ],
        "vrb_spline": {
            "degree": result.vrb.coordinates.degree,
            "cost_order": show.cost_order,
            "segments": result.vrb.coordinates.n_pieces,
            "cost_per_coordinate": _vec(result.vrb.solution.cost),
        },
        "phases": [
            {
                "index": i,
                "kind": p.phase.kind,
                "start_s": p.phase.start_s,
                "end_s": p.phase.end_s,
                "formation": p.phase.formation,
                "method": p.phase.method,
                "slots": {
                    name: {"start_m": _vec(p.start_local[v]), "end_m": _vec(p.end_local[v]),
                           "slot": int(p.end_slots[v])}
                    for v, name in enumerate(show.vehicle_names)
                },
            }
            for i, p in enumerate(result.phases)
        ],
        "sample_rate_hz": show.rate_hz,
        "samples": int(result.samples.t.size),
    }


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None  # a lone vehicle has no pair


def diagnostics_dict(result: ShowResult, timings: bool = True) -> dict:
    d = result.diagnostics
    c = d.clearance
    out = {
        "passed": d.passed,
        "min_separation": {
            "certified_m": _finite_or_none(c.certified_m),
            "achieved_m": _finite_or_none(c.achieved_m),
            "pair": list(c.pair),
            "time_s": c.time_s,
            "limit_m": c.limit_m,
        },
        "worst_margins": {
            name: {q: {"margin": m.margin, "value": m.value, "limit": m.limit, "time_s": m.time_s}
                   for q, m in qs.items()}
            for name, qs in d.margins.items()
        },
        "check_rate_hz": result.show.check_rate_hz,
        "violations": [
            {"vehicle": v.vehicle, "quantity": v.quantity, "time_s": v.time_s, "value": v.value,
             "limit": v.limit, "start_s": v.start_s, "end_s": v.end_s, "message": v.message()}
            for v in c.violations + d.violations
        ],
        "switch_continuity_max_relative_jump": d.switch_jump,
        "solver_statuses": d.solver_statuses,
        "warnings": d.warnings,
    }
    if timings:
        out["timings_s"] = d.timings_s
    return out


def _json(obj: dict) -> str:
    return json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"


_UMASK = os.umask(0)
os.umask(_UMASK)


def write_atomic(path: Path, text: str) -> None:
    """Write text to ``path`` through a temporary file in the same folder and a rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_outputs(result: ShowResult, out_dir: str | Path, timings: bool = True) -> list[Path]:
    """Render every output first, then write them all; returns the paths written."""
    texts = {
        "setpoints.csv": setpoints_csv(result),
        "vrb.csv": vrb_csv(result),
        "plan.json": _json(plan_dict(result)),
        "diagnostics.json": _json(diagnostics_dict(result, timings)),
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in texts.items():
        write_atomic(out / name, text)
        paths.append(out / name)
    return paths
