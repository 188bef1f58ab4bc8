"""The network's closed loop compiled with Numba: the serving path (no gradients).

The same computation as `TorchNet` + `simulate.rollout` (tests hold the two to a named
tolerance), written as one loop per event: a step costs well under a microsecond instead of the few
dozen array operations (each a few µs of dispatch) of the generic code; the gates' exp runs
in vectorised loops. Training and adaptation stay on torch, which has the gradients.

Arrays are float32 (masks bool); one weight set serves the whole batch [B, T].
"""

from __future__ import annotations

import math
import os
import threading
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

# Numba counts the references to each array a function binds (an atomic operation per binding)
# and removes the pairs only over short, exit-free stretches of code, and these loops bind
# arrays at every step. So error_model="numpy": a zero check on each float division would be
# an exit (every divisor here is positive by the head's bounds).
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
    """∂/∂(s, v, a) of `_ballistic` for ∂L/∂(s', v'), straight through the limits and the stop
    (as `backend._Ballistic`): the gradient of s' = s + leader − v dt − ½ a dt², v' = v + a dt."""
    gdx = -gs_next
    return gs_next, gv_next + gdx * dt, gv_next * dt + gdx * 0.5 * dt * dt


@_inline
def _net_step(net, s, v, vl, state, p_out):
    """One network step of one event: `state` (h, c and scratch) updated in place; p_out [P]
    gets the IDM parameters."""
    h, c, z, raw, tc = state
    H = h.shape[0]
    w = net.w
    dv = v - vl
    x0 = s * net.scale[0] + net.shift[0]
    x1 = v * net.scale[1] + net.shift[1]
    x2 = dv * net.scale[2] + net.shift[2]
    for j in range(4 * H):  # z = [x, h] @ w + b
        z[j] = net.b[j] + x0 * w[0, j] + x1 * w[1, j] + x2 * w[2, j]
    for k in range(H):
        hk = h[k]
        for j in range(4 * H):
            z[j] += hk * w[3 + k, j]
    _activate_gates(z)
    for k in range(H):
        c[k] = z[H + k] * c[k] + z[k] * z[3 * H + k]
        tc[k] = c[k]
    _tanh_inplace(tc)
    for k in range(H):
        h[k] = z[2 * H + k] * tc[k]
    raw[:] = net.bh
    for k in range(H):
        hk = h[k]
        for j in range(raw.shape[0]):
            raw[j] += hk * net.wh[k, j]
    if net.kind == KIND_LSTM:
        return net.accel_limit * math.tanh(raw[0])
    for j in range(raw.shape[0]):
        p_out[j] = net.lo[j] + net.span[j] * _sigmoid(raw[j])
    return _accel(s, v, dv, p_out, net.delta, net.relative_gain)


@_inline
def _idm_terms(s, v, dv, T, s0, a, b):
    """IDM's shared pieces, as `idm._idm_formula`: k = 1 / (2 √(ab)), ∂s*/∂v = T + dv k, the
    unclamped desired gap s* = s0 + v (T + dv k), the spacing clamped at MIN_GAP and
    q = max(s*, 0) / that spacing."""
    k = 1.0 / math.sqrt(4.0 * a * b)
    ds_dv = T + dv * k
    desired = s0 + v * ds_dv
    gap = max(s, MIN_GAP)
    return k, ds_dv, desired, gap, max(desired, 0.0) / gap


@_inline
def _free_term(v, v0, delta):
    """(v / v0)^δ, by two squarings for the usual δ = 4 (a pow call costs more)."""
    r = v / v0
    return (r * r) * (r * r) if delta == 4.0 else r**delta


@_inline
def _idm(s, v, dv, v0, T, s0, a, b, delta):
    """IDM acceleration a (1 − (v / v0)^δ − (s* / s)²), as `idm.idm_accel`."""
    q = _idm_terms(s, v, dv, T, s0, a, b)[4]
    return a * (1.0 - _free_term(v, v0, delta) - q * q)


@_inline
def _idm_backward(g, s, v, dv, v0, T, s0, a, b, delta):
    """`_idm`'s gradient times g: ∂/∂(s, v, dv, v0, T, s0, a, b). The rules of
    `idm._IDMAccel.backward`: a clamped s* or spacing passes no gradient."""
    k, ds_dv, desired, gap, q = _idm_terms(s, v, dv, T, s0, a, b)
    on = 1.0 if desired > 0.0 else 0.0
    free = _free_term(v, v0, delta)
    g_q = g * (-2.0 * a * q)  # through −a q²
    g_star = g_q * on / gap  # q = s* / gap
    g_k = g_star * v * dv  # s* = s0 + v T + v dv k
    gs = g_q * (-q / gap) if s > MIN_GAP else 0.0
    gv = -g * a * delta * (v / v0) ** (delta - 1.0) / v0 + g_star * ds_dv
    g_v0 = g * a * delta * free / v0
    g_a = g * (1.0 - free - q * q) - 0.5 * g_k * k / a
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
def _scratch(net):
    """h, c (zero) and the step's working arrays: z [4H], raw [P], tanh(c) [H]."""
    H = net.b.shape[0] // 4
    h = np.zeros(H, np.float32)
    c = np.zeros(H, np.float32)
    z = np.empty(4 * H, np.float32)
    return (
        h,
        c,
        z,
        np.empty(net.bh.shape[0], np.float32),
        np.empty(H, np.float32),
    )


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
    for t in range(warmup - 1, T):
        a = _net_step(net, s, v, obs_vl[i, t], state, out_p[i, t])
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


@njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def _loss_and_grad(net, lim, obs_s, obs_v, obs_vl, mask, warmup, rmse, gw, gb, gwh, gbh):
    """Summed per-event support loss; its gradient is added to gw, gb, gwh, gbh (float64).

    The backward of the closed loop by hand (backpropagation through time): what torch's
    autograd computes for `adapt.support_loss`, including its rules: the ballistic step
    passes gradients straight through (as `backend._Ballistic`), a clamped desired gap or
    spacing passes none (as `idm._IDMAccel`), and the steps from a collision on are
    constants. The weights' own forward is `_net_step` inlined with its intermediates kept.
    """
    B, T = obs_s.shape
    H = net.b.shape[0] // 4
    P = net.bh.shape[0]
    w, wh = net.w, net.wh
    XH = np.empty((T, 3 + H), np.float32)  # the cell's input [x, h_prev] at each step
    C = np.zeros((T + 1, H), np.float32)  # C[t] = c before step t
    G = np.empty((T, 4 * H), np.float32)  # gate activations i, f, o, g
    TC = np.empty((T, H), np.float32)  # tanh(c) after step t
    ACT = np.empty((T, P), np.float32)  # head activations: sigmoid(raw) or tanh(raw)
    PP = np.empty((T, P), np.float32)  # head parameters
    S = np.empty(T, np.float32)  # the state each step reads
    V = np.empty(T, np.float32)
    z = np.empty(4 * H, np.float32)
    tc = np.empty(H, np.float32)
    h = np.empty(H, np.float32)
    dz = np.empty(4 * H, np.float32)
    gh = np.empty(H, np.float32)
    gc = np.empty(H, np.float32)
    graw = np.empty(P, np.float32)
    total = 0.0
    for e in range(B):
        h[:] = 0.0
        s = obs_s[e, 0]
        v = obs_v[e, 0]
        for t in range(T):  # forward, as `_event`
            if t < warmup:
                s = obs_s[e, t]
                v = obs_v[e, t]
            S[t] = s
            V[t] = v
            dv = v - obs_vl[e, t]
            XH[t, 0] = s * net.scale[0] + net.shift[0]
            XH[t, 1] = v * net.scale[1] + net.shift[1]
            XH[t, 2] = dv * net.scale[2] + net.shift[2]
            XH[t, 3:] = h
            for j in range(4 * H):
                z[j] = net.b[j]
            for k in range(3 + H):
                xk = XH[t, k]
                for j in range(4 * H):
                    z[j] += xk * w[k, j]
            _activate_gates(z)
            G[t] = z
            for k in range(H):
                C[t + 1, k] = z[H + k] * C[t, k] + z[k] * z[3 * H + k]
                tc[k] = C[t + 1, k]
            _tanh_inplace(tc)
            for k in range(H):
                TC[t, k] = tc[k]
                h[k] = z[2 * H + k] * tc[k]
            for j in range(P):
                graw[j] = net.bh[j]
            for k in range(H):
                for j in range(P):
                    graw[j] += h[k] * wh[k, j]
            if net.kind == KIND_LSTM:
                ACT[t, 0] = math.tanh(graw[0])
                a = net.accel_limit * ACT[t, 0]
            else:
                for j in range(P):
                    ACT[t, j] = _sigmoid(graw[j])
                    PP[t, j] = net.lo[j] + net.span[j] * ACT[t, j]
                a = _accel(s, v, dv, PP[t], net.delta, net.relative_gain)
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
            total += math.sqrt(mse + 1e-6)
            d_mse = 0.5 / math.sqrt(mse + 1e-6)
        else:
            total += mse
            d_mse = 1.0
        gh[:] = 0.0
        gc[:] = 0.0
        gs_next = 0.0
        gv_next = 0.0
        for t in range(T - 1, -1, -1):  # backward
            ga = 0.0
            gs = 0.0
            gv = 0.0
            if warmup - 1 <= t < T - 1:  # step t moved the state to t + 1
                gs, gv, ga = _ballistic_backward(gs_next, gv_next, lim.dt)
            if t >= warmup and t < hit and mask[e, t]:
                gs += d_mse * 2.0 * (S[t] - obs_s[e, t]) / n
            s, v = S[t], V[t]
            dv = v - obs_vl[e, t]
            if net.kind == KIND_LSTM:
                graw[0] = ga * net.accel_limit * (1.0 - ACT[t, 0] * ACT[t, 0])
            else:
                gs_a, gv_a, gdv_a = _accel_backward(
                    ga, s, v, dv, PP[t], net.delta, net.relative_gain, graw
                )
                gs += gs_a
                gv += gv_a + gdv_a  # dv = v − leader
                for j in range(P):
                    graw[j] *= net.span[j] * ACT[t, j] * (1.0 - ACT[t, j])
            for k in range(H):
                hk = G[t, 2 * H + k] * TC[t, k]
                acc = gh[k]
                for j in range(P):
                    gwh[k, j] += hk * graw[j]
                    acc += wh[k, j] * graw[j]
                gh[k] = acc
            for j in range(P):
                gbh[j] += graw[j]
            for k in range(H):
                i_, f_, o_, g_ = G[t, k], G[t, H + k], G[t, 2 * H + k], G[t, 3 * H + k]
                tck = TC[t, k]
                gck = gc[k] + gh[k] * o_ * (1.0 - tck * tck)
                dz[k] = gck * g_ * i_ * (1.0 - i_)
                dz[H + k] = gck * C[t, k] * f_ * (1.0 - f_)
                dz[2 * H + k] = gh[k] * tck * o_ * (1.0 - o_)
                dz[3 * H + k] = gck * i_ * (1.0 - g_ * g_)
                gc[k] = gck * f_
            for j in range(4 * H):
                gb[j] += dz[j]
            for k in range(3 + H):
                xk = XH[t, k]
                acc = 0.0
                for j in range(4 * H):
                    gw[k, j] += xk * dz[j]
                    acc += w[k, j] * dz[j]
                if k < 3:
                    if k == 0:
                        gs += acc * net.scale[0]
                    elif k == 1:
                        gv += acc * net.scale[1]
                    else:
                        gv += acc * net.scale[2]
                else:
                    gh[k - 3] = acc
            if t >= warmup:  # s_t, v_t were simulated by step t - 1
                gs_next = gs
                gv_next = gv
            else:
                gs_next = 0.0
                gv_next = 0.0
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
    if B >= PARALLEL_MIN_BATCH:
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
    net: Net, lim: Limits, spacing, speed, leader_speed, mask, *, warmup: int, rmse: bool
) -> tuple[float, dict[str, np.ndarray]]:
    """Mean support loss over the events [B, T] and its gradient, by weight name."""
    s, v, vl = _f32(spacing), _f32(speed), _f32(leader_speed)
    grads = {
        "w_gates": np.zeros(net.w.shape),
        "b_gates": np.zeros(net.b.shape),
        "w_head": np.zeros(net.wh.shape),
        "b_head": np.zeros(net.bh.shape),
    }
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    total = _loss_and_grad(net, lim, s, v, vl, m, warmup, rmse, *grads.values())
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
    )
    for batch in (1, PARALLEL_MIN_BATCH):
        x = np.full((batch, 4), 10.0, np.float32)
        rollout(net, Limits(0.1, -9.0, 5.0), x, x, x, np.ones(x.shape, bool), warmup=2)
        observed(net, x, x, x)
    loss_and_grad(
        net, Limits(0.1, -9.0, 5.0), x, x, x, np.ones(x.shape, bool), warmup=2, rmse=False
    )
