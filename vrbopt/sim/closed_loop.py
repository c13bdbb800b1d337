"""Closed-loop flight of a planned show: every vehicle at once under the geometric controller.

The plant (:mod:`.plant`) is the true vehicle (mass and inertia errors, drag, rotor lag); the
controller (:mod:`.controller`) works with the model and tracks the plan's feed-forward, sampled
through :mod:`vrbopt.sampling` at the control rate (reusing the pipeline's check-grid samples when
the control rate is the check rate). Commands are saturated at the vehicle's rotor-force limits
(the simulator models the actuator; the time spent saturated is reported).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from ..pipeline import ShowResult
from ..progress import progress
from ..sampling import Samples, evaluate, sample_times
from . import _kernel
from .controller import GeometricController
from .disturbances import Disturbances, Wind
from .plant import Plant, hat_matrix


@dataclass(frozen=True)
class SimulationSettings:
    control_rate_hz: float = 500.0
    feedforward: bool = True  # of body rates, angular accelerations and rotor lag
    disturbances: Disturbances = field(default_factory=Disturbances)
    compiled: bool | None = None  # the Numba loop: None when installed, True required, False never


@dataclass(frozen=True, eq=False)
class SimulationResult:
    t: np.ndarray  # (K,)
    planned: np.ndarray  # (K, N, 3)
    position: np.ndarray  # (K, N, 3)
    attitude_error_rad: np.ndarray  # (K, N)
    rotor_force_n: np.ndarray  # (K, N, 4) actual rotor forces
    saturated: np.ndarray  # (K, N) bool: a command was clipped
    settings: SimulationSettings
    wall_time_s: float

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.position - self.planned, axis=-1)


def plan_samples(result: ShowResult, control_rate_hz: float) -> Samples:
    """The plan's feed-forward on the control grid: the pipeline's check-grid samples when they
    were kept and the grids are the same, otherwise evaluated here."""
    t = sample_times(result.vrb.start, result.vrb.end, control_rate_hz)
    kept = result.check_samples
    if kept is not None and kept.t.size == t.size and np.array_equal(kept.t, t):
        return kept
    return evaluate(result.vrb, result.local, t, result.show.vehicle)


def true_vehicle(result: ShowResult, dist: Disturbances) -> Plant:
    """The plant: the model with the disturbances' mass, inertia and drag errors applied."""
    veh = result.show.vehicle
    drag = veh.drag_nspm if dist.drag_nspm is None else dist.drag_nspm
    return Plant(veh.mass_kg * (1 + dist.mass_error), veh.inertia_kgm2 * (1 + dist.inertia_error), veh.mixer, drag,
                 veh.rotor_lag_s)


def simulate(result: ShowResult, settings: SimulationSettings = SimulationSettings()) -> SimulationResult:
    """Fly the planned show in closed loop; returns the flown trajectories at the control rate."""
    wall = time.perf_counter()
    veh, dist = result.show.vehicle, settings.disturbances
    rng = np.random.default_rng(dist.seed)
    n, dt = result.show.n_vehicles, 1.0 / settings.control_rate_hz
    plan = plan_samples(result, settings.control_rate_hz)
    t, k_steps = plan.t, plan.t.size
    pos, yaw, ff = plan.position, plan.yaw, plan.flat
    p_d, v_d, a_d = pos[0], pos[1], pos[2]
    heading = np.stack([np.cos(yaw[0]), np.sin(yaw[0]), np.zeros_like(yaw[0])], axis=-1)  # (K, N, 3)
    w_ff = ff.body_rate_radps if settings.feedforward else np.zeros_like(ff.body_rate_radps)
    wdot_ff = ff.body_acc_radps2 if settings.feedforward else np.zeros_like(ff.body_acc_radps2)
    lag = veh.rotor_lag_s
    lead = np.zeros_like(ff.rotor_force_n)
    if settings.feedforward and lag > 0:
        lead[:-1] = lag * np.diff(ff.rotor_force_n, axis=0) / dt
    controller = GeometricController(veh, lead)
    plant = true_vehicle(result, dist)
    wind = Wind(dist, dt, rng)

    offset = rng.normal(size=(n, 3))
    offset *= dist.initial_offset_m / np.maximum(np.linalg.norm(offset, axis=1, keepdims=True), 1e-12)
    y = np.concatenate([p_d[0] + offset, v_d[0], ff.rotation[0].reshape(n, 9), ff.body_rate_radps[0],
                        ff.rotor_force_n[0]], axis=1)
    out_p = np.empty((k_steps, n, 3))
    out_r = np.empty((k_steps, n, 3, 3))
    out_u = np.empty((k_steps, n, 4))
    out_sat = np.zeros((k_steps, n), dtype=bool)
    kernel = _kernel.compiled() if settings.compiled is not False else None
    if settings.compiled and kernel is None:
        raise RuntimeError("the compiled closed loop needs Numba (pip install 'vrbopt[fast]')")
    run = _run_numpy if kernel is None else partial(_run_compiled, kernel)
    run(y, k_steps, n, dist, rng, wind, controller, plant, veh, dt,
        (p_d, v_d, a_d, heading, w_ff, wdot_ff, lead), (out_p, out_r, out_u, out_sat))
    # attitude error: the angle of R_plan^T R
    cos_err = (np.einsum("knij,knij->kn", ff.rotation, out_r) - 1.0) / 2.0
    out_att = np.arccos(np.clip(cos_err, -1.0, 1.0))
    return SimulationResult(t, p_d, out_p, out_att, out_u, out_sat, settings, time.perf_counter() - wall)


#: Steps whose draws (noise, gusts) are made at once for the compiled loop (bounded memory).
DRAW_CHUNK_STEPS = 4096


def _draw_step(dist: Disturbances, rng: np.random.Generator, n: int):
    """One step's measurement noise (position, velocity, attitude; (N, 3) each, None when off),
    drawn in this order; the gust is drawn after it (``Wind.step``). Both loops draw through here,
    so they fly the same disturbances."""
    p = dist.position_noise_m * rng.normal(size=(n, 3)) if dist.position_noise_m else None
    v = dist.velocity_noise_mps * rng.normal(size=(n, 3)) if dist.velocity_noise_mps else None
    a = np.deg2rad(dist.attitude_noise_deg) * rng.normal(size=(n, 3)) if dist.attitude_noise_deg else None
    return p, v, a


def _run_numpy(y, k_steps, n, dist, rng, wind, controller, plant, veh, dt, plan, out) -> None:
    """The closed loop in NumPy, step by step, every vehicle at once; fills ``out``."""
    p_d, v_d, a_d, heading, w_ff, wdot_ff, _ = plan
    out_p, out_r, out_u, out_sat = out
    for k in progress(range(k_steps), desc="closed loop"):
        p, v, w = y[:, 0:3], y[:, 3:6], y[:, 15:18]
        r = y[:, 6:15].reshape(n, 3, 3)
        out_p[k], out_r[k], out_u[k] = p, r, y[:, 18:22]
        if k == k_steps - 1:
            break
        p_noise, v_noise, a_noise = _draw_step(dist, rng, n)
        p_m = p if p_noise is None else p + p_noise
        v_m = v if v_noise is None else v + v_noise
        r_m = r if a_noise is None else r + r @ hat_matrix(a_noise)  # R (I + [phi]x), to first order
        u_cmd = controller.command(k, p_m, v_m, r_m, w, p_d[k], v_d[k], a_d[k], heading[k], w_ff[k], wdot_ff[k])
        clipped = np.clip(u_cmd, veh.rotor_force_min_n, veh.rotor_force_max_n)
        out_sat[k] = np.any(clipped != u_cmd, axis=1)
        if plant.rotor_lag_s <= 0:
            y[:, 18:22] = clipped
        y = plant.step(y, clipped, wind.step(), dt)


def _run_compiled(kernel, y, k_steps, n, dist, rng, wind, controller, plant, veh, dt, plan, out) -> None:
    """The closed loop through the compiled kernel, chunk by chunk, the draws made first
    (:func:`_draw_step`, then the gust, step by step, as the NumPy loop makes them)."""
    p_d, v_d, a_d, heading, w_ff, wdot_ff, lead = (np.ascontiguousarray(a) for a in plan)
    model = np.array([controller.mass_kg, controller.kp, controller.kv, controller.drag], float)
    true = np.array([plant.mass_kg, plant.drag_nspm, plant.rotor_lag_s], float)
    matrices = [np.ascontiguousarray(m, float) for m in (controller.inertia, controller.k_r, controller.k_w,
                                                          controller.mix_inv)]
    plant_matrices = [np.ascontiguousarray(m, float) for m in (plant.inertia_kgm2, plant.inertia_inv, plant.torque_map)]
    for a in progress(range(0, k_steps, DRAW_CHUNK_STEPS), desc="closed loop"):
        b = min(a + DRAW_CHUNK_STEPS, k_steps)
        noise = np.zeros((3, b - a, n, 3))  # position, velocity, attitude
        gusts = np.zeros((b - a, 3))
        for j in range(min(b - a, k_steps - 1 - a)):  # no draw on the last step, as the NumPy loop
            for q, drawn in enumerate(_draw_step(dist, rng, n)):
                if drawn is not None:
                    noise[q, j] = drawn
            gusts[j] = wind.step()
        kernel(y, a, b, k_steps - 1, p_d, v_d, a_d, heading, w_ff, wdot_ff, lead, *noise, gusts, model, *matrices, true,
               *plant_matrices, float(veh.rotor_force_min_n), float(veh.rotor_force_max_n), dt, *out)
