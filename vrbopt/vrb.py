"""The virtual rigid body (VRB): keyframes -> a C^4 trajectory in SE(3).

Six coordinates ``(x, y, z, roll, pitch, yaw)`` are each a min-snap piecewise polynomial through
the keyframes. Angles are splined as plain real numbers (never wrapped: 0 -> 360 degrees is one
full turn), and ``R_v = Rz(yaw) Ry(pitch) Rx(roll)`` is evaluated on jets, which gives
``R_v, R_v', ..., R_v''''`` exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import jet
from .polynomial import PiecewisePolynomial
from .spline import MinSnapSolution

#: Derivative orders carried for every flat output (0..4: position to snap).
K_MAX = 4


def euler_zyx_jet(angles: np.ndarray) -> np.ndarray:
    """Rotation-matrix jet from a jet of ZYX Euler angles.

    Parameters
    ----------
    angles : (K+1, ..., 3) jet of (roll, pitch, yaw), rad.

    Returns
    -------
    (K+1, ..., 3, 3) jet of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body to world).
    """
    sr, cr = jet.sin_cos(angles[..., 0])
    sp, cp = jet.sin_cos(angles[..., 1])
    sy, cy = jet.sin_cos(angles[..., 2])
    m = jet.mul
    cy_sp, sy_sp = m(cy, sp), m(sy, sp)
    rows = [
        [m(cy, cp), m(cy_sp, sr) - m(sy, cr), m(cy_sp, cr) + m(sy, sr)],
        [m(sy, cp), m(sy_sp, sr) + m(cy, cr), m(sy_sp, cr) - m(cy, sr)],
        [-sp, m(cp, sr), m(cp, cr)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


@dataclass(frozen=True, eq=False)
class VrbState:
    """The VRB sampled at times ``t``, derivatives 0..4 stacked first.

    position : (5, T, 3) m, m/s, ...; angles : (5, T, 3) rad (roll, pitch, yaw), rad/s, ...;
    rotation : (5, T, 3, 3) R_v and its time derivatives.
    """

    t: np.ndarray
    position: np.ndarray
    angles: np.ndarray
    rotation: np.ndarray

    def take(self, index) -> VrbState:
        """The state at some of the samples: ``index`` selects along the time axis."""
        return VrbState(self.t[index], self.position[:, index], self.angles[:, index], self.rotation[:, index])

    @staticmethod
    def concatenate(parts: list[VrbState]) -> VrbState:
        """Join states along the time axis."""
        return VrbState(np.concatenate([p.t for p in parts]),
                        *(np.concatenate([getattr(p, f.name) for p in parts], axis=1) for f in fields(VrbState)[1:]))

    def rotation_jet(self) -> np.ndarray:
        return jet.from_derivatives(self.rotation)

    def position_jet(self) -> np.ndarray:
        return jet.from_derivatives(self.position)


@dataclass(frozen=True, eq=False)
class VrbTrajectory:
    """A VRB trajectory: one piecewise polynomial of value shape (6,) = (x, y, z, roll, pitch, yaw).

    Units: metres and radians, seconds.
    """

    coordinates: PiecewisePolynomial
    solution: MinSnapSolution | None = None

    @property
    def start(self) -> float:
        return self.coordinates.start

    @property
    def end(self) -> float:
        return self.coordinates.end

    def restrict(self, t0: float, t1: float) -> VrbTrajectory:
        """The trajectory's pieces owning some time in [t0, t1] (same bits there), no solution."""
        return VrbTrajectory(self.coordinates.restrict(t0, t1))

    def state(self, t: np.ndarray) -> VrbState:
        """Sample positions, angles and the rotation with derivatives 0..4 at times t (T,)."""
        t = np.asarray(t, dtype=float)
        c = self.coordinates.derivatives(t, K_MAX)  # (5, T, 6)
        rotation = jet.to_derivatives(euler_zyx_jet(jet.from_derivatives(c[..., 3:])))
        return VrbState(t, c[..., :3], c[..., 3:], rotation)
