"""The columns of the tables (names, units, order) and the tasks that evaluate parts of the
output grid for them: shared by the CSV writer (:mod:`.tables`) and the Parquet writer
(:mod:`.parquet`)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..pipeline import CHUNK_SAMPLES, ShowResult
from ..sampling import Samples, evaluate_chunks, plan_part

SETPOINT_COLUMNS = (
    "t_s,vehicle,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,ax_mps2,ay_mps2,az_mps2,jx_mps3,jy_mps3,jz_mps3,"
    "sx_mps4,sy_mps4,sz_mps4,yaw_rad,yaw_rate_radps,yaw_acc_radps2,qx,qy,qz,qw,wx_radps,wy_radps,"
    "wz_radps,thrust_n,tau_x_nm,tau_y_nm,tau_z_nm,f1_n,f2_n,f3_n,f4_n"
).split(",")

_VRB_BASE = ["x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad"]
_UNIT_PER_S = ["", "ps", "ps2", "ps3", "ps4"]


def vrb_columns() -> list[str]:
    """``t_s``, then the six coordinates, then their derivatives 1..4 (units per s^k)."""
    cols = ["t_s"] + _VRB_BASE
    for k in range(1, 5):
        for name in _VRB_BASE:
            coord, unit = name.rsplit("_", 1)
            cols.append(f"{coord}_d{k}_{unit}{_UNIT_PER_S[k]}")
    return cols


def vrb_values(t: np.ndarray, state) -> list[np.ndarray]:
    """The columns of the VRB table (``vrb_columns()``) at the times t (T,), from the VRB's state."""
    coords = np.concatenate([state.position, state.angles], axis=-1)  # (5, T, 6)
    return [t] + [coords[k, :, c] for k in range(5) for c in range(6)]


def setpoint_values(s: Samples) -> np.ndarray:
    """The setpoint table's numbers, (T * N, 34) float64: ``t_s`` then the float columns after
    ``vehicle`` (SETPOINT_COLUMNS[2:]), one row per sample and vehicle, time then vehicle order.
    Filled in place, one column at a time: a copy of 3-wide slices runs numpy's inner loop 3
    numbers at a time (0.064 against 0.050 s per 480,000 rows of grid_100, quaternions included)."""
    n_t, n_v = s.t.size, s.position.shape[2]
    st = s.flat
    out = np.empty((n_t, n_v, len(SETPOINT_COLUMNS) - 1))
    out[:, :, 0] = s.t[:, None]
    blocks = [s.position[k] for k in range(5)]  # position and derivatives to snap (m, m/s, ..., m/s^4)
    blocks += [np.moveaxis(s.yaw, 0, -1), s.quaternions(), st.body_rate_radps, st.thrust_n[..., None], st.torque_nm,
               st.rotor_force_n]
    column = 1
    for block in blocks:
        for a in range(block.shape[-1]):
            out[:, :, column] = block[..., a]
            column += 1
    return out.reshape(n_t * n_v, out.shape[2])


#: Output chunks per task of the executor when writing (a task's text is about 15 MB).
WRITE_CHUNKS_PER_TASK = 2


def _chunk(n_vehicles: int) -> int:
    """Output samples per chunk: about ``CHUNK_SAMPLES`` vehicle-samples."""
    return max(1, CHUNK_SAMPLES // n_vehicles)


def part_rows(n_vehicles: int) -> int:
    """Setpoint rows in one task of :func:`row_tasks` (the last may have fewer)."""
    return _chunk(n_vehicles) * WRITE_CHUNKS_PER_TASK * n_vehicles


def row_tasks(result: ShowResult) -> tuple[Iterator[tuple], int]:
    """The tasks that evaluate the output grid for the setpoint table, in parts of
    :data:`WRITE_CHUNKS_PER_TASK` chunks of about ``CHUNK_SAMPLES`` vehicle-samples, each carrying
    only the pieces of the plan that own its part; and how many there are."""
    grid, show = result.output_grid, result.show
    chunk = _chunk(show.n_vehicles)
    span = chunk * WRITE_CHUNKS_PER_TASK
    tasks = ((*plan_part(result.vrb, result.local, grid, a, a + span), show.vehicle, show.vehicle_names,
              grid, a, a + span, chunk) for a in range(0, grid.count, span))
    return tasks, -(-grid.count // span)


def part_samples(task) -> Iterator[Samples]:
    """The samples of a row task, chunk by chunk."""
    vrb, local, vehicle, _, grid, a, b, chunk = task
    return evaluate_chunks(vrb, local, grid, vehicle, chunk, a, b)
