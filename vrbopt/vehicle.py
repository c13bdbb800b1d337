"""Quadrotor vehicle models: everything physical and control-related, in SI units.

Body frame: x forward, y left, z up along the thrust. Rotor i sits at ``(x_i, y_i, 0)`` and pushes
``f_i >= 0`` along body z; its drag torque about body z is ``spin_i * kappa * f_i`` with
``kappa = k_m / k_f`` (m). The mixer maps rotor forces to collective thrust and body torques,
``[f, tau_x, tau_y, tau_z] = A u`` with columns ``(1, y_i, -x_i, spin_i kappa)``.

A :class:`VehicleModel` is the one record of a vehicle: the planner (flatness, limits) and the
closed loop (rotor lag, drag, controller gains) read the same fields, never the vehicle's name.
Presets are stored in SI; the spec (:mod:`vrbopt.spec`) converts its degrees once, at its edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ControllerGains:
    """Natural frequencies (rad/s) and damping ratio of the closed loop's position and attitude
    loops: k_p = m w_p^2, k_v = 2 zeta m w_p, K_R = J w_R^2, K_w = 2 zeta J w_R."""

    position_rad_s: float = 3.0
    attitude_rad_s: float = 25.0
    damping: float = 0.9


#: Rotor layouts of a quadrotor (the only vehicles vrbopt flies, see ``check_layout``).
LAYOUTS = ("x", "plus")
#: Rotor counts of multirotor layouts that are refused by name, with the reason.
NOT_QUADROTORS = {"hex": 6, "hexa": 6, "hexarotor": 6, "y6": 6, "octo": 8, "octa": 8, "octorotor": 8, "x8": 8,
                  "tri": 3, "y3": 3}


def check_layout(layout: str) -> str | None:
    """Why a rotor layout cannot be flown (None: it can). vrbopt's rotor allocation inverts the
    4 x 4 mixer (collective thrust and three torques from four rotor forces): with six or eight
    rotors the allocation is underdetermined and needs a choice (least squares, a QP with the
    rotor limits) that changes what the limit checks certify; with three it is overdetermined.
    Neither is implemented, so such a vehicle is refused, not flown wrongly."""
    if layout in LAYOUTS:
        return None
    rotors = NOT_QUADROTORS.get(layout.lower())
    if rotors is not None:
        return (f"a {rotors}-rotor layout: vrbopt flies quadrotors only (its rotor allocation inverts the 4 x 4 "
                f"mixer; a {rotors}-rotor allocation is not implemented); use one of {', '.join(LAYOUTS)}")
    return f"unknown rotor layout {layout!r} (use one of {', '.join(LAYOUTS)})"


def rotor_positions(layout: str, arm_length_m: float) -> np.ndarray:
    """(4, 2) rotor positions (m) for an 'x' or 'plus' layout, clockwise from front(-left) seen
    from above."""
    if layout == "x":
        angles = np.deg2rad([45.0, -45.0, -135.0, 135.0])
    elif layout == "plus":
        angles = np.deg2rad([0.0, -90.0, 180.0, 90.0])
    else:
        raise ValueError(f"unknown rotor layout {layout!r} (use 'x' or 'plus')")
    pos = arm_length_m * np.column_stack([np.cos(angles), np.sin(angles)])
    return np.where(np.abs(pos) < 1e-15, 0.0, pos)


@dataclass(frozen=True)
class MotionLimits:
    """Limits on how a vehicle moves (SI; None: not checked), with the meaning of Skybrush's
    validation settings (``maxVelocityXY``, ``maxVelocityZUp``, ``maxVelocityZ``,
    ``maxAccelerationXY`` and ``maxAccelerationZ``, ``maxAltitude``): the horizontal speed, the
    climb and descent speeds, the horizontal and the vertical acceleration (each at most
    ``max_acceleration_mps2``), the height above z = 0, and a geofence box (min corner, max
    corner) the vehicle's centre stays in. Certified between samples like the actuator limits."""

    max_speed_xy_mps: float | None = None
    max_climb_mps: float | None = None
    max_descent_mps: float | None = None
    max_acceleration_mps2: float | None = None
    ceiling_m: float | None = None
    geofence_m: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # (min (3,), max (3,)), m

    def as_dict(self) -> dict:
        return {"max_speed_xy_mps": self.max_speed_xy_mps, "max_climb_mps": self.max_climb_mps,
                "max_descent_mps": self.max_descent_mps, "max_acceleration_mps2": self.max_acceleration_mps2,
                "ceiling_m": self.ceiling_m,
                "geofence_m": None if self.geofence_m is None else {"min": list(self.geofence_m[0]),
                                                                      "max": list(self.geofence_m[1])}}


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """A quadrotor model with its actuator limits and closed-loop parameters (SI units).

    inertia_kgm2 : (3, 3) body-frame inertia.
    rotor_spins : (4,) +1 or -1, sign of each rotor's drag torque about body z (f1..f4).
    rotor_lag_s : first-order time constant of the rotor forces (closed loop only).
    drag_nspm : linear drag, N per m/s of air speed: in the flatness map's thrust (the planned
        thrust, attitude and rotor forces are what the vehicle needs at that speed) and in the
        closed loop's plant.
    vertical_radius_m : the least vertical clearance radius (downwash) of each vehicle; a team
        member's vertical radius is the larger of it and its horizontal ``clearance_m`` unless the
        spec gives one (None: the clearance is a sphere).
    motion : :class:`MotionLimits`.
    gains : the closed loop's controller gains.
    rotor_positions_m : (4, 2) rotor centres (x, y), derived from ``layout`` and the arm length.
    """

    name: str
    mass_kg: float
    inertia_kgm2: np.ndarray
    arm_length_m: float
    layout: str
    rotor_spins: np.ndarray
    torque_to_thrust_m: float
    rotor_force_min_n: float
    rotor_force_max_n: float
    max_body_rate_radps: float
    max_tilt_rad: float
    rotor_lag_s: float = 0.005
    drag_nspm: float = 0.1
    gains: ControllerGains = ControllerGains()
    vertical_radius_m: float | None = None
    motion: MotionLimits = MotionLimits()
    rotor_positions_m: np.ndarray = field(init=False, repr=False)
    mixer: np.ndarray = field(init=False, repr=False)
    mixer_inverse: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        positions = rotor_positions(self.layout, self.arm_length_m)
        a = np.vstack([
            np.ones(4),
            positions[:, 1],
            -positions[:, 0],
            np.asarray(self.rotor_spins, dtype=float) * self.torque_to_thrust_m,
        ])
        object.__setattr__(self, "inertia_kgm2", np.asarray(self.inertia_kgm2, dtype=float))
        object.__setattr__(self, "rotor_spins", np.asarray(self.rotor_spins, dtype=float))
        object.__setattr__(self, "rotor_positions_m", positions)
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
            "drag_nspm": self.drag_nspm,
            "vertical_radius_m": self.vertical_radius_m,
            "motion_limits": self.motion.as_dict(),
        }


#: Named presets, in SI. Sources and assumptions: docs/spec.md ("Vehicle presets").
PRESETS: dict[str, VehicleModel] = {
    # Crazyflie 2.x: mass, inertia and arm from Förster (ETH 2015) and the rotorpy parameter
    # file; per-rotor maximum thrust 0.144 N (rotorpy: k_eta 2.3e-8 N/(rad/s)^2 at 2500 rad/s);
    # kappa = k_m / k_f = 0.005964 m (Förster). Rotor lag 15 ms, drag 0.01 N s/m (assumed).
    # Vertical (downwash) radius 0.15 m per vehicle, 0.30 m for a pair: the z radius of the
    # Crazyflie's collision ellipsoid in Hoenig et al. (T-RO 2018); the firmware's buffered
    # Voronoi avoidance (collision_avoidance.c) defaults to a far more cautious 0.9 m. Motion
    # limits (assumed, for indoor flight under motion capture or Lighthouse): 3 m/s horizontal,
    # 2 m/s climb, 1.5 m/s descent (a vehicle sinking into its own downwash loses lift), 5 m/s^2;
    # no ceiling (the room sets it: give vehicle.ceiling_m or a geofence).
    "crazyflie": VehicleModel(
        name="crazyflie",
        mass_kg=0.027,
        inertia_kgm2=np.diag([1.395e-5, 1.436e-5, 2.173e-5]),
        arm_length_m=0.046,
        layout="x",
        rotor_spins=np.array([1.0, -1.0, 1.0, -1.0]),
        torque_to_thrust_m=0.005964,
        rotor_force_min_n=0.0,
        rotor_force_max_n=0.144,
        max_body_rate_radps=math.radians(1000.0),  # 1000 deg/s
        max_tilt_rad=math.radians(60.0),
        rotor_lag_s=0.015,
        drag_nspm=0.01,
        gains=ControllerGains(5.0, 30.0, 0.9),
        vertical_radius_m=0.15,
        motion=MotionLimits(max_speed_xy_mps=3.0, max_climb_mps=2.0, max_descent_mps=1.5, max_acceleration_mps2=5.0),
    ),
    # 0.5 kg Hummingbird class (the paper's KMel K500 is of this size; its parameters are not
    # published): mass, inertia, arm and kappa = k_m / k_eta from rotorpy's AscTec Hummingbird
    # file; rotor force limits assumed 0.05..5 N (thrust-to-weight 4). Rotor lag 5 ms, drag
    # 0.15 N s/m (assumed). Motion limits: Skybrush Studio's default safety settings for outdoor
    # shows (8 m/s horizontal, 3 m/s vertical, 4 m/s^2: studio-blender, SafetyCheckParams) and a
    # 120 m ceiling (the open-category height limit of EU regulation 2019/947; 400 ft in FAA part
    # 107). No downwash radius (a sphere): give team[i].clearance.vertical_m where it matters.
    "hummingbird": VehicleModel(
        name="hummingbird",
        mass_kg=0.5,
        inertia_kgm2=np.diag([3.65e-3, 3.68e-3, 7.03e-3]),
        arm_length_m=0.17,
        layout="x",
        rotor_spins=np.array([1.0, -1.0, 1.0, -1.0]),
        torque_to_thrust_m=0.0244,
        rotor_force_min_n=0.05,
        rotor_force_max_n=5.0,
        max_body_rate_radps=math.radians(720.0),  # 720 deg/s
        max_tilt_rad=math.radians(60.0),
        rotor_lag_s=0.005,
        drag_nspm=0.15,
        gains=ControllerGains(5.0, 25.0, 0.9),
        motion=MotionLimits(max_speed_xy_mps=8.0, max_climb_mps=3.0, max_descent_mps=3.0, max_acceleration_mps2=4.0,
                            ceiling_m=120.0),
    ),
}


def preset(name: str) -> VehicleModel:
    """A preset vehicle by name (one of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown vehicle preset {name!r} (choose from {', '.join(PRESETS)})")
    return PRESETS[name]
