from bench.ablation import _variant, build_parser
from metafollower.adapt import AdaptConfig


def test_repeated_set_options_all_apply() -> None:
    args = build_parser().parse_args(["--set", "a=1", "--set", "b=2", "c=3", "--adapt", "steps=3"])
    assert args.set == ["a=1", "b=2", "c=3"] and args.adapt == ["steps=3"]


def test_a_variant_can_scale_the_learned_lags_rate() -> None:
    name, (config, learned, lag_rate) = _variant("fast:lag_rate=10,steps=3", AdaptConfig())
    assert (name, config.steps, learned, lag_rate) == ("fast", 3, True, 10.0)
    _, (config, learned, lag_rate) = _variant('plain:rates="start"', AdaptConfig(learned_lr=True))
    assert not learned and not config.learned_lr and lag_rate == 1.0


def test_a_lag_rate_variant_without_a_learned_lag_is_refused_at_once(monkeypatch) -> None:
    import sys

    import pytest

    from bench.ablation import main

    argv = ["ablation", "--events", "/nonexistent.csv", "--variant", "x:lag_rate=10"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as refused:
        main()  # before the events are read: the file does not exist
    assert refused.value.code == 2
