"""Classical car-following laws: the Intelligent Driver Model and GHR, on tensors that broadcast."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from metafollower.backend import Array

IDM_PARAM_NAMES = ("v0", "T", "s0", "a", "b")
GHR_PARAM_NAMES = ("alpha", "m", "l")

# Physical bounds of the IDM parameters for calibration: v0 m/s, T s, s0 m, a and b m/s².
IDM_BOUNDS: dict[str, tuple[float, float]] = {
    "v0": (1.0, 42.0),
    "T": (0.1, 5.0),
    "s0": (0.1, 10.0),
    "a": (0.1, 5.0),
    "b": (0.1, 5.0),
}
# Calibration bounds of GHR: a = alpha * v^m * (v_leader - v) / s^l.
GHR_BOUNDS: dict[str, tuple[float, float]] = {
    "alpha": (0.01, 5.0),
    "m": (-1.0, 2.0),
    "l": (-1.0, 3.0),
}
# The network's physics head: IDM's five parameters plus a relative-speed gain k_dv (1/s), the
# linear response to the speed difference that GHR-like data reward (see `relative_speed_term`).
HEAD_PARAM_NAMES = (*IDM_PARAM_NAMES, "k_dv")
# Its bounds: physical ranges of a car's behaviour, narrower than the calibration's where the
# calibration's edges are not physical (T = 0.1 s is no gap). a also sets IDM's pull towards
# the desired gap, and these data want a soft one (with a floor of 0.3 m/s² 78–84 % of the
# steps sat on it; reports/ablation.md); a soft pull alone settles too slowly behind a steady
# leader, so training adds a settling term (`trainer.training.settling_grads`) that firms it
# where the leader is steady.
HEAD_BOUNDS: dict[str, tuple[float, float]] = {
    "v0": (30.0, 45.0),  # above the data's speeds: below them IDM has no equilibrium
    "T": (0.3, 4.0),
    "s0": (0.5, 10.0),
    "a": (0.1, 4.0),
    "b": (0.5, 6.0),
    "k_dv": (0.0, 2.0),
}
# What fixes the equilibrium gap (s0 + vT) / sqrt(1 − (v/v0)^δ): per driver, not per step, so
# that a rollout behind a steady leader settles to a gap that depends on the speed alone.
STATIC_PARAM_NAMES = ("v0", "T", "s0")
DEFAULT_DELTA = 4.0
MIN_GAP = 0.1  # m; keeps 1/s finite while a collision is being detected


@dataclass(frozen=True)
class IDMParams:
    """One IDM parameter set; `as_tensor` gives the [5] tensor in IDM_PARAM_NAMES order."""

    v0: float
    T: float
    s0: float
    a: float
    b: float

    def as_tensor(self) -> torch.Tensor:
        return torch.tensor([self.v0, self.T, self.s0, self.a, self.b])

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in IDM_PARAM_NAMES}


def idm_accel(
    spacing: Array, speed: Array, dv: Array, params: Array, delta: float = DEFAULT_DELTA
) -> Array:
    """IDM acceleration (paper eq. 1–3); speed ≥ 0, dv = follower − leader speed.

    params [..., 5] in IDM_PARAM_NAMES order broadcast against the state; the desired gap s*
    is clamped at ≥ 0 (an opening gap cannot ask for a negative one). Torch tensors. Under
    autograd it is one node with a hand-written (twice differentiable) backward: it runs at
    every simulated step.
    """
    if isinstance(params, torch.Tensor) and any(
        getattr(x, "requires_grad", False) for x in (spacing, speed, dv, params)
    ):
        return _IDMAccel.apply(spacing, speed, dv, params, delta)
    return _idm_formula(spacing, speed, dv, params, delta)


def _idm_formula(spacing: Array, speed: Array, dv: Array, params: Array, delta: float) -> Array:
    v0, T, s0, a, b = params.unbind(-1)
    half_inv_sqrt_ab = torch.rsqrt(4.0 * a * b)  # 1 / (2 sqrt(ab))
    desired_gap = (s0 + speed * torch.addcmul(T, dv, half_inv_sqrt_ab)).clamp(min=0.0)
    gap_ratio = desired_gap / spacing.clamp(min=MIN_GAP)
    ratio = speed / v0
    free = (ratio * ratio) * (ratio * ratio) if delta == 4.0 else ratio**delta
    return a * (1.0 - free - gap_ratio * gap_ratio)


def _sum_to(grad: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """Undo broadcasting: sum a gradient down to an input's shape."""
    while grad.dim() > len(shape):
        grad = grad.sum(0)
    for i, n in enumerate(shape):
        if n == 1 and grad.shape[i] != 1:
            grad = grad.sum(i, keepdim=True)
    return grad


class _IDMAccel(torch.autograd.Function):
    """IDM as one autograd node; the backward is made of torch ops, so MAML's second order
    differentiates through it. Checked against finite differences (gradcheck, gradgradcheck)."""

    @staticmethod
    def forward(spacing: Array, speed: Array, dv: Array, params: Array, delta: float) -> Array:
        return _idm_formula(spacing, speed, dv, params, delta)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
        spacing, speed, dv, params, delta = inputs
        ctx.save_for_backward(spacing, speed, dv, params)
        ctx.delta = delta

    @staticmethod
    def backward(ctx: Any, grad: Array) -> tuple[Array | None, ...]:
        s, v, dv, p = ctx.saved_tensors
        delta = ctx.delta
        v0, T, s0, a, b = p.unbind(-1)
        k = torch.rsqrt(4.0 * a * b)
        inner = T + dv * k  # ∂s*/∂v
        raw = s0 + v * inner
        on = (raw > 0).to(raw.dtype)  # s* clamped at 0: no gradient there
        gap = s.clamp(min=MIN_GAP)
        q = raw * on / gap  # s* / s
        r = v / v0
        g_q = grad * (-2.0 * a * q)
        g_star = g_q * on / gap
        g_k = g_star * v * dv
        d_spacing = g_q * (-q / gap) * (s > MIN_GAP).to(s.dtype)
        d_speed = -grad * a * delta * r ** (delta - 1) / v0 + g_star * inner
        d_params = torch.stack(
            [
                grad * a * delta * r**delta / v0,  # v0
                g_star * v,  # T
                g_star,  # s0
                grad * (1.0 - r**delta - q * q) - 0.5 * g_k * k / a,  # a
                -0.5 * g_k * k / b,  # b
            ],
            -1,
        )
        return (
            _sum_to(d_spacing, s.shape),
            _sum_to(d_speed, v.shape),
            _sum_to(g_star * v * k, dv.shape),
            _sum_to(d_params, p.shape),
            None,
        )


def equilibrium_gap(speed: float, p: IDMParams, delta: float = DEFAULT_DELTA) -> float:
    """Gap at which an IDM follower at constant `speed` behind an equal-speed leader has a = 0."""
    free = (speed / p.v0) ** delta
    if free >= 1.0:
        return math.inf
    return (p.s0 + speed * p.T) / math.sqrt(1.0 - free)


def relative_speed_term(spacing: Array, speed: Array, dv: Array, params: Array) -> Array:
    """−k_dv · dv · w with w = min(1, (s0 + vT) / s): params [..., 6] in HEAD_PARAM_NAMES order.

    A linear response to the speed difference, as GHR's, that fades with the gap beyond the
    desired one (a leader far ahead does not make anyone brake) and vanishes when dv = 0, so
    the equilibrium gap stays IDM's. Plain torch operations: autograd differentiates it twice.
    """
    T, s0, k = params[..., 1], params[..., 2], params[..., 5]
    weight = torch.clamp((s0 + speed * T) / spacing.clamp(min=MIN_GAP), max=1.0)
    return -k * dv * weight


def ghr_accel(spacing: Array, speed: Array, dv: Array, params: Array) -> Array:
    """GHR acceleration alpha v^m (v_l − v) / s^l; dv = follower − leader, so (v_l − v) = −dv."""
    alpha, m, ell = params.unbind(-1)
    v = speed.clamp(min=0.1)
    gap = spacing.clamp(min=MIN_GAP)
    return alpha * v**m * (-dv) / gap**ell


def squash(raw: torch.Tensor, bounds: dict[str, tuple[float, float]]) -> torch.Tensor:
    """Map unconstrained [..., P] values into the bounds by a scaled sigmoid."""
    lo, hi = bounds_tensors(bounds, raw.dtype)
    return lo + (hi - lo) * torch.sigmoid(raw)


def unsquash(values: torch.Tensor, bounds: dict[str, tuple[float, float]]) -> torch.Tensor:
    """Inverse of `squash` (values strictly inside the bounds)."""
    lo, hi = bounds_tensors(bounds, values.dtype)
    frac = ((values - lo) / (hi - lo)).clamp(1e-4, 1 - 1e-4)
    return torch.log(frac) - torch.log1p(-frac)


def bounds_tensors(
    bounds: dict[str, tuple[float, float]], dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    lo = torch.tensor([b[0] for b in bounds.values()], dtype=dtype)
    hi = torch.tensor([b[1] for b in bounds.values()], dtype=dtype)
    return lo, hi
