"""Checkpoint averaging in the outer loop's model selection (TrainConfig.checkpoint_average)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from metafollower.events import group_by_driver
from metafollower.synthetic import generate
from trainer.training import (
    InnerRates,
    TrainConfig,
    _Selection,
    build_model,
    make_tasks,
    personalized_validation,
)


@pytest.fixture(scope="module")
def setting():
    torch.set_num_threads(1)
    drivers = group_by_driver(generate(drivers=4, events_per_driver=6, seed=3, seconds=6.0))
    config = TrainConfig(hidden=8, meta_iters=4, eval_every=2)
    events = [e for evs in drivers.values() for e in evs]
    model = build_model("lstm_idm", events, config, init_idm=None, seed=0)
    validation = make_tasks(drivers, model.config, config.adapt)
    return config, model, validation


def _walk(selection: _Selection, model, rates) -> list[dict[str, torch.Tensor]]:
    """Checks at steps 0, 2 and 4 with the weights moved between them; the moved states."""
    states = []
    gen = torch.Generator().manual_seed(7)
    for it in (0, 2, 4):
        if it:
            with torch.no_grad():
                for p in [*model.parameters(), *rates.parameters()]:
                    p.add_(0.05 * torch.randn(p.shape, generator=gen))
            states.append({n: p.detach().clone() for n, p in model.named_parameters()})
        selection.check(it)
    return states


@pytest.mark.parametrize("mode", ["always", "select", "off"])
def test_average_of_the_checks_after_the_start(setting, mode: str) -> None:
    config, base, validation = setting
    config = replace(config, checkpoint_average=mode)
    model = build_model("lstm_idm", [e for t in validation for e in t.support_events], config,
                        init_idm=None, seed=0)  # fmt: skip
    model.load_state_dict(base.state_dict())
    rates = InnerRates(model, config.adapt)
    selection = _Selection(model, rates, validation, config)
    states = _walk(selection, model, rates)
    selection.keep_best()
    history = selection.history
    scores = dict(history["validation"])
    best_single = min(scores, key=scores.__getitem__)
    kept = {n: p.detach() for n, p in model.named_parameters()}
    if mode == "off":
        assert "validation_average" not in history
        assert history["best_iteration"] == best_single
        return
    mean = {n: (states[0][n] + states[1][n]) / 2 for n in kept}
    averaged_wins = history["validation_average"] < scores[best_single]
    if mode == "always" or averaged_wins:
        assert history["best_iteration"] == "average"
        for n in kept:
            torch.testing.assert_close(kept[n], mean[n], rtol=0, atol=1e-7)
        # the recorded score is the kept weights' own
        again = personalized_validation(model, validation, config, rates)
        assert again == pytest.approx(history["validation_average"], rel=1e-9)
    else:
        assert history["best_iteration"] == best_single
        assert not torch.equal(kept["b_head"], mean["b_head"])


def test_meta_validation_personalises_with_or_without_the_choice(setting, monkeypatch) -> None:
    """`select_with_choice=False` scores checkpoints by the recipe's personalisation with the
    standstill choice off; the served recipe keeps it (these synthetic drivers never stand, so
    the two scores agree)."""
    import trainer.training as training

    config, model, validation = setting
    seen: list[bool] = []

    class Spy(training.Adapter):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            seen.append(self.config.standstill_choice)

    monkeypatch.setattr(training, "Adapter", Spy)
    rates = InnerRates(model, config.adapt)
    scores = [
        personalized_validation(model, validation, replace(config, select_with_choice=flag), rates)
        for flag in (True, False)
    ]
    assert config.adapt.standstill_choice and seen == [True, False]
    assert scores[0] == scores[1]


@pytest.mark.parametrize(
    ("margin", "scores", "kept"),
    [
        (0.0, [9.0, 9.3, 9.2], 0),  # the plain minimum: the start by 2 %
        (0.1, [9.0, 9.3, 9.2], 4),  # within the margin: the best later check
        (0.1, [8.0, 9.3, 9.2], 0),  # more than 10 % better: the start
    ],
)
def test_the_start_is_kept_only_beyond_the_margin(
    setting, monkeypatch, margin: float, scores: list[float], kept: int
) -> None:
    """`start_margin`: outer step 0 must validate better than the best later check by more
    than the share, or the best later check is kept, weights and rates both."""
    import trainer.training as training

    config, base, validation = setting
    config = replace(config, start_margin=margin)
    model = build_model("lstm_idm", [e for t in validation for e in t.support_events], config,
                        init_idm=None, seed=0)  # fmt: skip
    model.load_state_dict(base.state_dict())
    rates = InnerRates(model, config.adapt)
    start = {n: p.detach().clone() for n, p in model.named_parameters()}
    scripted = iter(scores)
    monkeypatch.setattr(training, "personalized_validation", lambda *a, **k: next(scripted))
    selection = _Selection(model, rates, validation, config)
    states = _walk(selection, model, rates)
    selection.keep_best()
    assert selection.history["best_iteration"] == kept
    assert [it for it, _ in selection.history["validation"]] == [0, 2, 4]
    expected = start if kept == 0 else states[kept // 2 - 1]
    for n, p in model.named_parameters():
        assert torch.equal(p.detach(), expected[n]), n


def test_start_margin_is_a_share() -> None:
    with pytest.raises(ValueError, match="start_margin"):
        TrainConfig(start_margin=1.0)
