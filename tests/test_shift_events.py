"""bench.shift_events: per-event rows of a shift check and the means without its worst event."""

from dataclasses import replace

import numpy as np
import pytest

from bench.shift_events import EventRow, event_rows, peak_accel, summary, time_gap
from metafollower.events import Event, group_by_driver
from metafollower.simulate import Batch
from trainer.calibrate import DEConfig, calibrate
from trainer.training import TrainConfig, split_support_query, train_network


def _event(speed: np.ndarray, spacing: float = 20.0) -> Event:
    n = len(speed)
    return Event("d", "e", 0.1, np.full(n, spacing), speed, speed, np.zeros(n))


def test_peak_accel_is_the_largest_speed_change_over_one_second() -> None:
    speed = np.r_[np.full(20, 10.0), 10.0 + 0.3 * np.arange(1, 11), np.full(20, 13.0)]
    assert peak_accel(_event(speed)) == pytest.approx(3.0)
    assert peak_accel(_event(np.full(30, 8.0))) == 0.0


def test_time_gap_reads_only_where_the_follower_moves() -> None:
    speed = np.r_[np.full(10, 1.0), np.full(10, 10.0)]
    assert time_gap(_event(speed, spacing=15.0)) == pytest.approx(1.5)
    assert np.isnan(time_gap(_event(np.full(10, 2.0))))


def _row(driver: str, model: float, ghr: float) -> EventRow:
    return EventRow(driver, f"{driver}-{model}", 1.0, *[1.0] * 4, 10.0, 10.0, 10.0, model, ghr)


def test_summary_drops_the_event_where_the_model_loses_most() -> None:
    rows = [_row("a", 2.0, 3.0), _row("a", 100.0, 40.0), _row("b", 4.0, 5.0)]
    s = summary(rows)
    assert s["events"] == 3 and s["worst"]["model"] == 100.0
    assert s["model"] == pytest.approx(106 / 3) and s["ghr"] == pytest.approx(16.0)
    assert s["model_without_worst"] == pytest.approx(3.0)
    assert s["ghr_without_worst"] == pytest.approx(4.0)


def test_event_rows_cover_every_query_event_of_the_test_drivers(synthetic_events) -> None:
    drivers = group_by_driver(synthetic_events)
    names = sorted(drivers)
    train = {d: drivers[d] for d in names[:4]}
    test = {d: drivers[d] for d in names[4:]}
    config = replace(
        TrainConfig(), hidden=8, pretrain_iters=3, meta_iters=2, eval_every=1, synthetic_drivers=0
    )
    trained = train_network("lstm_idm", train, config, seed=0)
    pool = Batch.from_events([e for evs in train.values() for e in evs])
    ghr = calibrate("ghr", pool, warmup=config.history, seed=0, config=DEConfig(5, 3))
    rows = event_rows(trained, ghr, test, config.history)
    queries = [e.event_id for d in sorted(test) for e in split_support_query(test[d])[1]]
    assert [r.event_id for r in rows] == queries
    assert all(np.isfinite(r.model) and r.model >= 0 and np.isfinite(r.ghr) for r in rows)
    lo, hi = trained.model.config.bounds["a"]  # the head's a, in m/s², inside its bounds
    assert all(lo <= r.model_a_max <= hi and np.isfinite(r.model_peak_accel) for r in rows)
    by_id = {(d, e.event_id): e for d in test for e in test[d]}
    assert all(r.peak_accel == peak_accel(by_id[r.driver, r.event_id]) for r in rows)
    assert all(r.model_peak_accel <= 5.0 for r in rows)  # simulated, no warm-up's observed noise
