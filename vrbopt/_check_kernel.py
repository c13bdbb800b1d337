"""The check grid compiled (Numba): world positions (Theorem 2), the flatness map and every
actuator and motion margin, one vehicle-sample at a time.

The same formulas as :func:`vrbopt.formation.vehicle_positions`, :func:`vrbopt.flatness.flat_to_state`
and :func:`vrbopt.checks.actuator_quantities`, in the same order of operations on scalars: the
array code makes a few hundred NumPy calls per chunk, each writing a temporary of the chunk's size,
where this writes only the margins. The matrix products (inertia, mixer) sum in another order than
NumPy's, so the numbers agree to rounding, not bit for bit (a test holds them to 1e-12 of each
quantity's scale); the pipeline uses it for the show's own check grid when Numba is installed (the
``fast`` extra) and the array code otherwise.

Plain Python in the subset Numba compiles: :func:`compiled` jit-compiles it (or loads its cached
machine code).
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np

from .flatness import FREE_FALL_MPS2, GRAVITY_MPS2, HEADING_SINGULAR
from .vehicle import VehicleModel, preset

_COMPILED = None
_HELPERS = ("_mul", "_div", "_sqrt", "_cross", "_two_sided", "run")


def compiled():
    """The compiled :func:`run`, or None without Numba."""
    global _COMPILED
    if _COMPILED is None and importlib.util.find_spec("numba") is not None:
        import numba

        g = globals()
        for name in _HELPERS:
            g[name] = numba.njit(cache=True, nogil=True)(g[name])
        _COMPILED = g["run"]
    return _COMPILED


def warm() -> None:
    """Compile (or load from Numba's cache) the kernel for the argument types a solve passes."""
    if compiled() is not None:
        check_chunk(np.zeros((5, 1, 3, 3)), np.zeros((5, 1, 3)), np.zeros((5, 1, 1, 3)), np.zeros((3, 1)),
                    preset("crazyflie"))


def quantities(vehicle: VehicleModel) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """The quantities checked, in :func:`vrbopt.checks.actuator_quantities`' order (with the motion
    limits), each's slot in the kernel's output (-1: no limit set), and the limits' values."""
    m = vehicle.motion
    names = ["rotor_force_n", "thrust_n", "tilt_rad", "body_rate_radps"]
    optional = [("speed_xy_mps", m.max_speed_xy_mps), ("climb_mps", m.max_climb_mps),
                ("descent_mps", m.max_descent_mps), ("acceleration_xy_mps2", m.max_acceleration_mps2),
                ("acceleration_z_mps2", m.max_acceleration_mps2), ("altitude_m", m.ceiling_m)]
    slots = np.full(11, -1, dtype=np.int64)  # 4 actuator, 6 motion, the geofence's first
    for k in range(4):
        slots[k] = k
    limits = np.zeros(12)
    for k, (name, limit) in enumerate(optional):
        if limit is not None:
            slots[4 + k] = len(names)
            names.append(name)
            limits[k] = limit
    if m.geofence_m is not None:
        slots[10] = len(names)
        names += ["geofence_x_m", "geofence_y_m", "geofence_z_m"]
        limits[6:9], limits[9:12] = m.geofence_m[0], m.geofence_m[1]
    return tuple(names), slots, limits


def check_chunk(rot: np.ndarray, pos: np.ndarray, r: np.ndarray, yaw: np.ndarray, vehicle: VehicleModel
                ) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Margins of every vehicle-sample of a chunk.

    rot (5, T, 3, 3), pos (5, T, 3): the VRB's rotation and origin jets; r (5, T, N, 3): the local
    positions' jet; yaw (3, T): the VRB's yaw and its two derivatives. Returns the quantity names
    and (Q, T, N) margins, values and limits (as :func:`vrbopt.checks.actuator_quantities`), and the
    (T, N) free-fall and heading flags.
    """
    names, slots, limits = quantities(vehicle)
    n_t, n_v = r.shape[1], r.shape[2]
    margin, value, limit = (np.empty((len(names), n_t, n_v)) for _ in range(3))
    free_fall, heading = np.empty((n_t, n_v), dtype=np.bool_), np.empty((n_t, n_v), dtype=np.bool_)
    scalars = np.array([vehicle.mass_kg, vehicle.drag_nspm / vehicle.mass_kg, vehicle.rotor_force_min_n,
                        vehicle.rotor_force_max_n, vehicle.thrust_min_n, vehicle.thrust_max_n, vehicle.max_tilt_rad,
                        vehicle.max_body_rate_radps, 1.0 if vehicle.drag_nspm else 0.0])
    run = compiled()
    run(np.ascontiguousarray(rot), np.ascontiguousarray(pos), np.ascontiguousarray(r), np.ascontiguousarray(yaw),
        scalars, np.ascontiguousarray(vehicle.inertia_kgm2, dtype=float),
        np.ascontiguousarray(vehicle.mixer_inverse, dtype=float), slots, limits, margin, value, limit, free_fall,
        heading)
    return names, margin, value, limit, free_fall, heading


def _mul(a0, a1, a2, b0, b1, b2):
    """Product of two order-2 jets (jet.mul's order of additions)."""
    return a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0


def _div(a0, a1, a2, b0, b1, b2):
    q0 = a0 / b0
    q1 = (a1 - b1 * q0) / b0
    q2 = (a2 - b1 * q1 - b2 * q0) / b0
    return q0, q1, q2


def _sqrt(a0, a1, a2):
    s0 = math.sqrt(a0)
    two = 2.0 * s0
    s1 = a1 / two
    s2 = (a2 - s1 * s1) / two
    return s0, s1, s2


def _cross(a, b):
    """Cross product of two vector jets, each ((x0, x1, x2), (y0, ...), (z0, ...))."""
    p = _mul(a[1][0], a[1][1], a[1][2], b[2][0], b[2][1], b[2][2])
    q = _mul(a[2][0], a[2][1], a[2][2], b[1][0], b[1][1], b[1][2])
    x = (p[0] - q[0], p[1] - q[1], p[2] - q[2])
    p = _mul(a[2][0], a[2][1], a[2][2], b[0][0], b[0][1], b[0][2])
    q = _mul(a[0][0], a[0][1], a[0][2], b[2][0], b[2][1], b[2][2])
    y = (p[0] - q[0], p[1] - q[1], p[2] - q[2])
    p = _mul(a[0][0], a[0][1], a[0][2], b[1][0], b[1][1], b[1][2])
    q = _mul(a[1][0], a[1][1], a[1][2], b[0][0], b[0][1], b[0][2])
    z = (p[0] - q[0], p[1] - q[1], p[2] - q[2])
    return x, y, z


def _two_sided(v, low, high):
    """(margin, value, limit) of v against [low, high], judged on the nearer side."""
    below, above = v - low, high - v
    if below < above:
        return below, v, low
    return above, v, high


def run(rot, pos, r, yaw, scalars, inertia, mixer_inv, slots, limits, margin, value, limit, free_fall, heading):
    n_t, n_v = r.shape[1], r.shape[2]
    mass, k_drag, f_min, f_max, t_min, t_max, tilt_max, rate_max, drag = (
        scalars[0], scalars[1], scalars[2], scalars[3], scalars[4], scalars[5], scalars[6], scalars[7], scalars[8])
    fact = (1.0, 1.0, 2.0, 6.0, 24.0)
    p = np.empty((5, 3))
    tj = np.empty((3, 3))
    w = np.empty(3)
    wd = np.empty(3)
    jw = np.empty(3)
    wrench = np.empty(4)
    for t in range(n_t):
        u0, u1, u2 = yaw[0, t], yaw[1, t], 0.5 * yaw[2, t]
        s0, c0 = math.sin(u0), math.cos(u0)
        s1 = u1 * c0
        c1 = -(u1 * s0)
        s2 = (0.0 + 1.0 * u1 * c1 + 2.0 * u2 * c0) / 2.0
        c2 = -(0.0 + 1.0 * u1 * s1 + 2.0 * u2 * s0) / 2.0
        for n in range(n_v):
            # Theorem 2 on jets: p = p_v + sum_j R^(j) r^(k-j), then derivatives (x k!)
            for k in range(5):
                for i in range(3):
                    acc = 0.0
                    for j in range(k + 1):
                        acc += (rot[j, t, i, 0] * r[k - j, t, n, 0] + rot[j, t, i, 1] * r[k - j, t, n, 1]
                                + rot[j, t, i, 2] * r[k - j, t, n, 2])
                    p[k, i] = (pos[k, t, i] + acc) * fact[k]
            # the thrust acceleration's jet p'' + g e_z (+ drag), as flat_to_state
            for i in range(3):
                tj[i, 0], tj[i, 1], tj[i, 2] = p[2, i], p[3, i], p[4, i] * 0.5
            tj[2, 0] += GRAVITY_MPS2
            if drag != 0.0:
                for i in range(3):
                    tj[i, 0] += k_drag * p[1, i]
                    tj[i, 1] += k_drag * p[2, i]
                    tj[i, 2] += k_drag * (p[3, i] * 0.5)
            ff = math.sqrt(tj[0, 0] * tj[0, 0] + tj[1, 0] * tj[1, 0] + tj[2, 0] * tj[2, 0]) < FREE_FALL_MPS2
            if ff:
                tj[0, 0], tj[1, 0], tj[2, 0] = 0.0, 0.0, FREE_FALL_MPS2
            a = _mul(tj[0, 0], tj[0, 1], tj[0, 2], tj[0, 0], tj[0, 1], tj[0, 2])
            b = _mul(tj[1, 0], tj[1, 1], tj[1, 2], tj[1, 0], tj[1, 1], tj[1, 2])
            c = _mul(tj[2, 0], tj[2, 1], tj[2, 2], tj[2, 0], tj[2, 1], tj[2, 2])
            norm = _sqrt(a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2])
            zb = (_div(tj[0, 0], tj[0, 1], tj[0, 2], norm[0], norm[1], norm[2]),
                  _div(tj[1, 0], tj[1, 1], tj[1, 2], norm[0], norm[1], norm[2]),
                  _div(tj[2, 0], tj[2, 1], tj[2, 2], norm[0], norm[1], norm[2]))
            xc = ((c0, c1, c2), (s0, s1, s2), (0.0, 0.0, 0.0))
            yr = _cross(zb, xc)
            hs = math.sqrt(yr[0][0] * yr[0][0] + yr[1][0] * yr[1][0] + yr[2][0] * yr[2][0]) < HEADING_SINGULAR
            if hs:
                yr = _cross(zb, ((-s0, -s1, -s2), (c0, c1, c2), (0.0, 0.0, 0.0)))
            a = _mul(yr[0][0], yr[0][1], yr[0][2], yr[0][0], yr[0][1], yr[0][2])
            b = _mul(yr[1][0], yr[1][1], yr[1][2], yr[1][0], yr[1][1], yr[1][2])
            c = _mul(yr[2][0], yr[2][1], yr[2][2], yr[2][0], yr[2][1], yr[2][2])
            yn = _sqrt(a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2])
            yb = (_div(yr[0][0], yr[0][1], yr[0][2], yn[0], yn[1], yn[2]),
                  _div(yr[1][0], yr[1][1], yr[1][2], yn[0], yn[1], yn[2]),
                  _div(yr[2][0], yr[2][1], yr[2][2], yn[0], yn[1], yn[2]))
            xb = _cross(yb, zb)
            # body rate vee(R^T R') and its derivative (from R''), antisymmetrised
            for o, out, scale in ((1, w, 0.5), (2, wd, 1.0)):  # w' = 2 x 0.5 x vee(R^T (jet coefficient 2))
                out[0] = ((zb[0][0] * yb[0][o] + zb[1][0] * yb[1][o] + zb[2][0] * yb[2][o])
                          - (yb[0][0] * zb[0][o] + yb[1][0] * zb[1][o] + yb[2][0] * zb[2][o])) * scale
                out[1] = ((xb[0][0] * zb[0][o] + xb[1][0] * zb[1][o] + xb[2][0] * zb[2][o])
                          - (zb[0][0] * xb[0][o] + zb[1][0] * xb[1][o] + zb[2][0] * xb[2][o])) * scale
                out[2] = ((yb[0][0] * xb[0][o] + yb[1][0] * xb[1][o] + yb[2][0] * xb[2][o])
                          - (xb[0][0] * yb[0][o] + xb[1][0] * yb[1][o] + xb[2][0] * yb[2][o])) * scale
            for i in range(3):
                jw[i] = w[0] * inertia[i, 0] + w[1] * inertia[i, 1] + w[2] * inertia[i, 2]
            cross_w = (w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0])
            wrench[0] = mass * norm[0]
            for i in range(3):
                wrench[1 + i] = (wd[0] * inertia[i, 0] + wd[1] * inertia[i, 1] + wd[2] * inertia[i, 2]) + cross_w[i]
            # margins, in actuator_quantities' order
            best = (np.inf, 0.0, 0.0)
            for k in range(4):
                f = wrench[0] * mixer_inv[k, 0] + wrench[1] * mixer_inv[k, 1] + wrench[2] * mixer_inv[k, 2] \
                    + wrench[3] * mixer_inv[k, 3]
                m = _two_sided(f, f_min, f_max)
                if m[0] < best[0]:
                    best = m
            margin[0, t, n], value[0, t, n], limit[0, t, n] = best
            margin[1, t, n], value[1, t, n], limit[1, t, n] = _two_sided(wrench[0], t_min, t_max)
            tilt = math.acos(min(max(zb[2][0], -1.0), 1.0))
            margin[2, t, n], value[2, t, n], limit[2, t, n] = tilt_max - tilt, tilt, tilt_max
            rate = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            margin[3, t, n], value[3, t, n], limit[3, t, n] = rate_max - rate, rate, rate_max
            motion = (math.sqrt(p[1, 0] * p[1, 0] + p[1, 1] * p[1, 1]), p[1, 2], -p[1, 2],
                      math.sqrt(p[2, 0] * p[2, 0] + p[2, 1] * p[2, 1]), abs(p[2, 2]), p[0, 2])
            for k in range(6):
                q = slots[4 + k]
                if q >= 0:
                    margin[q, t, n], value[q, t, n], limit[q, t, n] = limits[k] - motion[k], motion[k], limits[k]
            if slots[10] >= 0:
                for i in range(3):
                    q = slots[10] + i
                    margin[q, t, n], value[q, t, n], limit[q, t, n] = _two_sided(p[0, i], limits[6 + i], limits[9 + i])
            free_fall[t, n] = ff
            heading[t, n] = hs
