"""outer_loops: several outer loops from one pre-trained network, their kept weights averaged."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

import trainer.training as training
from metafollower.events import group_by_driver
from trainer.training import TrainConfig, _snapshot, train_network

TOLERANCE = 1e-6  # float32 mean of three tensors against torch's own mean


def small_config(**over) -> TrainConfig:
    base = replace(TrainConfig(), hidden=8, pretrain_iters=2, meta_iters=2, eval_every=1)
    return replace(base, synthetic_drivers=0, **over)


def test_outer_loops_is_checked() -> None:
    with pytest.raises(ValueError, match="outer_loops"):
        TrainConfig(outer_loops=0)


def test_the_kept_weights_are_the_mean_of_the_loops(synthetic_events, monkeypatch) -> None:
    """Three loops, each with its own draws; the model ends at the mean of what each kept, and
    the first loop is the single loop's run to the bit."""
    torch.set_num_threads(1)
    drivers = group_by_driver(synthetic_events)
    kept: list[dict[str, torch.Tensor]] = []
    seeds: list[int] = []
    loop = training._outer_loop

    def recording(*args, seed, rates, **kwargs):
        history = loop(*args, seed=seed, rates=rates, **kwargs)
        seeds.append(seed)
        kept.append(_snapshot(args[1], rates))
        return history

    monkeypatch.setattr(training, "_outer_loop", recording)
    trained = train_network("lstm_idm", drivers, small_config(outer_loops=3), seed=4)
    assert seeds == [4, 1004, 2004]
    info = trained.info
    assert info["meta_best_iteration"] == "soup"
    assert [loop["seed"] for loop in info["outer_loops"]] == seeds
    assert all(len(loop["validation"]) == 3 for loop in info["outer_loops"])
    assert info["meta_validation_soup"] is not None
    final = _snapshot(trained.model, trained.rates)
    for name, value in final.items():
        mean = torch.stack([k[name] for k in kept]).mean(0)
        torch.testing.assert_close(value, mean, atol=TOLERANCE, rtol=0)
    assert any(not torch.equal(kept[0][n], kept[1][n]) for n in final)  # the draws differ

    single = train_network("lstm_idm", drivers, small_config(), seed=4)
    assert single.info["outer_loops"] is None and single.info["meta_validation_soup"] is None
    for name, value in _snapshot(single.model, single.rates).items():
        assert torch.equal(value, kept[0][name])
    record = trained.training_record(seed=4)
    assert record["outer_loops"] == info["outer_loops"]
    best = [loop["best_iteration"] for loop in info["outer_loops"]]
    assert record["meta_trained"] == any(b != 0 for b in best)


def test_the_flag_reaches_the_config() -> None:
    from trainer.cli import _train_config, build_parser

    args = ["train", "--events", "e.csv", "--out", "o", "--outer-loops", "3"]
    assert _train_config(build_parser().parse_args(args), TrainConfig()).outer_loops == 3


def test_the_report_gives_each_loops_step_and_the_means_score() -> None:
    from trainer.report import _meta_lines

    def job(curves: list[list[float]], kept: list[int], soup: float) -> dict:
        loops = [
            {"seed": k, "validation": [[0, a], [25, b]], "best_iteration": s}
            for k, ((a, b), s) in enumerate(zip(curves, kept, strict=True))
        ]
        return {"family": "lstm_idm", "meta_validation": loops[0]["validation"],
                "meta_best_iteration": "soup", "outer_loops": loops,
                "meta_validation_soup": soup}  # fmt: skip

    report = {
        "jobs": [
            job([[10.0, 9.0], [10.0, 8.0]], [25, 25], 8.5),
            job([[7.0, 8.0], [7.0, 6.0]], [0, 25], 7.5),
        ]
    }
    text = "\n".join(_meta_lines(report))
    assert "steps kept per loop: 25, 25; 0, 25." in text
    # kept checks 9 and 7 (median 8), the means 8.5 and 7.5 (median 8); one run lower
    assert "the first loop's kept check 8.00, the mean of the loops 8.00 (lower in 1 of 2" in text
    assert "0 of 2 kept the start" in text


def test_selection_vehicles_counts_the_runs_whose_start_validated_best(tmp_path, capsys) -> None:
    from bench.selection_vehicles import main

    def job(vehicles: list[str], curve: list[float], kept: int | str) -> dict:
        drivers = [f"{v}@ACC-S" for v in vehicles] + [f"{vehicles[0]}@human"]
        return {"family": "lstm_idm", "meta_best_iteration": kept,
                "meta_validation_drivers": drivers,
                "meta_validation": [[25 * i, v] for i, v in enumerate(curve)]}  # fmt: skip

    report = {
        "jobs": [
            job(["A"], [8.0, 9.0, 8.5], 0),  # the start validates best
            job(["A", "B"], [10.0, 9.0, 9.5], 25),  # the loop moved it by −10 %
            job(["B"], [10.0, 8.0, 7.5], 50),
            job(["B"], [10.0, 11.0], "average"),  # the checkpoint mean: left out
            {"family": "lstm", "meta_validation": [[0, 1.0], [25, 2.0]]},
        ]
    }
    path = tmp_path / "r.json"
    path.write_text(json.dumps(report))
    main([str(path)])
    out = capsys.readouterr().out
    assert "3 selecting runs from 1 reports" in out
    assert "| A | 2 | 1 | -1.9 % |" in out  # median of +6.25 % and −10 %
    assert "| B | 2 | 0 | -17.5 % |" in out  # median of −10 % and −25 %
    assert "| A | 1 | 1 |" in out and "| A + B | 1 | 0 |" in out
