"""Disturbances of the closed loop: wind with gusts, model errors, initial offsets, sensor noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Disturbances:
    """Everything that makes the flight differ from the plan (all seeded).

    wind_mps : constant wind (m/s), acting through the linear drag ``drag_nspm``.
    gust_std_mps, gust_time_s : gusts, a first-order Gauss-Markov process per axis (the simple
        form of the Dryden model) with this standard deviation and correlation time.
    drag_nspm : linear drag of the true vehicle (N per m/s of air speed); None (the default): the
        vehicle's own, which the plan's feed-forward includes, so it is no disturbance.
    mass_error, inertia_error : true mass (inertia) = (1 + error) * model mass (inertia).
    initial_offset_m : each vehicle starts this far from its plan, in a random direction.
    position_noise_m, velocity_noise_mps, attitude_noise_deg : measurement noise (std).
    """

    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_mps: float = 0.0
    gust_time_s: float = 1.0
    drag_nspm: float | None = None
    mass_error: float = 0.0
    inertia_error: float = 0.0
    initial_offset_m: float = 0.0
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    attitude_noise_deg: float = 0.0
    seed: int = 0

    @staticmethod
    def standard() -> Disturbances:
        """The documented disturbance set: 2 m/s wind with gusts (0.5 m/s, 1 s) through the vehicle's
        drag, 10 % mass and inertia error, 5 cm initial offsets, 2 mm / 0.01 m/s / 0.2 deg noise."""
        return Disturbances(wind_mps=(2.0, 0.0, 0.0), gust_std_mps=0.5, gust_time_s=1.0, drag_nspm=None, mass_error=0.10,
                            inertia_error=0.10, initial_offset_m=0.05, position_noise_m=0.002,
                            velocity_noise_mps=0.01, attitude_noise_deg=0.2, seed=1)


class Wind:
    """The wind over time at a fixed step ``dt_s``: constant part plus the gust process."""

    def __init__(self, dist: Disturbances, dt_s: float, rng: np.random.Generator):
        self.base = np.asarray(dist.wind_mps, dtype=float)
        self.gust = np.zeros(3)
        self.decay = np.exp(-dt_s / dist.gust_time_s) if dist.gust_time_s > 0 else 0.0
        self.drive = dist.gust_std_mps * np.sqrt(1 - self.decay**2)
        self.std = dist.gust_std_mps
        self.rng = rng

    def step(self) -> np.ndarray:
        """(3,) the wind over the next step, m/s (draws from the generator only with gusts)."""
        if self.std:
            self.gust = self.decay * self.gust + self.drive * self.rng.normal(size=3)
        return self.base + self.gust
