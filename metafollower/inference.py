"""Serving-side use of the model: one-step prediction from a history, and rollouts.

Both bind a driver's weights to the network explicitly (thread-safe: the module itself is
never modified), and the rollout is the trainer's closed-loop simulator, run through the
compiled loop of `kernel` (NumPy weights): the same numbers as torch's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from metafollower.adapt import Params
from metafollower.backend import to_numpy
from metafollower.model import CarFollower, ModelConfig, lag_gains
from metafollower.simulate import Batch, Rollout


@dataclass(frozen=True)
class Weights:
    """A driver's weights, as torch tensors and as NumPy arrays (converted once)."""

    tensors: Params
    arrays: dict[str, np.ndarray]

    @classmethod
    def of(cls, params: Params) -> Weights:
        return cls(params, to_numpy(params))


@dataclass
class History:
    """Observed states, oldest first; arrays of equal length ≥ 1."""

    spacing: Sequence[float]
    follower_speed: Sequence[float]
    leader_speed: Sequence[float]

    def __len__(self) -> int:
        return len(self.spacing)


def _front_padded(values: np.ndarray, length: int) -> np.ndarray:
    """The newest `length` samples; a shorter history repeats its oldest sample in front."""
    if len(values) >= length:
        return values[len(values) - length :]
    return np.concatenate([np.full(length - len(values), values[0], dtype=values.dtype), values])


def _stack(series: Sequence[Sequence[float]], length: int) -> np.ndarray:
    return np.stack([_front_padded(np.asarray(s, dtype=np.float32), length) for s in series])


def window_length(n: int, config: ModelConfig) -> int:
    """Samples the network reads for a history of n: at least its warm-up window, at most the
    trained event window (in training the LSTM state never ran longer than one event)."""
    return min(max(n, config.history), config.event_window)


def predict(
    model: CarFollower, weights: Weights, histories: Sequence[History], *, dt: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """Acceleration [B] after each history, and the head parameters [B, P] (LSTM-IDM).

    The network reads the history as it reads a warm-up: a history of exactly the window L
    is the situation of the first simulated step in training. Histories are grouped by
    length, so one history's answer never depends on the others sent with it.
    """
    accel = np.zeros(len(histories), dtype=np.float64)
    idm = (
        np.zeros((len(histories), model.config.head_size))
        if model.config.kind == "lstm_idm"
        else None
    )
    groups: dict[int, list[int]] = {}
    for i, h in enumerate(histories):
        groups.setdefault(window_length(len(h), model.config), []).append(i)
    for n, idx in groups.items():
        chosen = [histories[i] for i in idx]
        s = _stack([h.spacing for h in chosen], n)
        batch = Batch(
            s,
            _stack([h.follower_speed for h in chosen], n),
            _stack([h.leader_speed for h in chosen], n),
            np.zeros_like(s),
            np.ones_like(s, dtype=bool),
            dt,
        )
        seen = model.compiled_net(weights.arrays).observe(batch)
        last = None if seen.params is None else seen.params[:, -1]
        gains = lag_gains(model.config, last, len(chosen), dt)
        accel[idx] = _through_lag(seen.accel[:, -1], chosen, gains, dt)
        if idm is not None and seen.params is not None:
            idm[idx] = np.asarray(seen.params[:, -1], dtype=np.float64)
    return accel, idm


def _through_lag(
    law: np.ndarray, histories: Sequence[History], gains: np.ndarray, dt: float
) -> np.ndarray:
    """The acceleration the car applies next: with a lag (`ModelConfig.lag` or the head's),
    from its last observed speed change towards the law's, as the closed loop's first step."""
    out = np.asarray(law, dtype=np.float64)
    for i, h in enumerate(histories):
        if gains[i] < 1.0 and len(h) >= 2:
            last = (float(h.follower_speed[-1]) - float(h.follower_speed[-2])) / dt
            out[i] = last + gains[i] * (out[i] - last)
    return out


def rollout(
    model: CarFollower,
    weights: Weights,
    *,
    leader_speed: Sequence[float],
    dt: float,
    initial_spacing: float | None = None,
    initial_speed: float | None = None,
    warmup: History | None = None,
) -> tuple[Rollout, int]:
    """Simulate the follower behind `leader_speed` (t = 0 … N−1); returns the rollout and the
    index of t = 0 in its arrays.

    The start state is (initial_spacing, initial_speed), held steady for the network's
    window before t = 0; or the last sample of an observed `warmup`, whose earlier samples
    the network reads first (the warm-up ends at t = 0).
    """
    leader = np.asarray(leader_speed, dtype=np.float32)
    if warmup is not None:
        w = min(len(warmup), model.config.event_window)
        s_w = np.asarray(warmup.spacing, dtype=np.float32)[-w:]
        v_w = np.asarray(warmup.follower_speed, dtype=np.float32)[-w:]
        vl_w = np.asarray(warmup.leader_speed, dtype=np.float32)[-w:]
    else:
        if initial_spacing is None or initial_speed is None:
            raise ValueError("give initial_spacing and initial_speed, or a warmup history")
        w = model.config.history
        s_w = np.full(w, initial_spacing, dtype=np.float32)
        v_w = np.full(w, initial_speed, dtype=np.float32)
        vl_w = np.full(w, leader[0], dtype=np.float32)
    n = len(leader)
    if n < 2:
        raise ValueError("a rollout needs at least 2 leader samples")
    start = w - 1  # t = 0 is the warm-up's last sample
    T = start + n
    spacing = np.empty(T, dtype=np.float32)
    speed = np.empty(T, dtype=np.float32)
    spacing[:w], speed[:w] = s_w, v_w
    spacing[w:], speed[w:] = s_w[-1], v_w[-1]  # placeholders: simulated
    lead = np.concatenate([vl_w[:-1], leader])
    batch = Batch(
        spacing[None],
        speed[None],
        lead[None],
        np.zeros((1, T), np.float32),
        np.ones((1, T), bool),
        dt,
    )
    result = model.compiled_net(weights.arrays).rollout(batch, warmup=w)
    return result, start


@dataclass(frozen=True)
class Settled:
    """A rollout behind a leader at constant speed: where the gap ends and how still it is."""

    speed: float
    start_gap: float
    gap: float  # m, at the end
    drift: float  # m, |gap change| over the last 10 s
    min_gap: float  # m, over the whole rollout
    collided: bool


def settle(
    model: CarFollower,
    weights: Weights,
    *,
    speed: float,
    start_gap: float,
    seconds: float = 120.0,
    dt: float = 0.1,
) -> Settled:
    """Follow a leader at a constant `speed` from `start_gap` (follower at the same speed)."""
    n = round(seconds / dt) + 1
    result, start = rollout(
        model,
        weights,
        leader_speed=[speed] * n,
        dt=dt,
        initial_spacing=start_gap,
        initial_speed=speed,
    )
    gaps = np.asarray(result.spacing[0, start:], dtype=np.float64)
    last = round(10.0 / dt)
    return Settled(
        speed=speed,
        start_gap=start_gap,
        gap=float(gaps[-1]),
        drift=float(gaps[-last:].max() - gaps[-last:].min()),
        min_gap=float(gaps.min()),
        collided=bool(np.asarray(result.collided).any()),
    )


@dataclass(frozen=True)
class Stopped:
    """A rollout behind a leader braking to a standstill: how close the follower came."""

    min_gap: float  # m, after the warm-up
    collided: bool


def emergency_stop(
    model: CarFollower,
    weights: Weights,
    *,
    speed: float,
    start_gap: float,
    handover_accel: float,
    decel: float = 6.0,
    dt: float = 0.1,
) -> Stopped:
    """The leader brakes at `decel` from `speed` to a standstill right after a warm-up at
    `start_gap` in which the follower accelerated at `handover_accel` (the handover's start)."""
    steps = model.config.history
    warmup = History(
        spacing=[start_gap] * steps,
        follower_speed=list(speed - handover_accel * dt * np.arange(steps)[::-1]),
        leader_speed=[speed] * steps,
    )
    leader = np.maximum(0.0, speed - decel * dt * np.arange(200))
    result, start = rollout(model, weights, leader_speed=leader.tolist(), dt=dt, warmup=warmup)
    return Stopped(
        min_gap=float(np.asarray(result.spacing[0, start:]).min()),
        collided=bool(np.asarray(result.collided).any()),
    )
