"""The true vehicles' dynamics: rigid-body quadrotors with lagging rotors, integrated by RK4.

Per vehicle

    m p'' = R e3 sum(u) - m g e3 + c_d (w_wind - p'),   R' = R [w]x,
    J w' = tau(u) - w x J w,                             u' = (u_cmd - u) / tau_m,

with the rotor forces ``u`` lagging the commands (first order, ``rotor_lag_s``). Integration:
classical Runge-Kutta 4 with the commands held over each step; R is projected back onto SO(3)
after every step (a Newton step of the polar decomposition).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..flatness import GRAVITY_MPS2


def vee(m: np.ndarray) -> np.ndarray:
    return np.stack([m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]], -1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (numpy's cross is slow on small arrays)."""
    out = np.empty_like(a if a.ndim >= b.ndim else b)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


# [w]x as a scatter of w's components (signs folded in) into the 9 entries of a 3x3 matrix
_HAT_INDEX = np.array([5, 7, 6, 2, 1, 3])  # (1,2)=-wx, (2,1)=wx, (2,0)=-wy, (0,2)=wy, (0,1)=-wz, (1,0)=wz
_HAT_SOURCE = np.array([0, 0, 1, 1, 2, 2])
_HAT_SIGN = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0])


def hat_matrix(w: np.ndarray) -> np.ndarray:
    """[w]x (N, 3, 3) for w (N, 3)."""
    hat = np.zeros((w.shape[0], 9))
    hat[:, _HAT_INDEX] = w[:, _HAT_SOURCE] * _HAT_SIGN
    return hat.reshape(-1, 3, 3)


def _project_so3(r: np.ndarray) -> np.ndarray:
    """Nearest rotation to a nearly orthonormal R: one Newton step of the polar iteration,
    R (3 - R^T R) / 2, which squares the distance from SO(3) (1e-12 after a 2 ms step)."""
    return 0.5 * r @ (_THREE_I - np.swapaxes(r, -1, -2) @ r)


_THREE_I = 3.0 * np.eye(3)


@dataclass(frozen=True, eq=False)
class Plant:
    """The true vehicles' dynamics on the packed state y (N, 22):
    p (0:3), v (3:6), R row-major (6:15), w (15:18), rotor forces u (18:22)."""

    mass_kg: float
    inertia_kgm2: np.ndarray
    mixer: np.ndarray
    drag_nspm: float = 0.0
    rotor_lag_s: float = 0.0
    # derived in __post_init__
    inertia_diag: np.ndarray | None = field(init=False, default=None)
    inertia_inv: np.ndarray = field(init=False, default_factory=lambda: np.eye(3))
    torque_map: np.ndarray = field(init=False, default_factory=lambda: np.zeros((4, 3)))

    def __post_init__(self) -> None:
        j = self.inertia_kgm2
        diagonal = np.allclose(j, np.diag(np.diag(j)), rtol=0.0, atol=0.0)
        # a diagonal inertia (every preset) turns the matrix products into elementwise ones
        object.__setattr__(self, "inertia_diag", np.diag(j).copy() if diagonal else None)
        object.__setattr__(self, "inertia_inv", np.linalg.inv(j))
        object.__setattr__(self, "torque_map", self.mixer[1:].T.copy())

    def derivative(self, y: np.ndarray, u_cmd: np.ndarray, wind: np.ndarray) -> np.ndarray:
        n = y.shape[0]
        dy = np.empty_like(y)
        v, u = y[:, 3:6], y[:, 18:22]
        r = y[:, 6:15].reshape(n, 3, 3)
        w = y[:, 15:18]
        hat = hat_matrix(w)  # [w]x, used twice: R' = R [w]x and the gyroscopic w x (J w)
        dy[:, 0:3] = v
        acc = r[:, :, 2] * (u.sum(axis=1) / self.mass_kg)[:, None] - _GRAVITY
        if self.drag_nspm:
            acc += (self.drag_nspm / self.mass_kg) * (wind - v)
        dy[:, 3:6] = acc
        dy[:, 6:15] = (r @ hat).reshape(n, 9)
        jd = self.inertia_diag
        if jd is not None:
            dy[:, 15:18] = (u @ self.torque_map - (hat @ (w * jd)[:, :, None])[:, :, 0]) / jd
        else:
            jw = w @ self.inertia_kgm2.T
            dy[:, 15:18] = (u @ self.torque_map - (hat @ jw[:, :, None])[:, :, 0]) @ self.inertia_inv.T
        dy[:, 18:22] = (u_cmd - u) / self.rotor_lag_s if self.rotor_lag_s > 0 else 0.0
        return dy

    def step(self, y: np.ndarray, u_cmd: np.ndarray, wind: np.ndarray, dt: float) -> np.ndarray:
        """One classical Runge-Kutta 4 step with the commands and the wind held, then R back on SO(3)."""
        k1 = self.derivative(y, u_cmd, wind)
        k2 = self.derivative(y + (0.5 * dt) * k1, u_cmd, wind)
        k3 = self.derivative(y + (0.5 * dt) * k2, u_cmd, wind)
        k4 = self.derivative(y + dt * k3, u_cmd, wind)
        y = y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        y[:, 6:15] = _project_so3(y[:, 6:15].reshape(-1, 3, 3)).reshape(-1, 9)
        return y


_GRAVITY = np.array([0.0, 0.0, GRAVITY_MPS2])
