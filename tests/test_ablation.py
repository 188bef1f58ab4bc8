import pytest

from bench.ablation import _variant, build_parser
from metafollower.adapt import AdaptConfig


def test_repeated_set_options_all_apply() -> None:
    args = build_parser().parse_args(["--set", "a=1", "--set", "b=2", "c=3", "--adapt", "steps=3"])
    assert args.set == ["a=1", "b=2", "c=3"] and args.adapt == ["steps=3"]


def test_a_variant_can_scale_the_learned_lags_rate() -> None:
    name, variant = _variant("fast:lag_rate=10,steps=3", AdaptConfig())
    assert (name, variant.config.steps, variant.learned) == ("fast", 3, True)
    assert variant.lag_rate == 10.0
    assert (variant.search, variant.mode, variant.serve) == (None, None, "guarded")
    _, plain = _variant('plain:rates="start"', AdaptConfig(learned_lr=True))
    assert not plain.learned and not plain.config.learned_lr and plain.lag_rate == 1.0
    assert _variant('s:lag_search="speed"', AdaptConfig())[1].search == "speed"


def test_an_oracle_variant_is_flagged_and_keeps_its_other_fields() -> None:
    name, variant = _variant("orc:oracle=true,steps=50", AdaptConfig())
    assert (name, variant.mode, variant.config.steps) == ("orc", "oracle", 50)
    assert _variant("roll:rolling=4", AdaptConfig())[1].mode == ("rolling", 4)
    assert _variant("cross:crossfit=4", AdaptConfig())[1].mode == ("crossfit", 4)
    free = _variant("free:rolling=8,unguarded=true", AdaptConfig())[1]
    assert (free.mode, free.serve) == (("rolling", 8), "unguarded")
    assert _variant("x:unguarded=true", AdaptConfig())[1][4:6] == (None, "unguarded")
    assert _variant("x:refit=true", AdaptConfig())[1].serve == "refit"
    with pytest.raises(ValueError, match="not both"):
        _variant("x:oracle=true,rolling=4", AdaptConfig())
    with pytest.raises(ValueError, match="not both"):
        _variant("x:refit=true,unguarded=true", AdaptConfig())
    with pytest.raises(ValueError, match="unguarded already"):
        _variant("x:crossfit=4,refit=true", AdaptConfig())


def test_refit_serves_the_delta_fitted_on_every_event_once_the_guard_accepts(
    synthetic_events,
) -> None:
    """With a guard that accepts anything finite, `refit` serves the delta of the inner loop
    run on all events (none held out), which differs from the guarded one fitted on fewer."""
    import torch

    from bench.ablation import _served
    from metafollower.adapt import apply_delta
    from metafollower.model import CarFollower, ModelConfig
    from metafollower.personalize import Adapter, start_of

    torch.manual_seed(3)
    model = CarFollower(ModelConfig(hidden=8))
    config = AdaptConfig(scope="bias", lr=1e-2, steps=3, guard_tolerance=1e9)
    adapter = Adapter(model, start_of(model), config)
    events = synthetic_events[:8]
    guarded, refit = (_served(adapter, events, how) for how in ("guarded", "refit"))
    every = Adapter(model, adapter.start, AdaptConfig(**{**vars(config), "validation_share": 0.0}))
    expected = apply_delta(adapter.start, every.personalize(events).delta)
    assert torch.allclose(refit["b_head"], expected["b_head"])
    assert not torch.allclose(refit["b_head"], guarded["b_head"])
    assert adapter.personalize(events).activated


def test_matched_support_is_the_events_nearest_in_what_is_known_before_predicting() -> None:
    """Support events behind leaders at 10 or 25 m/s: an event behind a 24 m/s leader is
    matched with the fast ones, oldest first, whatever its follower does after the warm-up."""
    import numpy as np

    from bench.ablation import nearest_in
    from metafollower.events import Event

    def event(lead: float, after: float) -> Event:
        speed = np.r_[np.full(10, lead), np.full(20, after)]
        n = len(speed)
        return Event("d", f"{lead}", 0.1, np.full(n, 30.0), speed, np.full(n, lead), np.zeros(n))

    nearest = nearest_in([event(v, v) for v in (10, 25, 10, 25, 25, 10)], history=10)
    assert nearest(event(24, 0.0), 3) == (1, 3, 4)
    assert nearest(event(11, 40.0), 2) == (0, 2)
    assert _variant("m:matched=12,refit=true", AdaptConfig())[1][4:6] == (("matched", 12), "refit")


def test_a_lag_rate_variant_without_a_learned_lag_is_refused_at_once(monkeypatch) -> None:
    import sys

    import pytest

    from bench.ablation import main

    argv = ["ablation", "--events", "/nonexistent.csv", "--set", "learned_lag=false"]
    argv += ["--variant", "x:lag_rate=10"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as refused:
        main()  # before the events are read: the file does not exist
    assert refused.value.code == 2


def test_the_lag_search_finds_the_lag_that_made_the_data(synthetic_events) -> None:
    """Observations rolled out by the model itself with a head lag of 1.2 s: from a start at
    0.5 s the speed-fit search returns 1.2 s, the grid value with no error at all."""
    import dataclasses

    import torch
    from conftest import with_learned_lag

    from bench.ablation import _searched_lag
    from metafollower.backend import to_numpy
    from metafollower.idm import unsquash
    from metafollower.model import LAG_BOUNDS, LEARNED_LAG, CarFollower, ModelConfig, static_params
    from metafollower.simulate import Batch

    torch.manual_seed(6)
    model = with_learned_lag(CarFollower(ModelConfig(hidden=8, handover=1.0)), 1.2)
    truth = {n: p.detach().clone() for n, p in model.named_parameters()}
    batch = Batch.from_events(synthetic_events[:6])
    made = model.compiled_net(to_numpy(truth)).rollout(batch.numpy())
    observed = dataclasses.replace(
        batch,
        spacing=torch.as_tensor(made.spacing),
        follower_speed=torch.as_tensor(made.follower_speed),
    )
    raw = unsquash(torch.tensor([0.5]), {LEARNED_LAG: LAG_BOUNDS})
    start = dict(truth, b_head=torch.cat([truth["b_head"][:-1], raw]))
    assert static_params(model, start)["lag"] == pytest.approx(0.5, rel=1e-4)
    found = _searched_lag(model, start, observed, "speed")
    assert static_params(model, found)["lag"] == pytest.approx(1.2, rel=1e-4)


def test_rate_scale_choose_and_extrapolate_variants_parse_and_refuse_what_they_cannot() -> None:
    _, scaled = _variant("x:rate_scale=2,steps=3", AdaptConfig())
    assert (scaled.rate_scale, scaled.config.steps, scaled.choose) == (2.0, 3, ())
    _, chosen = _variant("x:choose=[1,4],steps=3", AdaptConfig())  # the list's comma stays
    assert (chosen.choose, chosen.config.steps) == ((1.0, 4.0), 3)
    assert _variant("x:extrapolate=[0.5,2]", AdaptConfig())[1].extrapolate == (0.5, 2.0)
    with pytest.raises(ValueError, match="on the support, guarded"):
        _variant("x:choose=[1,2],rolling=4", AdaptConfig())
    with pytest.raises(ValueError, match="not both"):
        _variant("x:choose=[1,2],extrapolate=[2]", AdaptConfig())


def test_the_held_out_choices_reduce_to_the_guard_with_one_candidate(synthetic_events) -> None:
    """choose=[1] and extrapolate=[1] serve what the guard serves; a rate scale scales every
    rate; a factor the held-out events prefer over 1 is served as start + c × delta."""
    import torch

    from bench.ablation import _chosen, _extrapolated, _scaled, _served
    from metafollower.adapt import apply_delta
    from metafollower.model import CarFollower, ModelConfig
    from metafollower.personalize import Adapter, _loss, split_for_guard, start_of, windows_batch

    torch.manual_seed(3)
    model = CarFollower(ModelConfig(hidden=8))
    rates = {"b_head": torch.full((model.config.head_size,), 1e-2)}
    config = AdaptConfig(scope="bias", steps=3, learned_lr=True, guard_tolerance=1e9)
    adapter = Adapter(model, start_of(model), config, rates)
    events = synthetic_events[:8]
    guarded = _served(adapter, events, "guarded")["b_head"]
    assert torch.equal(_chosen([_scaled(adapter, 1.0)], events)["b_head"], guarded)
    assert torch.allclose(_extrapolated(adapter, events, (1.0,))["b_head"], guarded, atol=1e-7)
    assert torch.equal(_scaled(adapter, 4.0).rates["b_head"], 4.0 * rates["b_head"])
    fitted = adapter.personalize(events).delta
    held_out = windows_batch(split_for_guard(events, config.validation_share)[1], model.config,
                             cap=config.max_events)  # fmt: skip
    factors = (1.0, 3.0)
    errors = [_loss(model, apply_delta(adapter.start, {"b_head": c * fitted["b_head"]}), held_out)
              for c in factors]  # fmt: skip
    assert errors[0] != errors[1]
    best = factors[errors.index(min(errors))]
    served = _extrapolated(adapter, events, factors)["b_head"]
    expected = adapter.start["b_head"] + best * fitted["b_head"]
    assert torch.allclose(served, expected, atol=1e-6)


def test_head_scale_and_distance_scale_variants_parse_and_refuse_what_they_cannot() -> None:
    _, v = _variant('x:head_scale={"T":2,"s0":3},steps=3', AdaptConfig(learned_lr=True))
    assert (v.head_scale, v.config.steps) == ({"T": 2.0, "s0": 3.0}, 3)  # the object's comma stays
    assert _variant("x:distance_scale=4", AdaptConfig())[1].distance_scale == 4.0
    with pytest.raises(ValueError, match="scales learned rates"):
        _variant('x:head_scale={"T":2}', AdaptConfig(learned_lr=False))
    with pytest.raises(ValueError, match="a cap ≥ 1"):
        _variant("x:distance_scale=0.5", AdaptConfig())
    with pytest.raises(ValueError, match="on the support alone"):
        _variant("x:distance_scale=2,rolling=4", AdaptConfig())


def test_head_scale_scales_the_named_rates_only_and_distance_factor_clips() -> None:
    import math

    import torch

    from bench.ablation import _head_scaled, distance_factor
    from metafollower.model import CarFollower, ModelConfig
    from metafollower.personalize import Adapter, start_of

    model = CarFollower(ModelConfig(hidden=8))
    rates = {"b_head": torch.linspace(1e-3, 1e-2, model.config.head_size)}
    adapter = Adapter(model, start_of(model), AdaptConfig(scope="bias", learned_lr=True), rates)
    head = _head_scaled(adapter, {"T": 2.0}).rates["b_head"]
    t = model.config.param_names.index("T")
    expected = rates["b_head"].clone()
    expected[t] *= 2.0
    assert torch.equal(head, expected) and torch.equal(adapter.rates["b_head"], rates["b_head"])
    with pytest.raises(ValueError, match="no head parameter"):
        _head_scaled(adapter, {"tau": 2.0})
    assert distance_factor(16.0, 4.0, 4.0) == 2.0  # RMSE twice the median's
    assert distance_factor(1.0, 4.0, 4.0) == 1.0  # nearer than the median: the learned rates
    assert distance_factor(400.0, 4.0, 4.0) == 4.0  # capped
    assert distance_factor(None, 4.0, 4.0) == distance_factor(math.inf, 4.0, 4.0) == 1.0


def test_train_config_reads_each_set_as_json() -> None:
    from bench.ablation import train_config
    from trainer.training import TrainConfig

    config = train_config(["synthetic_accel=[0.8, 4.0]", "hidden=8", 'checkpoint_average="always"'])
    assert config.synthetic_accel == [0.8, 4.0] and config.hidden == 8
    assert config.checkpoint_average == "always"
    assert train_config([]) == TrainConfig()


def test_train_config_fixed_lag_alone_turns_the_learned_lag_off() -> None:
    import pytest

    from bench.ablation import train_config

    fixed = train_config(["lag=0.5"])
    assert fixed.lag == 0.5 and fixed.learned_lag is False
    assert train_config([]).learned_lag is True
    with pytest.raises(ValueError, match="one or the other"):
        train_config(["lag=0.5", "learned_lag=true"])


def test_standstill_start_sets_s0_to_the_standing_gap_and_keeps_the_moving_gap() -> None:
    import numpy as np

    from bench.ablation import standstill_start
    from metafollower.events import Event
    from metafollower.model import CarFollower, ModelConfig, static_params
    from metafollower.personalize import start_of

    model = CarFollower(ModelConfig(hidden=8))
    start = start_of(model)
    config = AdaptConfig(validation_share=0.25)
    n = 40

    def event(i: int, speed: float, gap: float) -> Event:
        v = np.full(n, speed)
        return Event("d", f"e{i}", 0.1, np.full(n, gap), v, v.copy(), np.zeros(n))

    # three events read by the inner loop (two standing at 1.5 m, one moving at 10 m/s), the
    # newest held out by the guard: its 9 m standing gap must not count
    support = [event(0, 0.0, 1.5), event(1, 10.0, 20.0), event(2, 0.0, 1.5), event(3, 0.0, 9.0)]
    before = static_params(model, start)
    s0_only = static_params(model, standstill_start(model, start, support, config, "s0"))
    assert s0_only["s0"] == pytest.approx(1.5, abs=1e-4)
    assert s0_only["T"] == pytest.approx(before["T"], abs=1e-4)
    both = static_params(model, standstill_start(model, start, support, config, "s0T"))
    desired = before["s0"] + 10.0 * before["T"]  # the start's desired gap at 10 m/s, kept
    assert both["s0"] + 10.0 * both["T"] == pytest.approx(desired, abs=1e-3)
    # the start's s0 inside the standing gaps' 10th–90th percentile: "s0T_out" leaves it
    agreeing = [event(0, 0.0, 1.0), event(1, 0.0, 2 * before["s0"]), event(2, 10.0, 20.0)]
    assert standstill_start(model, start, [*agreeing, support[-1]], config, "s0T_out") is None
    outside = static_params(model, standstill_start(model, start, support, config, "s0T_out"))
    assert outside == pytest.approx(both)
    moving = [event(i, 10.0, 20.0) for i in range(4)]
    assert standstill_start(model, start, moving, config, "s0") is None  # nobody stood
    with pytest.raises(ValueError, match="standstill"):
        _variant('x:standstill="s1"', AdaptConfig())
    with pytest.raises(ValueError, match="alone"):
        _variant('x:standstill="s0",distance_scale=2', AdaptConfig())
