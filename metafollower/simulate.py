"""Batched closed-loop car-following simulation: the evaluation that matters.

The leader is replayed from data; the follower is integrated from the model's own
accelerations, so the model sees its simulated states, not the observed ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from metafollower.backend import Array, ballistic
from metafollower.events import Event

# Physical limits on the commanded acceleration (m/s²): hard braking and strong acceleration.
MAX_DECEL = 9.0
MAX_ACCEL = 5.0


@dataclass
class Batch:
    """Events as tensors [*batch, T], padded at the end; `mask` marks real samples."""

    spacing: Array  # torch tensors; NumPy arrays for the compiled serving loop (`numpy()`)
    follower_speed: Array
    leader_speed: Array
    follower_accel: Array
    mask: Array
    dt: float

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.spacing.shape[:-1])

    @property
    def steps(self) -> int:
        return self.spacing.shape[-1]

    @classmethod
    def from_events(
        cls, events: Sequence[Event], *, length: int | None = None, dtype=torch.float32
    ) -> Batch:
        """Stack events [E, T]; shorter ones are padded by holding their last sample."""
        if not events:
            raise ValueError("no events to batch")
        dts = {round(e.dt, 6) for e in events}
        if len(dts) != 1:
            raise ValueError(f"events with different dt {sorted(dts)} cannot share a batch")
        T = length or max(len(e) for e in events)
        arrays = np.zeros((5, len(events), T), dtype=np.float64)
        for i, ev in enumerate(events):
            n = min(len(ev), T)
            for k, a in enumerate(
                (ev.spacing, ev.follower_speed, ev.leader_speed, ev.follower_accel)
            ):
                arrays[k, i, :n] = a[:n]
                arrays[k, i, n:] = a[n - 1]
            arrays[4, i, :n] = 1.0
        t = torch.as_tensor(arrays, dtype=dtype)
        return cls(t[0], t[1], t[2], t[3], t[4] > 0.5, float(dts.pop()))

    @classmethod
    def stack(cls, batches: Sequence[Batch]) -> Batch:
        """Stack equally shaped batches along a new leading dim (drivers)."""
        T = max(b.steps for b in batches)
        padded = [b.pad_to(T) for b in batches]
        s, v, vl, a, m = (torch.stack([getattr(b, f) for b in padded]) for f in _TENSOR_FIELDS)
        return cls(s, v, vl, a, m, batches[0].dt)

    def pad_to(self, T: int) -> Batch:
        if self.steps == T:
            return self
        extra = T - self.steps

        def hold(x: torch.Tensor) -> torch.Tensor:
            return torch.cat([x, x[..., -1:].expand(*x.shape[:-1], extra)], dim=-1)

        return Batch(
            hold(self.spacing),
            hold(self.follower_speed),
            hold(self.leader_speed),
            hold(self.follower_accel),
            torch.cat([self.mask, self.mask.new_zeros(*self.mask.shape[:-1], extra)], -1),
            self.dt,
        )

    def numpy(self) -> Batch:
        """The same batch as NumPy arrays (float32), for the compiled serving loop."""
        if isinstance(self.spacing, np.ndarray):
            return self
        s, v, vl, a, m = (getattr(self, f).numpy() for f in _TENSOR_FIELDS)
        return Batch(s, v, vl, a, m, self.dt)

    def index(self, idx: Any) -> Batch:
        s, v, vl, a, m = (getattr(self, f)[idx] for f in _TENSOR_FIELDS)
        return Batch(s, v, vl, a, m, self.dt)


_TENSOR_FIELDS = ("spacing", "follower_speed", "leader_speed", "follower_accel", "mask")


class Policy(Protocol):
    """A car-following law: accelerations from (spacing, speed, leader speed) and a carry."""

    stateful: bool

    def initial_carry(self, shape: tuple[int, ...]) -> Any: ...

    def step(
        self, spacing: Array, speed: Array, leader_speed: Array, carry: Any
    ) -> tuple[Array, Any, Array | None]:
        """Return (acceleration, new carry, interpretable parameters [..., P] or None)."""
        ...


@dataclass
class Rollout:
    """A simulated trajectory [*batch, T]; steps before `warmup` replay the observation."""

    spacing: Array
    follower_speed: Array
    follower_accel: Array
    params: Array | None  # [*batch, T, P] for models with interpretable parameters
    collided: Array  # [*batch] bool
    collision_step: Array  # [*batch] integer, -1 when none
    warmup: int


def rollout(policy: Policy, batch: Batch, *, warmup: int) -> Rollout:
    """Simulate the follower from step `warmup` on; the first `warmup` steps are observed.

    A stateful policy reads the observed warm-up states first (building its memory), then its
    own simulated states. Speed is integrated ballistically with v ≥ 0 (a follower that would
    reverse stops within the step). A collision (spacing < 0) stops that event: from there its
    spacing is 0 and its speed frozen, so the remaining steps still count as error. A policy
    with a `handover` time constant τ > 0 (s) starts from the observed acceleration (the
    warm-up's last speed change): the offset to its own at the first step fades by exp(−t/τ).
    One with a `lag` > 0 (s) applies its acceleration through a first-order lag of that time
    constant, from the same observed acceleration; one with a `lag_index` ≥ 0 takes that time
    constant from its head parameter of that index (each driver's own).
    On torch; `kernel` is the same loop compiled for serving.
    """
    T = batch.steps
    if not 1 <= warmup < T:
        raise ValueError(f"warmup {warmup} must be in [1, {T - 1}] for events of {T} samples")
    dt = batch.dt
    obs_s, obs_v, obs_vl = batch.spacing, batch.follower_speed, batch.leader_speed
    leader_dx = 0.5 * dt * (obs_vl[..., 1:] + obs_vl[..., :-1])  # [*, T-1]
    carry = policy.initial_carry(batch.shape)
    spacing_out: list[Array] = []
    speed_out: list[Array] = []
    accel_out: list[Array] = []
    params_out: list[Array] = []

    first = 0 if policy.stateful else warmup - 1
    for t in range(first, warmup - 1):  # memory from observed states; no integration yet
        a, carry, p = policy.step(obs_s[..., t], obs_v[..., t], obs_vl[..., t], carry)
        accel_out.append(a)
        if p is not None:
            params_out.append(p)
    s, v = obs_s[..., warmup - 1], obs_v[..., warmup - 1]
    shape: tuple[int, ...] = tuple(s.shape)
    tau = float(getattr(policy, "handover", 0.0))
    residual: Array | float = 0.0
    lag = float(getattr(policy, "lag", 0.0))
    lag_index = int(getattr(policy, "lag_index", -1))  # a head parameter: each driver's lag
    gain: Array | float = 1.0 - math.exp(-dt / lag) if lag > 0 else 1.0
    applied = (obs_v[..., warmup - 1] - obs_v[..., warmup - 2]) / dt if warmup >= 2 else None
    for t in range(warmup - 1, T):
        a, carry, p = policy.step(s, v, obs_vl[..., t], carry)
        if t == warmup - 1:  # parameters may add batch dims (e.g. a calibration population)
            shape = tuple(np.broadcast_shapes(tuple(a.shape), tuple(s.shape)))
            s, v, a = s.expand(shape), v.expand(shape), a.expand(shape)
            if tau > 0 and warmup >= 2:  # a constant offset: no gradient, as the kernel's
                observed = (obs_v[..., warmup - 1] - obs_v[..., warmup - 2]) / dt
                residual = (observed - a).detach()
        a = a + residual * math.exp(-(t - warmup + 1) * dt / tau) if tau > 0 else a
        if lag > 0 or lag_index >= 0:  # the applied acceleration follows through a lag
            if lag_index >= 0 and p is not None:
                gain = 1.0 - torch.exp(-dt / p[..., lag_index])
            a = a if applied is None else applied + gain * (a - applied)
            applied = a
        accel_out.append(a.clamp(-MAX_DECEL, MAX_ACCEL))  # what the follower does
        if p is not None:
            params_out.append(p)
        spacing_out.append(s)
        speed_out.append(v)
        if t < T - 1:  # limits and v ≥ 0 inside, with straight-through gradients
            v, dx = ballistic(v, a, dt, -MAX_DECEL, MAX_ACCEL)
            s = s + leader_dx[..., t] - dx
    # Events are independent, so stopping a collided event can be done after the loop: the
    # steps it took past its collision are replaced and carry no gradient.
    sim_s, sim_v = torch.stack(spacing_out, -1), torch.stack(speed_out, -1)
    n_sim = sim_s.shape[-1]
    hit = (sim_s < 0) & batch.mask[..., warmup - 1 :]
    collided = hit.any(-1)
    first_hit = torch.where(collided, hit.to(torch.int8).argmax(-1), n_sim)
    if bool(collided.any()):
        after = torch.arange(n_sim) >= first_hit[..., None]  # [*, T-warmup+1]
        v_hit = sim_v.gather(-1, first_hit.clip(max=n_sim - 1).unsqueeze(-1))
        sim_s = torch.where(after, 0.0, sim_s)
        sim_v = torch.where(after, v_hit.expand(sim_v.shape), sim_v)
    collision_step = torch.where(collided, first_hit + (warmup - 1), -1)

    head = warmup - 1  # replayed observation before the warm-up ends
    spacing = torch.cat([obs_s[..., :head].expand(*shape, head), sim_s], -1)
    speed = torch.cat([obs_v[..., :head].expand(*shape, head), sim_v], -1)
    accel = torch.stack(accel_out, -1)
    if accel.shape[-1] < T:  # stateless policies skipped the early warm-up steps
        missing = T - accel.shape[-1]
        accel = torch.cat([batch.follower_accel[..., :missing].expand(*shape, missing), accel], -1)
    params = torch.stack(params_out, -2) if params_out else None
    if params is not None and params.shape[-2] < T:
        missing = T - params.shape[-2]
        pad = params[..., :1, :].expand(*params.shape[:-2], missing, params.shape[-1])
        params = torch.cat([pad, params], -2)
    return Rollout(spacing, speed, accel, params, collided, collision_step, warmup)


def closed_loop_mask(batch: Batch, warmup: int) -> Array:
    """Real samples that the simulation scores: t ≥ warmup."""
    m = batch.mask.copy() if isinstance(batch.mask, np.ndarray) else batch.mask.clone()
    m[..., :warmup] = False
    return m


def spacing_mse(result: Rollout, batch: Batch) -> Array:
    """Per-event closed-loop spacing MSE [*batch] in m²."""
    return _masked_mean(
        (result.spacing - batch.spacing) ** 2, closed_loop_mask(batch, result.warmup)
    )


def speed_mse(result: Rollout, batch: Batch) -> Array:
    """Per-event closed-loop follower-speed MSE [*batch] in m²/s²."""
    err = (result.follower_speed - batch.follower_speed) ** 2
    return _masked_mean(err, closed_loop_mask(batch, result.warmup))


def _masked_mean(values: Array, mask: Array) -> Array:
    m = mask.to(values.dtype) if isinstance(mask, torch.Tensor) else mask.astype(values.dtype)
    return (values * m).sum(-1) / m.sum(-1).clip(min=1.0)
