"""Vehicle models: the mixer against hand-derived rotor forces, presets written out by hand, overrides."""

import math
from dataclasses import fields

import numpy as np
import pytest
import yaml
from conftest import PROBLEMS

from vrbopt import parse_show, solve_show
from vrbopt.flatness import GRAVITY_MPS2, flat_to_state
from vrbopt.sim import Disturbances, SimulationSettings, simulate
from vrbopt.sim.closed_loop import true_vehicle
from vrbopt.vehicle import PRESETS, preset

#: The Crazyflie preset as a user would write it in a spec (README's preset table).
CRAZYFLIE_BY_HAND = {
    "mass_kg": 0.027, "inertia_kgm2": [1.395e-5, 1.436e-5, 2.173e-5], "arm_length_m": 0.046, "layout": "x",
    "spins": [1, -1, 1, -1], "torque_to_thrust_m": 0.005964, "rotor_force_min_n": 0.0, "rotor_force_max_n": 0.144,
    "max_body_rate_dps": 1000.0, "max_tilt_deg": 60.0, "rotor_lag_s": 0.015, "drag_nspm": 0.01,
    "vertical_radius_m": 0.15, "max_speed_xy_mps": 3.0, "max_climb_mps": 2.0, "max_descent_mps": 1.5,
    "max_acceleration_mps2": 5.0,
    "gains": {"position_rad_s": 5.0, "attitude_rad_s": 30.0, "damping": 0.9},
}


def spec_with_vehicle(vehicle: dict) -> dict:
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["vehicle"] = vehicle
    return data


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_mixer_against_hand_derived_rotor_forces(name):
    """X layout, f1 front-left, f2 front-right, f3 rear-right, f4 rear-left, arm l at 45 degrees:
    rotor i at (x_i, y_i) = l/sqrt(2) (sx_i, sy_i) with sx = (+, +, -, -), sy = (+, -, -, +).
    tau_x = sum y_i f_i, tau_y = -sum x_i f_i, tau_z = kappa sum spin_i f_i, so each unit wrench
    needs the forces below (one quarter of it from each rotor)."""
    v = preset(name)
    d = v.arm_length_m / math.sqrt(2.0)
    sx, sy = np.array([1.0, 1.0, -1.0, -1.0]), np.array([1.0, -1.0, -1.0, 1.0])
    spins = np.array([1.0, -1.0, 1.0, -1.0])
    cases = {
        (2.0, 0, 0, 0): np.full(4, 0.5),
        (0, 1e-3, 0, 0): 1e-3 / (4 * d) * sy,
        (0, 0, 1e-3, 0): -1e-3 / (4 * d) * sx,
        (0, 0, 0, 1e-4): 1e-4 / (4 * v.torque_to_thrust_m) * spins,
    }
    for wrench, forces in cases.items():
        assert np.allclose(v.mixer_inverse @ np.array(wrench, dtype=float), forces, rtol=1e-12, atol=1e-15), wrench


def test_flatness_thrust_and_yaw_torque_against_newton_and_euler():
    """Accelerating along any direction needs m |a + g e_z|; a yaw acceleration at hover needs
    Izz * alpha from the rotors' drag, shared with the spins' signs."""
    v = preset("hummingbird")
    rng = np.random.default_rng(3)
    pos = np.zeros((5, 6, 3))
    pos[2] = rng.normal(size=(6, 3)) * 3.0
    st = flat_to_state(pos, np.zeros((3, 6)), v)
    assert np.allclose(st.thrust_n, v.mass_kg * np.linalg.norm(pos[2] + [0, 0, GRAVITY_MPS2], axis=1), rtol=1e-12)
    alpha = 2.0
    hover = flat_to_state(np.zeros((5, 1, 3)), np.array([[0.0], [0.0], [alpha]]), v)
    izz = v.inertia_kgm2[2, 2]
    expected = v.mass_kg * GRAVITY_MPS2 / 4 + izz * alpha / (4 * v.torque_to_thrust_m) * np.array([1, -1, 1, -1])
    assert np.allclose(hover.rotor_force_n[0], expected, rtol=1e-12)


def test_a_preset_written_out_by_hand_flies_like_the_preset():
    by_hand = parse_show(spec_with_vehicle(CRAZYFLIE_BY_HAND)).vehicle
    named = parse_show(spec_with_vehicle({"preset": "crazyflie"})).vehicle
    for f in fields(named):
        if f.name == "name":
            continue
        a, b = getattr(by_hand, f.name), getattr(named, f.name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, f.name
    settings = SimulationSettings(control_rate_hz=100.0, disturbances=Disturbances.standard())
    flights = [simulate(solve_show(parse_show(spec_with_vehicle(v))), settings)
               for v in (CRAZYFLIE_BY_HAND, {"preset": "crazyflie"})]
    assert np.array_equal(flights[0].position, flights[1].position)


def test_a_mass_override_reaches_the_thrust_and_the_plant():
    heavy = solve_show(parse_show(spec_with_vehicle({"preset": "crazyflie", "mass_kg": 0.05, "rotor_force_max_n": 0.3})))
    first = heavy.samples.state.thrust_n[0]  # at rest on the ground
    assert np.allclose(first, 0.05 * GRAVITY_MPS2, rtol=1e-12)
    assert true_vehicle(heavy, Disturbances()).mass_kg == 0.05
    # with a perfect model the closed loop tracks: the controller and the plant agree on the mass
    sim = simulate(heavy, SimulationSettings(control_rate_hz=200.0))
    assert sim.position_error_m.max() < 1e-3


def test_units_are_converted_once_at_the_spec_edge():
    v = parse_show(spec_with_vehicle({"preset": "hummingbird", "max_body_rate_dps": 90.0, "max_tilt_deg": 30.0})).vehicle
    assert v.max_body_rate_radps == pytest.approx(math.pi / 2, rel=1e-15)
    assert v.max_tilt_rad == pytest.approx(math.pi / 6, rel=1e-15)
    assert v.inertia_kgm2.shape == (3, 3) and v.drag_nspm == PRESETS["hummingbird"].drag_nspm
