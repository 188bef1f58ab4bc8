"""A shift check's query events one by one: MetaFollower personalised against pooled GHR with
the handover, the event where MetaFollower loses most, and both means without it.

The shift's recipe for one seed: the default `TrainConfig` (or `--set field=JSON` overrides, as
`bench.ablation` takes them) trained on every driver of
`--train-events`, each driver of `--test-events` personalised as the service does, GHR with the
handover calibrated on the pooled training events (the evaluation's `ghr_handover` row):

    python -m bench.shift_events --train-events data/zalazone-acc.csv \\
        --test-events data/zalazone-human.csv --seed 0 --out runs/shift-events-s0.json
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from bench.ablation import train_config
from metafollower.backend import to_numpy
from metafollower.events import Event, group_by_driver, read_events
from metafollower.simulate import Batch, rollout, spacing_mse
from trainer.calibrate import Calibration, DEConfig, calibrate
from trainer.report import code_version
from trainer.training import TrainedNetwork, split_support_query, train_network

MOVING_SPEED = 5.0  # m/s: time gaps are read where the follower moves faster than this


@dataclass(frozen=True)
class EventRow:
    driver: str
    event_id: str
    time_gap: float  # s, the observed median where the follower moves
    peak_accel: float  # m/s², the follower's largest speed change over 1 s
    model_peak_accel: float  # m/s², the same of MetaFollower's rollout after the warm-up
    ghr_peak_accel: float
    model_a_max: float  # m/s², the largest IDM a MetaFollower's head gives along the event
    spacing_end: float  # m, observed
    model_end: float  # m, MetaFollower's
    ghr_end: float  # m, GHR's
    model: float  # spacing MSE, m²
    ghr: float


def peak_accel(event: Event, seconds: float = 1.0) -> float:
    """The follower's largest speed change over `seconds`, per second."""
    return _peak(event.follower_speed, event.dt, seconds)


def _peak(speed, dt: float, seconds: float = 1.0) -> float:
    k = round(seconds / dt)
    v = np.asarray(speed, dtype=np.float64)
    return float(((v[k:] - v[:-k]) / (k * dt)).max()) if len(v) > k else float("nan")


def time_gap(event: Event) -> float:
    v, s = np.asarray(event.follower_speed), np.asarray(event.spacing)
    moving = v > MOVING_SPEED
    return float(np.median(s[moving] / v[moving])) if moving.any() else float("nan")


def event_rows(
    trained: TrainedNetwork, ghr: Calibration, test: dict[str, list[Event]], history: int
) -> list[EventRow]:
    adapter = trained.adapter()
    a_index = trained.model.config.param_names.index("a")
    rows = []
    for driver in sorted(test):
        support, query = split_support_query(test[driver])
        params = adapter.personalize(support).params
        batch = Batch.from_events(query)
        ours = trained.model.compiled_net(to_numpy(params)).rollout(batch.numpy())
        theirs = rollout(ghr.law(), batch, warmup=history)
        ours_mse = np.asarray(spacing_mse(ours, batch.numpy()))
        theirs_mse = spacing_mse(theirs, batch).numpy()
        ours_v, theirs_v = np.asarray(ours.follower_speed), theirs.follower_speed.numpy()
        assert ours.params is not None  # an IDM head gives its parameters along the rollout
        ours_a = np.asarray(ours.params)[..., a_index]
        for i, e in enumerate(query):
            end, dt = len(e) - 1, e.dt
            rows.append(
                EventRow(
                    driver=driver,
                    event_id=e.event_id,
                    time_gap=time_gap(e),
                    peak_accel=peak_accel(e),
                    model_peak_accel=_peak(ours_v[i, history : len(e)], dt),
                    ghr_peak_accel=_peak(theirs_v[i, history : len(e)], dt),
                    model_a_max=float(ours_a[i, history : len(e)].max()),
                    spacing_end=float(e.spacing[end]),
                    model_end=float(np.asarray(ours.spacing)[i, end]),
                    ghr_end=float(theirs.spacing[i, end]),
                    model=float(ours_mse[i]),
                    ghr=float(theirs_mse[i]),
                )
            )
    return rows


def summary(rows: list[EventRow]) -> dict[str, object]:
    """Event-pooled means, with and without the event where MetaFollower loses most to GHR."""
    worst = max(rows, key=lambda r: r.model - r.ghr)
    rest = [r for r in rows if r is not worst]
    return {
        "events": len(rows),
        "model": float(np.mean([r.model for r in rows])),
        "ghr": float(np.mean([r.ghr for r in rows])),
        "worst": asdict(worst),
        "model_without_worst": float(np.mean([r.model for r in rest])),
        "ghr_without_worst": float(np.mean([r.ghr for r in rest])),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.shift_events", description=__doc__)
    p.add_argument("--train-events", required=True)
    p.add_argument("--test-events", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="JSON: the summary and every event's row")
    p.add_argument(
        "--set", nargs="*", action="extend", default=[], help="TrainConfig field=JSON value"
    )
    args = p.parse_args(argv)
    version = code_version()  # at the start: the code that runs, not what HEAD is at the end
    torch.set_num_threads(1)
    config = train_config(args.set)
    train = group_by_driver(read_events(args.train_events))
    test = group_by_driver(read_events(args.test_events))
    trained = train_network("lstm_idm", train, config, seed=args.seed)
    pool = Batch.from_events([e for evs in train.values() for e in evs])
    ghr = calibrate(
        "ghr",
        pool,
        warmup=config.history,
        seed=args.seed,
        config=DEConfig(),
        handover=config.handover,
    )
    rows = event_rows(trained, ghr, test, config.history)
    result = summary(rows) | {"seed": args.seed, "set": args.set, **version}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result | {"rows": [asdict(r) for r in rows]}, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
