"""`python -m trainer`: import data, generate synthetic data, train the artifact, evaluate."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, get_args

from metafollower.adapt import AdaptScope
from metafollower.artifact import ArtifactError
from metafollower.events import (
    Event,
    EventsError,
    events_hash,
    group_by_driver,
    read_events,
    require_min_events,
    require_min_length,
    resample,
    summarize,
    write_events,
)

MIN_EVENTS_PER_DRIVER = 3  # one support and two query events at the least


def _add_train_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("training (defaults: the full settings; --quick lowers them)")
    g.add_argument("--hidden", type=int, help="LSTM hidden units (32)")
    g.add_argument("--history", type=int, help="observed warm-up steps L (10 = 1 s)")
    g.add_argument("--pretrain-iters", type=int, help="pre-training Adam steps")
    g.add_argument("--meta-iters", type=int, help="MAML outer steps")
    g.add_argument("--meta-batch", type=int, help="drivers per MAML outer step")
    g.add_argument(
        "--eval-every",
        type=int,
        help="outer steps between meta-validation checks (25; the start and the last step are "
        "always checked)",
    )
    g.add_argument("--inner-steps", type=int, help="K, inner SGD steps (also used by the service)")
    g.add_argument("--inner-lr", type=float, help="α, inner SGD rate")
    g.add_argument(
        "--scope",
        choices=list(get_args(AdaptScope)),
        help="tensors the inner loop adapts (biases)",
    )
    g.add_argument(
        "--guard-tolerance",
        type=float,
        help="refuse a delta whose held-out error exceeds (1 + this) × what is served (0)",
    )
    g.add_argument(
        "--speed-weight",
        type=float,
        help="the inner loss adds this × the speed MSE (m²/s²) to the spacing MSE (0)",
    )
    g.add_argument(
        "--standstill-start",
        action=argparse.BooleanOptionalAction,
        help="start each standing driver from its support's standstill gap as s0 (default: on "
        "when fewer than 10 %% of the meta-train drivers stand 2 s)",
    )
    g.add_argument(
        "--standstill-choice",
        action=argparse.BooleanOptionalAction,
        help="a standing driver adapted with and without the standstill start, the held-out "
        "events choosing (on)",
    )
    g.add_argument(
        "--select-with-choice",
        action=argparse.BooleanOptionalAction,
        help="meta-validation personalises with the standstill choice too (off)",
    )
    g.add_argument(
        "--start-margin",
        type=float,
        help="keep outer step 0 only if it validates better than the best later check by more "
        "than this share (0)",
    )
    g.add_argument(
        "--checkpoint-average",
        choices=["off", "select", "always"],
        help="the mean of the weights at the checks after the start, kept if it validates "
        "better (select) or always (always); default off (round 34: not better)",
    )
    g.add_argument(
        "--outer-loops",
        type=int,
        help="outer loops from the one pre-trained network, each with its own draws and "
        "selection; their kept weights averaged (1)",
    )
    g.add_argument(
        "--refit",
        action=argparse.BooleanOptionalAction,
        help="meta-validation picks the outer step, then a second run trains on every driver, "
        "the held-out ones too, and stops there (off; about twice the outer loop's time)",
    )
    g.add_argument(
        "--refit-pretraining",
        choices=["all", "selecting"],
        help="with --refit, the second run pre-trains on every driver (all) or keeps the "
        "selecting run's pre-trained network (selecting); default all",
    )
    g.add_argument(
        "--meta-validation-share",
        type=float,
        help="share of the drivers (whole vehicles) held out to pick the kept outer step (0.15)",
    )
    g.add_argument(
        "--validation-events-share",
        type=float,
        help="hold back this share of every meta-train driver's latest events; model selection "
        "scores them beside the held-out vehicles (0)",
    )
    g.add_argument(
        "--validation-events-weight",
        type=float,
        help="the held-back events' part of a check's score (0.5; 0: recorded, not counted)",
    )
    g.add_argument(
        "--learned-lr",
        action=argparse.BooleanOptionalAction,
        help="Meta-SGD per-weight inner rates (on)",
    )
    g.add_argument(
        "--first-order",
        action=argparse.BooleanOptionalAction,
        help="first-order MAML on the compiled loop (on); --no-first-order: second order, torch",
    )
    g.add_argument("--scratch-iters", type=int, help="Adam steps of the no-pre-train LSTM")
    g.add_argument("--finetune-steps", type=int, help="Adam steps of the fine-tune baselines")
    g.add_argument(
        "--lag",
        type=float,
        help="MetaFollower's acceleration lag, s (first order; 0: the law's at once)",
    )
    g.add_argument(
        "--learned-lag",
        action=argparse.BooleanOptionalAction,
        help="each driver's own acceleration lag, adapted with v0, T, s0 (on; off with --lag)",
    )
    g.add_argument(
        "--lag-rate-scale",
        type=float,
        help="with --learned-lag: the lag's inner rate starts at this × the others' (10)",
    )
    g.add_argument(
        "--synthetic-drivers",
        type=int,
        help="synthetic IDM drivers (T 0.8–2.5 s) added to the meta-train drivers (2; 0: none)",
    )
    g.add_argument(
        "--synthetic-lags",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="each synthetic driver responds through its own acceleration lag from LO–HI s (none)",
    )
    g.add_argument(
        "--synthetic-accel",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="the synthetic drivers' IDM a drawn from LO–HI m/s² (0.8 2.0)",
    )
    g.add_argument(
        "--synthetic-stratified",
        action="store_true",
        default=None,
        help="the i-th synthetic driver's T in the i-th of N equal parts of 0.8–2.5 s (drawn)",
    )
    g.add_argument(
        "--synthetic-accel-stratified",
        action="store_true",
        default=None,
        help="the i-th synthetic driver's IDM a in the i-th of N equal parts of its range",
    )


def _train_config(args: argparse.Namespace, base):
    from dataclasses import replace

    from metafollower.adapt import AdaptConfig

    adapt = base.adapt
    adapt_over = {
        k: v
        for k, v in {
            "steps": args.inner_steps,
            "lr": args.inner_lr,
            "scope": args.scope,
            "learned_lr": args.learned_lr,
            "guard_tolerance": args.guard_tolerance,
            "speed_weight": args.speed_weight,
            "standstill_start": args.standstill_start,
            "standstill_choice": args.standstill_choice,
        }.items()
        if v is not None
    }
    if adapt_over:
        adapt = replace(adapt, **adapt_over)
    over = {
        "hidden": args.hidden,
        "history": args.history,
        "pretrain_iters": args.pretrain_iters,
        "meta_iters": args.meta_iters,
        "eval_every": args.eval_every,
        "meta_batch": args.meta_batch,
        "first_order": args.first_order,
        "scratch_iters": args.scratch_iters,
        "finetune_steps": args.finetune_steps,
        "synthetic_drivers": args.synthetic_drivers,
        "synthetic_lags": tuple(args.synthetic_lags) if args.synthetic_lags else None,
        "synthetic_accel": tuple(args.synthetic_accel) if args.synthetic_accel else None,
        "synthetic_stratified": args.synthetic_stratified,
        "synthetic_accel_stratified": args.synthetic_accel_stratified,
        "lag": args.lag,
        # a fixed lag replaces the driver's own unless both are asked for (then refused)
        "learned_lag": False if args.lag and args.learned_lag is None else args.learned_lag,
        "lag_rate_scale": args.lag_rate_scale,
        # either flag decides; neither leaves it to the training data (`standstill_auto`)
        "standstill_auto": False if args.standstill_start is not None else None,
        "select_with_choice": args.select_with_choice,
        "start_margin": args.start_margin,
        "checkpoint_average": args.checkpoint_average,
        "outer_loops": args.outer_loops,
        "refit": args.refit,
        "refit_pretraining": args.refit_pretraining,
        "meta_validation_share": args.meta_validation_share,
        "validation_events_share": args.validation_events_share,
        "validation_events_weight": args.validation_events_weight,
    }
    config = replace(base, adapt=adapt, **{k: v for k, v in over.items() if v is not None})
    assert isinstance(adapt, AdaptConfig)
    return config


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m trainer",
        description="MetaFollower trainer: data import, meta-training and the paper's comparison.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("import", help="raw data → canonical events CSV")
    p.add_argument("--source", required=True, choices=["openacc-zalazone"], help="raw data layout")
    p.add_argument("--path", required=True, help="directory of the raw files")
    p.add_argument("--out", required=True, help="events file to write (.csv, .csv.gz or .parquet)")
    p.add_argument("--window", type=float, default=15.0, help="event length in s (15)")
    p.add_argument("--min-events", type=int, default=20, help="drop drivers with fewer events (20)")

    p = sub.add_parser("synth", help="seeded synthetic IDM drivers → canonical events CSV")
    p.add_argument("--out", required=True)
    p.add_argument("--drivers", type=int, default=12)
    p.add_argument("--events", type=int, default=30, help="events per driver")
    p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("train", help="meta-train the artifact the service loads")
    p.add_argument(
        "--config",
        metavar="FILE",
        help='a JSON object of this command\'s options by name (e.g. {"events": …, "out": '
        '…, "meta_iters": 300}); options given on the command line win. How the service '
        "starts a training job.",
    )
    p.add_argument("--events", help="canonical events file (default: synthetic drivers, --seed)")
    p.add_argument("--out", help="artifact directory to write (required)")
    p.add_argument("--kind", choices=["lstm_idm", "lstm"], default="lstm_idm")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="few iterations (smoke runs)")
    p.add_argument("--metrics", help="an evaluate PREFIX.json whose rows go into the manifest")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one rank of torch.distributed (gloo), started by torchrun: each rank computes a "
        "share of every meta-batch; rank 0 writes the artifact",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="the inner loop's gradient on this many threads, each event's backward on one "
        "(the same artifact to the bit; for a machine that runs nothing else)",
    )
    _add_train_options(p)

    p = sub.add_parser(
        "upgrade-artifact",
        help="rewrite an artifact's manifest in the current format (weights untouched)",
    )
    p.add_argument("path", metavar="DIR", help="artifact directory")

    p = sub.add_parser(
        "evaluate", help="the eight-model comparison (writes PREFIX.json, PREFIX.md)"
    )
    p.add_argument("--events", help="one file: vehicle-held-out k-fold")
    p.add_argument("--train-events", help="transfer: every driver of this file is meta-train")
    p.add_argument("--test-events", help="transfer: every driver of this file is meta-test")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--out", required=True, help="report prefix (PREFIX.json, PREFIX.md)")
    p.add_argument(
        "--seed", type=int, nargs="+", default=[0], dest="seeds", help="one or more seeds"
    )
    p.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    p.add_argument("--quick", action="store_true", help="one fixed split, few iterations (~5 min)")
    p.add_argument("--models", nargs="+", help="subset of the rows (default: all)")
    p.add_argument(
        "--checkpoint",
        help="directory keeping each finished job; a re-run with the same settings resumes there",
    )
    _add_train_options(p)

    p = sub.add_parser(
        "subset", help="the drivers whose id matches a pattern, and/or the events in a speed range"
    )
    p.add_argument("--events", required=True, help="canonical events file")
    p.add_argument("--match", help="regular expression searched in driver ids (default: all)")
    p.add_argument("--exclude", action="store_true", help="keep the drivers that do NOT match")
    p.add_argument(
        "--min-speed", type=float, help="keep events whose mean follower speed is ≥ this (m/s)"
    )
    p.add_argument(
        "--max-speed", type=float, help="keep events whose mean follower speed is ≤ this (m/s)"
    )
    p.add_argument("--out", required=True, help="events file to write")

    p = sub.add_parser(
        "resample", help="events onto another sample interval (a model runs at its training dt)"
    )
    p.add_argument("--events", required=True, help="canonical events file")
    p.add_argument("--dt", type=float, required=True, help="the new sample interval, s")
    p.add_argument("--out", required=True, help="events file to write")

    p = sub.add_parser(
        "identify", help="synthetic drivers with known IDM parameters: is each one identified?"
    )
    p.add_argument("--out", required=True, help="report prefix (PREFIX.json, PREFIX.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-drivers", type=int, default=60)
    p.add_argument("--test-drivers", type=int, default=24)
    p.add_argument("--support-events", type=int, default=12, help="per test driver (12)")
    p.add_argument(
        "--lags",
        nargs=2,
        type=float,
        metavar=("LO", "HI"),
        help="give each synthetic driver an acceleration lag from LO–HI s (none)",
    )
    p.add_argument("--quick", action="store_true", help="few iterations (smoke runs)")
    _add_train_options(p)

    p = sub.add_parser(
        "composition", help="what each driver's support and query events are made of (.md)"
    )
    p.add_argument("--events", required=True, help="canonical events file")
    p.add_argument("--out", required=True, help="markdown report to write")

    p = sub.add_parser("style", help="driving-style heat maps, dominant modes and distances")
    p.add_argument("--events", required=True, help="canonical events file")
    p.add_argument("--out", required=True, help="directory for the PNGs and style.json")
    p.add_argument("--drivers", nargs="+", help="driver ids to analyse (default: all)")
    p.add_argument(
        "--thresholds",
        choices=["paper", "fit"],
        default="paper",
        help="the paper's table, or gamma fits to every event of the file (paper)",
    )
    p.add_argument("--dpi", type=int, default=80, help="figure resolution (80)")
    p.add_argument("--columns", type=int, default=5, help="drivers per row of dominant_modes.png")
    p = sub.add_parser("profile", help="driver profiles: manoeuvres, population vs personalised")
    p.add_argument("--events", required=True, help="canonical events file")
    p.add_argument("--artifact", default="service/artifacts/default", help="artifact directory")
    p.add_argument("--out", default="runs/profile", help="directory for PNGs and profiles.json")
    p.add_argument("--drivers", nargs="+", help="driver ids (default: all)")
    p.add_argument("--no-adapt", action="store_true", help="population model only")
    p.add_argument("--dpi", type=int, default=80)
    return parser


def _load(path: str, min_len: int, *, dt: float | None = None) -> tuple[list[Event], list[float]]:
    """A file's events, checked, and the dt they came at; with `dt`, resampled to it."""
    events = read_events(path)
    dts = sorted({e.dt for e in events})
    if dt is not None and dts != [dt]:
        print(f"{path}: events at dt {', '.join(map(str, dts))} s resampled to {dt} s")
        events = [resample(e, dt) for e in events]
    elif len(dts) > 1:
        raise EventsError(
            f"{path}: events at several dt {dts}; put them on one "
            f"(python -m trainer resample --events {path} --dt {dts[0]} --out FILE)"
        )
    require_min_length(events, min_len, source=path)
    require_min_events(group_by_driver(events), MIN_EVENTS_PER_DRIVER, source=path)
    return events, dts


def cmd_import(args: argparse.Namespace) -> None:
    from trainer.importers.openacc import ImportConfig, import_openacc

    config = ImportConfig(window_s=args.window, min_events=args.min_events)
    events, report = import_openacc(args.path, config)
    if not events:
        raise EventsError(f"{args.path}: no driver kept {args.min_events} or more events")
    write_events(events, args.out)
    print("\n".join(report.lines(events)))
    print(f"wrote {args.out}")


def cmd_synth(args: argparse.Namespace) -> None:
    from metafollower.synthetic import generate

    events = generate(drivers=args.drivers, events_per_driver=args.events, seed=args.seed)
    write_events(events, args.out)
    s = summarize(events)
    print(f"wrote {args.out}: {s['drivers']} drivers, {s['events']} events")


def cmd_train(args: argparse.Namespace) -> None:
    import torch

    from metafollower import kernel
    from metafollower.artifact import DataSummary
    from metafollower.synthetic import generate
    from trainer.evaluate import preset
    from trainer.training import train_network

    base = preset(quick=args.quick)
    tc = _train_config(args, base.train)
    share = _task_share(args, tc)
    if args.events:
        events, source = _load(args.events, tc.history + 1)[0], args.events
    else:
        events, source = generate(seed=args.seed), f"synthetic(seed={args.seed})"
    metrics_rows = None
    if args.metrics:
        try:
            metrics_rows = json.loads(Path(args.metrics).read_text())["rows"]
        except (OSError, KeyError, json.JSONDecodeError) as e:
            raise EventsError(f"{args.metrics}: not an evaluate report ({e})") from None
    try:
        torch.manual_seed(args.seed)
        started = time.perf_counter()
        if share.is_main:
            print(f"{summarize(events)['drivers']} drivers, {len(events)} events from {source}")
        with kernel.use_threads(args.threads):
            trained = train_network(
                args.kind,
                group_by_driver(events),
                tc,
                seed=args.seed,
                pooled_de=base.pooled_de,
                progress=share.is_main,
                share=share,
            )
        share.check_same(trained.model, trained.rates)
    except BaseException:
        share.close(clean=False)  # no barrier: the launcher ends the other ranks
        raise
    share.close()
    if not share.is_main:
        return  # rank 0 writes the artifact
    info = trained.info
    print(f"pooled IDM: {trained.pooled_idm}; pre-trained: {info['pretrain_final_loss']:.2f} m²")
    curve = ", ".join(f"{it}: {v:.2f}" for it, v in info["meta_validation"])
    kept = info["meta_best_iteration"]
    print(
        f"meta-validation (outer step: m²): {curve}; kept step {kept}"
        if curve
        else f"kept step {kept} (no meta-validation)"
    )
    if refit := info.get("refit"):
        chose = ", ".join(f"{it}: {v:.2f}" for it, v in refit["validation"])
        print(f"refit: the selecting run's meta-validation {chose}; stopped at its step")
    if "standing_drivers_share" in info:
        on = "on" if info["standstill_start"] else "off"
        stand = f"{info['standing_drivers_share']:.0%} of the meta-train drivers stand 2 s"
        print(f"standstill start: {on} ({stand})")
    # with `refit` the kept weights trained on the held-out drivers too: no validation score
    final = info.get("meta_validation_soup") or dict(info["meta_validation"]).get(
        info["meta_best_iteration"]
    )
    training = trained.training_record(
        seed=args.seed,
        seconds=time.perf_counter() - started,
        ranks=share.world,
        command="python -m trainer " + shlex.join(sys.argv[1:]),
    )
    start = dict(info["meta_validation"]).get(0)
    metrics: dict[str, Any] = {
        "pooled_idm_spacing_mse": info.get("pooled_idm_spacing_mse"),
        # personalised query spacing MSE of the held-out meta-validation drivers, m²
        "meta_validation_spacing_mse": final,
        "meta_validation_spacing_mse_at_start": start,
    }
    if metrics_rows is not None:
        metrics["evaluation"] = {"report": args.metrics, "rows": metrics_rows}
    manifest = trained.save(
        args.out, data=DataSummary.of(events, source=source), training=training, metrics=metrics
    )
    print(f"wrote {args.out} ({manifest.version}) in {training['seconds']:.0f} s")


def cmd_upgrade_artifact(args: argparse.Namespace) -> None:
    from metafollower.artifact import FORMAT_VERSION, upgrade_artifact

    old, manifest = upgrade_artifact(args.path)
    if old == FORMAT_VERSION:
        print(f"{args.path}: already format version {FORMAT_VERSION} ({manifest.version})")
    else:
        print(
            f"{args.path}: format version {old} -> {FORMAT_VERSION} ({manifest.version}, "
            "weights verified)"
        )


def _task_share(args: argparse.Namespace, tc):
    from trainer.distributed import DistributedShare, TaskShare, launched_by_torchrun

    if not args.distributed:
        return TaskShare()
    if not launched_by_torchrun():
        raise ValueError(
            "--distributed runs as one rank of torchrun: torchrun --nproc-per-node 2 "
            "-m trainer train --distributed …"
        )
    if not tc.first_order:
        raise ValueError("--distributed runs the first-order outer loop only (no --no-first-order)")
    return DistributedShare()


def cmd_evaluate(args: argparse.Namespace) -> None:
    from trainer.evaluate import (
        MODEL_NAMES,
        Split,
        preset,
        run_evaluation,
        seeded_vehicle_folds,
    )
    from trainer.report import code_version, machine, write_report

    base = preset(quick=args.quick)
    tc = _train_config(args, base.train)
    from dataclasses import replace

    config = replace(base, train=tc)
    models = args.models or list(MODEL_NAMES)
    unknown = sorted(set(models) - set(MODEL_NAMES))
    if unknown:
        raise EventsError(
            f"unknown model(s) {', '.join(unknown)}; choose from {', '.join(MODEL_NAMES)}"
        )
    min_len = tc.history + 1
    if args.events and not (args.train_events or args.test_events):
        events, _ = _load(args.events, min_len)
        # every seed draws its own partition; --quick runs fold 0 of each
        splits = seeded_vehicle_folds(
            group_by_driver(events), args.folds, args.seeds, first=1 if args.quick else None
        )
        n_folds = len(splits) // len(args.seeds)
        kind = (
            f"vehicle-held-out {n_folds}-fold (of {args.folds}), a partition per seed"
            if not args.quick
            else f"one vehicle-held-out split per seed (fold 0 of {args.folds})"
        )
        data = {"source": args.events, "hash": events_hash(events), **summarize(events)}
    elif args.train_events and args.test_events and not args.events:
        train, _ = _load(args.train_events, min_len)
        # the model runs at its training data's dt: test events at another are put on it
        test, test_dts = _load(args.test_events, min_len, dt=train[0].dt)
        splits = [
            Split(0, group_by_driver(train), group_by_driver(test), ["(all of the test file)"])
        ]
        kind = f"transfer: meta-train {args.train_events}, meta-test {args.test_events}"
        data = {
            "source": f"{args.train_events} → {args.test_events}",
            "hash": events_hash(train + test),
            **summarize(test),
            "train": summarize(train),
        }
        if test_dts != [train[0].dt]:
            data["resampled_from_dt"] = test_dts
    else:
        raise EventsError("give either --events FILE, or both --train-events A and --test-events B")
    code = code_version()  # before the run: what the results come from
    result = run_evaluation(
        splits,
        config,
        seeds=args.seeds,
        jobs=args.jobs,
        models=models,
        checkpoint=Path(args.checkpoint) if args.checkpoint else None,
    )
    report = {
        "title": kind,
        "command": "python -m trainer " + shlex.join(sys.argv[1:]),
        "split_kind": kind,
        "data": data,
        **code,
        "machine": machine(),
        "quick": bool(args.quick),
        **result,
    }
    json_path, md_path = write_report(args.out, report)
    from trainer.report import markdown

    print(markdown(report))
    print(f"wrote {json_path} and {md_path}")


def cmd_subset(args: argparse.Namespace) -> None:
    import re

    if args.match is None and args.min_speed is None and args.max_speed is None:
        raise EventsError("give --match, --min-speed and/or --max-speed: nothing to select by")
    try:
        pattern = re.compile(args.match or "")
    except re.error as e:
        raise EventsError(f"--match {args.match!r}: not a regular expression ({e})") from None
    events = read_events(args.events)
    kept = [e for e in events if bool(pattern.search(e.driver_id)) != args.exclude]
    if not kept:
        raise EventsError(f"{args.events}: no driver left by --match {args.match!r}")
    low = -math.inf if args.min_speed is None else args.min_speed
    high = math.inf if args.max_speed is None else args.max_speed
    kept = [e for e in kept if low <= float(e.follower_speed.mean()) <= high]
    # a driver with fewer events than a support : query split needs is no test driver
    drivers = group_by_driver(kept)
    few = sorted(d for d, evs in drivers.items() if len(evs) < MIN_EVENTS_PER_DRIVER)
    kept = [e for e in kept if e.driver_id not in few]
    if not kept:
        raise EventsError(f"{args.events}: no driver keeps {MIN_EVENTS_PER_DRIVER} events or more")
    write_events(kept, args.out)
    for d in few:
        print(f"driver dropped, fewer than {MIN_EVENTS_PER_DRIVER} events left: {d}")
    s = summarize(kept)
    print(f"wrote {args.out}: {s['drivers']} drivers, {s['events']} events")


def cmd_resample(args: argparse.Namespace) -> None:
    events = read_events(args.events)
    out = [resample(e, args.dt) for e in events]
    write_events(out, args.out)
    before = ", ".join(map(str, sorted({e.dt for e in events})))
    print(f"wrote {args.out}: {len(out)} events from dt {before} s to {args.dt} s")


def cmd_identify(args: argparse.Namespace) -> None:
    from dataclasses import replace

    from trainer.evaluate import preset
    from trainer.identification import IdentificationConfig, markdown, run_identification
    from trainer.report import code_version

    base = preset(quick=args.quick)
    # its training drivers are synthetic IDM drivers already: no prior to add to them
    base = replace(base, train=replace(base.train, synthetic_drivers=0))
    config = IdentificationConfig(
        train_drivers=args.train_drivers,
        test_drivers=args.test_drivers,
        support_events=args.support_events,
        lags=tuple(args.lags) if args.lags else None,
    )
    code = code_version()  # before the run: what the results come from
    result = run_identification(
        config, _train_config(args, base.train), seed=args.seed, progress=True
    )
    result.update(code)
    command = "python -m trainer " + shlex.join(sys.argv[1:])
    text = markdown(result, command)
    for path, body in (
        (f"{args.out}.json", json.dumps(result, indent=2)),
        (f"{args.out}.md", text),
    ):
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(body)
        tmp.replace(out)  # whole or not at all
    print(text)


def cmd_composition(args: argparse.Namespace) -> None:
    from trainer.composition import markdown
    from trainer.report import code_line, code_version

    events = read_events(args.events)
    command = "python -m trainer " + shlex.join(sys.argv[1:])
    text = markdown(events, source=args.events, command=command, code=code_line(code_version()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    print(f"wrote {out}")


def cmd_style(args: argparse.Namespace) -> None:
    from trainer import style_report as sr

    events = read_events(args.events)
    drivers = sr.select_drivers(events, args.drivers, source=args.events)
    thresholds = sr.choose_thresholds(args.thresholds, events)
    command = "python -m trainer " + shlex.join(sys.argv[1:])
    report = sr.build_report(
        drivers, thresholds, source=args.events, command=command, dpi=args.dpi, columns=args.columns
    )
    if args.thresholds == "fit":
        print("\n".join(sr.threshold_lines(thresholds)))
    print("\n".join(sr.summary_lines(report.profiles) + sr.distance_lines(report.document)))
    path = sr.write_report(report, Path(args.out))
    print(f"wrote {len(report.figures)} figures and {path}")


def cmd_profile(args: argparse.Namespace) -> None:
    from trainer import profile_report as pr

    results = pr.profiles_for_file(
        args.events, args.artifact, args.drivers, adapt=not args.no_adapt
    )
    for profile, reason in results:
        print(pr.summary_line(profile) + f" [{reason}]")
    print(f"wrote {pr.write_profiles(results, Path(args.out), dpi=args.dpi)}")


COMMANDS = {
    "import": cmd_import,
    "synth": cmd_synth,
    "train": cmd_train,
    "upgrade-artifact": cmd_upgrade_artifact,
    "evaluate": cmd_evaluate,
    "style": cmd_style,
    "identify": cmd_identify,
    "subset": cmd_subset,
    "resample": cmd_resample,
    "composition": cmd_composition,
    "profile": cmd_profile,
}


def _with_config(parser: argparse.ArgumentParser, argv: Sequence[str] | None):
    """`train --config FILE`: the file's options fill those left at their defaults on the
    command line (which wins). Unknown keys are an error naming the key."""
    args = parser.parse_args(argv)
    if args.command != "train" or not args.config:
        return args
    try:
        options = json.loads(Path(args.config).read_text())
    except (OSError, json.JSONDecodeError) as e:
        parser.error(f"--config {args.config}: {e}")
    if not isinstance(options, dict):
        parser.error(f"--config {args.config}: not a JSON object")
    defaults = vars(parser.parse_args(["train"]))
    unknown = sorted(set(options) - (set(defaults) - {"command", "config"}))
    if unknown:
        parser.error(f"--config {args.config}: unknown option {unknown[0]!r}")
    for name, value in options.items():
        if getattr(args, name) == defaults[name]:
            setattr(args, name, value)
    return args


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = _with_config(parser, argv)
    if args.command == "train" and not args.out:
        parser.error("train: --out is required (on the command line or in --config)")
    import torch

    # The rollouts are small sequential ops: threads add contention, not speed.
    torch.set_num_threads(1)
    try:
        COMMANDS[args.command](args)
    except (EventsError, ArtifactError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
