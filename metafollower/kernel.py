"""The network's closed loop compiled with Numba: serving, and the support loss's gradient.

The same computation as `TorchNet` + `simulate.rollout` (tests hold the two to a named
tolerance), written as one loop per event: a step costs well under a microsecond instead of the few
dozen array operations (each a few µs of dispatch) of the generic code; the gates' exp runs
in vectorised loops. `loss_and_grad` is the closed-loop loss with its gradient written by
hand (backpropagation through time), wherever no second-order gradient is needed: plain
adaptation, pre-training, first-order meta-training; what differentiates through adaptation
stays on torch.

Each physical step (the input normalisation, the LSTM cell, the head's linear layer and its
bounded parameters or the plain LSTM's limited output, IDM with the relative-speed term, the
ballistic position and speed update) is defined once, its hand-written backward beside it;
the serving loops and `_loss_and_grad` are made of them.

Arrays are float32 (masks bool); one weight set serves the whole batch [B, T].
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from metafollower.idm import MIN_GAP

KIND_LSTM_IDM = 0
KIND_LSTM = 1
LOG2E = 1.4426950408889634
LN2 = 0.6931471805599453
_POW2 = np.ldexp(1.0, np.arange(-126, 127)).astype(np.float32)  # 2^n at [n + 126], exact
PARALLEL_MIN_BATCH = 64  # below this one thread wins (starting the pool costs ~10 µs)

# Numba's own thread pool, not its OpenMP layer: once an OpenMP team of Numba's has run, torch's
# matrix products in the same process ran up to 18x slower here (training, evaluation).
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]
# That pool must not be entered by two threads at once; the serial
# kernel (every small batch, so every request) needs no lock and lets go of the GIL.
_parallel_lock = threading.Lock()
# A small batch's events on several threads (an adaptation's support): its gradient without
# the gate weights (`_loss_and_grad_parallel`: the events shared between Python threads that
# each run the serial kernel, then one sum in the serial order, so the same bits as one thread)
# and its guard's closed loops (Numba's pool). For a lone adaptation's latency; off by default:
# where processes already fill the cores (the evaluation's jobs, several adaptation workers)
# it only adds switching.
SMALL_PARALLEL_MIN = 2  # events
POOL_THREADS: int = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # Numba's pool
_threads = 1


def set_threads(threads: int) -> None:
    """From now on, run a small batch's gradient (without the gate weights) and closed loop
    on this many threads (1: in the calling thread, the default; at most the cores). Numba's
    count is the calling thread's own."""
    global _threads
    if threads < 1:
        raise ValueError("threads must be at least 1")
    if threads > 1 or _threads > 1:  # (setting the count starts Numba's pool)
        numba.set_num_threads(min(threads, POOL_THREADS) if threads > 1 else POOL_THREADS)
    _threads = min(threads, POOL_THREADS)


@contextmanager
def use_threads(threads: int) -> Iterator[None]:
    """`set_threads(threads)` for a block, then one thread again."""
    set_threads(threads)
    try:
        yield
    finally:
        set_threads(1)


def _parallel(batch: int, *, gradient: bool = False) -> bool:
    """Whether a batch of this many events runs on several threads (a gradient, and a small
    batch's closed loop, only after `set_threads`)."""
    if batch >= PARALLEL_MIN_BATCH and not gradient:
        return True
    return batch >= SMALL_PARALLEL_MIN and _threads > 1 and numba.get_num_threads() > 1


# Numba counts the references to each array a function binds (an atomic operation each) and
# prunes the pairs only over short stretches of code without exits, and the loops below bind
# arrays at every step. What keeps that cost low (each choice measured by counting the increfs):
# error_model="numpy", as the zero check of each float division is an exit (every divisor
# here is positive by the head's bounds); step helpers that take arrays and scalars, not the
# `Net`, and create no views; 2^n from a table in the exp; and `_loss_and_grad` making `_step`'s
# calls itself: through `_step`, its rows' references cost ~8 more pairs a step.
_inline = njit(cache=True, fastmath=True, error_model="numpy", inline="always")


class Net(NamedTuple):
    """One weight set and the constants of the network, as Numba reads them."""

    w: np.ndarray  # [3 + H, 4H], gates i, f, o, g
    b: np.ndarray  # [4H]
    wh: np.ndarray  # [H, P]
    bh: np.ndarray  # [P]
    shift: np.ndarray  # [3]: x_norm = x * scale + shift
    scale: np.ndarray  # [3]
    lo: np.ndarray  # [P] head bounds: lo + span * sigmoid(raw)
    span: np.ndarray  # [P]
    kind: int  # KIND_LSTM_IDM or KIND_LSTM
    delta: float  # IDM acceleration exponent
    accel_limit: float  # "lstm" output bound
    relative_gain: bool  # P = 6: IDM + the relative-speed term of parameter 5 (k_dv)
    handover: float  # s: the closed loop's start relaxes from the observed acceleration (0: off)
    lag: float  # s: the applied acceleration follows the law's through a first-order lag (0: off)
    lag_index: int  # the head parameter that is the lag's time constant, per driver (-1: none)


class Limits(NamedTuple):
    dt: float
    a_min: float
    a_max: float


@_inline
def _sigmoid(x):
    return 1.0 / (1.0 + math.exp(-x))


@_inline
def _exp_inplace(x):
    """x <- exp(x) in loops the compiler vectorises (no vector libm reaches Numba here).

    exp(x) = 2^n · e^f with n = round(x log2 e), |f| ≤ ln2 / 2: e^f by its Taylor series to
    degree 6 (relative error < 1e-7, below float32's), 2^n from the table (|n| ≤ 126).
    """
    for j in range(x.shape[0]):
        y = min(max(x[j], -87.0), 87.0) * LOG2E
        n = math.floor(y + 0.5)
        f = (y - n) * LN2
        e_f = 1.0 + f * (1.0 + f * (1 / 2 + f * (1 / 6 + f * (1 / 24 + f * (1 / 120 + f / 720)))))
        x[j] = e_f * _POW2[np.int32(n) + 126]


@_inline
def _activate_gates(z):
    """Pre-activations z [4H] -> sigmoid(i, f, o) and tanh(g) = 2 sigmoid(2g) - 1, in place."""
    n = z.shape[0]
    g = 3 * n // 4
    for j in range(g):
        z[j] = -z[j]
    for j in range(g, n):
        z[j] = -2.0 * z[j]
    _exp_inplace(z)
    for j in range(n):
        z[j] = 1.0 / (1.0 + z[j])
    for j in range(g, n):
        z[j] = 2.0 * z[j] - 1.0


@_inline
def _tanh_inplace(x):
    for j in range(x.shape[0]):
        x[j] = -2.0 * x[j]
    _exp_inplace(x)
    for j in range(x.shape[0]):
        x[j] = 2.0 / (1.0 + x[j]) - 1.0


# The physical steps: each forward (the value, all that serving runs) with its hand-written
# backward beside it (what `_loss_and_grad` runs). A backward takes ∂L/∂(outputs) and gives
# ∂L/∂(inputs), adding into the weights' gradients; it reads what its forward left in the arrays.


@_inline
def _features(scale, shift, s, v, dv, xh):
    """xh[:3] <- the network's input (s, v, dv), normalised: · scale + shift."""
    xh[0] = s * scale[0] + shift[0]
    xh[1] = v * scale[1] + shift[1]
    xh[2] = dv * scale[2] + shift[2]


@_inline
def _features_backward(scale, g0, g1, g2):
    """∂L/∂(s, v, dv) from ∂L/∂xh[:3]."""
    return g0 * scale[0], g1 * scale[1], g2 * scale[2]


@_inline
def _cell(w, b, xh, c_prev, gates, c, tc, h):
    """One LSTM step, as `backend.lstm_cell`: from xh = [x, h_prev] [3 + H] and c_prev [H],
    writes gates [4H] (i, f, o by sigmoid, g by tanh), c [H], tc = tanh(c) [H] and
    h = o tanh(c) [H]. c may be c_prev and h may be xh[3:]: serving updates its state in place."""
    H = c.shape[0]
    for j in range(4 * H):  # gates = xh @ w + b, w [3 + H, 4H]
        gates[j] = b[j]
    for k in range(xh.shape[0]):
        xk = xh[k]
        for j in range(4 * H):
            gates[j] += xk * w[k, j]
    _activate_gates(gates)
    for k in range(H):
        c[k] = gates[H + k] * c_prev[k] + gates[k] * gates[3 * H + k]
        tc[k] = c[k]
    _tanh_inplace(tc)
    for k in range(H):
        h[k] = gates[2 * H + k] * tc[k]


@_inline
def _cell_backward(w, xh, c_prev, gates, tc, gh, gc, dz, gw, gb, weights):
    """`_cell`'s backward: gh, gc = ∂L/∂(h, c) [H] become ∂L/∂(h_prev, c_prev); ∂L/∂b is
    added to gb, and ∂L/∂w to gw if `weights`; returns ∂L/∂x (the three inputs). dz [4H] is
    scratch: ∂L/∂ the gates' pre-activations."""
    H = gh.shape[0]
    for k in range(H):
        i_, f_, o_, g_ = gates[k], gates[H + k], gates[2 * H + k], gates[3 * H + k]
        tck = tc[k]
        gck = gc[k] + gh[k] * o_ * (1.0 - tck * tck)  # c reaches L also through h = o tanh(c)
        dz[k] = gck * g_ * i_ * (1.0 - i_)
        dz[H + k] = gck * c_prev[k] * f_ * (1.0 - f_)
        dz[2 * H + k] = gh[k] * tck * o_ * (1.0 - o_)
        dz[3 * H + k] = gck * i_ * (1.0 - g_ * g_)
        gc[k] = gck * f_
    for j in range(4 * H):
        gb[j] += dz[j]
    gx0 = 0.0
    gx1 = 0.0
    gx2 = 0.0
    if weights:  # a loop of its own: ∂L/∂x's sums below come out the same to the bit either way
        for k in range(xh.shape[0]):
            xk = xh[k]
            for j in range(4 * H):
                gw[k, j] += xk * dz[j]
    for k in range(xh.shape[0]):
        acc = 0.0
        for j in range(4 * H):
            acc += w[k, j] * dz[j]
        if k == 0:
            gx0 = acc
        elif k == 1:
            gx1 = acc
        elif k == 2:
            gx2 = acc
        else:
            gh[k - 3] = acc
    return gx0, gx1, gx2


@_inline
def _head(wh, bh, h, raw):
    """raw [P] <- h @ wh + bh: the head's pre-activations."""
    for j in range(raw.shape[0]):
        raw[j] = bh[j]
    for k in range(h.shape[0]):
        hk = h[k]
        for j in range(raw.shape[0]):
            raw[j] += hk * wh[k, j]


@_inline
def _head_backward(wh, h, graw, gh, gwh, gbh):
    """From ∂L/∂raw = graw [P]: adds ∂L/∂(wh, bh) to gwh, gbh and ∂L/∂h to gh [H]."""
    for k in range(h.shape[0]):
        hk = h[k]
        acc = gh[k]
        for j in range(graw.shape[0]):
            gwh[k, j] += hk * graw[j]
            acc += wh[k, j] * graw[j]
        gh[k] = acc
    for j in range(graw.shape[0]):
        gbh[j] += graw[j]


@_inline
def _bounded(lo, span, act, p):
    """The head's parameters p [P] = lo + span · sigmoid(raw), as `idm.squash`; act [P] holds
    raw and is left holding sigmoid(raw), which the backward reads."""
    for j in range(act.shape[0]):
        act[j] = _sigmoid(act[j])
        p[j] = lo[j] + span[j] * act[j]


@_inline
def _bounded_backward(span, act, g):
    """g [P]: ∂L/∂p in, ∂L/∂raw out (sigmoid' = sigmoid (1 − sigmoid))."""
    for j in range(g.shape[0]):
        g[j] *= span[j] * act[j] * (1.0 - act[j])


@_inline
def _limited(limit, act):
    """The plain LSTM's acceleration limit · tanh(raw); act[0] holds raw and is left holding
    tanh(raw), which the backward reads."""
    act[0] = math.tanh(act[0])
    return limit * act[0]


@_inline
def _limited_backward(limit, act, ga):
    """∂L/∂raw from ∂L/∂a = ga."""
    return ga * limit * (1.0 - act[0] * act[0])


@_inline
def _free_term(v, v0, delta):
    """(v / v0)^δ, by two squarings for the usual δ = 4 (a pow call costs more)."""
    r = v / v0
    return (r * r) * (r * r) if delta == 4.0 else r**delta


@_inline
def _idm_terms(s, v, dv, v0, T, s0, a, b, delta):
    """IDM's pieces, as `idm._idm_formula`: k = 1 / (2 √(ab)), ∂s*/∂v = T + dv k, the unclamped
    desired gap s* = s0 + v (T + dv k), the spacing clamped at MIN_GAP, q = max(s*, 0) / that
    spacing, (v / v0)^δ, and the acceleration's bracket 1 − (v / v0)^δ − q²."""
    k = 1.0 / math.sqrt(4.0 * a * b)
    ds_dv = T + dv * k
    desired = s0 + v * ds_dv
    gap = max(s, MIN_GAP)
    q = max(desired, 0.0) / gap
    free = _free_term(v, v0, delta)
    return k, ds_dv, desired, gap, q, free, 1.0 - free - q * q


@_inline
def _idm(s, v, dv, v0, T, s0, a, b, delta):
    """IDM acceleration a (1 − (v / v0)^δ − (s* / s)²), as `idm.idm_accel`."""
    return a * _idm_terms(s, v, dv, v0, T, s0, a, b, delta)[6]


@_inline
def _idm_backward(g, s, v, dv, v0, T, s0, a, b, delta):
    """`_idm`'s gradient times g: ∂/∂(s, v, dv, v0, T, s0, a, b). The rules of
    `idm._IDMAccel.backward`: a clamped s* or spacing passes no gradient."""
    k, ds_dv, desired, gap, q, free, bracket = _idm_terms(s, v, dv, v0, T, s0, a, b, delta)
    on = 1.0 if desired > 0.0 else 0.0
    g_q = g * (-2.0 * a * q)  # through −a q²
    g_star = g_q * on / gap  # q = s* / gap
    g_k = g_star * v * dv  # s* = s0 + v T + v dv k
    gs = g_q * (-q / gap) if s > MIN_GAP else 0.0
    gv = -g * a * delta * (v / v0) ** (delta - 1.0) / v0 + g_star * ds_dv
    g_v0 = g * a * delta * free / v0
    g_a = g * bracket - 0.5 * g_k * k / a
    return gs, gv, g_star * v * k, g_v0, g_star * v, g_star, g_a, -0.5 * g_k * k / b


@_inline
def _gain_weight(s, v, T, s0):
    """The relative-speed term's w = (s0 + v T) / spacing before its clamp at 1, and that
    spacing (clamped at MIN_GAP)."""
    gap = max(s, MIN_GAP)
    return (s0 + v * T) / gap, gap


@_inline
def _relative(s, v, dv, T, s0, k_dv):
    """−k_dv dv min(w, 1), as `idm.relative_speed_term`."""
    return -k_dv * dv * min(_gain_weight(s, v, T, s0)[0], 1.0)


@_inline
def _relative_backward(g, s, v, dv, T, s0, k_dv):
    """`_relative`'s gradient times g: ∂/∂(s, v, dv, T, s0, k_dv). A clamped w or spacing
    passes no gradient."""
    w, gap = _gain_weight(s, v, T, s0)
    gs = 0.0
    gv = 0.0
    g_T = 0.0
    g_s0 = 0.0
    if w < 1.0:
        g_w = -k_dv * dv * g
        g_s0 = g_w / gap  # w = (s0 + v T) / gap
        g_T = g_s0 * v
        gv = g_s0 * T
        if s > MIN_GAP:
            gs = g_w * (-w / gap)
    else:
        w = 1.0
    return gs, gv, -k_dv * w * g, g_T, g_s0, -dv * w * g


@_inline
def _accel(s, v, dv, p, delta, relative_gain):
    """The head's acceleration from its parameters p [P]: IDM, plus the relative-speed term
    when P = 6."""
    k_dv = p[5] if relative_gain else 0.0  # P = 5 has no k_dv
    v0, T, s0, a, b = p[0], p[1], p[2], p[3], p[4]
    acc = _idm(s, v, dv, v0, T, s0, a, b, delta)
    if relative_gain:
        acc += _relative(s, v, dv, T, s0, k_dv)
    return acc


@_inline
def _accel_backward(g, s, v, dv, p, delta, relative_gain, gp):
    """`_accel`'s gradient times g: returns ∂/∂(s, v, dv), writes ∂/∂p into gp [P]."""
    k_dv = p[5] if relative_gain else 0.0
    v0, T, s0, a, b = p[0], p[1], p[2], p[3], p[4]
    gs, gv, gdv, g_v0, g_T, g_s0, g_a, g_b = _idm_backward(g, s, v, dv, v0, T, s0, a, b, delta)
    if relative_gain:
        gs_r, gv_r, gdv_r, g_T_r, g_s0_r, gp[5] = _relative_backward(g, s, v, dv, T, s0, k_dv)
        gs += gs_r
        gv += gv_r
        gdv += gdv_r
        g_T += g_T_r
        g_s0 += g_s0_r
    gp[0] = g_v0
    gp[1] = g_T
    gp[2] = g_s0
    gp[3] = g_a
    gp[4] = g_b
    return gs, gv, gdv


@_inline
def _handover(v_before, v_last, dt, tau, a_first):
    """(residual, per-step decay) of the handover: the observed acceleration at the warm-up's
    end (its last speed change) minus the law's first one, fading by exp(−dt/τ) a step (as
    `simulate.rollout`); (0, 0) when off."""
    if tau <= 0.0:
        return 0.0, 0.0
    return (v_last - v_before) / dt - a_first, math.exp(-dt / tau)


@_inline
def _lag_gain(dt, lag):
    """The share of the gap between the commanded and the applied acceleration that one step
    closes (exact for a first-order lag); 1 when off."""
    return 1.0 - math.exp(-dt / lag) if lag > 0.0 else 1.0


@_inline
def _step_lag_gain(dt, fixed_gain, lag_index, p):
    """`_lag_gain` of this step: from the head's own lag (parameter `lag_index` of p) when it
    has one, else the fixed lag's gain (computed once per event)."""
    return _lag_gain(dt, p[lag_index]) if lag_index >= 0 else fixed_gain


@_inline
def _lag_start(speeds, warmup, dt):
    """(state, set) of the lag at the closed loop's start: the warm-up's last speed change;
    unset after a one-sample warm-up (the first step then applies the law's acceleration)."""
    if warmup < 2:
        return 0.0, False
    return (speeds[warmup - 1] - speeds[warmup - 2]) / dt, True


@_inline
def _ballistic(s, v, a, leader_now, leader_next, lim):
    """The next (spacing, speed): limits on a, and a follower braking to standstill stops
    within the step (as `backend.ballistic_step`)."""
    a = min(max(a, lim.a_min), lim.a_max)
    tau = min(v / max(-a, 1e-6), lim.dt) if a < 0.0 else lim.dt  # a stopped car may move off
    a_tau = a * tau
    dx = tau * (v + 0.5 * a_tau)
    return s + 0.5 * lim.dt * (leader_next + leader_now) - dx, max(v + a_tau, 0.0)


@_inline
def _ballistic_backward(gs_next, gv_next, dt):
    """∂L/∂(s, v, a) of `_ballistic` from ∂L/∂(s', v'), straight through the limits and the
    stop (as `backend._Ballistic`): the gradient of s' = s + leader − v dt − ½ a dt²,
    v' = v + a dt."""
    gdx = -gs_next
    return gs_next, gv_next + gdx * dt, gv_next * dt + gdx * 0.5 * dt * dt


# Serving: `_event` and `_observed_event`, one network step at a time through `_step`.


@_inline
def _step(arrays, scalars, s, v, vl, xh, c_prev, gates, c, tc, h, act, p):
    """One network step at the state (s, v) behind a leader at speed vl: the arrays of `_cell`,
    act [P] the head's activations, p [P] its parameters (lstm_idm). arrays = (w, b, wh, bh,
    scale, shift, lo, span) and scalars = (kind, delta, accel_limit, relative_gain) of the
    `Net`. Returns the commanded acceleration (`_ballistic` applies the limits)."""
    w, b, wh, bh, scale, shift, lo, span = arrays
    kind, delta, limit, gain = scalars
    dv = v - vl
    _features(scale, shift, s, v, dv, xh)
    _cell(w, b, xh, c_prev, gates, c, tc, h)
    _head(wh, bh, h, act)
    if kind == KIND_LSTM:
        a = _limited(limit, act)
    else:
        _bounded(lo, span, act, p)
        a = _accel(s, v, dv, p, delta, gain)
    return a


@_inline
def _scratch(net):
    """A serving event's state and working arrays for `_net_step`: xh = [x, h] [3 + H]
    (h = xh[3:], from 0), c [H] (from 0), gates [4H], tanh(c) [H], h, head activations [P]."""
    H = net.b.shape[0] // 4
    xh = np.zeros(3 + H, np.float32)
    return (
        xh,
        np.zeros(H, np.float32),
        np.empty(4 * H, np.float32),
        np.empty(H, np.float32),
        xh[3:],
        np.empty(net.bh.shape[0], np.float32),
    )


@_inline
def _net_step(net, s, v, vl, state, p_out):
    """`_step` on a serving event's `state`, updated in place; p_out [P] gets the parameters."""
    xh, c, gates, tc, h, act = state
    arrays = (net.w, net.b, net.wh, net.bh, net.scale, net.shift, net.lo, net.span)
    scalars = (net.kind, net.delta, net.accel_limit, net.relative_gain)
    return _step(arrays, scalars, s, v, vl, xh, c, gates, c, tc, h, act, p_out)


@_inline
def _event(i, net, lim, obs_s, obs_v, obs_vl, mask, warmup, out_s, out_v, out_a, out_p, hit):
    """Event i: the observed warm-up, then the closed loop; a collision freezes the event."""
    T = obs_s.shape[1]
    state = _scratch(net)
    for t in range(warmup - 1):  # memory from the observed states
        out_a[i, t] = _net_step(net, obs_s[i, t], obs_v[i, t], obs_vl[i, t], state, out_p[i, t])
        out_s[i, t] = obs_s[i, t]
        out_v[i, t] = obs_v[i, t]
    s = obs_s[i, warmup - 1]
    v = obs_v[i, warmup - 1]
    hit[i] = -1
    residual, fade = 0.0, 0.0
    lagged = net.lag > 0.0 or net.lag_index >= 0
    fixed_gain = _lag_gain(lim.dt, net.lag)
    applied, lagging = _lag_start(obs_v[i], warmup, lim.dt)
    for t in range(warmup - 1, T):
        a = _net_step(net, s, v, obs_vl[i, t], state, out_p[i, t])
        if t == warmup - 1 and warmup >= 2:
            v_before, v_last = obs_v[i, warmup - 2], obs_v[i, warmup - 1]
            residual, fade = _handover(v_before, v_last, lim.dt, net.handover, a)
        a += residual
        residual *= fade
        if lagged:
            lag_gain = _step_lag_gain(lim.dt, fixed_gain, net.lag_index, out_p[i, t])
            a = applied + lag_gain * (a - applied) if lagging else a
            applied, lagging = a, True
        a = min(max(a, lim.a_min), lim.a_max)
        out_a[i, t] = a
        if hit[i] < 0 and s < 0.0 and mask[i, t]:
            hit[i] = t
        if hit[i] >= 0:  # collided: spacing 0, speed frozen at its value then
            out_s[i, t] = 0.0
            out_v[i, t] = out_v[i, hit[i]] if t > hit[i] else v
        else:
            out_s[i, t] = s
            out_v[i, t] = v
        if t < T - 1:
            s, v = _ballistic(s, v, a, obs_vl[i, t], obs_vl[i, t + 1], lim)


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _rollout_serial(net, lim, obs_s, obs_v, obs_vl, mask, warmup, out_s, out_v, out_a, out_p, hit):
    for i in range(obs_s.shape[0]):
        _event(i, net, lim, obs_s, obs_v, obs_vl, mask, warmup, out_s, out_v, out_a, out_p, hit)


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def _rollout_parallel(
    net, lim, obs_s, obs_v, obs_vl, mask, warmup, out_s, out_v, out_a, out_p, hit
):
    for i in prange(obs_s.shape[0]):
        _event(i, net, lim, obs_s, obs_v, obs_vl, mask, warmup, out_s, out_v, out_a, out_p, hit)


@_inline
def _observed_event(i, net, obs_s, obs_v, obs_vl, out_a, out_p):
    state = _scratch(net)
    for t in range(obs_s.shape[1]):
        out_a[i, t] = _net_step(net, obs_s[i, t], obs_v[i, t], obs_vl[i, t], state, out_p[i, t])


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _observed_serial(net, obs_s, obs_v, obs_vl, out_a, out_p):
    for i in range(obs_s.shape[0]):
        _observed_event(i, net, obs_s, obs_v, obs_vl, out_a, out_p)


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def _observed_parallel(net, obs_s, obs_v, obs_vl, out_a, out_p):
    for i in prange(obs_s.shape[0]):
        _observed_event(i, net, obs_s, obs_v, obs_vl, out_a, out_p)


@_inline
def _grad_scratch(T, H, P):
    """One event's records for `_event_loss_and_grad`: XH's first row and C's stay 0 (h_0,
    c_0), and an event writes every other record before it reads it, so one set serves one
    event after another."""
    return (
        np.zeros((T + 1, 3 + H), np.float32),  # XH: the input [x, h_prev]; h_t = XH[t + 1, 3:]
        np.zeros((T + 1, H), np.float32),  # C[t] = c before step t
        np.empty((T, 4 * H), np.float32),  # G: gate activations i, f, o, g
        np.empty((T, H), np.float32),  # TC: tanh(c) after step t
        np.empty((T, P), np.float32),  # ACT: head activations, sigmoid(raw) or tanh(raw)
        np.zeros((T, P), np.float32),  # PP: head parameters (lstm_idm)
        np.empty(T, np.float32),  # S: the state each step reads
        np.empty(T, np.float32),  # V
        np.empty(4 * H, np.float32),  # dz
        np.empty(H, np.float32),  # gh
        np.empty(H, np.float32),  # gc
        np.empty(P, np.float32),  # graw
        # the lag's records: each step's gain (not `gain`: that name holds the relative-speed
        # flag), the law's acceleration and the applied one it moved from
        np.ones(T, np.float32),  # LG
        np.zeros(T, np.float32),  # LAW
        np.zeros(T, np.float32),  # PREV
    )


@_inline
def _event_loss_and_grad(
    e, net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, speed_weight, weights, gw,
    gb, gwh, gbh, record, rec_dz, rec_h, rec_g, scratch,
):  # fmt: skip
    """Event e's loss, as (spacing term, speed term), and its gradient added to gb, gwh, gbh
    and, if `weights`, to gw. With `record`, also each step t's own terms of the bias and
    head sums: the gates' ∂L/∂z to rec_dz[t] [4H], h_t to rec_h[t] [H], the head's ∂L/∂raw
    to rec_g[t] [P], for a later sum (`_add_records`)."""
    T = obs_s.shape[1]
    w, b, wh, bh, lo, span = net.w, net.b, net.wh, net.bh, net.lo, net.span
    scale, shift = net.scale, net.shift
    kind, delta, limit, gain = net.kind, net.delta, net.accel_limit, net.relative_gain
    tau = net.handover
    lag, lag_index = net.lag, net.lag_index
    lagged = lag > 0.0 or lag_index >= 0
    fixed_gain = _lag_gain(lim.dt, lag)
    XH, C, G, TC, ACT, PP, S, V, dz, gh, gc, graw, LG, LAW, PREV = scratch
    s = obs_s[e, 0]
    v = obs_v[e, 0]
    residual, fade = 0.0, 0.0  # the handover's: a constant offset, no gradient
    applied, lagging = _lag_start(obs_v[e], warmup, lim.dt)
    for t in range(T):  # forward, as `_event`
        if t < warmup:
            s = obs_s[e, t]
            v = obs_v[e, t]
        S[t] = s
        V[t] = v
        dv = v - obs_vl[e, t]
        _features(scale, shift, s, v, dv, XH[t])
        _cell(w, b, XH[t], C[t], G[t], C[t + 1], TC[t], XH[t + 1, 3:])
        _head(wh, bh, XH[t + 1, 3:], ACT[t])
        if kind == KIND_LSTM:
            a = _limited(limit, ACT[t])
        else:
            _bounded(lo, span, ACT[t], PP[t])
            a = _accel(s, v, dv, PP[t], delta, gain)
        if t == warmup - 1 and warmup >= 2:
            v_before, v_last = obs_v[e, warmup - 2], obs_v[e, warmup - 1]
            residual, fade = _handover(v_before, v_last, lim.dt, tau, a)
        if t >= warmup - 1:
            a += residual
            residual *= fade
            if lagged:
                LG[t] = _step_lag_gain(lim.dt, fixed_gain, lag_index, PP[t])
                LAW[t] = a
                PREV[t] = applied
                a = applied + LG[t] * (a - applied) if lagging else a
                applied, lagging = a, True
        if warmup - 1 <= t < T - 1:
            s, v = _ballistic(s, v, a, obs_vl[e, t], obs_vl[e, t + 1], lim)
    hit = T
    for t in range(warmup - 1, T):
        if S[t] < 0.0 and mask[e, t]:
            hit = t
            break
    n = 0.0
    mse = 0.0
    for t in range(warmup, T):
        if mask[e, t]:
            n += 1.0
            err = (S[t] if t < hit else 0.0) - obs_s[e, t]
            mse += err * err
    n = max(n, 1.0)
    mse /= n
    if rmse:
        first = math.sqrt(mse + 1e-6)
        d_mse = 0.5 / math.sqrt(mse + 1e-6)
    else:
        first = mse
        d_mse = 1.0
    # the speed term: after the hit the frozen speed V[hit] is what each step's error reads
    second = 0.0
    g_frozen = 0.0  # ∂(speed term)/∂V[hit], summed over the frozen steps
    if speed_weight > 0.0:
        speed_sq = 0.0
        for t in range(warmup, T):
            if mask[e, t]:
                err = (V[t] if t < hit else V[hit]) - obs_v[e, t]
                speed_sq += err * err
                if t >= hit:
                    g_frozen += 2.0 * speed_weight * err / n
        second = speed_weight * speed_sq / n
    gh[:] = 0.0
    gc[:] = 0.0
    gs_next = 0.0
    gv_next = 0.0
    g_later = 0.0  # the lag: ∂L/∂(applied acceleration) through the steps after t
    for t in range(T - 1, -1, -1):  # backward: the forward's calls in reverse
        ga = 0.0
        gs = 0.0
        gv = 0.0
        g_lag = 0.0  # ∂L/∂(the head's lag time constant) at step t
        if warmup - 1 <= t < T - 1:  # step t moved the state to t + 1
            gs, gv, ga = _ballistic_backward(gs_next, gv_next, lim.dt)
        if lagged and t >= warmup - 1:
            g_applied = ga + g_later
            if t > warmup - 1 or warmup >= 2:  # step t followed through the lag
                ga = LG[t] * g_applied
                g_later = (1.0 - LG[t]) * g_applied
                if lag_index >= 0:  # gain 1 − exp(−dt/τ): ∂gain/∂τ = −(1 − gain) dt/τ²
                    tau_t = PP[t, lag_index]
                    g_gain = g_applied * (LAW[t] - PREV[t])
                    g_lag = -g_gain * (1.0 - LG[t]) * lim.dt / (tau_t * tau_t)
            else:
                ga = g_applied
                g_later = 0.0
        if t >= warmup and t < hit and mask[e, t]:
            gs += d_mse * 2.0 * (S[t] - obs_s[e, t]) / n
            gv += 2.0 * speed_weight * (V[t] - obs_v[e, t]) / n
        if t == hit and t >= warmup:
            gv += g_frozen
        if kind == KIND_LSTM:
            gs_a, gv_a, gdv_a = 0.0, 0.0, 0.0
            graw[0] = _limited_backward(limit, ACT[t], ga)
        else:
            dv = V[t] - obs_vl[e, t]
            gs_a, gv_a, gdv_a = _accel_backward(ga, S[t], V[t], dv, PP[t], delta, gain, graw)
            if lag_index >= 0:
                graw[lag_index] = g_lag
            _bounded_backward(span, ACT[t], graw)
        if record:  # h_t and ∂L/∂raw, before the backward below moves on from them
            rec_h[t, :] = XH[t + 1, 3:]
            rec_g[t, :] = graw
        _head_backward(wh, XH[t + 1, 3:], graw, gh, gwh, gbh)
        gx0, gx1, gx2 = _cell_backward(w, XH[t], C[t], G[t], TC[t], gh, gc, dz, gw, gb, weights)
        if record:
            rec_dz[t, :] = dz
        gs_x, gv_x, gdv_x = _features_backward(scale, gx0, gx1, gx2)
        gs += gs_a + gs_x
        gv += gv_a + gv_x + gdv_a + gdv_x  # dv = v − leader
        if t >= warmup:  # s_t, v_t were simulated by step t - 1
            gs_next = gs
            gv_next = gv
        else:
            gs_next = 0.0
            gv_next = 0.0
    return first, second


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _loss_and_grad(
    net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, speed_weight, weights, gw, gb, gwh, gbh
):
    """Summed per-event support loss; its gradient is added to gb, gwh, gbh and, if
    `weights`, to gw (float64).

    An event's loss is its spacing MSE (its RMSE with `rmse`) plus speed_weight × its speed
    MSE; after a collision the speed is frozen at its value then, as the spacing is at 0.

    The backward of the closed loop by hand (backpropagation through time): what torch's
    autograd computes for `adapt.support_loss`, including its rules: the ballistic step
    passes gradients straight through (as `backend._Ballistic`), a clamped desired gap or
    spacing passes none (as `idm._IDMAccel`), and the steps from a collision on are
    constants. The forward is `_step`'s sequence on rows of the records the backward reads.
    """
    B, T = obs_s.shape
    H, P = net.b.shape[0] // 4, net.bh.shape[0]
    scratch = _grad_scratch(T, H, P)
    unused = np.empty((1, 1), np.float32)  # no records
    total = 0.0
    for e in range(B):
        first, second = _event_loss_and_grad(
            e, net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, speed_weight, weights, gw,
            gb, gwh, gbh, False, unused, unused, unused, scratch,
        )  # fmt: skip
        total += first
        if speed_weight > 0.0:
            total += second
    return total


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _event_records(net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, speed_weight, rec_dz,
                   rec_h, rec_g, firsts, seconds):  # fmt: skip
    """`_event_loss_and_grad` without the gates' weight gradient on each event [B, T]: each
    step's terms to rec_dz, rec_h, rec_g [B, T, …], each event's loss terms to firsts,
    seconds [B]; the sums go to throw-away arrays. One thread's share of the events."""
    B, T = obs_s.shape
    H, P = net.b.shape[0] // 4, net.bh.shape[0]
    scratch = _grad_scratch(T, H, P)
    sink_b, sink_wh, sink_bh = np.zeros(4 * H), np.zeros((H, P)), np.zeros(P)
    unused = np.empty((1, 1))
    for e in range(B):
        firsts[e], seconds[e] = _event_loss_and_grad(
            e, net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, speed_weight, False, unused,
            sink_b, sink_wh, sink_bh, True, rec_dz[e], rec_h[e], rec_g[e], scratch,
        )  # fmt: skip


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _add_records(rec_dz, rec_h, rec_g, firsts, seconds, speed_weight, gb, gwh, gbh, total):
    """The records' sums in the serial kernel's order (event by event, step T - 1 down to 0)
    and with its expressions (`_cell_backward`'s and `_head_backward`'s), so they come out
    as its bits; returns `total` plus the events' losses, added in the same order."""
    B, T = firsts.shape[0], rec_dz.shape[1]
    for e in range(B):
        total += firsts[e]
        if speed_weight > 0.0:
            total += seconds[e]
        for t in range(T - 1, -1, -1):
            dz, h, graw = rec_dz[e, t], rec_h[e, t], rec_g[e, t]
            for k in range(h.shape[0]):
                hk = h[k]
                for j in range(graw.shape[0]):
                    gwh[k, j] += hk * graw[j]
            for j in range(graw.shape[0]):
                gbh[j] += graw[j]
            for j in range(dz.shape[0]):
                gb[j] += dz[j]
    return total


_NET_ARRAYS = ("w", "b", "wh", "bh", "shift", "scale", "lo", "span")
_helpers: dict[int, ThreadPoolExecutor] = {}  # by count: the threads besides the caller's


def _share(net: Net, lim: Limits, arrays: tuple[np.ndarray, ...], warmup: int, rmse: bool,
           speed_weight: float) -> tuple[np.ndarray, ...]:  # fmt: skip
    """`_event_records` on one share of the events, with arrays of its own: Numba counts the
    references to every array the event loop binds, at every step, and two threads counting
    on the same arrays slowed each other down more than their split sped them up (ablation
    round 22, where Numba's `prange` did that); returns the records and the loss terms."""
    own = net._replace(**{name: getattr(net, name).copy() for name in _NET_ARRAYS})
    s, v, vl, m = (a.copy() for a in arrays)
    (B, T), H, P = s.shape, net.b.shape[0] // 4, net.bh.shape[0]
    records = tuple(np.empty(shape, np.float32) for shape in ((B, T, 4 * H), (B, T, H), (B, T, P)))
    terms = (np.empty(B), np.empty(B))
    _event_records(*(own, lim, s, v, vl, m, warmup, rmse, speed_weight, *records, *terms))
    return (*records, *terms)


def _loss_and_grad_parallel(net, lim, s, v, vl, m, warmup, rmse, speed_weight, gb, gwh, gbh):
    """`_loss_and_grad` without the gates' weight gradient, its events shared between the
    calling thread and `_threads - 1` others (each running the serial kernel, which lets go
    of the GIL); one thread then adds up every share's records, in the events' order."""
    parts = np.array_split(np.arange(s.shape[0]), min(_threads, s.shape[0]))
    helpers = _helpers.get(len(parts) - 1)
    if helpers is None:
        helpers = _helpers[len(parts) - 1] = ThreadPoolExecutor(len(parts) - 1, "mf-kernel")

    def share(part: np.ndarray) -> tuple[np.ndarray, ...]:
        sl = slice(part[0], part[-1] + 1)
        return _share(net, lim, (s[sl], v[sl], vl[sl], m[sl]), warmup, rmse, speed_weight)

    others = [helpers.submit(share, part) for part in parts[1:]]
    shares = [share(parts[0]), *(f.result() for f in others)]
    total = 0.0
    for records in shares:  # in the events' order
        total = _add_records(*(*records, speed_weight, gb, gwh, gbh, total))
    return total


def _f32(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32)


def _outputs(net: Net, B: int, T: int) -> tuple[np.ndarray, np.ndarray]:
    P = net.bh.shape[0]
    return np.empty((B, T), np.float32), np.zeros((B, T, P), np.float32)


def rollout(
    net: Net, lim: Limits, spacing, speed, leader_speed, mask, *, warmup: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Closed loop over [B, T]: spacing, speed, acceleration, parameters [B, T, P] or None
    (the plain LSTM), and each event's collision step (-1 when none)."""
    s, v, vl = _f32(spacing), _f32(speed), _f32(leader_speed)
    B, T = s.shape
    out_s, out_v = np.empty((B, T), np.float32), np.empty((B, T), np.float32)
    out_a, out_p = _outputs(net, B, T)
    hit = np.empty(B, np.int64)
    args = (net, lim, s, v, vl, np.ascontiguousarray(mask, dtype=np.bool_), warmup)
    if _parallel(B):
        with _parallel_lock:
            _rollout_parallel(*args, out_s, out_v, out_a, out_p, hit)
    else:
        _rollout_serial(*args, out_s, out_v, out_a, out_p, hit)
    return out_s, out_v, out_a, (out_p if net.kind == KIND_LSTM_IDM else None), hit


def observed(net: Net, spacing, speed, leader_speed) -> tuple[np.ndarray, np.ndarray | None]:
    """The network read along observed states [B, T]: accelerations and parameters."""
    s, v, vl = _f32(spacing), _f32(speed), _f32(leader_speed)
    out_a, out_p = _outputs(net, *s.shape)
    if s.shape[0] >= PARALLEL_MIN_BATCH:
        with _parallel_lock:
            _observed_parallel(net, s, v, vl, out_a, out_p)
    else:
        _observed_serial(net, s, v, vl, out_a, out_p)
    return out_a, (out_p if net.kind == KIND_LSTM_IDM else None)


def loss_and_grad(
    net: Net,
    lim: Limits,
    spacing,
    speed,
    leader_speed,
    mask,
    *,
    warmup: int,
    rmse: bool,
    speed_weight: float = 0.0,
    gate_weights: bool = True,
) -> tuple[float, dict[str, np.ndarray]]:
    """Mean support loss over the events [B, T] and its gradient, by weight name: the spacing
    loss plus speed_weight × the speed MSE (m²/s²). gate_weights=False leaves out "w_gates",
    the costliest part of the backward (the other gradients are the same to the bit)."""
    s, v, vl = _f32(spacing), _f32(speed), _f32(leader_speed)
    grads = {
        "w_gates": np.zeros(net.w.shape),
        "b_gates": np.zeros(net.b.shape),
        "w_head": np.zeros(net.wh.shape),
        "b_head": np.zeros(net.bh.shape),
    }
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    args = (net, lim, s, v, vl, m, warmup, rmse, float(speed_weight))
    if not gate_weights and _parallel(s.shape[0], gradient=True):
        total = _loss_and_grad_parallel(*args, *list(grads.values())[1:])
    else:
        total = _loss_and_grad(*args, gate_weights, *grads.values())
    if not gate_weights:
        del grads["w_gates"]
    B = s.shape[0]
    return total / B, {n: g / B for n, g in grads.items()}


def warm_up() -> None:
    """Compile (or load from Numba's on-disk cache) every variant, so no request waits for it."""
    H = 4
    net = Net(
        np.zeros((3 + H, 4 * H), np.float32),
        np.zeros(4 * H, np.float32),
        np.zeros((H, 6), np.float32),
        np.zeros(6, np.float32),
        *(np.ones(3, np.float32), np.ones(3, np.float32)),
        *(np.ones(6, np.float32), np.ones(6, np.float32)),
        KIND_LSTM_IDM,
        4.0,
        5.0,
        True,
        1.0,
        1.0,
        -1,
    )
    for batch in (1, PARALLEL_MIN_BATCH):
        x = np.full((batch, 4), 10.0, np.float32)
        rollout(net, Limits(0.1, -9.0, 5.0), x, x, x, np.ones(x.shape, bool), warmup=2)
        observed(net, x, x, x)
    loss_and_grad(
        net, Limits(0.1, -9.0, 5.0), x, x, x, np.ones(x.shape, bool), warmup=2, rmse=False
    )
