"""Closed-loop flight of a planned show: rigid-body quadrotors under a geometric SE(3) controller.

Every vehicle at once (arrays over vehicles). Per vehicle the true model is

    m p'' = R e3 sum(u) - m g e3 + c_d (w_wind - p'),   R' = R [w]x,
    J w' = tau(u) - w x J w,                             u' = (sat(u_cmd) - u) / tau_m,

with the rotor forces ``u`` lagging the commands (first order, ``rotor_lag_s``) and the commands
saturated at the vehicle's rotor-force limits (the simulator models the actuator; the time spent
saturated is reported). Integration: classical Runge-Kutta 4 at the control rate with the
commands held over each step; R is projected back onto SO(3) after every step (a Newton step
of the polar decomposition).

Controller (Lee, Leok and McClamroch, CDC 2010): feedback on position, velocity, attitude and
angular-velocity errors; feed-forward of the planned acceleration (collective thrust) and, unless
switched off, of the planned body rates and angular accelerations (torque), plus a lead on the
rotor commands that cancels the rotor lag. Gains come from natural frequencies and a damping ratio
(``ControllerGains``): k_p = m w_p^2, k_v = 2 zeta m w_p, K_R = J w_R^2, K_w = 2 zeta J w_R.

Disturbances (``Disturbances``, all seeded): constant wind plus gusts (a first-order Gauss-Markov
process per axis, the simple form of the Dryden model: standard deviation ``gust_std_mps``,
correlation time ``gust_time_s``) acting through linear drag ``drag_nspm``; errors of mass and
inertia of the true vehicle against the controller's model; initial position offsets; noise on the
measured position, velocity and attitude.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .flatness import GRAVITY_MPS2, flat_to_state
from .show import ShowResult, flat_outputs, sample_times


@dataclass(frozen=True)
class ControllerGains:
    """Natural frequencies (rad/s) and damping of the position and attitude loops."""

    position_rad_s: float = 3.0
    attitude_rad_s: float = 25.0
    damping: float = 0.9


#: Gains per vehicle preset (documented in the README).
GAINS = {"hummingbird": ControllerGains(5.0, 25.0, 0.9), "crazyflie": ControllerGains(5.0, 30.0, 0.9)}

#: Linear drag per preset (N per m/s of air speed) for the wind model.
DRAG_NSPM = {"hummingbird": 0.15, "crazyflie": 0.01}
#: First-order rotor time constant per preset (s).
ROTOR_LAG_S = {"hummingbird": 0.005, "crazyflie": 0.015}


@dataclass(frozen=True)
class Disturbances:
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_mps: float = 0.0
    gust_time_s: float = 1.0
    drag_nspm: float = 0.0  # linear drag of the true vehicle, N per m/s of air speed
    mass_error: float = 0.0  # true mass = (1 + mass_error) * model mass
    inertia_error: float = 0.0
    initial_offset_m: float = 0.0  # each vehicle starts this far from its plan, random direction
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    attitude_noise_deg: float = 0.0
    seed: int = 0

    @staticmethod
    def standard() -> "Disturbances":
        """The documented disturbance set: 2 m/s wind with gusts (0.5 m/s, 1 s) through the preset's
        drag, 10 % mass and inertia error, 5 cm initial offsets, 2 mm / 0.01 m/s / 0.2 deg noise."""
        return Disturbances(wind_mps=(2.0, 0.0, 0.0), gust_std_mps=0.5, gust_time_s=1.0, drag_nspm=-1.0, mass_error=0.10,
                            inertia_error=0.10, initial_offset_m=0.05, position_noise_m=0.002,
                            velocity_noise_mps=0.01, attitude_noise_deg=0.2, seed=1)


@dataclass(frozen=True)
class SimulationSettings:
    control_rate_hz: float = 500.0
    feedforward: bool = True  # of body rates, angular accelerations and rotor lag
    rotor_lag_s: float | None = None  # None: the preset's
    gains: ControllerGains | None = None
    disturbances: Disturbances = field(default_factory=Disturbances)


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


def _vee(m: np.ndarray) -> np.ndarray:
    return np.stack([m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]], -1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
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


def _hat(w: np.ndarray) -> np.ndarray:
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
        hat = _hat(w)  # [w]x, used twice: R' = R [w]x and the gyroscopic w x (J w)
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


def simulate(result: ShowResult, settings: SimulationSettings = SimulationSettings()) -> SimulationResult:
    """Fly the planned show in closed loop; returns the flown trajectories at the control rate."""
    wall = time.perf_counter()
    show, veh = result.show, result.show.vehicle
    dist = settings.disturbances
    rng = np.random.default_rng(dist.seed)
    n = show.n_vehicles
    dt = 1.0 / settings.control_rate_hz
    t = sample_times(result.vrb.start, result.vrb.end, settings.control_rate_hz)
    k_steps = t.size
    # the plan on the control grid: references and feed-forward
    _, pos, yaw = flat_outputs(result.vrb, result.local, t)
    plan = flat_to_state(pos, yaw, veh)
    p_d, v_d, a_d = pos[0], pos[1], pos[2]
    heading = np.stack([np.cos(yaw[0]), np.sin(yaw[0]), np.zeros_like(yaw[0])], axis=-1)  # (K, N, 3)
    w_ff = plan.body_rate_radps if settings.feedforward else np.zeros_like(plan.body_rate_radps)
    wdot_ff = plan.body_acc_radps2 if settings.feedforward else np.zeros_like(plan.body_acc_radps2)
    u_ff = plan.rotor_force_n
    lag = ROTOR_LAG_S.get(veh.name, 0.005) if settings.rotor_lag_s is None else settings.rotor_lag_s
    # a negative drag in the disturbance set means "the preset's drag coefficient"
    drag = DRAG_NSPM.get(veh.name, 0.1) if dist.drag_nspm < 0 else dist.drag_nspm
    gains = settings.gains or GAINS.get(veh.name, ControllerGains())
    # controller model (nominal) and truth
    m, j_model = veh.mass_kg, veh.inertia_kgm2
    kp = m * gains.position_rad_s**2
    kv = 2 * gains.damping * m * gains.position_rad_s
    k_r = j_model * gains.attitude_rad_s**2
    k_w = 2 * gains.damping * j_model * gains.attitude_rad_s
    m_true = m * (1 + dist.mass_error)
    j_true = j_model * (1 + dist.inertia_error)
    mix, mix_inv = veh.mixer, veh.mixer_inverse
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    lead = np.zeros_like(u_ff)
    if settings.feedforward and lag > 0:
        lead[:-1] = lag * np.diff(u_ff, axis=0) / dt

    # state
    offset = rng.normal(size=(n, 3))
    offset *= dist.initial_offset_m / np.maximum(np.linalg.norm(offset, axis=1, keepdims=True), 1e-12)
    p = p_d[0] + offset
    v = v_d[0].copy()
    r = plan.rotation[0].copy()
    w = plan.body_rate_radps[0].copy()
    u = u_ff[0].copy()
    gust = np.zeros(3)
    gust_decay = np.exp(-dt / dist.gust_time_s) if dist.gust_time_s > 0 else 0.0
    gust_drive = dist.gust_std_mps * np.sqrt(1 - gust_decay**2)
    wind0 = np.asarray(dist.wind_mps, dtype=float)

    out_p = np.empty((k_steps, n, 3))
    out_r = np.empty((k_steps, n, 3, 3))
    out_u = np.empty((k_steps, n, 4))
    out_sat = np.zeros((k_steps, n), dtype=bool)

    plant = Plant(m_true, j_true, mix, drag, lag)
    y = np.concatenate([p, v, r.reshape(n, 9), w, u], axis=1)
    for k in range(k_steps):
        p, v, w, u = y[:, 0:3], y[:, 3:6], y[:, 15:18], y[:, 18:22]
        r = y[:, 6:15].reshape(n, 3, 3)
        out_p[k] = p
        out_r[k] = r
        out_u[k] = u
        if k == k_steps - 1:
            break
        # measurements
        p_m = p + dist.position_noise_m * rng.normal(size=p.shape) if dist.position_noise_m else p
        v_m = v + dist.velocity_noise_mps * rng.normal(size=v.shape) if dist.velocity_noise_mps else v
        # a small rotation error, to first order: R (I + [phi]x)
        r_m = r + r @ _hat(np.deg2rad(dist.attitude_noise_deg) * rng.normal(size=(n, 3))) if dist.attitude_noise_deg else r
        # position loop -> desired force, thrust and attitude
        force = -kp * (p_m - p_d[k]) - kv * (v_m - v_d[k]) + m * (a_d[k] + gravity)
        b3 = force / np.sqrt((force * force).sum(axis=1))[:, None]
        b2 = _cross(b3, heading[k])
        b2 /= np.sqrt((b2 * b2).sum(axis=1))[:, None]
        rd = np.empty((n, 3, 3))
        rd[:, :, 0], rd[:, :, 1], rd[:, :, 2] = _cross(b2, b3), b2, b3
        f = (force * r_m[:, :, 2]).sum(axis=1)
        # attitude loop with feed-forward of the planned rates and angular accelerations
        rt_rd = np.swapaxes(r_m, 1, 2) @ rd
        e_r = 0.5 * _vee(np.swapaxes(rd, 1, 2) @ r_m - rt_rd)
        w_ref = (rt_rd @ w_ff[k][:, :, None])[:, :, 0]
        hat_w = _hat(w)
        tau = (-(e_r @ k_r.T) - ((w - w_ref) @ k_w.T) + (hat_w @ (w @ j_model.T)[:, :, None])[:, :, 0]
               - ((hat_w @ w_ref[:, :, None])[:, :, 0] - (rt_rd @ wdot_ff[k][:, :, None])[:, :, 0]) @ j_model.T)
        u_cmd = f[:, None] * mix_inv[:, 0] + tau @ mix_inv[:, 1:].T + lead[k]
        clipped = np.clip(u_cmd, veh.rotor_force_min_n, veh.rotor_force_max_n)
        out_sat[k] = np.any(clipped != u_cmd, axis=1)
        u_cmd = clipped
        if lag <= 0:
            y[:, 18:22] = u_cmd
        gust = gust_decay * gust + gust_drive * rng.normal(size=3) if dist.gust_std_mps else gust
        wind = wind0 + gust
        y = plant.step(y, u_cmd, wind, dt)
    # attitude error: the angle of R_plan^T R
    cos_err = (np.einsum("knij,knij->kn", plan.rotation, out_r) - 1.0) / 2.0
    out_att = np.arccos(np.clip(cos_err, -1.0, 1.0))
    return SimulationResult(t, p_d, out_p, out_att, out_u, out_sat, settings, time.perf_counter() - wall)


@dataclass(frozen=True)
class SeparationReport:
    min_m: float
    pair: tuple[str, str]
    time_s: float
    limit_m: float
    breaches: list[dict]  # one per pair that came closer than its limit: worst distance and time


def closed_loop_separation(sim: SimulationResult, radii_m: np.ndarray, names: list[str]) -> SeparationReport:
    """Minimum pairwise distance of the flown positions at every control step."""
    from scipy.spatial import cKDTree

    pos = sim.position
    k_steps, n = pos.shape[:2]
    if n < 2:
        return SeparationReport(float("inf"), ("", ""), 0.0, 0.0, [])
    limits = radii_m[:, None] + radii_m[None, :]
    worst: dict[tuple[int, int], tuple[float, int]] = {}
    best = (np.inf, 0, 1, 0)
    if n <= 40:
        iu, ju = np.triu_indices(n, 1)
        for a in range(0, k_steps, 4000):
            d = np.linalg.norm(pos[a : a + 4000, iu] - pos[a : a + 4000, ju], axis=-1)  # (K, P)
            k, q = np.unravel_index(np.argmin(d), d.shape)
            if d[k, q] < best[0]:
                best = (float(d[k, q]), int(iu[q]), int(ju[q]), a + int(k))
            for q in np.flatnonzero((d < limits[iu, ju]).any(axis=0)):
                kk = int(np.argmin(d[:, q]))
                key = (int(iu[q]), int(ju[q]))
                if key not in worst or d[kk, q] < worst[key][0]:
                    worst[key] = (float(d[kk, q]), a + kk)
    else:
        reach = 2.0 * float(radii_m.max())
        for k in range(k_steps):
            tree = cKDTree(pos[k])
            d, idx = tree.query(pos[k], k=2)
            i = int(np.argmin(d[:, 1]))
            if d[i, 1] < best[0]:
                best = (float(d[i, 1]), min(i, int(idx[i, 1])), max(i, int(idx[i, 1])), k)
            for i, j in tree.query_pairs(reach, output_type="ndarray"):
                dij = float(np.linalg.norm(pos[k, i] - pos[k, j]))
                if dij < limits[i, j] and ((i, j) not in worst or dij < worst[(i, j)][0]):
                    worst[(int(i), int(j))] = (dij, k)
    d, i, j, k = best
    breaches = [{"pair": [names[a], names[b]], "distance_m": dist, "time_s": float(sim.t[kk]), "limit_m": float(limits[a, b])}
                for (a, b), (dist, kk) in sorted(worst.items())]
    return SeparationReport(d, (names[i], names[j]), float(sim.t[k]), float(limits[i, j]), breaches)


def summary(sim: SimulationResult, show) -> dict:
    """Per-vehicle tracking figures and the closed-loop separation (JSON-ready)."""
    names = list(show.vehicle_names)
    err = sim.position_error_m
    dt = 1.0 / sim.settings.control_rate_hz
    sep = closed_loop_separation(sim, show.clearance_m, names)
    s = sim.settings
    return {
        "show": show.name,
        "control_rate_hz": s.control_rate_hz,
        "feedforward": s.feedforward,
        "disturbances": s.disturbances.__dict__,
        "gains": (s.gains or GAINS.get(show.vehicle.name, ControllerGains())).__dict__,
        "vehicles": {
            name: {
                "rms_position_error_m": float(np.sqrt(np.mean(err[:, n] ** 2))),
                "max_position_error_m": float(err[:, n].max()),
                "max_position_error_time_s": float(sim.t[int(np.argmax(err[:, n]))]),
                "max_attitude_error_deg": float(np.degrees(sim.attitude_error_rad[:, n].max())),
                "saturated_s": float(sim.saturated[:, n].sum() * dt),
            }
            for n, name in enumerate(names)
        },
        "closed_loop_min_separation": {"distance_m": sep.min_m, "pair": list(sep.pair), "time_s": sep.time_s,
                                       "limit_m": sep.limit_m, "breaches": sep.breaches},
        "clearance_held": not sep.breaches,
        "wall_time_s": sim.wall_time_s,
    }


def tracking_csv(sim: SimulationResult, show, rate_hz: float) -> str:
    """Long-format table at ``rate_hz`` (a whole divisor of the control rate is exact)."""
    from .export import _rows_to_text

    stride = max(1, int(round(sim.settings.control_rate_hz / rate_hz)))
    sel = np.arange(0, sim.t.size, stride)
    n_t, n_v = sel.size, show.n_vehicles
    cols = [np.repeat(sim.t[sel], n_v), list(show.vehicle_names) * n_t]
    for src in (sim.planned, sim.position):
        for a in range(3):
            cols.append(src[sel, :, a].ravel())
    cols.append(sim.position_error_m[sel].ravel())
    cols.append(np.degrees(sim.attitude_error_rad[sel]).ravel())
    for a in range(4):
        cols.append(sim.rotor_force_n[sel, :, a].ravel())
    header = ["t_s", "vehicle", "x_plan_m", "y_plan_m", "z_plan_m", "x_m", "y_m", "z_m", "position_error_m",
              "attitude_error_deg", "f1_n", "f2_n", "f3_n", "f4_n"]
    return _rows_to_text(header, cols)
