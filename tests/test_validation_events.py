"""validation_events_share: meta-train drivers' latest events held back for model selection."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

import trainer.training as training
from metafollower.events import group_by_driver
from metafollower.synthetic import generate
from trainer.training import (
    InnerRates,
    TrainConfig,
    _Selection,
    build_model,
    hold_back_latest,
    make_tasks,
    train_network,
)


def test_the_latest_share_is_held_back_where_enough_is_left() -> None:
    drivers = group_by_driver(generate(drivers=2, events_per_driver=10, seed=1, seconds=4.0))
    a, b = sorted(drivers)
    drivers[b] = drivers[b][:3]  # one held back would leave two: kept whole
    kept, held = hold_back_latest(drivers, share=0.2)
    assert kept[a] == drivers[a][:8] and held[a] == drivers[a][8:]
    assert kept[b] == drivers[b] and b not in held
    assert hold_back_latest(drivers, share=0.0) == (drivers, {})


def test_share_and_weight_are_checked() -> None:
    with pytest.raises(ValueError, match="validation_events_share"):
        TrainConfig(validation_events_share=0.5)
    with pytest.raises(ValueError, match="validation_events_weight"):
        TrainConfig(validation_events_weight=1.5)


@pytest.mark.parametrize(
    ("weight", "combined", "kept"),
    [(0.5, [7.5, 7.5, 7.0], 4), (0.0, [10.0, 9.0, 12.0], 2), (1.0, [5.0, 6.0, 2.0], 4)],
)
def test_the_weight_splits_a_checks_score(
    monkeypatch, weight: float, combined: list[float], kept: int
) -> None:
    """Vehicles alone keep step 2; weighed in, the held-back events move the pick to step 4."""
    torch.set_num_threads(1)
    drivers = group_by_driver(generate(drivers=4, events_per_driver=6, seed=3, seconds=6.0))
    config = TrainConfig(hidden=8, meta_iters=4, eval_every=2, validation_events_weight=weight)
    events = [e for evs in drivers.values() for e in evs]
    model = build_model("lstm_idm", events, config, init_idm=None, seed=0)
    tasks = make_tasks(drivers, model.config, config.adapt)
    vehicles, later = tasks[:2], tasks[2:]
    scores = {id(vehicles): iter([10.0, 9.0, 12.0]), id(later): iter([5.0, 6.0, 2.0])}
    monkeypatch.setattr(training, "personalized_validation", lambda m, t, *a: next(scores[id(t)]))
    rates = InnerRates(model, config.adapt)
    selection = _Selection(model, rates, vehicles, config, later=later)
    for it in (0, 2, 4):
        selection.check(it)
    selection.keep_best()
    history = selection.history
    assert history["validation"] == list(zip((0, 2, 4), combined, strict=True))
    assert history["validation_groups"] == [(0, 10.0, 5.0), (2, 9.0, 6.0), (4, 12.0, 2.0)]
    assert history["best_iteration"] == kept


def test_training_never_sees_the_held_back_events(synthetic_events, monkeypatch) -> None:
    drivers = group_by_driver(synthetic_events)  # 6 drivers of 12 events
    config = replace(
        TrainConfig(),
        hidden=8,
        pretrain_iters=2,
        meta_iters=2,
        eval_every=1,
        synthetic_drivers=0,
        validation_events_share=0.25,
    )
    seen: dict[str, int] = {}
    pretrain = training.pretrain_with_driver_biases

    def recording(model, batches, *args, **kwargs):
        seen.update({d: b.shape[0] for d, b in batches.items()})
        return pretrain(model, batches, *args, **kwargs)

    monkeypatch.setattr(training, "pretrain_with_driver_biases", recording)
    trained = train_network("lstm_idm", drivers, config, seed=0)
    info = trained.info
    assert sorted(seen) == info["meta_train_drivers"]
    assert all(n == 9 for n in seen.values())  # 12 less the latest 3
    assert info["validation_events_held"] == 3 * len(seen)
    groups = info["meta_validation_groups"]
    assert [g[0] for g in groups] == [0, 1, 2]
    for (_, score), (_, vehicles, later) in zip(info["meta_validation"], groups, strict=True):
        assert score == pytest.approx((vehicles + later) / 2)


def test_the_selection_flags_reach_the_config() -> None:
    from trainer.cli import _train_config, build_parser

    base = ["train", "--events", "e.csv", "--out", "o"]
    flags = "--meta-validation-share 0.3 --validation-events-share 0.2 --validation-events-weight 0"
    flags += " --checkpoint-average always"
    config = _train_config(build_parser().parse_args(base + flags.split()), TrainConfig())
    assert config.meta_validation_share == 0.3 and config.checkpoint_average == "always"
    assert config.validation_events_share == 0.2 and config.validation_events_weight == 0.0
    assert _train_config(build_parser().parse_args(base), TrainConfig()) == TrainConfig()


def test_the_report_gives_both_parts_of_the_curve() -> None:
    from trainer.report import _meta_lines

    def job(vehicles: list[float], later: list[float], kept: int) -> dict:
        groups = [[it, v, w] for it, v, w in zip((0, 25), vehicles, later, strict=True)]
        curve = [[it, (v + w) / 2] for it, v, w in groups]
        return {"family": "lstm_idm", "meta_validation": curve, "meta_best_iteration": kept,
                "meta_validation_groups": groups}  # fmt: skip

    report = {"jobs": [job([10.0, 9.0], [5.0, 6.0], 25), job([12.0, 8.0], [7.0, 4.0], 25)]}
    text = "\n".join(_meta_lines(report))
    assert "- held-out vehicles: 0: 11.00, 25: 8.50" in text
    assert "- held-back later events of meta-train drivers: 0: 6.00, 25: 5.00" in text
    assert "`lstm_idm`: 0: 8.50, 25: 6.75" in text


def test_without_meta_validation_the_last_step_is_kept_and_recorded(synthetic_events) -> None:
    drivers = group_by_driver(synthetic_events)
    config = replace(
        TrainConfig(), hidden=8, pretrain_iters=2, meta_iters=3, synthetic_drivers=0,
        meta_validation_share=0.0,
    )  # fmt: skip
    trained = train_network("lstm_idm", drivers, config, seed=0)
    info = trained.info
    assert info["meta_validation_drivers"] == [] and info["meta_validation"] == []
    assert len(info["meta_train_drivers"]) == len(drivers)
    assert info["meta_best_iteration"] == 3
    assert trained.training_record(seed=0)["meta_trained"] is True
    moved = [not torch.equal(p, trained.pretrained[n]) for n, p in trained.model.named_parameters()]
    assert any(moved)  # the outer loop's last weights, not the pre-trained ones


def test_eval_every_reaches_the_config() -> None:
    from trainer.cli import _train_config, build_parser

    args = ["evaluate", "--events", "e.csv", "--out", "o", "--eval-every", "1000"]
    assert _train_config(build_parser().parse_args(args), TrainConfig()).eval_every == 1000
