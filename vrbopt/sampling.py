"""The one evaluation path: a plan (VRB trajectory + local plan) -> every vehicle's feed-forward.

Every consumer of a plan (the checks, the tables, the optimiser's re-check, ``compare``, the
closed loop, the Crazyflie and Skybrush exports) samples it here: VRB state, vehicle positions
with derivatives to snap (Theorem 2 on jets), yaw with two derivatives, and, given a vehicle
model, the flatness map (attitude, body rates and accelerations, thrust, torques, rotor forces).
Index order is time, vehicle, axis.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from . import jet
from .flatness import FlatState, flat_to_state, quaternions
from .formation import vehicle_positions
from .polynomial import PiecewisePolynomial
from .vehicle import VehicleModel
from .vrb import K_MAX, VrbState, VrbTrajectory


@dataclass(frozen=True, eq=False)
class Samples:
    """A plan sampled at times ``t`` (T,), s.

    vrb : the VRB state (positions, angles, R_v, derivatives 0..4).
    position : (5, T, N, 3) world positions and derivatives 1..4 (m, m/s, ..., m/s^4).
    yaw : (3, T, N) yaw and its derivatives 1..2 (rad, rad/s, rad/s^2); inherited from the VRB.
    state : the flatness map at every sample, leading shape (T, N); None when sampled without a
        vehicle model (positions only).
    """

    t: np.ndarray
    vrb: VrbState
    position: np.ndarray
    yaw: np.ndarray
    state: FlatState | None

    @property
    def flat(self) -> FlatState:
        """The flatness map's state (for samples taken with a vehicle model)."""
        if self.state is None:
            raise ValueError("these samples were taken without a vehicle model: no attitude, thrust or rotor forces")
        return self.state

    def take(self, index) -> Samples:
        """Some of the samples: ``index`` selects along the time axis."""
        return Samples(self.t[index], self.vrb.take(index), self.position[:, index], self.yaw[:, index],
                       None if self.state is None else self.state.take(index))

    @staticmethod
    def concatenate(parts: list[Samples]) -> Samples:
        """Join samples along the time axis."""
        states = [p.state for p in parts]
        known = [s for s in states if s is not None]
        return Samples(np.concatenate([p.t for p in parts]), VrbState.concatenate([p.vrb for p in parts]),
                       np.concatenate([p.position for p in parts], axis=1), np.concatenate([p.yaw for p in parts], axis=1),
                       FlatState.concatenate(known) if len(known) == len(states) else None)

    def quaternions(self) -> np.ndarray:
        """(T, N, 4) body-to-world attitude, scalar-last, w >= 0."""
        return quaternions(self.flat.rotation)


def sample_times(start: float, end: float, rate_hz: float) -> np.ndarray:
    """Uniform grid ``start + k / rate`` up to ``end`` (the end itself when it lies on the grid), s."""
    return Grid.uniform(start, end, rate_hz).times()


@dataclass(frozen=True)
class Grid:
    """A uniform time grid of ``count`` samples: ``start + (k * stride) / rate_hz``, k = 0, 1, ...

    The times are computed exactly as :func:`sample_times` at ``rate_hz`` computes the ones it
    keeps (every ``stride``-th), so a part of the grid is the same numbers as the whole grid's
    part, and the grid is never held in memory whole.
    """

    start: float
    rate_hz: float
    count: int
    stride: int = 1

    @staticmethod
    def uniform(start: float, end: float, rate_hz: float) -> Grid:
        """The grid of :func:`sample_times` (start, end, rate_hz)."""
        return Grid(start, rate_hz, int(np.floor((end - start) * rate_hz + 1e-9)) + 1)

    def times(self, a: int = 0, b: int | None = None) -> np.ndarray:
        """Times of the samples a..b-1 (all by default), s."""
        b = self.count if b is None else min(b, self.count)
        return self.start + (np.arange(a, b) * self.stride) / self.rate_hz

    def chunks(self, size: int, a: int = 0, b: int | None = None) -> Iterator[np.ndarray]:
        """Times of the samples a..b-1 (all by default) in consecutive parts of at most ``size``
        samples, the parts starting at a, a + size, ..."""
        b = self.count if b is None else min(b, self.count)
        for c in range(a, b, size):
            yield self.times(c, min(c + size, b))


def evaluate(vrb: VrbTrajectory, local: PiecewisePolynomial, t: np.ndarray,
             vehicle: VehicleModel | None = None) -> Samples:
    """Sample a plan at times ``t`` (T,), s: the local plan ``local`` (value shape (N, 3), m, VRB
    frame) carried by the VRB ``vrb``; with ``vehicle``, the flatness map too."""
    return _carried(vrb.state(np.asarray(t, dtype=float)), local, vehicle)


def _carried(state: VrbState, local: PiecewisePolynomial, vehicle: VehicleModel | None) -> Samples:
    """:func:`evaluate` from the VRB already sampled."""
    position = vehicle_positions(state, local)
    n_veh = local.value_shape[0]
    vrb_yaw = state.angles[:3, :, 2][:, :, None]  # (3, T, 1): every vehicle flies the VRB's yaw
    yaw = np.repeat(vrb_yaw, n_veh, axis=2)
    flat = None if vehicle is None else flat_to_state(position, vrb_yaw, vehicle)
    return Samples(state.t, state, position, yaw, flat)


#: Samples of the VRB evaluated at once by :func:`evaluate_chunks` (a chunk of a big team is a
#: few samples, and the VRB's state costs the same few hundred array operations for 16 or 512).
VRB_SPAN_SAMPLES = 512


def evaluate_chunks(vrb: VrbTrajectory, local: PiecewisePolynomial, grid: Grid, vehicle: VehicleModel | None,
                    chunk: int, a: int = 0, b: int | None = None) -> Iterator[Samples]:
    """:func:`evaluate` over the grid's samples a..b-1 (all by default) in consecutive chunks of
    at most ``chunk`` samples (memory bounded by the chunk, whatever the grid's length). A
    sample's numbers depend on its chunk only to rounding (matrix products of other row counts
    round differently; the tasks' chunks never depend on who runs them)."""
    span = chunk * max(1, VRB_SPAN_SAMPLES // chunk)
    for t in grid.chunks(span, a, b):
        state = vrb.state(t)
        for c in range(0, t.size, chunk):
            yield _carried(state.take(slice(c, c + chunk)), local, vehicle)


def jet_chunks(vrb: VrbTrajectory, local: PiecewisePolynomial, grid: Grid, chunk: int, a: int = 0,
               b: int | None = None) -> Iterator[tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    """What the compiled check reads (:mod:`vrbopt._check_kernel`), in :func:`evaluate_chunks`'
    chunks: the times (T,) and the VRB's rotation jet (5, T, 3, 3), origin jet (5, T, 3), the
    local positions' jet (5, T, N, 3) and the yaw with two derivatives (3, T)."""
    span = chunk * max(1, VRB_SPAN_SAMPLES // chunk)
    for t in grid.chunks(span, a, b):
        state = vrb.state(t)
        for c in range(0, t.size, chunk):
            part = state.take(slice(c, c + chunk))
            r = jet.from_derivatives(local.derivatives(part.t, K_MAX, "right"), in_place=True)
            yield part.t, (part.rotation_jet(), part.position_jet(), r, part.angles[:3, :, 2])


def plan_part(vrb: VrbTrajectory, local: PiecewisePolynomial, grid: Grid, a: int, b: int
              ) -> tuple[VrbTrajectory, PiecewisePolynomial]:
    """The VRB and the local plan with only the pieces owning the grid's samples a..b-1: the same
    bits there as the whole, and less to send to a worker."""
    b = min(b, grid.count)
    t0, t1 = grid.times(a, a + 1)[0], grid.times(b - 1, b)[0]
    return vrb.restrict(t0, t1), local.restrict(t0, t1)
