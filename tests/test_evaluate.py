import re

import numpy as np
import pytest

from metafollower.events import Event
from trainer.breakdown import band_order, breakdown, worst_shares
from trainer.evaluate import (
    aggregate,
    gains,
    job_keys,
    seeded_vehicle_folds,
    vehicle_folds,
)
from trainer.report import _breakdown_lines, code_version, markdown


def _result(driver: str, scores: list[float]) -> dict:
    return {
        "driver_id": driver,
        "event_ids": [f"{driver}.e{i}" for i in range(len(scores))],
        "spacing_mse": scores,
        "speed_mse": [1.0] * len(scores),
        "collided": [False] * len(scores),
        "adapt_seconds": 0.0,
    }


def _outputs() -> list[dict]:
    # two seeds, a different fold for driver C under each; two query events per driver
    per_seed = {
        0: {"A": [1.0, 1.0], "B": [2.0, 2.0], "C": [3.0, 3.0]},
        1: {"A": [1.0, 1.0], "B": [10.0, 10.0], "C": [3.0, 3.0]},
    }
    start = {0: {"A": [2.0, 2.0], "B": [4.0, 4.0], "C": [2.0, 2.0]}}
    start[1] = start[0]
    out = []
    for seed in (0, 1):
        for fold, drivers in ((0, ["A", "B"]), (1, ["C"])):
            results = {
                "metafollower": [_result(d, per_seed[seed][d]) for d in drivers],
                "metafollower_zero_shot": [_result(d, start[seed][d]) for d in drivers],
            }
            out.append({"seed": seed, "fold": fold, "family": "lstm_idm", "results": results})
    return out


def test_driver_median_is_over_drivers_and_query_events_are_counted_once() -> None:
    rows, fold_rows, per_driver = aggregate(_outputs(), ["metafollower_zero_shot", "metafollower"])
    row = next(r for r in rows if r["model"] == "metafollower")
    # per driver, over its query events and both seeds: A 1, B (2+2+10+10)/4 = 6, C 3
    assert per_driver["metafollower"] == {"A": 1.0, "B": 6.0, "C": 3.0}
    assert row["spacing_mse_driver_median"] == 3.0  # over (driver, seed) records it is 2.5
    assert row["spacing_mse"] == pytest.approx(np.mean([1, 1, 2, 2, 3, 3, 1, 1, 10, 10, 3, 3]))
    assert row["query_events"] == 6 and row["seeds"] == 2 and row["scored_rollouts"] == 12
    assert row["drivers"] == 3
    seed1_fold0 = next(
        r for r in fold_rows if r["model"] == "metafollower" and (r["seed"], r["fold"]) == (1, 0)
    )
    assert seed1_fold0["query_events"] == 4 and seed1_fold0["seeds"] == 1
    assert seed1_fold0["spacing_mse_driver_median"] == pytest.approx(5.5)  # A 1, B 10


def test_gain_over_the_start_by_mean_and_driver_median() -> None:
    rows, _, per_driver = aggregate(_outputs(), ["metafollower_zero_shot", "metafollower"])
    (g,) = gains(rows, per_driver)
    assert (g["model"], g["start"]) == ("metafollower", "metafollower_zero_shot")
    assert g["start_spacing_mse"] == pytest.approx(8 / 3)  # A 2, B 4, C 2
    assert g["change_mean"] == pytest.approx(g["spacing_mse"] / (8 / 3) - 1)
    assert g["start_spacing_mse_driver_median"] == 2.0
    assert g["change_driver_median"] == pytest.approx(3.0 / 2.0 - 1)
    # per driver: A 1/2, B 6/4, C 3/2 → improved only A
    assert g["per_driver_ratio_median"] == pytest.approx(1.5)
    assert (g["drivers_improved"], g["drivers"]) == (1, 3)


def _drivers(vehicles: int) -> dict[str, list[Event]]:
    ev = Event("x", "e", 0.1, np.ones(3), np.ones(3), np.ones(3), np.zeros(3))
    return {f"CAR{v}@{c}": [ev] for v in range(vehicles) for c in ("ACC-S", "ACC-L")}


def test_each_seed_draws_its_own_partition() -> None:
    drivers = _drivers(10)
    splits = seeded_vehicle_folds(drivers, 5, [0, 1, 2])
    assert len(splits) == 15 and len({s.key for s in splits}) == 15
    partitions = {}
    for seed in (0, 1, 2):
        folds = [s for s in splits if s.seed == seed]
        held = [v for s in folds for v in s.test_vehicles]
        assert sorted(held) == sorted(f"CAR{v}" for v in range(10))  # each vehicle once
        assert all(not set(s.train) & set(s.test) for s in folds)
        partitions[seed] = {frozenset(s.test_vehicles) for s in folds}
    assert partitions[0] != partitions[1] != partitions[2] != partitions[0]
    assert [s.test_vehicles for s in splits[:5]] == [
        s.test_vehicles for s in vehicle_folds(drivers, 5, seed=0)
    ]
    quick = seeded_vehicle_folds(drivers, 5, [0, 1], first=1)
    assert [(s.seed, s.fold) for s in quick] == [(0, 0), (1, 0)]


def test_jobs_run_each_seed_on_its_own_folds() -> None:
    splits = seeded_vehicle_folds(_drivers(4), 2, [0, 1])
    keys = job_keys(splits, [0, 1], ["classical", "lstm_idm"])
    assert len(keys) == 2 * 2 * 2
    assert all(key[0] == seed for key, _, seed in keys)
    shared = [s for s in splits if s.seed == 0]
    for s in shared:
        s.seed = None  # a split shared by every seed (a transfer) runs under each
    keys = job_keys(shared, [0, 1], ["classical"])
    assert sorted((k, seed) for k, _, seed in keys) == [
        ((None, 0), 0),
        ((None, 0), 1),
        ((None, 1), 0),
        ((None, 1), 1),
    ]


def test_report_states_code_data_seeds_and_gains(tmp_path) -> None:
    outputs = _outputs()
    models = ["metafollower_zero_shot", "metafollower"]
    rows, fold_rows, per_driver = aggregate(outputs, models)
    code = code_version()
    assert code["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", code["commit"])
    assert code_version(tmp_path) == {"commit": None, "dirty": None}
    report = {
        "title": "t",
        "command": "python -m trainer evaluate",
        "split_kind": "k",
        "data": {"source": "x.csv", "hash": "ab" * 32, "drivers": 3, "events": 18},
        "commit": "c" * 40,
        "dirty": True,
        "machine": {"cores": 2},
        "seeds": [0, 1],
        "wall_seconds": 60.0,
        "workers": 2,
        "rows": rows,
        "fold_rows": fold_rows,
        "gains": gains(rows, per_driver),
        "split": [
            {
                "seed": seed,
                "fold": 0,
                "test_vehicles": [f"V{seed}"],
                "test_drivers": ["A"],
                "support_events": 1,
                "query_events": 2,
            }
            for seed in (0, 1)
        ],
    }
    md = markdown(report)
    assert "commit `" + "c" * 40 + "` with uncommitted changes" in md
    assert "ab" * 32 in md
    assert "6 distinct query events per model, each scored once per seed (2 seeds: 0, 1)" in md
    assert "| `metafollower` | `metafollower_zero_shot` | 2.67 → " in md
    assert "- seed 0, fold 0: test vehicles V0" in md and "- seed 1, fold 0: test vehicles V1" in md


def _query_event(driver: str, name: str, spacing: float, speed: float) -> Event:
    n = 5
    s, v = np.full(n, spacing), np.full(n, speed)
    return Event(driver, name, 0.1, s, v, v.copy(), np.zeros(n))


def test_breakdown_groups_by_condition_and_time_gap_and_weighs_the_worst() -> None:
    # A@ACC-S at 1.5 s, B@ACC-L at 4.5 s, C@human crawling at 2 m/s; two events each
    drivers = {"A@ACC-S": (15.0, 10.0), "B@ACC-L": (45.0, 10.0), "C@human": (10.0, 2.0)}
    events = [_query_event(d, f"{d}.e{i}", s, v) for d, (s, v) in drivers.items() for i in range(2)]
    scores = {"idm": {"A@ACC-S": [2.0, 2.0], "B@ACC-L": [40.0, 0.0], "C@human": [4.0, 4.0]}}
    scores["metafollower"] = {"A@ACC-S": [1.0, 1.0], "B@ACC-L": [30.0, 30.0], "C@human": [1.0, 3.0]}
    outputs = [
        {
            "seed": 0,
            "fold": 0,
            "results": {m: [_result(d, v) for d, v in by.items()] for m, by in scores.items()},
        }
    ]
    got = breakdown(outputs, events, ["idm", "metafollower"])
    cond = got["by_condition"]
    assert cond["events"] == {"ACC-S": 2, "ACC-L": 2, "human": 2}
    assert cond["rows"]["metafollower"] == {"ACC-S": 1.0, "ACC-L": 30.0, "human": 2.0}
    gaps = got["by_time_gap"]
    assert gaps["events"] == {"1–2 s": 2, "≥ 4 s": 2, "slow (≤ 5 m/s)": 2}
    assert gaps["rows"]["idm"] == {"1–2 s": 2.0, "≥ 4 s": 20.0, "slow (≤ 5 m/s)": 4.0}
    assert set(gaps["events"]) <= set(band_order())
    # 6 rollouts: the worst 1 % and 5 % are both its single worst one
    assert got["worst_shares"]["idm"]["worst_1pct"] == pytest.approx(40 / 52)
    assert got["worst_shares"]["metafollower"]["worst_5pct"] == pytest.approx(30 / 66)
    assert worst_shares(list(range(1, 101)))["worst_5pct"] == pytest.approx(490 / 5050)
    md = _breakdown_lines({"breakdown": got})
    assert "| model | ACC-L (2) | ACC-S (2) | human (2) |" in md
    assert "| `metafollower` | 30.00 (1.50) | 1.00 (0.50) | 2.00 (0.50) |" in md
    assert any("`idm` 77 % / 77 %" in line for line in md)
