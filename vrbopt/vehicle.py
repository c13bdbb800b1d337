"""Quadrotor vehicle models: mass, inertia, rotor layout, mixer and limits.

Body frame: x forward, y left, z up along the thrust. Rotor i sits at ``(x_i, y_i, 0)`` and pushes
``f_i >= 0`` along body z; its drag torque about body z is ``spin_i * kappa * f_i`` with
``kappa = k_m / k_f`` (m). The mixer maps rotor forces to collective thrust and body torques,
``[f, tau_x, tau_y, tau_z] = A u`` with columns ``(1, y_i, -x_i, spin_i kappa)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """A quadrotor model with its actuator limits (SI units).

    rotor_positions_m : (4, 2) rotor centres (x, y) in the body frame, in the order f1..f4.
    rotor_spins : (4,) +1 or -1, sign of each rotor's drag torque about body z.
    """

    name: str
    mass_kg: float
    inertia_kgm2: np.ndarray  # (3, 3)
    arm_length_m: float
    layout: str
    rotor_positions_m: np.ndarray
    rotor_spins: np.ndarray
    torque_to_thrust_m: float
    rotor_force_min_n: float
    rotor_force_max_n: float
    max_body_rate_radps: float
    max_tilt_rad: float
    mixer: np.ndarray = field(init=False, repr=False)
    mixer_inverse: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a = np.vstack([
            np.ones(4),
            self.rotor_positions_m[:, 1],
            -self.rotor_positions_m[:, 0],
            self.rotor_spins * self.torque_to_thrust_m,
        ])
        object.__setattr__(self, "mixer", a)
        object.__setattr__(self, "mixer_inverse", np.linalg.inv(a))

    @property
    def thrust_min_n(self) -> float:
        return 4.0 * self.rotor_force_min_n

    @property
    def thrust_max_n(self) -> float:
        return 4.0 * self.rotor_force_max_n

    def as_dict(self) -> dict:
        """JSON-ready description (SI units), rotors in the order of f1_n..f4_n."""
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "inertia_kgm2": self.inertia_kgm2.tolist(),
            "arm_length_m": self.arm_length_m,
            "layout": self.layout,
            "rotors": [
                {"name": f"f{i + 1}", "x_m": float(p[0]), "y_m": float(p[1]), "spin": int(s)}
                for i, (p, s) in enumerate(zip(self.rotor_positions_m, self.rotor_spins))
            ],
            "torque_to_thrust_m": self.torque_to_thrust_m,
            "limits": {
                "rotor_force_min_n": self.rotor_force_min_n,
                "rotor_force_max_n": self.rotor_force_max_n,
                "thrust_min_n": self.thrust_min_n,
                "thrust_max_n": self.thrust_max_n,
                "max_body_rate_radps": self.max_body_rate_radps,
                "max_tilt_rad": self.max_tilt_rad,
            },
        }


def rotor_positions(layout: str, arm_length_m: float) -> np.ndarray:
    """(4, 2) rotor positions for an 'x' or 'plus' layout, clockwise from front(-left) seen from above."""
    if layout == "x":
        angles = np.deg2rad([45.0, -45.0, -135.0, 135.0])
    elif layout == "plus":
        angles = np.deg2rad([0.0, -90.0, 180.0, 90.0])
    else:
        raise ValueError(f"unknown rotor layout {layout!r} (use 'x' or 'plus')")
    pos = arm_length_m * np.column_stack([np.cos(angles), np.sin(angles)])
    return np.where(np.abs(pos) < 1e-15, 0.0, pos)


#: Named presets. Sources and assumptions are in the README ("Vehicle presets").
PRESETS: dict[str, dict] = {
    # Crazyflie 2.x: mass, inertia and arm from Förster (ETH 2015) and the rotorpy parameter
    # file; per-rotor maximum thrust 0.144 N (rotorpy: k_eta 2.3e-8 N/(rad/s)^2 at 2500 rad/s);
    # kappa = k_m / k_f = 0.005964 m (Förster).
    "crazyflie": dict(
        mass_kg=0.027,
        inertia_kgm2=[1.395e-5, 1.436e-5, 2.173e-5],
        arm_length_m=0.046,
        layout="x",
        spins=[1, -1, 1, -1],
        torque_to_thrust_m=0.005964,
        rotor_force_min_n=0.0,
        rotor_force_max_n=0.144,
        max_body_rate_dps=1000.0,
        max_tilt_deg=60.0,
    ),
    # 0.5 kg Hummingbird class (the paper's KMel K500 is of this size; its parameters are not
    # published): mass, inertia, arm and kappa = k_m / k_eta from rotorpy's AscTec Hummingbird
    # file; rotor force limits assumed 0.05..5 N (thrust-to-weight 4).
    "hummingbird": dict(
        mass_kg=0.5,
        inertia_kgm2=[3.65e-3, 3.68e-3, 7.03e-3],
        arm_length_m=0.17,
        layout="x",
        spins=[1, -1, 1, -1],
        torque_to_thrust_m=0.0244,
        rotor_force_min_n=0.05,
        rotor_force_max_n=5.0,
        max_body_rate_dps=720.0,
        max_tilt_deg=60.0,
    ),
}


def build_vehicle(name: str, params: dict) -> VehicleModel:
    """A :class:`VehicleModel` from spec-level parameters (degrees for the limits)."""
    inertia = np.asarray(params["inertia_kgm2"], dtype=float)
    if inertia.shape == (3,):
        inertia = np.diag(inertia)
    layout = params["layout"]
    return VehicleModel(
        name=name,
        mass_kg=float(params["mass_kg"]),
        inertia_kgm2=inertia,
        arm_length_m=float(params["arm_length_m"]),
        layout=layout,
        rotor_positions_m=rotor_positions(layout, float(params["arm_length_m"])),
        rotor_spins=np.asarray(params["spins"], dtype=float),
        torque_to_thrust_m=float(params["torque_to_thrust_m"]),
        rotor_force_min_n=float(params["rotor_force_min_n"]),
        rotor_force_max_n=float(params["rotor_force_max_n"]),
        max_body_rate_radps=float(np.deg2rad(params["max_body_rate_dps"])),
        max_tilt_rad=float(np.deg2rad(params["max_tilt_deg"])),
    )


def preset(name: str) -> VehicleModel:
    """A preset vehicle by name ('crazyflie' or 'hummingbird')."""
    return build_vehicle(name, PRESETS[name])
