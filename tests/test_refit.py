"""refit: meta-validation picks the outer step, a run on every driver stops at it."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

import trainer.training as training
from metafollower.events import group_by_driver
from trainer.training import TrainConfig, _snapshot, train_network


def small_config(**over) -> TrainConfig:
    base = replace(TrainConfig(), hidden=8, pretrain_iters=2, meta_iters=4, eval_every=1)
    return replace(base, synthetic_drivers=0, **over)


@pytest.mark.parametrize(
    "over",
    [
        {"refit": True, "meta_validation_share": 0.0},  # nothing to choose the step on
        {"refit": True, "outer_loops": 2},
        {"refit": True, "checkpoint_average": "always"},
        {"meta_stop_at": 5, "meta_iters": 4},
        {"meta_stop_at": 2, "first_order": False},
        {"refit_pretraining": "selecting"},  # without refit there is no second run
    ],
)
def test_refit_and_stop_are_checked(over) -> None:
    with pytest.raises(ValueError, match=r"refit|meta_stop_at"):
        TrainConfig(**over)


def test_a_stop_is_that_step_of_the_full_schedule(synthetic_events, monkeypatch) -> None:
    """Stopping at step 2 of 4 gives the weights the 4-step run had at step 2, to the bit
    (the same draws and learning-rate schedule), not a 2-step run's."""
    torch.set_num_threads(1)
    drivers = group_by_driver(synthetic_events)
    seen: dict[int, dict[str, torch.Tensor]] = {}
    check = training._Selection.check

    def recording(self, it: int) -> None:
        seen[it] = _snapshot(self.model, self.rates)
        check(self, it)

    monkeypatch.setattr(training._Selection, "check", recording)
    config = small_config(meta_validation_share=0.0)
    full = train_network("lstm_idm", drivers, config, seed=3)
    at_two = seen[2]
    stopped = train_network("lstm_idm", drivers, replace(config, meta_stop_at=2), seed=3)
    assert stopped.info["meta_best_iteration"] == 2 and full.info["meta_best_iteration"] == 4
    final = _snapshot(stopped.model, stopped.rates)
    assert all(torch.equal(final[n], at_two[n]) for n in final)
    short = train_network("lstm_idm", drivers, replace(config, meta_iters=2), seed=3)
    assert any(not torch.equal(v, _snapshot(short.model, short.rates)[n]) for n, v in final.items())


def test_refit_trains_every_driver_and_stops_where_selection_kept(synthetic_events) -> None:
    torch.set_num_threads(1)
    drivers = group_by_driver(synthetic_events)
    selecting = train_network("lstm_idm", drivers, small_config(), seed=5)
    refit = train_network("lstm_idm", drivers, small_config(refit=True), seed=5)
    info = refit.info
    step = selecting.info["meta_best_iteration"]
    assert info["refit"]["kept_step"] == step == info["meta_best_iteration"]
    assert info["refit"]["validation"] == selecting.info["meta_validation"]
    assert info["refit"]["validation_drivers"] == selecting.info["meta_validation_drivers"] != []
    assert info["meta_validation_drivers"] == [] and info["meta_validation"] == []
    assert info["meta_train_drivers"] == sorted(drivers)
    # the second run is the plain no-validation run stopped at that step
    direct = small_config(meta_validation_share=0.0, meta_stop_at=step)
    same = train_network("lstm_idm", drivers, direct, seed=5)
    mine, theirs = _snapshot(refit.model, refit.rates), _snapshot(same.model, same.rates)
    assert all(torch.equal(mine[n], theirs[n]) for n in mine)
    record = refit.training_record(seed=5)
    assert record["refit"]["kept_step"] == step
    assert record["meta_trained"] == (step != 0)


def test_refit_can_keep_the_selecting_runs_pretraining(synthetic_events) -> None:
    """`refit_pretraining="selecting"`: the second run pre-trains on nothing; it starts MAML
    from the selecting run's pre-trained network, every driver a task."""
    torch.set_num_threads(1)
    drivers = group_by_driver(synthetic_events)
    selecting = train_network("lstm_idm", drivers, small_config(), seed=5)
    config = small_config(refit=True, refit_pretraining="selecting")
    refit = train_network("lstm_idm", drivers, config, seed=5)
    assert refit.info["refit"]["kept_step"] == selecting.info["meta_best_iteration"]
    assert refit.info["meta_train_drivers"] == sorted(drivers)
    assert refit.info["pretrain_seconds"] == 0.0 and refit.pooled_idm == selecting.pooled_idm
    assert all(torch.equal(refit.pretrained[n], p) for n, p in selecting.pretrained.items())
    on_all = train_network("lstm_idm", drivers, small_config(refit=True), seed=5)
    assert any(not torch.equal(on_all.pretrained[n], p) for n, p in selecting.pretrained.items())
    # two outer steps from that start move the weights; the start itself stays the selecting run's
    stop = small_config(meta_validation_share=0.0, meta_stop_at=2)
    moved = train_network("lstm_idm", drivers, stop, seed=5, pretrained_from=selecting)
    assert moved.info["meta_best_iteration"] == 2
    assert any(not torch.equal(p, moved.pretrained[n]) for n, p in moved.model.named_parameters())
    assert all(torch.equal(moved.pretrained[n], p) for n, p in selecting.pretrained.items())


def test_the_report_says_what_the_refit_pretrained_on() -> None:
    from trainer.report import _refit_lines

    assert _refit_lines([{"refit": None}]) == []
    plain = " ".join(_refit_lines([{"refit": {"kept_step": 50, "pretraining": "all"}}]))
    kept = " ".join(_refit_lines([{"refit": {"kept_step": 50, "pretraining": "selecting"}}]))
    assert "held-out ones included" in plain and "pre-trained network" not in plain
    assert "selecting run's pre-trained network" in kept
