"""Crazyflie piecewise-polynomial trajectories: the pieces, their fit, the CSV and its reader.

The Crazyflie firmware's high-level commander plays piecewise polynomials of degree 7 in x, y, z
and yaw. Crazyswarm's CSV has one header line
``Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7`` (33 columns) and one row per
piece: its duration (s) and coefficients in ascending powers of time local to the piece (s),
in metres and radians. Onboard, a piece takes 132 bytes (33 floats) and the default trajectory
memory holds 4096 bytes: 31 pieces.

The vehicles' world trajectories are not polynomials (the VRB rotates), so each piece is the
degree-7 Hermite interpolant of the exact trajectory: position, velocity, acceleration and jerk
match the exact ones at both ends, so consecutive pieces are continuous through jerk. Yaw is the
quintic Hermite interpolant of yaw, yaw rate and yaw acceleration (flatness needs yaw C^2 only).
Pieces are chosen greedily, each as long as the fit stays within the position and yaw tolerances
on the fitting grid (200 Hz); :mod:`.crazyflie_export` verifies them on a finer grid, cuts the
show into upload parts and certifies what the firmware will fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import comb
from pathlib import Path

import numpy as np

from ..polynomial import subdivided_bernstein

PIECE_BYTES = 132
MEMORY_BYTES = 4096
PIECES_PER_UPLOAD = MEMORY_BYTES // PIECE_BYTES  # 31
HEADER = ["Duration"] + [f"{axis}^{j}" for axis in ("x", "y", "z", "yaw") for j in range(8)]

_P = np.polynomial.polynomial


def _end_matrix(first: int, last: int, orders: int) -> np.ndarray:
    """Inverse of B[k, j - first] = comb(j, k): the tau = 1 conditions on the upper coefficients."""
    b = np.array([[comb(j, k) for j in range(first, last + 1)] for k in range(orders)], dtype=float)
    return np.linalg.inv(b)


_HERMITE = {4: _end_matrix(4, 7, 4), 3: _end_matrix(3, 5, 3)}
_LOWER = {q: np.array([[comb(j, k) for j in range(q)] for k in range(q)], dtype=float) for q in (3, 4)}
_FACT = np.array([1.0, 1.0, 2.0, 6.0])


def hermite_coefficients(d0: np.ndarray, d1: np.ndarray, h: float, orders: int) -> np.ndarray:
    """Ascending coefficients in local time s in [0, h] of the Hermite interpolant.

    d0, d1 : (orders, ...) derivatives 0..orders-1 at both ends (orders 4: degree 7; 3: degree 5).
    Returns (2*orders, ...) coefficients, units of value / s^j.
    """
    scale = (h ** np.arange(orders) / _FACT[:orders]).reshape((-1,) + (1,) * (d0.ndim - 1))
    q0, q1 = d0 * scale, d1 * scale  # Taylor coefficients in tau = s / h
    rest = q1 - np.tensordot(_LOWER[orders], q0, axes=(1, 0))
    upper = np.tensordot(_HERMITE[orders], rest, axes=(1, 0))
    c_tau = np.concatenate([q0, upper])
    return c_tau / (h ** np.arange(2 * orders)).reshape((-1,) + (1,) * (d0.ndim - 1))


@dataclass(frozen=True)
class FitReport:
    """One vehicle's fit: pieces, worst errors (on the verification grid), memory."""

    vehicle: str
    pieces: int
    max_position_error_m: float
    max_yaw_error_rad: float
    bytes: int
    fits_memory: bool
    part_pieces: list[int]  # pieces in each upload part (one part when the show fits)

    def as_dict(self) -> dict:
        return {**self.__dict__, "max_yaw_error_deg": math.degrees(self.max_yaw_error_rad)}


def _eval(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate ascending coefficients (m+1, ...) at local times s (K,) -> (K, ...)."""
    out = np.zeros((s.size,) + coeffs.shape[1:])
    for c in coeffs[::-1]:
        out = out * s.reshape((-1,) + (1,) * (coeffs.ndim - 1)) + c
    return out


def greedy_breaks(n: int, ok) -> list[int]:
    """Break indices 0 = k_0 < k_1 < ... = n - 1 on a grid of n points, each piece as long as
    ``ok(a, b)`` allows: exponential search for an end that fails, then bisection between the
    last good end and it (``ok`` is assumed to hold for a one-step piece)."""
    keys, a = [0], 0
    while a < n - 1:
        good, step, bad = a + 1, 1, None
        while good < n - 1:
            cand = min(a + 2 * step, n - 1)
            if not ok(a, cand):
                bad = cand
                break
            good, step = cand, 2 * step
        if bad is not None:
            while bad - good > 1:
                mid = (good + bad) // 2
                good, bad = (mid, bad) if ok(a, mid) else (good, mid)
        keys.append(good)
        a = good
    return keys


def fit_vehicle(t: np.ndarray, pos: np.ndarray, yaw: np.ndarray, tol_m: float, tol_yaw_rad: float) -> list[tuple[int, int]]:
    """Greedy piece boundaries (grid indices) for one vehicle.

    t (T,) the fitting grid; pos (4, T, 3) derivatives 0..3; yaw (3, T).
    """
    def ok(a: int, b: int) -> bool:
        h = t[b] - t[a]
        c = hermite_coefficients(pos[:, a], pos[:, b], h, 4)
        cy = hermite_coefficients(yaw[:, a], yaw[:, b], h, 3)
        s = t[a : b + 1] - t[a]
        err = np.linalg.norm(_eval(c, s) - pos[0, a : b + 1], axis=1).max()
        err_yaw = np.abs(_eval(cy, s) - yaw[0, a : b + 1]).max()
        return err <= tol_m and err_yaw <= tol_yaw_rad

    keys = greedy_breaks(t.size, ok)
    return list(zip(keys[:-1], keys[1:]))


@dataclass(frozen=True, eq=False)
class CrazyflieTrajectory:
    """Pieces as the firmware plays them: durations (P,) s and coefficients (P, 4, 8) ascending
    in local time (x, y, z in m, yaw in rad)."""

    durations: np.ndarray
    coefficients: np.ndarray

    @property
    def pieces(self) -> int:
        return self.durations.size

    def rows(self) -> np.ndarray:
        return np.column_stack([self.durations, self.coefficients.reshape(self.pieces, 32)])

    def as_float32(self, total_s: float | None = None) -> CrazyflieTrajectory:
        """The numbers the firmware stores (float32), held exactly in float64. With ``total_s``
        the last duration is raised by float32 ulps until the durations sum to at least it
        however they are added: in float32 one after another (the firmware), in float64 one after
        another and by numpy's pairwise sum (the Crazyswarm loaders, whose ``eval`` asserts
        ``t <= sum``): every loader can evaluate the show's last instant."""
        durations = self.durations.astype(np.float32)
        if total_s is not None and durations.size:
            def short(d: np.ndarray) -> bool:
                read = np.array([float(printed(x)) for x in d])  # what a loader parses from the CSV
                seq32, seq64 = np.float32(0.0), 0.0
                for x, r in zip(d, read):
                    seq32, seq64 = np.float32(seq32 + x), seq64 + r
                return min(float(seq32), seq64, float(np.sum(read))) < total_s
            for _ in range(64):
                if not short(durations):
                    break
                durations[-1] = np.nextafter(durations[-1], np.float32(np.inf))
        return CrazyflieTrajectory(durations.astype(float), self.coefficients.astype(np.float32).astype(float))

    def take(self, first: int, last: int) -> CrazyflieTrajectory:
        """Pieces first..last-1."""
        return CrazyflieTrajectory(self.durations[first:last], self.coefficients[first:last])


def build(t: np.ndarray, pos: np.ndarray, yaw: np.ndarray, bounds: list[tuple[int, int]]) -> CrazyflieTrajectory:
    durations, coeffs = [], []
    for a, b in bounds:
        h = t[b] - t[a]
        c = hermite_coefficients(pos[:, a], pos[:, b], h, 4)  # (8, 3)
        cy = hermite_coefficients(yaw[:, a], yaw[:, b], h, 3)  # (6,)
        piece = np.zeros((4, 8))
        piece[:3] = c.T
        piece[3, :6] = cy
        durations.append(h)
        coeffs.append(piece)
    return CrazyflieTrajectory(np.array(durations), np.array(coeffs))


def printed(x: float) -> str:
    """A float32 number as the CSV prints it: 9 significant digits read back to the same float32."""
    return f"{float(np.float32(x)) + 0.0:.9g}"


def csv_text(traj: CrazyflieTrajectory) -> str:
    """The CSV the Crazyswarm loaders read: one header line, one row per piece. Values are the
    float32 numbers the firmware stores, printed so that they read back to the same float32."""
    lines = [",".join(HEADER)]
    for row in traj.rows():
        lines.append(",".join(printed(x) for x in row))
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------- reader
@dataclass(frozen=True, eq=False)
class CrazyflieFile:
    """A Crazyflie CSV read back: evaluation by its own code (numpy polynomial routines)."""

    durations: np.ndarray  # (P,)
    coefficients: np.ndarray  # (P, 4, 8)

    @property
    def breaks(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    def evaluate(self, t: np.ndarray, k: int = 0) -> np.ndarray:
        """(T, 4) k-th derivative of (x, y, z, yaw) at times t (s from the start of the file)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        breaks = self.breaks
        idx = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, self.durations.size - 1)
        out = np.empty((t.size, 4))
        for p in np.unique(idx):
            sel = idx == p
            s = t[sel] - breaks[p]
            for axis in range(4):
                c = self.coefficients[p, axis]
                out[sel, axis] = _P.polyval(s, _P.polyder(c, k) if k else c)
        return out


def read_csv(path: str | Path) -> CrazyflieFile:
    """Read a Crazyswarm-style polynomial CSV (any number of pieces, one included)."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    if header != HEADER:
        raise ValueError(f"{path}: unexpected header {header[:3]}...")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)  # ndmin: a one-piece file is one row
    if data.shape[1] != 33:
        raise ValueError(f"{path}: rows have {data.shape[1]} columns, expected 33")
    return CrazyflieFile(data[:, 0], data[:, 1:].reshape(-1, 4, 8))




def _piece_errors(traj: CrazyflieTrajectory, t: np.ndarray, t_fine: np.ndarray, pos: np.ndarray,
                  yaw: np.ndarray, bounds: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece, on the fine grid: worst position error (m), worst yaw error (rad) and the lowest
    height of the fit (m). ``pos`` (F, 3) and ``yaw`` (F,) are the plan on the fine grid."""
    err_p, err_y, low = np.zeros(len(bounds)), np.zeros(len(bounds)), np.zeros(len(bounds))
    for i, (a, b) in enumerate(bounds):
        sel = (t_fine >= t[a] - 1e-12) & (t_fine <= t[b] + 1e-12)
        s = t_fine[sel] - t[a]
        fit = _eval(traj.coefficients[i, :3].T, s)
        err_p[i] = np.linalg.norm(fit - pos[sel], axis=1).max()
        err_y[i] = np.abs(_eval(traj.coefficients[i, 3], s) - yaw[sel]).max()
        low[i] = _lowest(traj.coefficients[i, 2], traj.durations[i])
    return err_p, err_y, low


def _lowest(c: np.ndarray, h: float) -> float:
    """A lower bound (m) of the polynomial c (ascending in local time) over [0, h]: the smallest
    Bernstein coefficient on 8 sub-intervals (a polynomial stays within the hull of them)."""
    tau = c * h ** np.arange(c.size)  # in tau = s / h
    return float((subdivided_bernstein(c.size - 1, 8) @ tau).min())
