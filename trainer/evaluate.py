"""The paper's comparison on real data: classical and learned models, vehicle-held-out folds.

Every model sees the same support events of a test driver (its earliest third) and is scored
on the same query events (the rest) by closed-loop spacing MSE.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from metafollower.adapt import Params, apply_delta
from metafollower.backend import to_numpy
from metafollower.events import Event
from metafollower.inference import Weights, settle
from metafollower.model import CarFollower, ModelKind, equilibrium_gap_of, static_params
from metafollower.simulate import Batch, Rollout, rollout, spacing_mse, speed_mse
from trainer.breakdown import breakdown
from trainer.calibrate import DEConfig, calibrate
from trainer.training import (
    TrainConfig,
    build_model,
    finetune,
    pretrain,
    split_support_query,
    train_network,
)

MODEL_NAMES = (
    "ghr",
    "idm",
    "ghr_handover",
    "idm_handover",
    "idm_per_driver",
    "lstm_scratch",
    "lstm_pretrained",
    "lstm_finetune",
    "lstm_maml_zero_shot",
    "lstm_maml",
    "lstm_idm_pretrained",
    "lstm_idm_finetune",
    "metafollower_zero_shot",
    "metafollower",
    "lstm_maml_unguarded",
    "metafollower_unguarded",
)
MODEL_LABELS = {
    "ghr": "GHR (pooled)",
    "idm": "IDM (pooled)",
    "ghr_handover": "GHR (pooled), with MetaFollower's handover",
    "idm_handover": "IDM (pooled), with MetaFollower's handover",
    "idm_per_driver": "IDM per driver",
    "lstm_scratch": "LSTM, no pre-train",
    "lstm_pretrained": "LSTM, pre-trained, no adaptation",
    "lstm_finetune": "LSTM, pre-train + fine-tune",
    "lstm_maml_zero_shot": "LSTM + MAML, meta-init, no adaptation",
    "lstm_maml": "LSTM + MAML",
    "lstm_idm_pretrained": "LSTM-IDM, pre-trained, no adaptation",
    "lstm_idm_finetune": "LSTM-IDM, pre-train + fine-tune",
    "metafollower_zero_shot": "LSTM-IDM + MAML, meta-init, no adaptation (zero-shot)",
    "metafollower": "**LSTM-IDM + MAML (MetaFollower)**",
    "lstm_maml_unguarded": "LSTM + MAML, every delta applied (no guard)",
    "metafollower_unguarded": "MetaFollower, every delta applied (no guard)",
}
# The MAML rows scored with the adapted weights whatever the guard decided (its ablation).
UNGUARDED = {"lstm_maml": "lstm_maml_unguarded", "metafollower": "metafollower_unguarded"}
# Work is split into independent jobs per (seed, fold, family) so two cores can share it.
FAMILIES = {
    "classical": ("ghr", "idm", "ghr_handover", "idm_handover", "idm_per_driver", "lstm_scratch"),
    "lstm": ("lstm_finetune", "lstm_maml"),
    "lstm_idm": ("lstm_idm_finetune", "metafollower"),
}  # a network family's two rows: (pre-train + fine-tune, MAML)
# Their starts, scored on the query events without adaptation: (pre-trained, meta-init).
STARTS = {
    "lstm": ("lstm_pretrained", "lstm_maml_zero_shot"),
    "lstm_idm": ("lstm_idm_pretrained", "metafollower_zero_shot"),
}
# Each adapted row against the parameters it adapts from.
ADAPTED_FROM = {
    adapted: start
    for kind in STARTS
    for adapted, start in zip(FAMILIES[kind], STARTS[kind], strict=True)
}


@dataclass(frozen=True)
class EvalConfig:
    train: TrainConfig = field(default_factory=TrainConfig)
    pooled_de: DEConfig = field(default_factory=DEConfig)
    # per-driver IDM sees what personalisation sees: the newest support events, at most 24
    driver_de: DEConfig = field(default_factory=lambda: DEConfig(maxiter=60, max_events=24))

    def to_dict(self) -> dict[str, Any]:
        return {
            "train": self.train.to_dict(),
            "pooled_de": asdict(self.pooled_de),
            "driver_de": asdict(self.driver_de),
        }


QUICK = EvalConfig(
    train=TrainConfig(
        pretrain_iters=60, meta_iters=8, eval_every=4, scratch_iters=30, finetune_steps=10
    ),
    pooled_de=DEConfig(maxiter=25, max_events=150),
    driver_de=DEConfig(maxiter=20, max_events=32),
)


def preset(*, quick: bool) -> EvalConfig:
    """The two training presets every command starts from: the full settings, or `--quick`."""
    return QUICK if quick else EvalConfig()


@dataclass
class Split:
    """One train/test partition of the drivers (a fold, or a transfer between two files).

    `seed` is the seed whose partition this fold belongs to; None: the same split for every
    seed (a transfer)."""

    fold: int
    train: dict[str, list[Event]]
    test: dict[str, list[Event]]
    test_vehicles: list[str]
    seed: int | None = None

    @property
    def key(self) -> tuple[int | None, int]:
        return self.seed, self.fold


def vehicle_of(driver_id: str) -> str:
    """Drivers named VEHICLE@CONDITION share a vehicle; others are their own vehicle."""
    return driver_id.split("@", 1)[0]


def vehicle_folds(drivers: dict[str, list[Event]], k: int, seed: int) -> list[Split]:
    """k folds over vehicles: every condition of a test vehicle is held out together."""
    vehicles = sorted({vehicle_of(d) for d in drivers})
    if len(vehicles) < 2:
        raise ValueError("vehicle-held-out folds need at least two vehicles")
    k = min(k, len(vehicles))
    order = np.random.default_rng(seed).permutation(len(vehicles))
    splits = []
    for fold, idx in enumerate(np.array_split(order, k)):
        held = sorted(vehicles[i] for i in idx)
        splits.append(
            Split(
                fold=fold,
                train={d: e for d, e in drivers.items() if vehicle_of(d) not in held},
                test={d: e for d, e in drivers.items() if vehicle_of(d) in held},
                test_vehicles=held,
                seed=seed,
            )
        )
    return splits


def seeded_vehicle_folds(
    drivers: dict[str, list[Event]], k: int, seeds: Sequence[int], *, first: int | None = None
) -> list[Split]:
    """Each seed's own k-fold partition (its first `first` folds if given)."""
    return [s for seed in seeds for s in vehicle_folds(drivers, k, seed)[:first]]


def job_keys(
    splits: Sequence[Split], seeds: Sequence[int], families: Sequence[str]
) -> list[tuple[tuple[int | None, int], str, int]]:
    """(split key, family, seed) of every job: a seed runs on its own partition's folds and on
    the splits shared by all seeds."""
    return [
        (s.key, f, seed)
        for seed in seeds
        for s in splits
        if s.seed is None or s.seed == seed
        for f in families
    ]


@dataclass
class DriverResult:
    driver_id: str
    event_ids: list[str]
    spacing_mse: list[float]
    speed_mse: list[float]
    collided: list[bool]
    adapt_seconds: float


Scores = tuple[list[float], list[float], list[bool]]


def _score(result: Rollout, query: Batch) -> Scores:
    return (
        spacing_mse(result, query).tolist(),
        speed_mse(result, query).tolist(),
        result.collided.tolist(),
    )


def _net_score(model: CarFollower, params: dict[str, torch.Tensor], query: Batch) -> Scores:
    """Closed-loop scores on the compiled loop (torch's numbers within the kernel tests')."""
    arrays = query.numpy()
    result = model.compiled_net(to_numpy(params)).rollout(arrays)
    return (
        spacing_mse(result, arrays).tolist(),
        speed_mse(result, arrays).tolist(),
        np.asarray(result.collided).tolist(),
    )


@dataclass
class _Job:
    """What one job's model families share: the split's tensors and the result records."""

    split: Split
    config: EvalConfig
    seed: int
    train_events: list[Event]
    pool: Batch
    test: dict[str, tuple[Batch, Batch]]  # driver → (support, query)
    results: dict[str, list[DriverResult]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def record(self, name: str, driver: str, scores: Scores, seconds: float) -> None:
        ids = [e.event_id for e in split_support_query(self.split.test[driver])[1]]
        spacing, speed, collided = scores
        self.results.setdefault(name, []).append(
            DriverResult(driver, ids, spacing, speed, collided, seconds)
        )


def run_job(
    split: Split, family: str, config: EvalConfig, seed: int, progress: bool = False
) -> dict[str, Any]:
    """Train and score one family of models on one split; returns per-driver results."""
    torch.manual_seed(seed)
    train_events = [e for evs in split.train.values() for e in evs]
    test = {
        d: (Batch.from_events(support), Batch.from_events(query))
        for d, (support, query) in ((d, split_support_query(evs)) for d, evs in split.test.items())
    }
    job = _Job(split, config, seed, train_events, Batch.from_events(train_events), test)
    started = time.perf_counter()
    if family == "classical":
        _classical(job)
    else:
        _network(job, "lstm" if family == "lstm" else "lstm_idm", progress=progress)
    job.info["seconds"] = time.perf_counter() - started
    return {
        "fold": split.fold,
        "seed": seed,
        "family": family,
        "info": job.info,
        "results": {name: [asdict(r) for r in rs] for name, rs in job.results.items()},
    }


def _classical(job: _Job) -> None:
    """GHR and IDM pooled over the training drivers, as published and with MetaFollower's
    handover (calibrated with it: the same closed-loop start as the network's); IDM per
    driver; LSTM from scratch."""
    tc, warmup = job.config.train, job.config.train.history
    pooled_de, seed = job.config.pooled_de, job.seed
    pooled = {
        f"{kind}{suffix}": calibrate(
            kind, job.pool, warmup=warmup, seed=seed, config=pooled_de, handover=tau
        )
        for suffix, tau in (("", 0.0), ("_handover", tc.handover))
        for kind in ("ghr", "idm")
    }
    job.info.update({f"{name}_params": law.params for name, law in pooled.items()})
    for driver, (support, query) in job.test.items():
        for name, law in pooled.items():
            job.record(name, driver, _score(rollout(law.law(), query, warmup=warmup), query), 0.0)
        t0 = time.perf_counter()
        de = job.config.driver_de
        own = calibrate(
            "idm", _latest(support, de.max_events), warmup=warmup, seed=job.seed, config=de
        )
        seconds = time.perf_counter() - t0
        job.record(
            "idm_per_driver",
            driver,
            _score(rollout(own.law(), query, warmup=warmup), query),
            seconds,
        )
        t0 = time.perf_counter()
        scratch = build_model("lstm", job.train_events, tc, init_idm=None, seed=job.seed)
        pretrain(
            scratch,
            _latest(support, tc.adapt.max_events),
            tc,
            seed=job.seed,
            iters=tc.scratch_iters,
            lr=tc.scratch_lr,
        )
        seconds = time.perf_counter() - t0
        job.record(
            "lstm_scratch",
            driver,
            _net_score(scratch, dict(scratch.named_parameters()), query),
            seconds,
        )


def _network(job: _Job, kind: ModelKind, *, progress: bool) -> None:
    """One network kind: the training recipe, fine-tune per test driver from the pre-trained
    weights; then personalise from the meta-trained start as the service does."""
    tc, seed = job.config.train, job.seed
    trained = train_network(
        kind, job.split.train, tc, seed=seed, pooled_de=job.config.pooled_de, progress=progress
    )
    job.info.update(trained.info)
    if trained.pooled_idm is not None:
        job.info["idm_params"] = trained.pooled_idm
    model, adapt_config = trained.model, trained.config.adapt
    finetuned_name, maml_name = FAMILIES[kind]
    _record_start(job, STARTS[kind][0], model, trained.pretrained)
    for driver, (support, query) in job.test.items():
        t0 = time.perf_counter()
        fast = finetune(
            model,
            trained.pretrained,
            _latest(support, adapt_config.max_events),
            steps=tc.finetune_steps,
            lr=tc.finetune_lr,
        )
        job.record(finetuned_name, driver, _net_score(model, fast, query), time.perf_counter() - t0)
    adapter = trained.adapter()
    meta_init = adapter.start
    _record_start(job, STARTS[kind][1], model, meta_init)
    activated = 0
    guard, settled, at_bound = [], [], []
    for driver, (_, query) in job.test.items():
        support_events = split_support_query(job.split.test[driver])[0]
        outcome = adapter.personalize(support_events)
        activated += outcome.activated
        scores = _net_score(model, outcome.params, query)
        job.record(maml_name, driver, scores, outcome.duration_s)
        # the guard's decision against the query outcome: the delta's score, applied or not
        adapted = apply_delta(meta_init, outcome.delta)
        unguarded = scores if outcome.activated else _net_score(model, adapted, query)
        job.record(UNGUARDED[maml_name], driver, unguarded, outcome.duration_s)
        guard.append(
            {
                "driver": driver,
                "activated": outcome.activated,
                "start": float(np.mean(_net_score(model, meta_init, query)[0])),
                "adapted": float(np.mean(unguarded[0])),
            }
        )
        if kind == "lstm_idm":
            settled.append(_settled_gaps(model, meta_init, outcome.params, driver, job))
            at_bound.append(steps_at_bounds(model, outcome.params, query))
    job.info["deltas_activated"] = f"{activated}/{len(job.test)}"
    if at_bound:  # share of query-rollout steps with a head parameter at its bound
        names = model.config.param_names
        total = sum(n for n, _ in at_bound)
        job.info["steps_at_bound"] = {
            name: float(sum(c[j] for _, c in at_bound) / max(total, 1))
            for j, name in enumerate(names)
        }
    job.info["guard"] = guard
    if settled:
        job.info["settled"] = settled


BOUND_MARGIN = 0.01  # of a parameter's span: "at its bound" (the sigmoid's flat tails)


def steps_at_bounds(model: CarFollower, params: Params, query: Batch) -> tuple[int, np.ndarray]:
    """(closed-loop steps, per-parameter count of steps within BOUND_MARGIN of a bound)."""
    arrays = query.numpy()
    result = model.compiled_net(to_numpy(params)).rollout(arrays)
    lo, hi = (np.array(x) for x in zip(*model.config.bounds.values(), strict=True))
    p = np.asarray(result.params)[..., result.warmup :, :]  # [E, T', P]
    mask = np.asarray(arrays.mask)[..., result.warmup :]
    margin = BOUND_MARGIN * (hi - lo)
    near = (p <= lo + margin) | (p >= hi - margin)
    return int(mask.sum()), (near & mask[..., None]).sum((0, 1))


SETTLE_SPEEDS = (10.0, 20.0, 25.0)  # m/s: where the report compares settled and observed gaps


def _settled_gaps(
    model: CarFollower, meta_init: Params, params: Params, driver: str, job: _Job
) -> dict[str, Any]:
    """A driver's settled gaps behind a steady leader, population and personal, beside the
    time gaps observed in its support events (the data adaptation saw)."""
    out: dict[str, Any] = {"driver": driver}
    observed = observed_time_gaps(split_support_query(job.split.test[driver])[0], SETTLE_SPEEDS)
    for v in SETTLE_SPEEDS:
        start = equilibrium_gap_of(model, meta_init, v)  # from the population's gap
        start = start if math.isfinite(start) else 5.0 + 2.5 * v
        own = settle(model, Weights.of(params), speed=v, start_gap=start)
        out[f"gap_{v:g}"] = own.gap
        out[f"drift_{v:g}"] = own.drift
        out[f"population_gap_{v:g}"] = equilibrium_gap_of(model, meta_init, v)
        out[f"observed_time_gap_{v:g}"] = observed.get(v)
    out["static_params"] = static_params(model, params)
    return out


def observed_time_gaps(events: Sequence[Event], speeds: Sequence[float]) -> dict[float, float]:
    """Median spacing / speed of near-steady samples (|dv| < 0.5 m/s) within ±2.5 m/s of each
    speed; a speed the events never drove near is left out."""
    s = np.concatenate([e.spacing for e in events])
    v = np.concatenate([e.follower_speed for e in events])
    dv = np.abs(np.concatenate([e.relative_speed for e in events]))
    out = {}
    for speed in speeds:
        near = (np.abs(v - speed) < 2.5) & (dv < 0.5) & (v > 1.0)
        if near.sum() >= 20:
            out[speed] = float(np.median(s[near] / v[near]))
    return out


def _record_start(job: _Job, name: str, model: CarFollower, params: dict[str, torch.Tensor]):
    """Score the parameters an adaptation starts from on every test driver, unadapted."""
    for driver, (_, query) in job.test.items():
        job.record(name, driver, _net_score(model, params, query), 0.0)


def _latest(batch: Batch, n: int) -> Batch:
    """The last n events of a batch (a driver's most recent support events)."""
    return batch if batch.shape[0] <= n else batch.index(slice(batch.shape[0] - n, None))


# -- running the jobs ------------------------------------------------------------------

_WORKER_SPLITS: dict[tuple[int | None, int], Split] = {}


def _init_worker(splits: list[Split]) -> None:
    torch.set_num_threads(1)  # jobs are overhead-bound: one core each beats shared threads
    _WORKER_SPLITS.update({s.key: s for s in splits})


def _worker(
    key: tuple[int | None, int], family: str, config: EvalConfig, seed: int
) -> dict[str, Any]:
    return run_job(_WORKER_SPLITS[key], family, config, seed)


def run_jobs(
    splits: list[Split],
    config: EvalConfig,
    seeds: Sequence[int],
    *,
    jobs: int,
    families: Sequence[str],
    checkpoint: Path | None = None,
) -> list[dict[str, Any]]:
    work = job_keys(splits, seeds, families)
    # Seed by seed (an interrupted run has whole seeds), the longest jobs of each first.
    work.sort(key=lambda w: (w[2], w[1] == "classical"))
    outputs: list[dict[str, Any]] = []
    done = _load_checkpoints(checkpoint, config, work) if checkpoint else {}
    outputs += done.values()
    work = [w for w in work if _job_name(*w) not in done]

    def keep(out: dict[str, Any], w: tuple[Any, str, int]) -> None:
        outputs.append(out)
        if checkpoint is not None:  # a finished job survives an interrupted evaluation
            path = checkpoint / f"{_job_name(*w)}.json"
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(json.dumps({"config": config.to_dict(), "output": out}, default=float))
            tmp.replace(path)

    if jobs <= 1:
        by_key = {s.key: s for s in splits}
        for w in tqdm(work, desc="evaluate", unit="job"):
            keep(run_job(by_key[w[0]], w[1], config, w[2], progress=True), w)
        return outputs
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(splits,),
    ) as pool:
        futures = {pool.submit(_worker, w[0], w[1], config, w[2]): w for w in work}
        for fut in tqdm(as_completed(futures), total=len(futures), desc="evaluate", unit="job"):
            keep(fut.result(), futures[fut])
    return outputs


def _job_name(key: tuple[int | None, int], family: str, seed: int) -> str:
    split_seed, fold = key
    return f"split{'all' if split_seed is None else split_seed}-fold{fold}-{family}-seed{seed}"


def _load_checkpoints(
    directory: Path, config: EvalConfig, work: Sequence[tuple[Any, str, int]]
) -> dict[str, dict[str, Any]]:
    """Finished jobs of an earlier run with the same configuration (others are run again)."""
    directory.mkdir(parents=True, exist_ok=True)
    wanted = json.loads(json.dumps(config.to_dict(), default=float))
    found = {}
    for w in work:
        path = directory / f"{_job_name(*w)}.json"
        if path.exists():
            saved = json.loads(path.read_text())
            if saved["config"] == wanted:
                found[_job_name(*w)] = saved["output"]
    return found


# -- aggregation -----------------------------------------------------------------------


def aggregate(
    outputs: list[dict[str, Any]], models: Sequence[str]
) -> tuple[list[dict], list[dict], dict]:
    """Rows per model (pooled over folds and seeds), per-(seed, fold) rows, per-driver means."""
    by_model: dict[str, list[tuple[int, int, dict]]] = {m: [] for m in models}
    for out in outputs:
        for name, drivers in out["results"].items():
            if name not in by_model:
                continue  # trained alongside a requested model, not asked for
            for r in drivers:
                by_model[name].append((out["seed"], out["fold"], r))
    rows, fold_rows = [], []
    per_driver: dict[str, dict[str, float]] = {}
    for name in models:
        records = by_model[name]
        if not records:
            continue
        rows.append(_row(name, records))
        keys = sorted({(seed, fold) for seed, fold, _ in records})
        fold_values = []
        for seed, fold in keys:
            row = _row(name, [x for x in records if (x[0], x[1]) == (seed, fold)])
            fold_rows.append({"seed": seed, "fold": fold, **row})
            fold_values.append(row["spacing_mse"])
        rows[-1]["spacing_mse_fold_mean"] = float(np.mean(fold_values))
        rows[-1]["spacing_mse_fold_std"] = (
            float(np.std(fold_values, ddof=1)) if len(fold_values) > 1 else 0.0
        )
        per_driver[name] = driver_means(records)
    idm = next((r for r in rows if r["model"] == "idm"), None)
    for r in rows:
        r["vs_idm"] = (
            r["spacing_mse"] / idm["spacing_mse"] if idm and idm["spacing_mse"] > 0 else None
        )
    return rows, fold_rows, per_driver


def driver_means(records: Sequence[tuple[int, int, dict]]) -> dict[str, float]:
    """Each driver's mean spacing MSE over its query events and over the seeds."""
    scores: dict[str, list[float]] = {}
    for _, _, r in records:
        scores.setdefault(r["driver_id"], []).extend(r["spacing_mse"])
    return {d: float(np.mean(v)) for d, v in sorted(scores.items())}


def _row(name: str, records: list[tuple[int, int, dict]]) -> dict[str, Any]:
    results = [r for _, _, r in records]
    mse = np.concatenate([r["spacing_mse"] for r in results])
    speed = np.concatenate([r["speed_mse"] for r in results])
    collided = np.concatenate([r["collided"] for r in results]).astype(bool)
    events = {(r["driver_id"], e) for r in results for e in r["event_ids"]}
    return {
        "model": name,
        "spacing_mse": float(mse.mean()),
        "spacing_mse_driver_median": float(np.median(list(driver_means(records).values()))),
        "speed_rmse": float(math.sqrt(speed.mean())),
        "collisions": int(collided.sum()),
        "collision_rate_permille": float(1000.0 * collided.mean()),
        "query_events": len(events),  # distinct events, each scored once per seed
        "seeds": len({seed for seed, _, _ in records}),
        "scored_rollouts": int(mse.size),
        "drivers": len({r["driver_id"] for r in results}),
        "adapt_seconds_per_driver": float(np.mean([r["adapt_seconds"] for r in results])),
    }


def gains(rows: Sequence[dict], per_driver: dict[str, dict[str, float]]) -> list[dict[str, Any]]:
    """Each adapted row against its own start (ADAPTED_FROM), by mean and by driver median."""
    by_name = {r["model"]: r for r in rows}
    out = []
    for adapted, start in ADAPTED_FROM.items():
        if adapted not in by_name or start not in by_name:
            continue
        a, b = per_driver[adapted], per_driver[start]
        common = sorted(set(a) & set(b))
        ratios = [a[d] / b[d] for d in common if b[d] > 0]
        mean, start_mean = by_name[adapted]["spacing_mse"], by_name[start]["spacing_mse"]
        median = by_name[adapted]["spacing_mse_driver_median"]
        start_median = by_name[start]["spacing_mse_driver_median"]
        out.append(
            {
                "model": adapted,
                "start": start,
                "spacing_mse": mean,
                "start_spacing_mse": start_mean,
                "change_mean": mean / start_mean - 1.0 if start_mean > 0 else None,
                "spacing_mse_driver_median": median,
                "start_spacing_mse_driver_median": start_median,
                "change_driver_median": median / start_median - 1.0 if start_median > 0 else None,
                "per_driver_ratio_median": float(np.median(ratios)) if ratios else None,
                "drivers_improved": sum(a[d] < b[d] for d in common),
                "drivers": len(common),
            }
        )
    return out


def run_evaluation(
    splits: list[Split],
    config: EvalConfig,
    *,
    seeds: Sequence[int],
    jobs: int,
    models: Sequence[str] = MODEL_NAMES,
    checkpoint: Path | None = None,
) -> dict[str, Any]:
    families = [
        f for f, names in FAMILIES.items() if any(n in models for n in (*names, *STARTS.get(f, ())))
    ]
    started = time.perf_counter()
    jobs = max(1, min(jobs, os.cpu_count() or 1, len(job_keys(splits, seeds, families))))
    outputs = run_jobs(splits, config, seeds, jobs=jobs, families=families, checkpoint=checkpoint)
    names = [m for m in MODEL_NAMES if m in models]
    rows, fold_rows, per_driver = aggregate(outputs, names)
    test_events = (e for s in splits for evs in s.test.values() for e in evs)
    return {
        "rows": rows,
        "fold_rows": fold_rows,
        "per_driver_spacing_mse": per_driver,
        "gains": gains(rows, per_driver),
        "breakdown": breakdown(outputs, test_events, names),
        "split": [
            {
                "seed": s.seed,
                "fold": s.fold,
                "test_vehicles": s.test_vehicles,
                "test_drivers": sorted(s.test),
                "train_drivers": sorted(s.train),
                "query_events": sum(len(split_support_query(e)[1]) for e in s.test.values()),
                "support_events": sum(len(split_support_query(e)[0]) for e in s.test.values()),
            }
            for s in splits
        ],
        "seeds": list(seeds),
        "jobs": [
            {"seed": o["seed"], "fold": o["fold"], "family": o["family"], **o["info"]}
            for o in outputs
        ],
        "config": config.to_dict(),
        "wall_seconds": time.perf_counter() - started,
        # the jobs' own durations, also those read back from checkpoints of an earlier run
        "job_seconds_total": float(sum(o["info"].get("seconds", 0.0) for o in outputs)),
        "workers": jobs,
    }


def with_overrides(config: EvalConfig, **train_overrides: Any) -> EvalConfig:
    overrides = {k: v for k, v in train_overrides.items() if v is not None}
    return replace(config, train=replace(config.train, **overrides)) if overrides else config
