"""The paper's comparison (SPEC §5) on real data: eight models, vehicle-held-out folds.

Every model sees the same support events of a test driver (its earliest third) and is scored
on the same query events (the rest) by closed-loop spacing MSE.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from typing import Any

import numpy as np
import torch
from torch.func import functional_call
from tqdm.auto import tqdm

from metafollower.events import Event
from metafollower.model import CarFollower, ModelKind
from metafollower.personalize import personalize
from metafollower.simulate import Batch, Rollout, rollout, spacing_mse, speed_mse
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
    "idm_per_driver",
    "lstm_scratch",
    "lstm_finetune",
    "lstm_maml",
    "lstm_idm_finetune",
    "metafollower",
)
MODEL_LABELS = {
    "ghr": "GHR (pooled)",
    "idm": "IDM (pooled)",
    "idm_per_driver": "IDM per driver",
    "lstm_scratch": "LSTM, no pre-train",
    "lstm_finetune": "LSTM, pre-train + fine-tune",
    "lstm_maml": "LSTM + MAML",
    "lstm_idm_finetune": "LSTM-IDM, pre-train + fine-tune",
    "metafollower": "**LSTM-IDM + MAML (MetaFollower)**",
}
# Work is split into independent jobs per (seed, fold, family) so two cores can share it.
FAMILIES = {
    "classical": ("ghr", "idm", "idm_per_driver", "lstm_scratch"),
    "lstm": ("lstm_finetune", "lstm_maml"),
    "lstm_idm": ("lstm_idm_finetune", "metafollower"),
}  # a network family's two rows: (pre-train + fine-tune, MAML)


@dataclass(frozen=True)
class EvalConfig:
    train: TrainConfig = field(default_factory=TrainConfig)
    pooled_de: DEConfig = field(default_factory=DEConfig)
    driver_de: DEConfig = field(default_factory=lambda: DEConfig(maxiter=60, max_events=64))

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


@dataclass
class Split:
    """One train/test partition of the drivers (a fold, or a transfer between two files)."""

    fold: int
    train: dict[str, list[Event]]
    test: dict[str, list[Event]]
    test_vehicles: list[str]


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
            )
        )
    return splits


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


def _net_score(model: CarFollower, params: dict[str, torch.Tensor], query: Batch):
    with torch.no_grad():
        return _score(functional_call(model, params, (query,)), query)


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
    """GHR and IDM pooled over the training drivers; IDM per driver; LSTM from scratch."""
    tc, warmup = job.config.train, job.config.train.history
    idm = calibrate("idm", job.pool, warmup=warmup, seed=job.seed, config=job.config.pooled_de)
    ghr = calibrate("ghr", job.pool, warmup=warmup, seed=job.seed, config=job.config.pooled_de)
    job.info.update(idm_params=idm.params, ghr_params=ghr.params)
    for driver, (support, query) in job.test.items():
        job.record("ghr", driver, _score(rollout(ghr.law(), query, warmup=warmup), query), 0.0)
        job.record("idm", driver, _score(rollout(idm.law(), query, warmup=warmup), query), 0.0)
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
    inner_lrs = trained.inner_lrs
    meta_init = trained.meta_init()
    activated = 0
    for driver, (_, query) in job.test.items():
        support_events = split_support_query(job.split.test[driver])[0]
        outcome = personalize(model, meta_init, support_events, adapt_config, inner_lrs=inner_lrs)
        activated += outcome.activated
        job.record(maml_name, driver, _net_score(model, outcome.params, query), outcome.duration_s)
    job.info["deltas_activated"] = f"{activated}/{len(job.test)}"


def _latest(batch: Batch, n: int) -> Batch:
    """The last n events of a batch (a driver's most recent support events)."""
    return batch if batch.shape[0] <= n else batch.index(slice(batch.shape[0] - n, None))


# -- running the jobs ------------------------------------------------------------------

_WORKER_SPLITS: dict[int, Split] = {}


def _init_worker(splits: list[Split]) -> None:
    torch.set_num_threads(1)  # jobs are overhead-bound: one core each beats shared threads
    _WORKER_SPLITS.update({s.fold: s for s in splits})


def _worker(fold: int, family: str, config: EvalConfig, seed: int) -> dict[str, Any]:
    return run_job(_WORKER_SPLITS[fold], family, config, seed)


def run_jobs(
    splits: list[Split],
    config: EvalConfig,
    seeds: Sequence[int],
    *,
    jobs: int,
    families: Sequence[str],
) -> list[dict[str, Any]]:
    work = [(s.fold, f, seed) for seed in seeds for s in splits for f in families]
    # Longest first keeps both cores busy until the end.
    work.sort(key=lambda w: w[1] == "classical")
    outputs: list[dict[str, Any]] = []
    if jobs <= 1:
        by_fold = {s.fold: s for s in splits}
        for fold, family, seed in tqdm(work, desc="evaluate", unit="job"):
            outputs.append(run_job(by_fold[fold], family, config, seed, progress=True))
        return outputs
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(splits,),
    ) as pool:
        futures = [pool.submit(_worker, fold, family, config, seed) for fold, family, seed in work]
        for fut in tqdm(as_completed(futures), total=len(futures), desc="evaluate", unit="job"):
            outputs.append(fut.result())
    return outputs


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
        rows.append(_row(name, [r for _, _, r in records]))
        keys = sorted({(seed, fold) for seed, fold, _ in records})
        fold_values = []
        for seed, fold in keys:
            row = _row(name, [r for s, f, r in records if (s, f) == (seed, fold)])
            fold_rows.append({"seed": seed, "fold": fold, **row})
            fold_values.append(row["spacing_mse"])
        rows[-1]["spacing_mse_fold_mean"] = float(np.mean(fold_values))
        rows[-1]["spacing_mse_fold_std"] = (
            float(np.std(fold_values, ddof=1)) if len(fold_values) > 1 else 0.0
        )
        driver_means: dict[str, list[float]] = {}
        for _, _, r in records:
            driver_means.setdefault(r["driver_id"], []).append(float(np.mean(r["spacing_mse"])))
        per_driver[name] = {d: float(np.mean(v)) for d, v in sorted(driver_means.items())}
    idm = next((r for r in rows if r["model"] == "idm"), None)
    for r in rows:
        r["vs_idm"] = (
            r["spacing_mse"] / idm["spacing_mse"] if idm and idm["spacing_mse"] > 0 else None
        )
    return rows, fold_rows, per_driver


def _row(name: str, records: list[dict]) -> dict[str, Any]:
    mse = np.concatenate([r["spacing_mse"] for r in records])
    speed = np.concatenate([r["speed_mse"] for r in records])
    collided = np.concatenate([r["collided"] for r in records]).astype(bool)
    driver_means = [float(np.mean(r["spacing_mse"])) for r in records]
    return {
        "model": name,
        "spacing_mse": float(mse.mean()),
        "spacing_mse_driver_median": float(np.median(driver_means)),
        "speed_rmse": float(math.sqrt(speed.mean())),
        "collisions": int(collided.sum()),
        "collision_rate_permille": float(1000.0 * collided.mean()),
        "query_events": int(mse.size),
        "adapt_seconds_per_driver": float(np.mean([r["adapt_seconds"] for r in records])),
    }


def run_evaluation(
    splits: list[Split],
    config: EvalConfig,
    *,
    seeds: Sequence[int],
    jobs: int,
    models: Sequence[str] = MODEL_NAMES,
) -> dict[str, Any]:
    families = [f for f, names in FAMILIES.items() if any(n in models for n in names)]
    started = time.perf_counter()
    jobs = max(1, min(jobs, os.cpu_count() or 1, len(splits) * len(seeds) * len(families)))
    outputs = run_jobs(splits, config, seeds, jobs=jobs, families=families)
    rows, fold_rows, per_driver = aggregate(outputs, [m for m in MODEL_NAMES if m in models])
    return {
        "rows": rows,
        "fold_rows": fold_rows,
        "per_driver_spacing_mse": per_driver,
        "split": [
            {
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
        "workers": jobs,
    }


def with_overrides(config: EvalConfig, **train_overrides: Any) -> EvalConfig:
    overrides = {k: v for k, v in train_overrides.items() if v is not None}
    return replace(config, train=replace(config.train, **overrides)) if overrides else config
