import torch

from metafollower.adapt import AdaptConfig, adapt, apply_delta, delta, per_driver, support_loss
from metafollower.events import group_by_driver
from metafollower.model import CarFollower
from metafollower.simulate import Batch

# float32 closed-loop rollouts over 150 steps: agreement to this relative tolerance
REL_TOL = 1e-4


def _driver_batches(events, n: int = 2, per: int = 4) -> list[Batch]:
    drivers = list(group_by_driver(events).values())[:n]
    return [Batch.from_events(evs[:per]) for evs in drivers]


def test_zero_inner_steps_reproduce_the_meta_initialisation(
    small_model: CarFollower, synthetic_events
) -> None:
    params = dict(small_model.named_parameters())
    support = _driver_batches(synthetic_events, 1)[0]
    fast, losses = adapt(small_model, params, support, AdaptConfig(steps=0))
    assert losses == []
    for name, p in params.items():
        assert torch.equal(fast[name], p)
    assert delta(fast, params) == {}


def test_inner_steps_lower_the_support_loss(small_model: CarFollower, synthetic_events) -> None:
    params = {n: p.detach() for n, p in small_model.named_parameters()}
    support = _driver_batches(synthetic_events, 1, per=6)[0]
    config = AdaptConfig(steps=5, lr=3e-3, grad_clip=100.0)
    fast, losses = adapt(small_model, params, support, config)
    after = float(support_loss(small_model, fast, support))
    assert len(losses) == 5
    assert after < losses[0] * 0.98, (losses, after)
    # the stored delta rebuilds the adapted weights (to float32 rounding)
    rebuilt = apply_delta(params, delta(fast, params))
    for name in fast:
        torch.testing.assert_close(rebuilt[name], fast[name], rtol=0.0, atol=1e-6)


def test_batched_drivers_match_one_at_a_time(small_model: CarFollower, synthetic_events) -> None:
    """Per-driver params [D, ...] give each driver the adaptation it would get alone."""
    params = {n: p.detach() for n, p in small_model.named_parameters()}
    supports = _driver_batches(synthetic_events, 2)
    config = AdaptConfig(steps=3, lr=3e-3)
    batched, _ = adapt(small_model, per_driver(params, 2), Batch.stack(supports), config)
    for d, support in enumerate(supports):
        alone, _ = adapt(small_model, params, support, config)
        for name in params:
            torch.testing.assert_close(batched[name][d], alone[name], rtol=REL_TOL, atol=1e-6)


def test_meta_gradients_are_finite_for_second_and_first_order(
    small_model: CarFollower, synthetic_events
) -> None:
    supports = _driver_batches(synthetic_events, 2, per=3)
    queries = [
        Batch.from_events(evs[3:6]) for evs in list(group_by_driver(synthetic_events).values())[:2]
    ]
    support, query = Batch.stack(supports), Batch.stack(queries)
    grads = {}
    for first_order in (False, True):
        small_model.zero_grad()
        fast, _ = adapt(
            small_model,
            per_driver(dict(small_model.named_parameters()), 2),
            support,
            AdaptConfig(steps=2, lr=1e-3),
            differentiable=True,
            first_order=first_order,
        )
        support_loss(small_model, fast, query).mean().backward()
        grads[first_order] = {n: p.grad.clone() for n, p in small_model.named_parameters()}
        for name, g in grads[first_order].items():
            assert torch.isfinite(g).all(), name
            assert g.abs().sum() > 0, name
    # the second-order term changes the gradient: the two paths really differ
    assert any(not torch.allclose(grads[False][n], grads[True][n]) for n in grads[False])


def test_head_scope_moves_only_the_head(small_model: CarFollower, synthetic_events) -> None:
    params = {n: p.detach() for n, p in small_model.named_parameters()}
    support = _driver_batches(synthetic_events, 1)[0]
    fast, _ = adapt(small_model, params, support, AdaptConfig(steps=2, lr=1e-2, scope="head"))
    assert set(delta(fast, params)) == {"w_head", "b_head"}


def test_the_adapter_runs_its_own_k_unless_told_and_records_what_it_did(
    small_model: CarFollower, synthetic_events
) -> None:
    from metafollower.personalize import AdaptationRecord, Adapter, start_of

    events = next(iter(group_by_driver(synthetic_events).values()))
    adapter = Adapter(small_model, start_of(small_model), AdaptConfig(steps=2, lr=1e-3))
    default, none = adapter.personalize(events), adapter.personalize(events, steps=0)
    assert default.steps == 2 and none.steps == 0 and none.delta == {}
    assert set(default.delta) == {"w_gates", "b_gates", "w_head", "b_head"}  # scope "all"
    record = default.record()
    assert type(record) is AdaptationRecord
    assert set(record.model_dump()) == set(AdaptationRecord.model_fields)
    assert record.model_dump() == default.model_dump()  # the tensors are not part of it


def test_the_adapters_support_losses_are_spacing_mse_with_a_speed_term_too(
    small_model: CarFollower, synthetic_events
) -> None:
    from metafollower.personalize import Adapter, adaptation_batch, start_of

    events = next(iter(group_by_driver(synthetic_events).values()))
    plain, speed = AdaptConfig(steps=2, lr=1e-3), AdaptConfig(steps=2, lr=1e-3, speed_weight=25.0)
    support = adaptation_batch(events, small_model.config, plain)
    start = start_of(small_model)
    spacing = float(support_loss(small_model, start, support))
    for config in (plain, speed):
        outcome = Adapter(small_model, start, config).personalize(events)
        assert abs(outcome.support_loss_before - spacing) <= REL_TOL * spacing
    # the speed term changes the steps, so what they reach
    a = Adapter(small_model, start, plain).personalize(events).delta["b_head"]
    b = Adapter(small_model, start, speed).personalize(events).delta["b_head"]
    assert not torch.allclose(a, b)


def test_the_adapter_puts_events_at_another_dt_on_the_models(
    small_model: CarFollower, synthetic_events
) -> None:
    from metafollower.events import resample
    from metafollower.personalize import Adapter, start_of

    events = next(iter(group_by_driver(synthetic_events).values()))[:4]
    coarse = [resample(e, 0.2) for e in events]
    adapter = Adapter(small_model, start_of(small_model), AdaptConfig(steps=1))
    # the same outcome as the caller resampling them first: the events at 0.2 s go on 0.1 s
    given = adapter.personalize(coarse)
    by_hand = adapter.personalize([resample(e, small_model.config.dt) for e in coarse])
    assert given.support_loss_after == by_hand.support_loss_after
    assert given.events_used == by_hand.events_used > 0


def test_the_adapter_refuses_events_it_cannot_adapt_on(
    small_model: CarFollower, synthetic_events
) -> None:
    from dataclasses import replace

    import pytest

    from metafollower.personalize import Adapter, NotAdaptable, start_of

    events = next(iter(group_by_driver(synthetic_events).values()))[:4]
    adapter = Adapter(small_model, start_of(small_model), AdaptConfig(steps=1))
    n = small_model.config.history  # no sample after the warm-up: nothing to simulate
    short = [
        replace(e, spacing=e.spacing[:n], follower_speed=e.follower_speed[:n],
                leader_speed=e.leader_speed[:n], follower_accel=e.follower_accel[:n])
        for e in events
    ]  # fmt: skip
    with pytest.raises(NotAdaptable, match="window"):
        adapter.personalize(short)
