"""The few torch operations of the model and the simulator that carry their own rules.

The network, IDM and the simulator are written once, on torch (training and adaptation
need the gradients). Serving, which needs none, runs the compiled loop of
`kernel` on NumPy arrays instead; tests hold the two to the same numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

Array = Any  # a torch.Tensor here; np.ndarray on the serving side (`kernel`)


def ballistic_step(v: Array, a: Array, dt: float) -> tuple[Array, Array]:
    """v += a τ, x += v τ + ½ a τ², with τ = dt, or the time to standstill if that is shorter.

    τ = min(dt, v / −a) while braking, dt otherwise: a stopped follower told to accelerate
    moves off (v / max(−a, ε) alone would be 0 at v = 0 and hold it still for ever).
    """
    tau = torch.where(a < 0, (v / (-a).clamp(min=1e-6)).clamp(max=dt), dt)
    a_tau = a * tau
    return (v + a_tau).clamp(min=0.0), tau * (v + 0.5 * a_tau)


class _Ballistic(torch.autograd.Function):
    """The physical step (acceleration limits, v ≥ 0) with the gradient of the unlimited one.

    A stopped follower that keeps braking, or a command beyond the limits, has a zero
    gradient: the model could never learn its way out. The values stay exact; the gradient
    is that of v + a dt and v dt + ½ a dt² (straight-through), linear, so also twice.
    """

    @staticmethod
    def forward(v: Array, a: Array, dt: float, a_min: float, a_max: float) -> tuple[Array, Array]:
        return ballistic_step(v, a.clamp(a_min, a_max), dt)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
        ctx.dt = inputs[2]

    @staticmethod
    def backward(ctx: Any, g_v: Array, g_dx: Array) -> tuple[Array | None, ...]:
        dt = ctx.dt
        return g_v + g_dx * dt, g_v * dt + g_dx * (0.5 * dt * dt), None, None, None


def ballistic(v: Array, a: Array, dt: float, a_min: float, a_max: float) -> tuple[Array, Array]:
    """(v', dx) of one step with a limited to [a_min, a_max]; straight-through under autograd."""
    if v.requires_grad or a.requires_grad:
        return _Ballistic.apply(v, a, dt, a_min, a_max)
    return ballistic_step(v, a.clamp(a_min, a_max), dt)


def lstm_cell(xh: Array, c: Array, w: Array, b: Array) -> tuple[Array, Array]:
    """(h, c) after one step; xh = [input, h] [..., in + H], w [in + H, 4H] (i, f, o, g).

    Left to autograd: a hand-fused version measured no faster here (its backward needs
    about as many operations as autograd's own nodes).
    """
    H = c.shape[-1]
    z = linear(xh, w, b)
    ifo = torch.sigmoid(z[..., : 3 * H])
    c_next = torch.addcmul(ifo[..., H : 2 * H] * c, ifo[..., :H], torch.tanh(z[..., 3 * H :]))
    return ifo[..., 2 * H :] * torch.tanh(c_next), c_next


def linear(x: Array, w: Array, b: Array) -> Array:
    """x [..., in] @ w [in, out] + b; per driver: x [D, E, in], w [D, in, out], b [D, out]."""
    if w.dim() == 3:
        return torch.baddbmm(b.unsqueeze(1), x, w)
    if x.dim() == 2:
        return torch.addmm(b, x, w)
    return torch.matmul(x, w) + b


def to_numpy(params: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Weights as float32 NumPy arrays (what the compiled serving loop reads)."""
    return {n: p.detach().cpu().numpy().astype(np.float32) for n, p in params.items()}
