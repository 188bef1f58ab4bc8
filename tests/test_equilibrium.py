"""A car-following model settles behind a steady leader, to a gap set by speed and driver."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from metafollower.adapt import AdaptConfig, adapt, apply_delta
from metafollower.artifact import load_artifact
from metafollower.backend import to_numpy
from metafollower.events import group_by_driver
from metafollower.inference import Weights, emergency_stop, settle
from metafollower.model import CarFollower, ModelConfig, equilibrium_gap_of
from metafollower.personalize import Adapter
from metafollower.simulate import MAX_ACCEL, MAX_DECEL, Batch

SETTLED_M = 0.2  # largest gap change over the last 10 s of a 120 s rollout
START_TOLERANCE_M = 1.0  # the settled gap may depend on the start by at most this


def _weights(model: CarFollower) -> dict[str, torch.Tensor]:
    return {n: p.detach() for n, p in model.named_parameters()}


def _check_settles(model: CarFollower, params: dict[str, torch.Tensor], speed: float) -> float:
    expected = equilibrium_gap_of(model, params, speed)
    gaps = []
    for factor in (0.5, 1.0, 2.0):
        out = settle(model, Weights.of(params), speed=speed, start_gap=factor * expected)
        assert not out.collided
        assert out.drift < SETTLED_M, (speed, factor, out)
        gaps.append(out.gap)
    assert max(gaps) - min(gaps) < START_TOLERANCE_M, gaps
    assert gaps[1] == pytest.approx(expected, abs=START_TOLERANCE_M)
    return gaps[1]


@pytest.mark.parametrize("speed", [5.0, 10.0, 20.0])
def test_population_model_settles_to_one_gap_whatever_the_start(speed: float) -> None:
    torch.manual_seed(4)
    model = CarFollower(ModelConfig(hidden=16))
    with torch.no_grad():  # an LSTM that varies a, b and k_dv strongly: they must not move the gap
        model.w_head.mul_(30.0)
    _check_settles(model, _weights(model), speed)


def test_adapted_driver_settles_to_its_own_gap(small_model: CarFollower, synthetic_events) -> None:
    params = _weights(small_model)
    support = Batch.from_events(synthetic_events[:8])
    fast, _ = adapt(
        small_model, params, support, AdaptConfig(steps=5, lr=0.05, scope="bias", grad_clip=1e3)
    )
    before = equilibrium_gap_of(small_model, params, 20.0)
    after = _check_settles(small_model, fast, 20.0)
    assert abs(after - before) > 0.5  # the adaptation moved the driver's gap


def test_static_parameters_do_not_vary_along_a_rollout(small_model: CarFollower, synthetic_events):
    with torch.no_grad():
        out = small_model(Batch.from_events(synthetic_events[:4]))
    names = list(small_model.config.bounds)
    for n in small_model.config.static_params:
        series = out.params[..., names.index(n)]
        assert torch.allclose(series, series[..., :1].expand_as(series))
    dynamic = [names.index(n) for n in names if n not in small_model.config.static_params]
    assert float(out.params[..., dynamic].std(-2).max()) > 0.0


BUNDLED = Path(__file__).resolve().parents[1] / "service" / "artifacts" / "default"


@pytest.mark.parametrize("speed", [10.0, 20.0, 25.0])
def test_bundled_artifact_settles_before_and_after_adaptation(speed: float, synthetic_events):
    art = load_artifact(BUNDLED)
    meta = {n: p.detach() for n, p in art.model.named_parameters()}
    _check_settles(art.model, meta, speed)
    for events in list(group_by_driver(synthetic_events).values())[:2]:
        outcome = Adapter.of(art).personalize(events)
        adapted = apply_delta(meta, outcome.delta)  # served or not: it must settle either way
        _check_settles(art.model, adapted, speed)


def test_settling_term_firms_a_soft_pull_without_moving_the_gap(small_model: CarFollower) -> None:
    from trainer.training import settling_batch, settling_grads

    cfg = small_model.config
    names = list(cfg.bounds)
    with torch.no_grad():  # a soft pull (a near its floor) and strong damping: a slow creep
        small_model.b_head[names.index("a")] = -4.0
        small_model.b_head[names.index("k_dv")] = 3.0
    params = _weights(small_model)
    gap = equilibrium_gap_of(small_model, params, 20.0)
    before = settle(small_model, Weights.of(params), speed=20.0, start_gap=2.0 * gap)
    rng = np.random.default_rng(0)
    batch = settling_batch(small_model, params, rng)
    assert batch is not None and batch.mask.sum(1).min() == round(70.0 / cfg.dt)
    opt = torch.optim.Adam(small_model.parameters(), lr=0.05)
    for _ in range(30):
        params = _weights(small_model)
        grads = settling_grads(small_model, params, rng, weight=1.0)
        assert grads
        b_head = grads["b_head"]
        assert float(b_head[[names.index(n) for n in cfg.static_params]].abs().max()) == 0.0
        for n, p in small_model.named_parameters():
            p.grad = grads[n]
        opt.step()
    params = _weights(small_model)
    after = settle(small_model, Weights.of(params), speed=20.0, start_gap=2.0 * gap)
    assert equilibrium_gap_of(small_model, params, 20.0) == pytest.approx(gap, rel=1e-6)
    assert after.drift < 0.5 * before.drift, (before, after)
    assert settling_grads(small_model, params, rng, weight=0.0) == {}


def _first_steps(model: CarFollower, events, **change: float):
    """(observed, the model's own, the changed model's) first closed-loop accelerations [6] of
    a copy of `model` with `change` to its config, and that copy."""
    changed = CarFollower(replace(model.config, **change))
    changed.load_state_dict(model.state_dict())
    weights = to_numpy(_weights(model))
    batch = Batch.from_events(events[:6]).numpy()
    L = model.config.history
    observed = (batch.follower_speed[:, L - 1] - batch.follower_speed[:, L - 2]) / batch.dt
    own, first = (m.compiled_net(weights).rollout(batch).follower_accel[:, L - 1]
                  for m in (model, changed))  # fmt: skip
    return observed, own, first, changed


def _settled_gaps(model: CarFollower, changed: CarFollower, speed: float):
    gap = equilibrium_gap_of(model, _weights(model), speed)
    weights = Weights.of(_weights(model))
    return [settle(m, weights, speed=speed, start_gap=0.5 * gap) for m in (model, changed)]


def test_a_handover_starts_at_the_observed_acceleration_and_keeps_the_gap(
    small_model: CarFollower, synthetic_events
) -> None:
    observed, own, first, handed = _first_steps(small_model, synthetic_events, handover=1.0)
    np.testing.assert_allclose(first, np.clip(observed, -MAX_DECEL, MAX_ACCEL), atol=1e-4)
    assert np.abs(own - first).max() > 0.05  # it did start elsewhere
    for speed in (10.0, 20.0):  # it fades: the settled gap is the law's
        plain, with_handover = _settled_gaps(small_model, handed, speed)
        assert plain.gap == pytest.approx(with_handover.gap, abs=0.01)


def test_a_lag_starts_at_the_observed_acceleration_and_keeps_the_gap(
    small_model: CarFollower, synthetic_events
) -> None:
    observed, own, first, lagged = _first_steps(small_model, synthetic_events, lag=0.5)
    gain = 1.0 - np.exp(-0.1 / 0.5)  # one step of the lag from the observed acceleration
    np.testing.assert_allclose(first, observed + gain * (own - observed), atol=1e-4)
    for speed in (10.0, 20.0):  # at rest the lag is spent: the settled gap is the law's
        plain, with_lag = _settled_gaps(small_model, lagged, speed)
        assert plain.gap == pytest.approx(with_lag.gap, abs=0.05)
        assert with_lag.drift < 0.2


@pytest.mark.parametrize("speed", [10.0, 20.0, 30.0])
def test_bundled_artifact_stops_behind_an_emergency_stop_after_any_handover(speed: float) -> None:
    """The leader brakes at 6 m/s² to a standstill right after the warm-up, with the follower at
    half its gap; the handover starts it accelerating, steady or braking, and it still stops."""
    artifact = load_artifact(BUNDLED)
    model, params = artifact.model, _weights(artifact.model)
    gap = 0.5 * equilibrium_gap_of(model, params, min(speed, 25.0))
    for accel in (1.5, 0.0, -1.0):  # the follower's observed acceleration at the handover
        out = emergency_stop(
            model, Weights.of(params), speed=speed, start_gap=gap, handover_accel=accel
        )
        assert not out.collided, (speed, accel)
        assert out.min_gap > 1.0, (speed, accel)
