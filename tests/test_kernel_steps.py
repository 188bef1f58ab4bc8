"""Each physical step of `kernel`: its forward against its torch twin, its hand-written backward
against torch autograd of that twin (float64 on both sides)."""

import numpy as np
import pytest
import torch

from metafollower import kernel
from metafollower.backend import ballistic, lstm_cell
from metafollower.idm import _idm_formula, relative_speed_term

STEP_RTOL = 1e-9  # scalar steps: the same formulas in another operation order
CELL_RTOL = 1e-6  # the cell's gates use the kernel's exp (relative error < 1e-7)

V0, T_, S0, A, B = 33.0, 1.4, 2.5, 1.2, 2.0
# (spacing, speed, dv): free flow; a closing gap; s* clamped at 0 (fast-opening gap);
# spacing below MIN_GAP (collision being detected); standstill
STATES = [
    (40.0, 15.0, 0.5),
    (12.0, 14.0, 3.0),
    (5.0, 10.0, -30.0),
    (0.05, 6.0, 1.0),
    (8.0, 0.0, 0.0),
]


def _grads(f, *xs: float) -> tuple[float, list[float]]:
    """f's value and its gradient, by autograd, at the scalars xs."""
    ts = [torch.tensor(x, dtype=torch.float64, requires_grad=True) for x in xs]
    y = f(*ts)
    return float(y.detach()), [float(g) for g in torch.autograd.grad(y, ts)]


@pytest.mark.parametrize("delta", [4.0, 3.5])
@pytest.mark.parametrize(("s", "v", "dv"), STATES)
def test_idm_step_and_backward_match_autograd(s: float, v: float, dv: float, delta: float) -> None:
    def twin(*x: torch.Tensor) -> torch.Tensor:
        return _idm_formula(x[0], x[1], x[2], torch.stack(x[3:]), delta)

    value, ref = _grads(twin, s, v, dv, V0, T_, S0, A, B)
    assert kernel._idm(s, v, dv, V0, T_, S0, A, B, delta) == pytest.approx(value, rel=STEP_RTOL)
    got = kernel._idm_backward(1.0, s, v, dv, V0, T_, S0, A, B, delta)
    np.testing.assert_allclose(got, ref, rtol=STEP_RTOL, atol=1e-12)


@pytest.mark.parametrize(("s", "v", "dv"), [*STATES, (200.0, 10.0, -2.0)])  # the last: w < 1
def test_relative_speed_step_and_backward_match_autograd(s: float, v: float, dv: float) -> None:
    def twin(s_, v_, dv_, T, s0, k):
        p = torch.stack([torch.zeros_like(T), T, s0, torch.zeros_like(T), torch.zeros_like(T), k])
        return relative_speed_term(s_, v_, dv_, p)

    value, ref = _grads(twin, s, v, dv, T_, S0, 0.7)
    assert kernel._relative(s, v, dv, T_, S0, 0.7) == pytest.approx(value, rel=STEP_RTOL)
    got = kernel._relative_backward(1.0, s, v, dv, T_, S0, 0.7)
    np.testing.assert_allclose(got, ref, rtol=STEP_RTOL, atol=1e-12)


@pytest.mark.parametrize("a", [1.5, -2.0, -80.0, 9.0])  # accelerate; brake; stop within dt; clamp
def test_ballistic_step_and_backward_match_autograd(a: float) -> None:
    lim = kernel.Limits(0.1, -9.0, 5.0)
    s, v, leader_now, leader_next = 20.0, 0.6, 10.0, 10.5  # at -9 m/s² it stops within dt
    gs_next, gv_next = 0.3, -1.7

    def twin(s_, v_, a_):
        v_next, dx = ballistic(v_, a_, lim.dt, lim.a_min, lim.a_max)
        s_next = s_ + 0.5 * lim.dt * (leader_now + leader_next) - dx
        return gs_next * s_next + gv_next * v_next, s_next, v_next

    ts = [torch.tensor(x, dtype=torch.float64, requires_grad=True) for x in (s, v, a)]
    loss, s_next, v_next = twin(*ts)
    ref = torch.autograd.grad(loss, ts)
    got_s, got_v = kernel._ballistic(s, v, a, leader_now, leader_next, lim)
    assert (got_s, got_v) == pytest.approx((float(s_next), float(v_next)), rel=STEP_RTOL)
    got = kernel._ballistic_backward(gs_next, gv_next, lim.dt)
    np.testing.assert_allclose(got, [float(g) for g in ref], rtol=STEP_RTOL)


def test_cell_and_head_and_their_backward_match_autograd() -> None:
    rng = np.random.default_rng(0)
    H, P = 5, 6
    w, b = rng.normal(0, 0.5, (3 + H, 4 * H)), rng.normal(0, 0.5, 4 * H)
    wh, bh = rng.normal(0, 0.5, (H, P)), rng.normal(0, 0.5, P)
    lo, span = rng.uniform(0.1, 1.0, P), rng.uniform(1.0, 5.0, P)
    xh, c_prev = rng.normal(0, 1, 3 + H), rng.normal(0, 1, H)
    g_p, g_c = rng.normal(0, 1, P), rng.normal(0, 1, H)  # upstream ∂L/∂p, ∂L/∂c

    tw = [torch.tensor(x, requires_grad=True) for x in (w, b, wh, bh, xh, c_prev)]
    h_ref, c_ref = lstm_cell(tw[4], tw[5], tw[0], tw[1])
    p_ref = torch.tensor(lo) + torch.tensor(span) * torch.sigmoid(h_ref @ tw[2] + tw[3])
    loss = (torch.tensor(g_p) * p_ref).sum() + (torch.tensor(g_c) * c_ref).sum()
    ref = [g.numpy() for g in torch.autograd.grad(loss, tw)]

    gates, c, tc, h, act, p = (np.empty(n) for n in (4 * H, H, H, H, P, P))
    kernel._cell(w, b, xh, c_prev, gates, c, tc, h)
    kernel._head(wh, bh, h, act)
    kernel._bounded(lo, span, act, p)
    np.testing.assert_allclose(c, c_ref.detach().numpy(), rtol=CELL_RTOL, atol=CELL_RTOL)
    np.testing.assert_allclose(p, p_ref.detach().numpy(), rtol=CELL_RTOL, atol=CELL_RTOL)

    graw, gh, gc, dz = g_p.copy(), np.zeros(H), g_c.copy(), np.empty(4 * H)
    gw, gb, gwh, gbh = np.zeros_like(w), np.zeros_like(b), np.zeros_like(wh), np.zeros_like(bh)
    kernel._bounded_backward(span, act, graw)
    kernel._head_backward(wh, h, graw, gh, gwh, gbh)
    gx = kernel._cell_backward(w, xh, c_prev, gates, tc, gh, gc, dz, gw, gb, True)
    got = [gw, gb, gwh, gbh, np.r_[gx, gh], gc]  # gh, gc now hold ∂L/∂(h_prev, c_prev)
    for name, g, r in zip(["w", "b", "wh", "bh", "xh", "c_prev"], got, ref, strict=True):
        np.testing.assert_allclose(
            g, r, rtol=CELL_RTOL, atol=CELL_RTOL * np.abs(r).max(), err_msg=name
        )


def test_limited_output_and_backward_match_autograd() -> None:
    raw, limit = 0.8, 5.0
    value, ref = _grads(lambda x: limit * torch.tanh(x), raw)
    act = np.array([raw])
    assert kernel._limited(limit, act) == pytest.approx(value, rel=STEP_RTOL)
    assert kernel._limited_backward(limit, act, 1.0) == pytest.approx(ref[0], rel=STEP_RTOL)
