"""The evaluation before the component-first rewrite, kept as the per-sample benchmark's baseline.

The flatness map on jets whose last axis is xyz (sliced with stride 3), vehicle positions by the
same layout, and the VRB's yaw repeated for every vehicle before the flatness map: the code of
``vrbopt.flatness.flat_to_state``, ``vrbopt.jet.matvec`` and ``vrbopt.sampling.evaluate`` as they
were, on today's generic jet primitives (whose results are the same bits). It gives the same
numbers as today's evaluation, which the benchmark asserts before timing.
"""

from __future__ import annotations

import numpy as np

from vrbopt import jet
from vrbopt.flatness import FREE_FALL_MPS2, GRAVITY_MPS2, HEADING_SINGULAR, FlatState
from vrbopt.sampling import Samples
from vrbopt.vehicle import VehicleModel
from vrbopt.vrb import K_MAX


def _body_rate(x_b: np.ndarray, y_b: np.ndarray, z_b: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """vee(R^T dR) for R = [x_b y_b z_b] and dR = [dx dy dz] (columns), antisymmetrised.

    With R' this is the body rate w; with R'' it is w' (since vee(W^2) = 0 for skew W).
    """
    def d(a, b):
        return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]

    return 0.5 * np.stack([d(z_b, dy) - d(y_b, dz), d(x_b, dz) - d(z_b, dx), d(y_b, dx) - d(x_b, dy)], axis=-1)


def flat_to_state(position: np.ndarray, yaw: np.ndarray, vehicle: VehicleModel) -> FlatState:
    """Apply the flatness map.

    Parameters
    ----------
    position : (5, ..., 3) position and its derivatives 1..4 (m, m/s, m/s^2, m/s^3, m/s^4).
    yaw : (3, ...) yaw and its derivatives 1..2 (rad, rad/s, rad/s^2).
    vehicle : mass, inertia and mixer.
    """
    thrust_acc = position[2:5].copy()
    thrust_acc[0, ..., 2] += GRAVITY_MPS2
    t_jet = jet.from_derivatives(thrust_acc)  # (3, ..., 3)
    if vehicle.drag_nspm:  # linear drag, as today's map has it: thrust = m (p'' + g e_z) + d p'
        t_jet += (vehicle.drag_nspm / vehicle.mass_kg) * jet.from_derivatives(position[1:4])
    free_fall = np.linalg.norm(t_jet[0], axis=-1) < FREE_FALL_MPS2
    if np.any(free_fall):
        # keep the numbers finite: where the thrust vanishes, point it up (flagged, never silent)
        t_jet[0][free_fall] = np.array([0.0, 0.0, FREE_FALL_MPS2])
    t_norm = jet.sqrt(jet.dot(t_jet, t_jet))
    z_b = jet.div(t_jet, t_norm[..., None])
    s, c = jet.sin_cos(jet.from_derivatives(yaw))
    x_c = np.stack([c, s, np.zeros_like(c)], axis=-1)
    y_raw = jet.cross(z_b, x_c)
    heading_singular = np.linalg.norm(y_raw[0], axis=-1) < HEADING_SINGULAR
    if np.any(heading_singular):
        # keep the numbers finite: where z_B is parallel to the heading, take the heading a
        # quarter turn on (flagged, so never used silently)
        x_c2 = np.stack([-s, c, np.zeros_like(c)], axis=-1)
        y_raw[:, heading_singular] = jet.cross(z_b, x_c2)[:, heading_singular]
    y_norm = jet.sqrt(jet.dot(y_raw, y_raw))
    y_b = jet.div(y_raw, y_norm[..., None])
    x_b = jet.cross(y_b, z_b)
    r0 = np.stack([x_b[0], y_b[0], z_b[0]], axis=-1)  # columns x_B, y_B, z_B
    w = _body_rate(x_b[0], y_b[0], z_b[0], x_b[1], y_b[1], z_b[1])
    w_dot = _body_rate(x_b[0], y_b[0], z_b[0], 2.0 * x_b[2], 2.0 * y_b[2], 2.0 * z_b[2])
    inertia = vehicle.inertia_kgm2
    jw = w @ inertia.T
    torque = w_dot @ inertia.T + np.cross(w, jw)
    thrust = vehicle.mass_kg * t_norm[0]
    wrench = np.concatenate([thrust[..., None], torque], axis=-1)
    rotor = wrench @ vehicle.mixer_inverse.T
    tilt = np.arccos(np.clip(z_b[0][..., 2], -1.0, 1.0))
    return FlatState(r0, w, w_dot, thrust, torque, rotor, tilt, free_fall, heading_singular)


def _matvec0(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    # explicit 3-term sum: much faster than einsum with broadcasting for 3x3 batches
    return m[..., :, 0] * v[..., None, 0] + m[..., :, 1] * v[..., None, 1] + m[..., :, 2] * v[..., None, 2]


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product of jets: ``m`` is ``(K+1, ..., 3, 3)``, ``v`` is ``(K+1, ..., 3)``."""
    order = m.shape[0]
    out = np.zeros(np.broadcast_shapes(m.shape[:-1], v.shape))
    live = [bool(np.any(v[k])) for k in range(order)]  # a hold's r has no moving terms: skip them
    for k in range(order):
        for j in range(k + 1):
            if live[k - j]:
                out[k] += _matvec0(m[j], v[k - j])
    return out


def evaluate(vrb, local, t, vehicle) -> Samples:
    """``vrbopt.sampling.evaluate`` with the previous layout (see the module docstring)."""
    t = np.asarray(t, dtype=float)
    state = vrb.state(t)
    r_jet = jet.from_derivatives(local.derivatives(state.t, K_MAX, "right"))
    rot = state.rotation_jet()[:, :, None, :, :]
    position = jet.to_derivatives(state.position_jet()[:, :, None, :] + matvec(rot, r_jet))
    yaw = np.repeat(state.angles[:3, :, 2][:, :, None], local.value_shape[0], axis=2)
    return Samples(t, state, position, yaw, flat_to_state(position, yaw, vehicle))
