"""The firmware's compressed trajectories: encoder, and the firmware's own decoder as the truth.

``src/modules/src/pptraj_compressed.c`` (crazyflie-firmware) stores a trajectory as a start point
(x, y, z in int16 millimetres, yaw in int16 tenths of a degree: 8 bytes) and per piece a header
byte (two bits per axis: 0 constant, 1 linear, 2 cubic Bezier, 3 degree-7 Bezier), the duration
in uint16 milliseconds and each axis's Bezier control points but the first (0, 1, 3 or 7 int16).
The first control point of a piece is *not stored*: the decoder takes the end of the previous
piece as it evaluated it (``poly4d_eval`` at the duration, in float32). The decoder then turns
control points into monomial coefficients in float32 (``polybezier``: sums of
``sign x_i / i! / (j - i)!`` times ``n! / (n - j)!``, then ``polystretchtime`` by powers of
``1 / duration``) and plays them with the same Horner evaluation as the uncompressed pieces.

:func:`decode` repeats those float32 operations in the same order, so its coefficients are the
firmware's bit for bit; what is certified is what it computes. :func:`encode` chooses the control
points: positions and yaw from the fitted Hermite pieces, rounded to the stored units, except that
a piece's first three free control points are set from the *decoded* end of the previous piece so
that velocity, acceleration and jerk continue across the join to within one stored unit (error
feedback: rounding errors do not pile up along the show). A degree-7 piece takes 3 + 56 bytes
against 132 uncompressed: the 4096-byte trajectory memory holds 69 of them instead of 31.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from math import comb

import numpy as np

from .crazyflie import CrazyflieTrajectory

F32 = np.float32
#: Stored units: millimetres, milliseconds, and the firmware's angle scale (tenths of a degree),
#: ``STORED_ANGLE_SCALE = 1800.0f / M_PI_F`` in float32.
DISTANCE_SCALE = F32(1000.0)
ANGLE_SCALE = F32(1800.0) / F32(np.pi)
#: Control points stored per storage type (constant, linear, cubic, degree 7).
STORED_POINTS = (0, 1, 3, 7)
START_BYTES = 8
#: The terminating header (types 0, duration 0).
END_BYTES = 3
#: How far (stored units: mm, or the angle unit) the first free control points of a piece may move
#: from the fit's own to continue the previous piece's decoded derivatives.
CONTINUATION_UNITS = 1.0
_FACS = (1, 1, 2, 6, 24, 120, 720, 5040)
INT16 = (-32768, 32767)


@dataclass(frozen=True, eq=False)
class CompressedTrajectory:
    """A compressed trajectory as stored: ``start`` (4,) int (x, y, z mm, yaw in stored angle
    units), ``durations_ms`` (P,) int, ``points`` a list of P pieces, each four lists (x, y, z,
    yaw) of 0, 1, 3 or 7 stored ints."""

    start: tuple[int, ...]  # (4,)
    durations_ms: tuple[int, ...]
    points: tuple[tuple[tuple[int, ...], ...], ...]

    @property
    def pieces(self) -> int:
        return len(self.durations_ms)

    def nbytes(self) -> int:
        """Bytes in trajectory memory, the terminating header included."""
        return START_BYTES + sum(3 + 2 * sum(len(a) for a in piece) for piece in self.points) + END_BYTES

    def pack(self) -> bytes:
        """The bytes written to trajectory memory (little endian, laid out as cflib's
        ``CompressedStart`` and ``CompressedSegment.pack`` do), ended by a header of duration 0:
        the decoder reads pieces until it meets one (``parse_header_of_current_piece``), and
        whatever an earlier upload left in memory must not be read as a piece."""
        out = bytearray(struct.pack("<hhhh", *self.start))
        for ms, piece in zip(self.durations_ms, self.points):
            kinds = sum(STORED_POINTS.index(len(a)) << (2 * i) for i, a in enumerate(piece))
            out += struct.pack("<BH", kinds, ms)
            for axis in piece:
                out += struct.pack(f"<{len(axis)}h", *axis)
        out += struct.pack("<BH", 0, 0)
        return bytes(out)


def parse(data: bytes) -> CompressedTrajectory:
    """The trajectory the firmware reads from memory (``piecewise_compressed_rewind`` and
    ``parse_header_of_current_piece``): the start point, then pieces until one of duration 0."""
    start = struct.unpack_from("<hhhh", data, 0)
    at = START_BYTES
    durations: list[int] = []
    points: list[tuple[tuple[int, ...], ...]] = []
    while True:
        kinds, ms = struct.unpack_from("<BH", data, at)
        at += 3
        if ms == 0:
            return CompressedTrajectory(tuple(start), tuple(durations), tuple(points))
        piece = []
        for i in range(4):
            n = STORED_POINTS[(kinds >> (2 * i)) & 3]
            piece.append(tuple(struct.unpack_from(f"<{n}h", data, at)))
            at += 2 * n
        durations.append(ms)
        points.append(tuple(piece))


def _polybezier(x: list, duration: F32) -> list:
    """``polybezier`` of pptraj.c in float32: monomial coefficients (8,) of the Bezier curve with
    control points x (1, 2, 4 or 8 float32) over ``duration``."""
    p = [F32(0.0)] * 8
    dim = len(x)
    if dim == 1:
        p[0] = x[0]
    elif dim == 2:  # polylinear
        p[0] = x[0]
        p[1] = F32((x[1] - x[0]) / duration)
    elif dim > 2:
        n = dim - 1
        for j in range(n + 1):
            coeff = F32(0.0)
            sign = -1 if j % 2 else 1
            for i in range(j + 1):
                coeff = F32(coeff + F32(F32(F32(sign) * x[i]) / F32(_FACS[i])) / F32(_FACS[j - i]))
                sign = -sign
            p[j] = F32(F32(coeff * F32(_FACS[n])) / F32(_FACS[n - j]))
        recip = F32(F32(1.0) / duration)  # polystretchtime
        scale = recip
        for i in range(1, 8):
            p[i] = F32(p[i] * scale)
            scale = F32(scale * recip)
    return p


def _polyval(p: list, t: F32) -> F32:
    x = F32(0.0)
    for c in reversed(p):
        x = F32(F32(x * t) + c)
    return x


def _start_point(start: tuple[int, ...]) -> list:
    """The decoded start point: ``value / STORED_DISTANCE_SCALE`` with the double literal 1000.0,
    stored in a float; the yaw divided by the float32 angle scale."""
    return [F32(np.float64(v) / 1000.0) for v in start[:3]] + [F32(F32(start[3]) / ANGLE_SCALE)]


def _decode_piece(prev: list, ms: int, piece) -> tuple[F32, list, list]:
    """One piece as ``piecewise_compressed_update_current_poly4d`` computes it from the end
    ``prev`` (4 float32) of the previous one: its duration, its poly4d (4 lists of 8 float32) and
    its end (``poly4d_eval`` at the duration)."""
    duration = F32(np.float64(ms) / 1000.0)  # duration_in_msec / STORED_DURATION_SCALE (double)
    poly = []
    for a, axis in enumerate(piece):
        scale = DISTANCE_SCALE if a < 3 else ANGLE_SCALE
        poly.append(_polybezier([prev[a]] + [F32(F32(v) / scale) for v in axis], duration))
    return duration, poly, [_polyval(p, duration) for p in poly]


def decode(ct: CompressedTrajectory) -> tuple[CrazyflieTrajectory, np.ndarray]:
    """What the firmware computes from the stored trajectory (``piecewise_compressed_rewind``,
    ``..._update_current_poly4d``, ``..._advance_playhead``): per piece its float32 duration and
    monomial coefficients (P, 4, 8), as a :class:`CrazyflieTrajectory` (float64 holding the
    float32 values), and the (P + 1, 4) float32 points the pieces start from (and the last end)."""
    prev = _start_point(ct.start)
    starts = [prev]
    durations, coeffs = [], []
    for ms, piece in zip(ct.durations_ms, ct.points):
        duration, poly, prev = _decode_piece(prev, ms, piece)
        starts.append(prev)
        durations.append(duration)
        coeffs.append(poly)
    traj = CrazyflieTrajectory(np.array(durations, dtype=np.float32).astype(float),
                               np.array(coeffs, dtype=np.float32).astype(float).reshape(-1, 4, 8))
    return traj, np.array(starts, dtype=np.float32)


def _to_bezier(c: np.ndarray, h: float) -> np.ndarray:
    """Control points (8,) of the degree-7 polynomial with ascending coefficients c (8,) in local
    time over [0, h]."""
    a = c * h ** np.arange(8)  # coefficients in u = s / h
    return np.array([sum(comb(i, j) / comb(7, j) * a[j] for j in range(i + 1)) for i in range(8)])


def _stored(value: float, axis: int) -> int:
    return int(np.rint(value * (1000.0 if axis < 3 else float(ANGLE_SCALE))))


class EncodingError(ValueError):
    """The trajectory cannot be stored (a coordinate beyond int16 in its unit, a piece longer than
    65.535 s or not a whole number of milliseconds)."""


def encode(traj: CrazyflieTrajectory) -> CompressedTrajectory:
    """Degree-7 Bezier pieces (constant where an axis does not move) from fitted pieces; see the
    module docstring. Raises :class:`EncodingError` when a value does not fit its storage."""
    first = traj.coefficients[0, :, 0]
    start = tuple(_stored(first[a], a) for a in range(4))
    for a, v in enumerate(start):
        if not INT16[0] <= v <= INT16[1]:
            raise EncodingError(f"start: {'xyz'[a] if a < 3 else 'yaw'} leaves the int16 range of its storage")
    prev = _start_point(start)  # the decoded end of the previous piece
    # its derivatives 1..3 there: the exact ones at the show's start
    deriv = [traj.coefficients[0, :, d] * _FACS[d] for d in (1, 2, 3)]
    points: list[tuple[tuple[int, ...], ...]] = []
    durations: list[int] = []
    for k in range(traj.pieces):
        h_exact = float(traj.durations[k])
        ms = int(round(h_exact * 1000.0))
        if abs(ms - h_exact * 1000.0) > 1e-3 or not 1 <= ms <= 65535:
            raise EncodingError(f"piece {k}: duration {h_exact:.6g} s is not a whole number of milliseconds "
                                "in 1..65535")
        h = float(F32(np.float64(ms) / 1000.0))
        piece = []
        for a in range(4):
            scale = 1000.0 if a < 3 else float(ANGLE_SCALE)
            b = _to_bezier(traj.coefficients[k, a], h)
            b0 = float(prev[a])
            # the first free points continue the previous piece's decoded velocity, acceleration
            # and jerk (each to one stored unit), the rest follow the fit
            # (each kept within CONTINUATION_UNITS of the fit's own point: where the pieces differ
            # much in length, continuing the previous piece's rounding exactly would swing far)
            q1 = _near(b0 + deriv[0][a] * h / 7.0, b[1], scale)
            q2 = _near(deriv[1][a] * h * h / 42.0 + 2.0 * q1 / scale - b0, b[2], scale)
            q3 = _near(deriv[2][a] * h**3 / 210.0 + (3.0 * q2 - 3.0 * q1) / scale + b0, b[3], scale)
            stored = [int(q1), int(q2), int(q3)] + [int(np.rint(v * scale)) for v in b[4:]]
            if all(v == int(np.rint(b0 * scale)) for v in stored) and not np.any(traj.coefficients[k, a, 1:]):
                stored = []  # a still axis: constant storage
            if any(not INT16[0] <= v <= INT16[1] for v in stored):
                raise EncodingError(f"piece {k}: axis {'xyz'[a] if a < 3 else 'yaw'} leaves the int16 range of "
                                    "its storage (+-32.767 m, +-3276.7 degrees)")
            piece.append(tuple(stored))
        points.append(tuple(piece))
        durations.append(ms)
        duration, poly, prev = _decode_piece(prev, ms, piece)
        hd = float(duration)
        deriv = [np.array([sum(_falling(j, d) * float(poly[a][j]) * hd ** (j - d) for j in range(d, 8))
                           for a in range(4)]) for d in (1, 2, 3)]
    return CompressedTrajectory(start, tuple(durations), tuple(points))


def _near(value: float, fit: float, scale: float) -> float:
    """``value`` in stored units, rounded, within CONTINUATION_UNITS of the fit's point ``fit``."""
    return float(np.rint(np.clip(value * scale, fit * scale - CONTINUATION_UNITS, fit * scale + CONTINUATION_UNITS)))


def _falling(j: int, d: int) -> float:
    out = 1.0
    for i in range(d):
        out *= j - i
    return out
