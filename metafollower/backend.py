"""The few array operations the model and the simulator need, with their autograd rules.

The network, IDM and the simulator are written once against these, on torch (training and
adaptation need the gradients). Serving, which needs none, runs the compiled loop of
`kernel` on NumPy arrays instead; tests hold the two to the same numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

Array = Any  # a torch.Tensor here; np.ndarray on the serving side (`kernel`)


def ballistic_step(v: Array, a: Array, dt: float) -> tuple[Array, Array]:
    """v += a τ, x += v τ + ½ a τ², with τ = dt, or the time to standstill if that is shorter.

    Branch-free: τ = min(dt, v / max(−a, ε)) is dt unless the follower brakes to 0 in the step.
    """
    xp = ops_for(v)
    tau = xp.at_most(v / xp.at_least(-a, 1e-6), dt)
    a_tau = a * tau
    return xp.at_least(v + a_tau, 0.0), tau * (v + 0.5 * a_tau)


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


class TorchOps:
    name = "torch"

    @staticmethod
    def ballistic(v: Array, a: Array, dt: float, a_min: float, a_max: float) -> tuple[Array, Array]:
        if v.requires_grad or a.requires_grad:
            return _Ballistic.apply(v, a, dt, a_min, a_max)
        return ballistic_step(v, a.clamp(a_min, a_max), dt)

    @staticmethod
    def lstm_cell(xh: Array, c: Array, w: Array, b: Array) -> tuple[Array, Array]:
        """(h, c) after one step; xh = [input, h] [..., in + H], w [in + H, 4H] (i, f, o, g).

        Left to autograd: a hand-fused version measured no faster here (its backward needs
        about as many operations as autograd's own nodes).
        """
        H = c.shape[-1]
        z = TorchOps.linear(xh, w, b)
        ifo = torch.sigmoid(z[..., : 3 * H])
        c_next = torch.addcmul(ifo[..., H : 2 * H] * c, ifo[..., :H], torch.tanh(z[..., 3 * H :]))
        return ifo[..., 2 * H :] * torch.tanh(c_next), c_next

    @staticmethod
    def sigmoid(x: Array) -> Array:
        return torch.sigmoid(x)

    @staticmethod
    def tanh(x: Array) -> Array:
        return torch.tanh(x)

    @staticmethod
    def rsqrt(x: Array) -> Array:
        return torch.rsqrt(x)

    @staticmethod
    def addcmul(a: Array, b: Array, c: Array) -> Array:
        """a + b * c in one operation."""
        return torch.addcmul(a, b, c)

    @staticmethod
    def stack(xs: list[Array], axis: int) -> Array:
        return torch.stack(xs, axis)

    @staticmethod
    def cat(xs: list[Array], axis: int) -> Array:
        return torch.cat(xs, axis)

    @staticmethod
    def unbind(x: Array) -> tuple[Array, ...]:
        return torch.unbind(x, -1)

    @staticmethod
    def linear(x: Array, w: Array, b: Array) -> Array:
        """x [..., in] @ w [in, out] + b; per driver: x [D, E, in], w [D, in, out], b [D, out]."""
        if w.dim() == 3:
            return torch.baddbmm(b.unsqueeze(1), x, w)
        if x.dim() == 2:
            return torch.addmm(b, x, w)
        return torch.matmul(x, w) + b

    @staticmethod
    def broadcast_to(x: Array, shape: tuple[int, ...]) -> Array:
        return x.expand(shape)

    @staticmethod
    def at_least(x: Array, lo: float) -> Array:
        return x.clamp(min=lo)

    @staticmethod
    def at_most(x: Array, hi: float) -> Array:
        return x.clamp(max=hi)

    @staticmethod
    def limit(x: Array, lo: float, hi: float) -> Array:
        return x.clamp(lo, hi)

    @staticmethod
    def where(cond: Array, a: Array, b: Array) -> Array:
        return torch.where(cond, a, b)

    @staticmethod
    def first_true(mask: Array) -> Array:
        """Index of the first True along the last axis (0 when none)."""
        return mask.to(torch.int8).argmax(-1)

    @staticmethod
    def take_last(x: Array, index: Array) -> Array:
        return x.gather(-1, index.unsqueeze(-1))

    @staticmethod
    def arange(n: int) -> Array:
        return torch.arange(n)


Ops = type[TorchOps]


def ops_for(x: Array) -> Ops:
    """The operations for x's kind of array (torch; NumPy serving runs `kernel` instead)."""
    return TorchOps


def requires_grad(x: Array) -> bool:
    return bool(getattr(x, "requires_grad", False))


def to_numpy(params: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Weights as float32 NumPy arrays (what the compiled serving loop reads)."""
    return {n: p.detach().cpu().numpy().astype(np.float32) for n, p in params.items()}
