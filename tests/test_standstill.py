"""The standstill start: a standing driver's s0 read off its support before the steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from metafollower.adapt import AdaptConfig, adapt, apply_delta, per_driver, standstill_start
from metafollower.events import Event
from metafollower.idm import unsquash
from metafollower.model import CarFollower, static_params
from metafollower.personalize import Adapter
from metafollower.simulate import Batch

GAP_TOL = 1e-3  # m: the move is exact up to float32 rounding of the head's bias


def _event(i: int, *, stand_gap: float | None, speed: float = 10.0) -> Event:
    """15 s: standing 4 s at `stand_gap` (if given), then following at about `speed`."""
    n, dt = 150, 0.1
    v = np.full(n, speed) + 0.3 * np.sin(np.arange(n) * 0.05 + i)
    s = np.full(n, 5.0 + 1.2 * speed)
    if stand_gap is not None:
        v[:40], s[:40] = 0.0, stand_gap
    return Event(f"d{stand_gap}", f"e{i}", dt, s, v, v.copy(), np.gradient(v, dt))


def _support(stand_gap: float | None) -> Batch:
    return Batch.from_events([_event(i, stand_gap=stand_gap) for i in range(4)])


def _with_start(model: CarFollower, s0: float, T: float) -> dict[str, torch.Tensor]:
    params = {n: p.detach().clone() for n, p in model.named_parameters()}
    names = list(model.config.bounds)
    for name, value in (("s0", s0), ("T", T)):
        i = names.index(name)
        raw = unsquash(torch.tensor([value]), {name: model.config.bounds[name]})
        params["b_head"][i] = raw[0]
    return params


def test_a_standing_driver_starts_at_its_standstill_gap_with_its_moving_gap_kept(
    small_model: CarFollower,
) -> None:
    params = _with_start(small_model, s0=8.0, T=1.0)
    support = _support(stand_gap=2.5)
    moved = static_params(small_model, standstill_start(small_model, params, support))
    speeds = support.follower_speed[support.follower_speed > 0.5]
    v = float(np.median(speeds.numpy()))
    assert moved["s0"] == pytest.approx(2.5, abs=GAP_TOL)
    assert moved["s0"] + v * moved["T"] == pytest.approx(8.0 + v * 1.0, abs=10 * GAP_TOL)
    # only s0 and T move: the other head entries and every other tensor keep the start's
    out = standstill_start(small_model, params, support)
    names = list(small_model.config.bounds)
    keep = [i for i, n in enumerate(names) if n not in ("s0", "T")]
    assert torch.equal(out["b_head"][keep], params["b_head"][keep])
    assert all(torch.equal(out[n], params[n]) for n in params if n != "b_head")


def test_a_driver_that_never_stands_keeps_the_start(small_model: CarFollower) -> None:
    params = _with_start(small_model, s0=8.0, T=1.0)
    out = standstill_start(small_model, params, _support(stand_gap=None))
    assert torch.equal(out["b_head"], params["b_head"])


def test_per_driver_moves_each_driver_alone_and_keeps_gradients_finite(
    small_model: CarFollower,
) -> None:
    """[D, ...] params: the standing driver moves, the other keeps its start, and the
    differentiable inner loop (MAML) gets finite meta-gradients through both."""
    start = dict(small_model.named_parameters())
    support = Batch.stack([_support(stand_gap=3.0), _support(stand_gap=None)])
    config = AdaptConfig(steps=2, lr=1e-3, scope="bias", standstill_start=True)
    fast, _ = adapt(small_model, per_driver(start, 2), support, config, differentiable=True)
    alone = standstill_start(small_model, start, _support(stand_gap=3.0))
    i_s0 = list(small_model.config.bounds).index("s0")
    # two steps at 1e-3 move the raw s0 by little next to the move itself
    raw = fast["b_head"].detach()[:, i_s0]
    assert float(raw[0]) == pytest.approx(float(alone["b_head"][i_s0]), abs=0.05)
    assert float(raw[1]) == pytest.approx(float(start["b_head"][i_s0]), abs=0.05)
    loss = sum(p.pow(2).sum() for p in fast.values())
    grads = torch.autograd.grad(loss, list(start.values()), allow_unused=True)
    assert all(g is None or bool(torch.isfinite(g).all()) for g in grads)


def test_personalisation_starts_there_and_reports_the_start_s_loss(
    small_model: CarFollower,
) -> None:
    events = [_event(i, stand_gap=2.0) for i in range(8)]
    start = _with_start(small_model, s0=8.0, T=1.0)
    on = Adapter(small_model, start, AdaptConfig(steps=0, scope="bias", standstill_start=True))
    off = Adapter(small_model, start, AdaptConfig(steps=0, scope="bias"))
    outcome = on.personalize(events)
    personal = apply_delta(start, outcome.delta)
    assert static_params(small_model, personal)["s0"] == pytest.approx(2.0, abs=GAP_TOL)
    # the record's "before" is the start's error, as without the standstill start; "after"
    # is the moved start's
    assert outcome.support_loss_before == pytest.approx(
        off.personalize(events).support_loss_before, rel=1e-6
    )
    assert outcome.support_loss_after != pytest.approx(outcome.support_loss_before, rel=1e-3)


def test_the_choice_serves_the_start_the_held_out_events_prefer(small_model: CarFollower) -> None:
    """With `standstill_choice` a standing driver is adapted both ways; the adaptation kept is
    the one with the lower held-out error, and a driver who never stands is adapted once."""
    from dataclasses import replace

    from metafollower.personalize import _loss, split_for_guard, windows_batch

    events = [_event(i, stand_gap=2.0) for i in range(8)]
    start = _with_start(small_model, s0=8.0, T=1.0)
    base = AdaptConfig(steps=2, lr=1e-3, scope="bias", guard_tolerance=10.0)
    held_out = windows_batch(
        split_for_guard(events, base.validation_share)[1], small_model.config, cap=64
    )
    errors = {}
    for on in (False, True):
        outcome = Adapter(small_model, start, replace(base, standstill_start=on)).personalize(
            events
        )
        errors[on] = _loss(small_model, apply_delta(start, outcome.delta), held_out)
    chosen = Adapter(small_model, start, replace(base, standstill_choice=True)).personalize(events)
    error = _loss(small_model, apply_delta(start, chosen.delta), held_out)
    assert errors[True] != pytest.approx(errors[False], rel=1e-3)  # the two starts differ there
    assert error == pytest.approx(min(errors.values()), rel=1e-6)
    assert ("standstill gap" in chosen.reason) == (errors[True] < errors[False])
    never = [_event(i, stand_gap=None) for i in range(8)]
    plain = Adapter(small_model, start, base).personalize(never)
    assert Adapter(small_model, start, replace(base, standstill_choice=True)).personalize(
        never
    ).support_loss_after == pytest.approx(plain.support_loss_after, rel=1e-9)
