"""Seeded synthetic drivers: heterogeneous IDM followers behind realistic leaders.

The embedded default data set (trainer and service run without any real data) and the fast
data for tests. Each driver has its own IDM parameters; within an event they drift slowly
(temporal heterogeneity), the follower adds process noise and the sensors measurement noise.
"""

from __future__ import annotations

import numpy as np
import torch

from metafollower.events import Event
from metafollower.idm import IDM_BOUNDS, IDM_PARAM_NAMES, IDMParams, equilibrium_gap, idm_accel
from metafollower.simulate import Batch, rollout

# Population of drivers: (mean, relative spread) per IDM parameter.
POPULATION = {
    "v0": (30.0, 0.12),
    "T": (1.4, 0.35),
    "s0": (2.5, 0.35),
    "a": (1.2, 0.3),
    "b": (1.8, 0.3),
}


# Drivers for the identification check: the desired time gap spans timid to tight (0.8–2.5 s)
# and the other parameters vary too, so a model has to tell them apart from data alone.
IDENTIFICATION_RANGES = {
    "v0": (30.0, 40.0),
    "T": (0.8, 2.5),
    "s0": (1.0, 4.0),
    "a": (0.8, 2.0),
    "b": (1.2, 2.5),
}


def identification_drivers(
    n: int, *, seed: int, ranges: dict[str, tuple[float, float]] = IDENTIFICATION_RANGES
) -> list[IDMParams]:
    """n drivers with parameters drawn uniformly from `ranges` (IDENTIFICATION_RANGES)."""
    rng = np.random.default_rng(seed)
    return [
        IDMParams(**{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in ranges.items()})
        for _ in range(n)
    ]


def draw_lags(n: int, span: tuple[float, float], *, seed: int | list[int]) -> list[float]:
    """n acceleration lags (s) drawn uniformly from span, on a stream of their own."""
    return [float(x) for x in np.random.default_rng(seed).uniform(*span, n)]


def sample_driver(rng: np.random.Generator) -> IDMParams:
    values = {}
    for name in IDM_PARAM_NAMES:
        mean, spread = POPULATION[name]
        lo, hi = IDM_BOUNDS[name]
        values[name] = float(np.clip(mean * np.exp(rng.normal(0.0, spread)), lo * 1.2, hi * 0.9))
    return IDMParams(**values)


def leader_profile(rng: np.random.Generator, steps: int, dt: float) -> np.ndarray:
    """Leader speed [steps]: cruise, speed up and brake towards random targets, within limits."""
    v = np.empty(steps)
    v[0] = rng.uniform(4.0, 25.0)
    target = rng.uniform(2.0, 28.0)
    next_change = rng.uniform(3.0, 9.0)
    gain = rng.uniform(0.3, 0.8)
    jitter = 0.0
    for t in range(1, steps):
        if t * dt >= next_change:
            target = rng.uniform(0.0, 28.0) if rng.random() < 0.85 else v[t - 1]
            next_change += rng.uniform(3.0, 9.0)
        jitter = 0.9 * jitter + rng.normal(0.0, 0.05)
        a = float(np.clip(gain * (target - v[t - 1]) + jitter, -3.5, 2.0))
        v[t] = max(0.0, v[t - 1] + a * dt)
    return v


class _DriftingIDM:
    """IDM whose parameters follow a per-event schedule [E, T, 5], plus process noise."""

    stateful = True

    def __init__(self, schedule: torch.Tensor, noise: torch.Tensor, lag: float = 0.0):
        self.schedule, self.noise = schedule, noise
        self.lag = lag  # s: the applied acceleration follows IDM's through it (`rollout`)

    def initial_carry(self, shape: tuple[int, ...]) -> int:
        return 0

    def step(self, spacing, speed, leader_speed, carry: int):
        p = self.schedule[:, carry]
        a = idm_accel(spacing, speed, speed - leader_speed, p) + self.noise[:, carry]
        return a, carry + 1, p


def generate(
    *,
    drivers: int = 12,
    events_per_driver: int = 30,
    seconds: float = 15.0,
    dt: float = 0.1,
    seed: int = 0,
    drift: float = 0.1,
    process_noise: float = 0.15,
    spacing_noise: float = 0.05,
    speed_noise: float = 0.03,
    driver: IDMParams | None = None,
    params: list[IDMParams] | None = None,
    lags: list[float] | None = None,
    prefix: str = "syn",
) -> list[Event]:
    """Events of `drivers` synthetic drivers, each driver's events in chronological order.

    `driver` fixes every driver's base IDM parameters instead of drawing them; `params` gives
    each driver its own (then `drivers` is its length). `lags` gives each driver a first-order
    acceleration lag (s, 0: none), as a car's actuator or a human's response has. Driver ids
    are PREFIX + index + "@idm".
    """
    rng = np.random.default_rng(seed)
    steps = round(seconds / dt)
    out: list[Event] = []
    if params is not None:
        drivers = len(params)
    if lags is not None and len(lags) != drivers:
        raise ValueError(f"{len(lags)} lags for {drivers} drivers")
    for d in range(drivers):
        drawn = sample_driver(rng)
        base = params[d] if params is not None else (driver or drawn)
        vl = np.stack([leader_profile(rng, steps, dt) for _ in range(events_per_driver)])
        v_f0 = np.clip(vl[:, 0] + rng.normal(0.0, 1.0, events_per_driver), 0.0, None)
        s0 = np.array([equilibrium_gap(float(v), base) for v in v_f0])
        s0 = np.clip(s0 * rng.uniform(0.8, 1.3, events_per_driver), 2.0, 120.0)
        tt = np.arange(steps) * dt
        phase = rng.uniform(0, 2 * np.pi, (events_per_driver, 1, 5))
        period = rng.uniform(20.0, 60.0, (events_per_driver, 1, 5))
        scale = 1.0 + drift * np.sin(2 * np.pi * tt[None, :, None] / period + phase)
        schedule = torch.tensor(
            base.as_tensor().numpy()[None, None, :] * scale, dtype=torch.float32
        )
        noise = torch.tensor(
            rng.normal(0.0, process_noise, (events_per_driver, steps)), dtype=torch.float32
        )
        ones = torch.ones(events_per_driver, steps)
        batch = Batch(
            spacing=torch.tensor(s0, dtype=torch.float32)[:, None] * ones,
            follower_speed=torch.tensor(v_f0, dtype=torch.float32)[:, None] * ones,
            leader_speed=torch.tensor(vl, dtype=torch.float32),
            follower_accel=torch.zeros(events_per_driver, steps),
            mask=ones > 0,
            dt=dt,
        )
        with torch.no_grad():
            policy = _DriftingIDM(schedule, noise, lags[d] if lags is not None else 0.0)
            sim = rollout(policy, batch, warmup=1)
        spacing = sim.spacing.numpy().astype(np.float64)
        speed = sim.follower_speed.numpy().astype(np.float64)
        accel = sim.follower_accel.numpy().astype(np.float64)
        for e in range(events_per_driver):
            if sim.collided[e]:
                continue  # a crashed synthetic follower is not car-following data
            obs_s = np.clip(spacing[e] + rng.normal(0.0, spacing_noise, steps), 0.05, None)
            obs_v = np.clip(speed[e] + rng.normal(0.0, speed_noise, steps), 0.0, None)
            out.append(
                Event(
                    driver_id=f"{prefix}{d:02d}@idm",
                    event_id=f"e{e:03d}",
                    dt=dt,
                    spacing=obs_s,
                    follower_speed=obs_v,
                    leader_speed=vl[e].copy(),
                    follower_accel=accel[e],
                    t0=round(e * (seconds + 5.0), 3),
                )
            )
    return out
