"""Differential flatness: flat outputs (p, psi) -> attitude, body rates, thrust, torque, rotor forces.

The construction (docs/mathematics.md, section 4), with the vehicle's linear drag in the thrust
(``m (p'' + g e_z) + d p'``, so the feed-forward is what the vehicle needs at speed), is evaluated on jets of order 2, so the body rates
``[w]x = R^T R'`` and angular accelerations ``[w']x = R^T R'' - [w]x^2`` are exact derivatives of
the very attitude that is output (no ``w_z = psi' z_W . z_B`` shortcut).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import enclosure as enc
from . import jet
from .vehicle import VehicleModel

GRAVITY_MPS2 = 9.81
#: Thrust acceleration ||p'' + g e_z|| below this (m/s^2) is free fall: the attitude is undefined.
FREE_FALL_MPS2 = 1e-3 * GRAVITY_MPS2
#: |z_B x x_C| below this: the body z axis is (nearly) parallel to the heading, yaw undefined.
HEADING_SINGULAR = 1e-3


@dataclass(frozen=True, eq=False)
class FlatState:
    """Full state and inputs of vehicles sampled on a grid; leading shape ``(...)`` e.g. (T, N).

    rotation (..., 3, 3) body to world;
    body_rate_radps, body_acc_radps2 (..., 3) body frame; thrust_n (...,); torque_nm (..., 3) body
    frame; rotor_force_n (..., 4) in the order f1..f4; tilt_rad (...,);
    free_fall, heading_singular (...,) bool flags where the map is undefined (outputs there are
    finite but meaningless and reported as violations).
    """

    rotation: np.ndarray
    body_rate_radps: np.ndarray
    body_acc_radps2: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray
    rotor_force_n: np.ndarray
    tilt_rad: np.ndarray
    free_fall: np.ndarray
    heading_singular: np.ndarray

    def take(self, index) -> FlatState:
        """The state at some of the samples: ``index`` selects along the leading (time) axis."""
        return FlatState(*(getattr(self, f.name)[index] for f in fields(self)))

    @staticmethod
    def concatenate(parts: list[FlatState]) -> FlatState:
        """Join states along the leading (time) axis."""
        return FlatState(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(FlatState)))


def quaternions(rotation: np.ndarray) -> np.ndarray:
    """Scalar-last unit quaternions (..., 4) with w >= 0 from rotation matrices (..., 3, 3).

    Shepperd's method as SciPy's ``Rotation.from_matrix`` computes it for orthonormal matrices
    (the flatness map's are, to rounding): of 1 + trace and 1 + 2 m_ii - trace the largest is
    the component computed first, the others follow from the off-diagonal sums and differences,
    then the quaternion is normalised. The same operations in the same order, so the same numbers
    as SciPy's (tested), without its per-matrix checks (a quarter of the time)."""
    m = [[rotation[..., i, j] for j in range(3)] for i in range(3)]
    trace = m[0][0] + m[1][1] + m[2][2]
    choice = np.zeros(trace.shape, dtype=np.int8)  # numpy.argmax of (m00, m11, m22, trace): the first largest
    largest = m[0][0]
    for index, candidate in ((1, m[1][1]), (2, m[2][2]), (3, trace)):
        above = candidate > largest
        choice[above] = index
        largest = np.where(above, candidate, largest)
    quat = np.empty(trace.shape + (4,))
    quat[..., 0], quat[..., 1], quat[..., 2] = m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]
    quat[..., 3] = 1 + trace
    for i in range(3):  # where m_ii is the largest: every component computed, then kept there
        j, k = (i + 1) % 3, (i + 2) % 3
        pick = choice == i
        for a, value in ((i, 1 - trace + 2 * m[i][i]), (j, m[j][i] + m[i][j]), (k, m[k][i] + m[i][k]),
                         (3, m[k][j] - m[j][k])):
            np.copyto(quat[..., a], value, where=pick)
    q = [quat[..., a] for a in range(4)]
    quat /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])[..., None]
    return np.where(quat[..., 3:4] < 0, -quat, quat) + 0.0


def _body_rate(x_b, y_b, z_b, dx, dy, dz) -> np.ndarray:
    """vee(R^T dR) for R = [x_b y_b z_b] and dR = [dx dy dz] (columns), antisymmetrised; every
    argument a tuple of the vector's three components (...,). Returns (..., 3).

    With R' this is the body rate w; with R'' it is w' (since vee(W^2) = 0 for skew W).
    """
    def d(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    out = np.empty(np.broadcast_shapes(x_b[0].shape, dx[0].shape) + (3,))
    out[..., 0] = d(z_b, dy) - d(y_b, dz)
    out[..., 1] = d(x_b, dz) - d(z_b, dx)
    out[..., 2] = d(y_b, dx) - d(x_b, dy)
    out *= 0.5
    return out


def _vector_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (..., 3), as numpy.cross computes it (the same bits) but without
    its axis juggling (three times faster on 16,000 vehicle-samples)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _norm0(a) -> np.ndarray:
    """Euclidean norm of the value (order 0) of a component-tuple vector jet."""
    return np.sqrt(a[0][0] * a[0][0] + a[1][0] * a[1][0] + a[2][0] * a[2][0])


def flat_to_state(position: np.ndarray, yaw: np.ndarray, vehicle: VehicleModel) -> FlatState:
    """Apply the flatness map.

    Parameters
    ----------
    position : (5, ..., 3) position and its derivatives 1..4 (m, m/s, m/s^2, m/s^3, m/s^4).
    yaw : (3, ...) yaw and its derivatives 1..2 (rad, rad/s, rad/s^2); it may have length 1 on
        axes it shares by broadcasting (every vehicle flying the VRB's yaw: (3, T, 1)).
    vehicle : mass, inertia and mixer.

    Vectors are carried as tuples of their three components, each a contiguous jet (3, ...):
    the products then run on contiguous arrays (twice as fast as on the xyz axis's stride), in
    the same order of operations, so the results are the same bits.
    """
    scale = np.array([1.0, 1.0, 0.5]).reshape((3,) + (1,) * (position.ndim - 2))  # 1 / k!: derivatives -> jet
    # (3, ...) each, contiguous: the thrust acceleration p'' + g e_z (scale[0] is 1, so adding g
    # after scaling is the same bits as before)
    t_jet = tuple(position[2:5, ..., i] * scale for i in range(3))
    t_jet[2][0] += GRAVITY_MPS2
    if vehicle.drag_nspm:
        # linear drag -d v: the rotors also push against it, thrust = m (p'' + g e_z) + d p'
        # (a vehicle without drag skips this, so its numbers are the same bits as without it)
        k_drag = vehicle.drag_nspm / vehicle.mass_kg
        for i in range(3):
            t_jet[i][...] += k_drag * (position[1:4, ..., i] * scale)
    free_fall = _norm0(t_jet) < FREE_FALL_MPS2
    if np.any(free_fall):
        # keep the numbers finite: where the thrust vanishes, point it up (flagged, never silent)
        for c, v in zip(t_jet, (0.0, 0.0, FREE_FALL_MPS2)):
            c[0][free_fall] = v
    t_norm = jet.sqrt(jet.dot_xyz(t_jet, t_jet))
    z_b = tuple(jet.div(c, t_norm) for c in t_jet)
    s, c = jet.sin_cos(jet.from_derivatives(yaw))
    zero = np.zeros_like(c)
    y_raw = jet.cross_xyz(z_b, (c, s, zero))
    heading_singular = _norm0(y_raw) < HEADING_SINGULAR
    if np.any(heading_singular):
        # keep the numbers finite: where z_B is parallel to the heading, take the heading a
        # quarter turn on (flagged, so never used silently)
        for dst, src in zip(y_raw, jet.cross_xyz(z_b, (-s, c, zero))):
            dst[:, heading_singular] = src[:, heading_singular]
    y_norm = jet.sqrt(jet.dot_xyz(y_raw, y_raw))
    y_b = tuple(jet.div(c, y_norm) for c in y_raw)
    x_b = jet.cross_xyz(y_b, z_b)
    at, d1, d2 = ([tuple(v[k] for v in b) for b in (x_b, y_b, z_b)] for k in range(3))
    # columns x_B, y_B, z_B: stored column-major (entry (i, j) at [j, i]) so that each component is
    # one contiguous copy (writing them at a stride of 9 cost 3 % of this map, and the checks never
    # read R); r0 is a (..., 3, 3) view of it, copied where a reader wants it contiguous
    columns = np.empty((3, 3) + at[0][0].shape)
    for j, column in enumerate(at):
        for i in range(3):
            columns[j, i] = column[i]
    r0 = np.moveaxis(columns, (0, 1), (-1, -2))
    w = _body_rate(*at, *d1)
    w_dot = 2.0 * _body_rate(*at, *d2)  # R'' = 2 x (jet coefficient 2); doubling is exact
    inertia = vehicle.inertia_kgm2
    jw = w @ inertia.T
    torque = w_dot @ inertia.T + _vector_cross(w, jw)
    thrust = vehicle.mass_kg * t_norm[0]
    wrench = np.concatenate([thrust[..., None], torque], axis=-1)
    rotor = wrench @ vehicle.mixer_inverse.T
    tilt = np.arccos(np.clip(z_b[2][0], -1.0, 1.0))
    return FlatState(r0, w, w_dot, thrust, torque, rotor, tilt, free_fall, heading_singular)


@dataclass(frozen=True, eq=False)
class FlatBounds:
    """Bounds of the flatness map's outputs over whole time intervals, leading shape (M, N).

    thrust_n, rotor_force_n : (lo, hi) pairs, (M, N) and (M, N, 4); tilt_rad and
    body_rate_radps : upper bounds (M, N); free_fall, heading_singular : (M, N) bool where the
    interval may reach the singularity (the attitude is then not bounded: the other bounds there
    are infinite).
    """

    thrust_n: tuple[np.ndarray, np.ndarray]
    rotor_force_n: tuple[np.ndarray, np.ndarray]
    tilt_rad: np.ndarray
    body_rate_radps: np.ndarray
    free_fall: np.ndarray
    heading_singular: np.ndarray


def _vee_bound(x_b, y_b, z_b, dx, dy, dz, scale: float):
    """scale * vee(R^T dR) antisymmetrised (as :func:`_body_rate`) on order-0 interval jets."""
    d = enc.dot
    return enc.stack([d(z_b, dy) - d(y_b, dz), d(x_b, dz) - d(z_b, dx), d(y_b, dx) - d(x_b, dy)]).scale(0.5 * scale)


def flat_bounds(position, yaw, vehicle: VehicleModel) -> FlatBounds:
    """The flatness map on interval jets (:mod:`vrbopt.enclosure`): bounds over each interval.

    position : IJet (5, M, N, 3) of the vehicles' positions (Taylor coefficients to snap);
    yaw : IJet (3, M, N) of their yaw.
    """
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):  # unbounded where singular
        return _flat_bounds(position, yaw, vehicle)


def _flat_bounds(position, yaw, vehicle: VehicleModel) -> FlatBounds:
    k = np.arange(3)
    factor = ((k + 2) * (k + 1)).reshape(-1, 1, 1, 1).astype(float)  # p'' jet from p's jet
    acc = enc.IJet(position.c[2:5] * factor, position.r[2:5] * factor).shift(np.array([0.0, 0.0, GRAVITY_MPS2]))
    if vehicle.drag_nspm:  # + (d / m) p', as in flat_to_state
        vel = (k + 1).reshape(-1, 1, 1, 1).astype(float)  # p' jet from p's jet
        acc = acc + enc.IJet(position.c[1:4] * vel, position.r[1:4] * vel).scale(vehicle.drag_nspm / vehicle.mass_kg)
    norm = enc.sqrt(enc.dot(acc, acc))
    free_fall = norm.lo[0] <= FREE_FALL_MPS2
    z_b = enc.div(acc, enc.IJet(norm.c[..., None], norm.r[..., None]))
    s, c = enc.sin_cos(yaw)
    x_c = enc.stack([c, s, enc.IJet(np.zeros_like(c.c), np.zeros_like(c.r))])
    y_raw = enc.cross(z_b, x_c)
    y_norm = enc.sqrt(enc.dot(y_raw, y_raw))
    heading_singular = y_norm.lo[0] <= HEADING_SINGULAR
    y_b = enc.div(y_raw, enc.IJet(y_norm.c[..., None], y_norm.r[..., None]))
    x_b = enc.cross(y_b, z_b)
    at, d1, d2 = ([enc.IJet(j.c[k : k + 1], j.r[k : k + 1]) for j in (x_b, y_b, z_b)] for k in range(3))
    w = _vee_bound(at[0], at[1], at[2], d1[0], d1[1], d1[2], 1.0)  # (1, M, N, 3) intervals of the body rate
    w_dot = _vee_bound(at[0], at[1], at[2], d2[0], d2[1], d2[2], 2.0)
    j_mat = vehicle.inertia_kgm2
    jw = enc.IJet(w.c @ j_mat.T, w.r @ np.abs(j_mat).T)
    jwd = enc.IJet(w_dot.c @ j_mat.T, w_dot.r @ np.abs(j_mat).T)
    torque = jwd + enc.cross(w, jw)
    thrust = norm.scale(vehicle.mass_kg)
    wrench_c = np.concatenate([thrust.c[:1, ..., None], torque.c], axis=-1)[0]
    wrench_r = np.concatenate([thrust.r[:1, ..., None], torque.r], axis=-1)[0]
    m_inv = vehicle.mixer_inverse
    rotor_c, rotor_r = wrench_c @ m_inv.T, wrench_r @ np.abs(m_inv).T
    rotor_r = rotor_r + 4 * np.finfo(float).eps * (np.abs(rotor_c) + rotor_r)
    tilt = np.arccos(np.clip(z_b.lo[0][..., 2], -1.0, 1.0))
    rate = np.sqrt(np.sum((np.abs(w.c[0]) + w.r[0]) ** 2, axis=-1))
    bad = free_fall | heading_singular
    tilt = np.where(free_fall, np.pi, tilt)
    rate = np.where(bad, np.inf, rate)
    rotor_lo = np.where(bad[..., None], -np.inf, rotor_c - rotor_r)
    rotor_hi = np.where(bad[..., None], np.inf, rotor_c + rotor_r)
    return FlatBounds((thrust.lo[0], thrust.hi[0]), (rotor_lo, rotor_hi), tilt, rate, free_fall, heading_singular)
