"""The geometric SE(3) controller (Lee, Leok and McClamroch, CDC 2010) with feed-forward.

Feedback on position, velocity, attitude and angular-velocity errors; feed-forward of the planned
acceleration (collective thrust) and, unless switched off, of the planned body rates and angular
accelerations (torque), plus a lead on the rotor commands that cancels the rotor lag. Gains come
from the vehicle's :class:`~vrbopt.vehicle.ControllerGains`.
"""

from __future__ import annotations

import numpy as np

from ..flatness import GRAVITY_MPS2
from ..vehicle import VehicleModel
from .plant import cross, hat_matrix, vee


class GeometricController:
    """Rotor-force commands for every vehicle at once from measured states and the plan.

    The controller works with the *model* (mass, inertia, mixer of ``vehicle``), whatever the true
    vehicle is. ``lead`` (K, N, 4) is added to the commands at step k (rotor-lag compensation).
    """

    def __init__(self, vehicle: VehicleModel, lead: np.ndarray):
        gains = vehicle.gains
        self.mass_kg, self.inertia = vehicle.mass_kg, vehicle.inertia_kgm2
        self.kp = self.mass_kg * gains.position_rad_s**2
        self.kv = 2 * gains.damping * self.mass_kg * gains.position_rad_s
        self.k_r = self.inertia * gains.attitude_rad_s**2
        self.k_w = 2 * gains.damping * self.inertia * gains.attitude_rad_s
        self.mix_inv = vehicle.mixer_inverse
        self.drag = vehicle.drag_nspm
        self.lead = lead
        self.gravity = np.array([0.0, 0.0, GRAVITY_MPS2])

    def command(self, k: int, p_m: np.ndarray, v_m: np.ndarray, r_m: np.ndarray, w: np.ndarray,
                p_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, heading: np.ndarray,
                w_ff: np.ndarray, wdot_ff: np.ndarray) -> np.ndarray:
        """(N, 4) unsaturated rotor-force commands, N.

        Measured position, velocity (N, 3), attitude (N, 3, 3) and true body rate (N, 3); the plan's
        position, velocity, acceleration and heading (N, 3) and the feed-forward body rate and
        angular acceleration (N, 3) at step k.
        """
        n = p_m.shape[0]
        m, j_model = self.mass_kg, self.inertia
        # position loop -> desired force, thrust and attitude
        force = -self.kp * (p_m - p_d) - self.kv * (v_m - v_d) + m * (a_d + self.gravity)
        if self.drag:  # the model's drag at the planned velocity, as the flatness map plans it
            force = force + self.drag * v_d
        b3 = force / np.sqrt((force * force).sum(axis=1))[:, None]
        b2 = cross(b3, heading)
        b2 /= np.sqrt((b2 * b2).sum(axis=1))[:, None]
        rd = np.empty((n, 3, 3))
        rd[:, :, 0], rd[:, :, 1], rd[:, :, 2] = cross(b2, b3), b2, b3
        f = (force * r_m[:, :, 2]).sum(axis=1)
        # attitude loop with feed-forward of the planned rates and angular accelerations
        rt_rd = np.swapaxes(r_m, 1, 2) @ rd
        e_r = 0.5 * vee(np.swapaxes(rd, 1, 2) @ r_m - rt_rd)
        w_ref = (rt_rd @ w_ff[:, :, None])[:, :, 0]
        hat_w = hat_matrix(w)
        tau = (-(e_r @ self.k_r.T) - ((w - w_ref) @ self.k_w.T) + (hat_w @ (w @ j_model.T)[:, :, None])[:, :, 0]
               - ((hat_w @ w_ref[:, :, None])[:, :, 0] - (rt_rd @ wdot_ff[:, :, None])[:, :, 0]) @ j_model.T)
        return f[:, None] * self.mix_inv[:, 0] + tau @ self.mix_inv[:, 1:].T + self.lead[k]
