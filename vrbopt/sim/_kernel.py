"""The closed loop compiled (Numba): the same controller, plant, RK4 and SO(3) projection as
:mod:`.controller` and :mod:`.plant`, written out per vehicle so that a step costs microseconds
instead of the tens of NumPy calls (each a few microseconds) the array code makes per step.

Plain Python in the subset Numba compiles: :func:`compiled` jit-compiles it (or loads its cached
machine code) when Numba is installed (the ``fast`` extra); :func:`vrbopt.sim.closed_loop.simulate`
flies the NumPy loop otherwise. The random draws (noise, gusts) are made outside, in the NumPy
loop's order, so both paths fly the same disturbances; a test compares them.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from ..flatness import GRAVITY_MPS2

G = GRAVITY_MPS2
_COMPILED = None


def compiled():
    """The compiled :func:`run`, or None without Numba. Every helper is compiled first and put
    in this module's globals, where Numba resolves the calls of the functions compiled after it."""
    global _COMPILED
    if _COMPILED is None and importlib.util.find_spec("numba") is not None:
        import numba

        g = globals()
        for name in ("_cross", "_derivative", "_step", "run"):
            g[name] = numba.njit(cache=True)(g[name])
        _COMPILED = g["run"]
    return _COMPILED


def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def _derivative(y, u_cmd, wind, dy, mass, inertia, inertia_inv, torque_map, drag, lag):
    """dy (22,) of one vehicle's packed state y (22,): p, v, R row-major, w, rotor forces."""
    v0, v1, v2 = y[3], y[4], y[5]
    w0, w1, w2 = y[15], y[16], y[17]
    u_sum = y[18] + y[19] + y[20] + y[21]
    dy[0], dy[1], dy[2] = v0, v1, v2
    # R e3 = the third column of R (row-major: entries 2, 5, 8)
    a0 = y[8] * u_sum / mass
    a1 = y[11] * u_sum / mass
    a2 = y[14] * u_sum / mass - G
    if drag != 0.0:
        k = drag / mass
        a0 += k * (wind[0] - v0)
        a1 += k * (wind[1] - v1)
        a2 += k * (wind[2] - v2)
    dy[3], dy[4], dy[5] = a0, a1, a2
    # R' = R [w]x, [w]x = [[0, -w2, w1], [w2, 0, -w0], [-w1, w0, 0]]
    for row in range(3):
        r0, r1, r2 = y[6 + 3 * row], y[7 + 3 * row], y[8 + 3 * row]
        dy[6 + 3 * row] = r1 * w2 - r2 * w1
        dy[7 + 3 * row] = -r0 * w2 + r2 * w0
        dy[8 + 3 * row] = r0 * w1 - r1 * w0
    # J w' = tau(u) - w x J w
    jw0 = inertia[0, 0] * w0 + inertia[0, 1] * w1 + inertia[0, 2] * w2
    jw1 = inertia[1, 0] * w0 + inertia[1, 1] * w1 + inertia[1, 2] * w2
    jw2 = inertia[2, 0] * w0 + inertia[2, 1] * w1 + inertia[2, 2] * w2
    g0, g1, g2 = _cross(w0, w1, w2, jw0, jw1, jw2)
    t0 = t1 = t2 = 0.0
    for m in range(4):
        t0 += y[18 + m] * torque_map[m, 0]
        t1 += y[18 + m] * torque_map[m, 1]
        t2 += y[18 + m] * torque_map[m, 2]
    t0, t1, t2 = t0 - g0, t1 - g1, t2 - g2
    dy[15] = inertia_inv[0, 0] * t0 + inertia_inv[0, 1] * t1 + inertia_inv[0, 2] * t2
    dy[16] = inertia_inv[1, 0] * t0 + inertia_inv[1, 1] * t1 + inertia_inv[1, 2] * t2
    dy[17] = inertia_inv[2, 0] * t0 + inertia_inv[2, 1] * t1 + inertia_inv[2, 2] * t2
    for m in range(4):
        dy[18 + m] = (u_cmd[m] - y[18 + m]) / lag if lag > 0.0 else 0.0


def _step(y, u_cmd, wind, dt, mass, inertia, inertia_inv, torque_map, drag, lag, k1, k2, k3, k4, tmp):
    """One RK4 step of one vehicle in place, then R back onto SO(3) (R (3 I - R^T R) / 2)."""
    _derivative(y, u_cmd, wind, k1, mass, inertia, inertia_inv, torque_map, drag, lag)
    for i in range(22):
        tmp[i] = y[i] + 0.5 * dt * k1[i]
    _derivative(tmp, u_cmd, wind, k2, mass, inertia, inertia_inv, torque_map, drag, lag)
    for i in range(22):
        tmp[i] = y[i] + 0.5 * dt * k2[i]
    _derivative(tmp, u_cmd, wind, k3, mass, inertia, inertia_inv, torque_map, drag, lag)
    for i in range(22):
        tmp[i] = y[i] + dt * k3[i]
    _derivative(tmp, u_cmd, wind, k4, mass, inertia, inertia_inv, torque_map, drag, lag)
    for i in range(22):
        y[i] = y[i] + (dt / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    # tmp holds R (0:9) and R^T R (9:18) now that the stages are done (no allocation per step)
    for a in range(9):
        tmp[a] = y[6 + a]
    for a in range(3):
        for b in range(3):
            s = 0.0
            for c in range(3):
                s += tmp[3 * c + a] * tmp[3 * c + b]
            tmp[9 + 3 * a + b] = s
    for a in range(3):
        for b in range(3):
            s = 0.0
            for c in range(3):
                s += tmp[3 * a + c] * ((3.0 if c == b else 0.0) - tmp[9 + 3 * c + b])
            y[6 + 3 * a + b] = 0.5 * s


def run(y, k_begin, k_end, k_last, p_d, v_d, a_d, heading, w_ff, wdot_ff, lead, p_noise, v_noise, a_noise, wind,
        model, model_inertia, k_r, k_w, mix_inv, plant, plant_inertia, plant_inertia_inv, torque_map,
        rotor_min, rotor_max, dt, out_p, out_r, out_u, out_sat):
    """Steps k_begin..k_end-1 of every vehicle (y (N, 22), updated in place). The plan's arrays
    are indexed by k; the draws (noise (K', N, 3), wind (K', 3)) by k - k_begin. ``model``:
    (mass, kp, kv, drag) of the controller's model; ``plant``: (mass, drag, lag) of the true
    vehicle."""
    n = y.shape[0]
    m_model, kp, kv, drag_model = model[0], model[1], model[2], model[3]
    m_plant, drag_plant, lag = plant[0], plant[1], plant[2]
    k1, k2, k3, k4, tmp = np.empty(22), np.empty(22), np.empty(22), np.empty(22), np.empty(22)
    rm = np.empty((3, 3))
    rd = np.empty((3, 3))
    rt_rd = np.empty((3, 3))
    skew = np.empty((3, 3))
    tau = np.empty(3)
    u_cmd = np.empty(4)
    for k in range(k_begin, k_end):
        j = k - k_begin
        for i in range(n):
            for a in range(3):
                out_p[k, i, a] = y[i, a]
                for b in range(3):
                    out_r[k, i, a, b] = y[i, 6 + 3 * a + b]
            for m in range(4):
                out_u[k, i, m] = y[i, 18 + m]
        if k == k_last:
            break
        for i in range(n):
            yi = y[i]
            # measurements: p, v with noise; R (I + [phi]x)
            pm0, pm1, pm2 = yi[0] + p_noise[j, i, 0], yi[1] + p_noise[j, i, 1], yi[2] + p_noise[j, i, 2]
            vm0, vm1, vm2 = yi[3] + v_noise[j, i, 0], yi[4] + v_noise[j, i, 1], yi[5] + v_noise[j, i, 2]
            f0, f1, f2 = a_noise[j, i, 0], a_noise[j, i, 1], a_noise[j, i, 2]
            for a in range(3):
                r0, r1, r2 = yi[6 + 3 * a], yi[7 + 3 * a], yi[8 + 3 * a]
                rm[a, 0] = r0 + (r1 * f2 - r2 * f1)
                rm[a, 1] = r1 + (-r0 * f2 + r2 * f0)
                rm[a, 2] = r2 + (r0 * f1 - r1 * f0)
            w0, w1, w2 = yi[15], yi[16], yi[17]
            # position loop
            fx = -kp * (pm0 - p_d[k, i, 0]) - kv * (vm0 - v_d[k, i, 0]) + m_model * a_d[k, i, 0]
            fy = -kp * (pm1 - p_d[k, i, 1]) - kv * (vm1 - v_d[k, i, 1]) + m_model * a_d[k, i, 1]
            fz = -kp * (pm2 - p_d[k, i, 2]) - kv * (vm2 - v_d[k, i, 2]) + m_model * (a_d[k, i, 2] + G)
            if drag_model != 0.0:
                fx += drag_model * v_d[k, i, 0]
                fy += drag_model * v_d[k, i, 1]
                fz += drag_model * v_d[k, i, 2]
            norm = np.sqrt(fx * fx + fy * fy + fz * fz)
            b30, b31, b32 = fx / norm, fy / norm, fz / norm
            b20, b21, b22 = _cross(b30, b31, b32, heading[k, i, 0], heading[k, i, 1], heading[k, i, 2])
            norm = np.sqrt(b20 * b20 + b21 * b21 + b22 * b22)
            b20, b21, b22 = b20 / norm, b21 / norm, b22 / norm
            b10, b11, b12 = _cross(b20, b21, b22, b30, b31, b32)
            rd[0, 0], rd[1, 0], rd[2, 0] = b10, b11, b12
            rd[0, 1], rd[1, 1], rd[2, 1] = b20, b21, b22
            rd[0, 2], rd[1, 2], rd[2, 2] = b30, b31, b32
            thrust = fx * rm[0, 2] + fy * rm[1, 2] + fz * rm[2, 2]
            # attitude loop
            for a in range(3):
                for b in range(3):
                    rt_rd[a, b] = rm[0, a] * rd[0, b] + rm[1, a] * rd[1, b] + rm[2, a] * rd[2, b]
            for a in range(3):
                for b in range(3):
                    skew[a, b] = rt_rd[b, a] - rt_rd[a, b]  # Rd^T R - R^T Rd
            e0, e1, e2 = 0.5 * skew[2, 1], 0.5 * skew[0, 2], 0.5 * skew[1, 0]
            wr0 = rt_rd[0, 0] * w_ff[k, i, 0] + rt_rd[0, 1] * w_ff[k, i, 1] + rt_rd[0, 2] * w_ff[k, i, 2]
            wr1 = rt_rd[1, 0] * w_ff[k, i, 0] + rt_rd[1, 1] * w_ff[k, i, 1] + rt_rd[1, 2] * w_ff[k, i, 2]
            wr2 = rt_rd[2, 0] * w_ff[k, i, 0] + rt_rd[2, 1] * w_ff[k, i, 1] + rt_rd[2, 2] * w_ff[k, i, 2]
            wd0 = rt_rd[0, 0] * wdot_ff[k, i, 0] + rt_rd[0, 1] * wdot_ff[k, i, 1] + rt_rd[0, 2] * wdot_ff[k, i, 2]
            wd1 = rt_rd[1, 0] * wdot_ff[k, i, 0] + rt_rd[1, 1] * wdot_ff[k, i, 1] + rt_rd[1, 2] * wdot_ff[k, i, 2]
            wd2 = rt_rd[2, 0] * wdot_ff[k, i, 0] + rt_rd[2, 1] * wdot_ff[k, i, 1] + rt_rd[2, 2] * wdot_ff[k, i, 2]
            jw0 = model_inertia[0, 0] * w0 + model_inertia[0, 1] * w1 + model_inertia[0, 2] * w2
            jw1 = model_inertia[1, 0] * w0 + model_inertia[1, 1] * w1 + model_inertia[1, 2] * w2
            jw2 = model_inertia[2, 0] * w0 + model_inertia[2, 1] * w1 + model_inertia[2, 2] * w2
            g0, g1, g2 = _cross(w0, w1, w2, jw0, jw1, jw2)
            c0, c1, c2 = _cross(w0, w1, w2, wr0, wr1, wr2)
            q0, q1, q2 = c0 - wd0, c1 - wd1, c2 - wd2
            for a in range(3):
                tau[a] = (-(k_r[a, 0] * e0 + k_r[a, 1] * e1 + k_r[a, 2] * e2)
                          - (k_w[a, 0] * (w0 - wr0) + k_w[a, 1] * (w1 - wr1) + k_w[a, 2] * (w2 - wr2))
                          + (g0, g1, g2)[a]
                          - (model_inertia[a, 0] * q0 + model_inertia[a, 1] * q1 + model_inertia[a, 2] * q2))
            saturated = False
            for m in range(4):
                c = (thrust * mix_inv[m, 0] + mix_inv[m, 1] * tau[0] + mix_inv[m, 2] * tau[1]
                     + mix_inv[m, 3] * tau[2] + lead[k, i, m])
                clipped = min(max(c, rotor_min), rotor_max)
                if clipped != c:
                    saturated = True
                u_cmd[m] = clipped
            out_sat[k, i] = saturated
            if lag <= 0.0:
                for m in range(4):
                    yi[18 + m] = u_cmd[m]
            _step(yi, u_cmd, wind[j], dt, m_plant, plant_inertia, plant_inertia_inv, torque_map, drag_plant, lag,
                  k1, k2, k3, k4, tmp)
