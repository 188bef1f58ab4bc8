"""Personalisation (the artifact's inner loop) against per-driver IDM calibration by DE."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import differential_evolution

from bench.common import ROOT
from metafollower import kernel
from metafollower.artifact import load_artifact, read_manifest
from metafollower.events import Event, events_hash, group_by_driver, read_events, write_events
from metafollower.idm import IDM_BOUNDS, IDM_PARAM_NAMES
from metafollower.model import FixedLaw
from metafollower.personalize import Adapter, Outcome
from metafollower.simulate import Batch, rollout, spacing_mse
from trainer.evaluate import vehicle_folds
from trainer.training import split_support_query

DE_USUAL = {"popsize": 15, "maxiter": 60, "polish": True, "tol": 0.01}


def fold_artifact_path(work: Path) -> Path:
    """Where `run` keeps the fold-0 artifact (meta-trained without fold 0's test vehicles)."""
    path = work / "fold0-artifact"
    if not (path / "manifest.json").exists():
        raise FileNotFoundError(f"{path}: run the personalization benchmark first")
    return path


def fold_artifact(train: list[Event], out: Path, *, seed: int, quick: bool) -> Path:
    """Meta-train on the fold's training drivers only (cached by the data hash)."""
    digest = events_hash(train)
    if (out / "manifest.json").exists() and read_manifest(out).data.hash == digest:
        return out
    csv = out.with_suffix(".train.csv")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_events(train, csv)
    cmd = [
        sys.executable,
        "-m",
        "trainer",
        "train",
        "--events",
        str(csv),
        "--out",
        str(out),
        "--seed",
        str(seed),
    ]
    subprocess.run([*cmd, *(["--quick"] if quick else [])], check=True, cwd=ROOT)
    return out


def _idm_mse(params: np.ndarray, batch: Batch, warmup: int) -> torch.Tensor:
    law = FixedLaw("idm", torch.as_tensor(params, dtype=torch.float64))
    with torch.no_grad():
        return spacing_mse(rollout(law, batch, warmup=warmup), batch)


def calibrate_usual(
    support: Batch, *, warmup: int, seed: int, vectorized: bool
) -> tuple[np.ndarray, float]:
    """scipy DE over the IDM bounds on the support events; returns the parameters and seconds."""
    bounds = [IDM_BOUNDS[n] for n in IDM_PARAM_NAMES]

    def one(x: np.ndarray) -> float:
        return float(_idm_mse(x, support, warmup).mean())

    def population(x: np.ndarray) -> np.ndarray:  # x [5, S]
        if x.ndim == 1:
            return np.array(one(x))
        return _idm_mse(x.T[:, None, :], support, warmup).mean(-1).numpy()

    t0 = time.perf_counter()
    if vectorized:
        result = differential_evolution(
            population, bounds, seed=seed, vectorized=True, updating="deferred", **DE_USUAL
        )
    else:
        result = differential_evolution(one, bounds, seed=seed, **DE_USUAL)
    return result.x, time.perf_counter() - t0


THREADS = 2  # an adaptation on this many threads (`kernel.set_threads`)


def _threaded(adapter: Adapter, events: list[Event], serial: Outcome) -> tuple[float, bool]:
    """The median of 3 adaptations on THREADS threads, and whether each served `serial`'s
    delta to the bit."""
    times, same = [], True
    with kernel.use_threads(THREADS):
        for _ in range(3):
            outcome = adapter.personalize(events)
            times.append(outcome.duration_s)
            same &= outcome.activated == serial.activated and all(
                torch.equal(outcome.delta[n], d) for n, d in serial.delta.items()
            )
    return float(np.median(times)), same


def run(
    events_path: Path, *, work: Path, seed: int, quick: bool, max_drivers: int | None
) -> dict[str, Any]:
    events = read_events(events_path)
    split = vehicle_folds(group_by_driver(events), 5, seed=seed)[0]
    train = [e for evs in split.train.values() for e in evs]
    artifact = load_artifact(fold_artifact(train, work / "fold0-artifact", seed=seed, quick=quick))
    adapter = Adapter.of(artifact)
    model, cfg = adapter.model, adapter.config
    warmup = model.config.history
    rows: list[dict[str, Any]] = []
    drivers = sorted(split.test)[:max_drivers] if max_drivers else sorted(split.test)
    for driver in drivers:
        support_events, query_events = split_support_query(split.test[driver])
        support = Batch.from_events(support_events[-cfg.max_events :], dtype=torch.float64)
        query = Batch.from_events(query_events)
        times = []
        for _ in range(3):
            outcome = adapter.personalize(support_events)
            times.append(outcome.duration_s)
        threaded, same = _threaded(adapter, support_events, outcome)
        with torch.no_grad():
            net = model.torch_net(outcome.params)
            mf_mse = float(spacing_mse(net.rollout(query), query).mean())
        idm_usual, t_usual = calibrate_usual(support, warmup=warmup, seed=seed, vectorized=False)
        idm_vec, t_vec = calibrate_usual(support, warmup=warmup, seed=seed, vectorized=True)
        query64 = Batch.from_events(query_events, dtype=torch.float64)
        row: dict[str, Any] = {
            "driver": driver,
            "support_events": len(support_events),
            "query_events": len(query_events),
            "adapt_seconds": float(np.median(times)),
            "adapt_activated": outcome.activated,
            "adapt_threaded_seconds": threaded,
            "adapt_threaded_same_delta": same,
            "de_seconds": t_usual,
            "de_vectorized_seconds": t_vec,
            "metafollower_query_mse": mf_mse,
            "idm_de_query_mse": float(_idm_mse(idm_usual, query64, warmup).mean()),
            "idm_de_vectorized_query_mse": float(_idm_mse(idm_vec, query64, warmup).mean()),
            "time_ratio": t_usual / float(np.median(times)),
        }
        row["mse_ratio"] = mf_mse / row["idm_de_query_mse"]
        rows.append(row)
    return {
        "artifact": artifact.version,
        "fold": {"test_vehicles": split.test_vehicles, "drivers": drivers},
        "de_settings": DE_USUAL,
        "per_driver": rows,
        "adapt_seconds_median": float(np.median([r["adapt_seconds"] for r in rows])),
        "adapt_threaded_seconds_median": float(
            np.median([r["adapt_threaded_seconds"] for r in rows])
        ),
        "adapt_threads": THREADS,
        "adapt_threaded_same_delta": all(r["adapt_threaded_same_delta"] for r in rows),
        "de_seconds_median": float(np.median([r["de_seconds"] for r in rows])),
        "de_vectorized_seconds_median": float(
            np.median([r["de_vectorized_seconds"] for r in rows])
        ),
        "time_ratio_median": float(np.median([r["time_ratio"] for r in rows])),
        "metafollower_query_mse_mean": float(np.mean([r["metafollower_query_mse"] for r in rows])),
        "idm_de_query_mse_mean": float(np.mean([r["idm_de_query_mse"] for r in rows])),
        "mse_ratio_median": float(np.median([r["mse_ratio"] for r in rows])),
        "drivers_better_than_de": int(sum(r["mse_ratio"] < 1 for r in rows)),
    }
