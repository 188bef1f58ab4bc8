"""One fold, one configuration: the start, the personalised and the unguarded query error.

The ablation rows of the closing notes come from this script; it trains with the project's
recipe (`train_network`) and personalises each test driver as the service does:

    python -m bench.ablation --fold 0 --set pretrain_driver_bias=false
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Literal, NamedTuple

import numpy as np
import torch

from metafollower.adapt import AdaptConfig, apply_delta
from metafollower.backend import to_numpy
from metafollower.events import Event, group_by_driver, read_events, standing
from metafollower.idm import squash, unsquash
from metafollower.model import LEARNED_LAG, CarFollower, static_params
from metafollower.personalize import (
    Adapter,
    _loss,
    adaptation_batch,
    split_for_guard,
    windows_batch,
)
from metafollower.profile import MIN_SAMPLES
from metafollower.simulate import Batch, spacing_mse, speed_mse
from trainer.evaluate import EvalConfig, Split, steps_at_bounds, vehicle_folds, vehicle_of
from trainer.report import code_version
from trainer.training import TrainConfig, split_support_query, train_network


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", default="data/zalazone.csv")
    p.add_argument("--fold", type=int, default=0)
    p.add_argument(
        "--train-events",
        help="with --test-events: train on this file, test on that one (a shift check) "
        "instead of a fold of --events",
    )
    p.add_argument("--test-events")
    p.add_argument("--seed", type=int, default=0)
    # "extend": `--set a=1 --set b=2` and `--set a=1 b=2` both set both (the report prints
    # the first form)
    p.add_argument(
        "--set", nargs="*", action="extend", default=[], help="TrainConfig field=JSON value"
    )
    p.add_argument(
        "--adapt", nargs="*", action="extend", default=[], help="AdaptConfig field=JSON value"
    )
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        help="test-time only: NAME:field=JSON,... overrides of the trained AdaptConfig "
        '(rates="start" ignores the learned rates; lag_rate=X multiplies a learned lag\'s '
        "learned rate by X; rate_scale=X multiplies every inner rate by X; choose=[1,4] adapts "
        "with each rate scale and serves the accepted delta with the lowest held-out error; "
        "extrapolate=[1,2,4] serves start + c × delta for the c with the lowest held-out "
        "error if the guard accepts it over the start; "
        'head_scale={"T":2} multiplies the learned rate of those head parameters; '
        "distance_scale=X multiplies each driver's rates by its start RMSE on the support over "
        "the training drivers' median, clipped to [1, X]; "
        'standstill="s0" starts each driver from its own standstill gap as s0 (the median '
        "spacing of the support's samples with both cars below 0.3 m/s, where IDM's gap is s0 "
        'alone; drivers without 2 s of them keep the start), standstill="s0T" also moves T so '
        "that the desired gap at the support's median moving speed stays the start's, "
        '"s0T_out" does so only where the start\'s s0 lies outside the 10th–90th percentile '
        "of those standing gaps; "
        'lag_search="speed" or "spacing" then sets the learned lag to the '
        "grid value whose support rollout fits that best; oracle=true adapts on the query events "
        "themselves, all of them, none held out, and scores the delta unguarded: the most that "
        "subspace and those steps can fit, a ceiling, not a result; rolling=K splits each query "
        "into K chronological chunks and predicts chunk k after adapting on the support and "
        "chunks before k, as a service re-adapting on a driver's new events would; crossfit=K "
        "predicts each of K query chunks after adapting, as the oracle does, on the other chunks: "
        "the oracle's fit out of sample; matched=M predicts each query event after adapting on "
        "the M support events nearest to it in what a service knows before predicting (the "
        "leader's speed profile, the warm-up's end); how a delta is served, on the support, in "
        "rolling or matched: unguarded=true serves it whatever the guard says, refit=true refits "
        "on every event, none held out, once the guard has accepted the delta fitted without "
        "the held-out ones); one extra personalised row each",
    )
    p.add_argument(
        "--test-order",
        choices=["chronological", "shuffled"],
        default="chronological",
        help="shuffled: each test driver's events in a seeded random order before the 1 : 2 "
        "support/query split, so support and query come from the same conditions (a "
        "diagnostic of how much the chronological split's shift costs, not the benchmark)",
    )
    return p


def train_config(sets: list[str]) -> TrainConfig:
    """The default TrainConfig with `--set field=JSON` overrides."""
    over = {k: json.loads(v) for k, v in (a.split("=", 1) for a in sets)}
    if over.get("lag") and "learned_lag" not in over:
        over["learned_lag"] = False  # as the trainer's CLI: a fixed lag asked alone replaces it
    return replace(TrainConfig(), **over)


def main() -> None:
    p = build_parser()
    args = p.parse_args()
    version = code_version()  # the code this run imported, not what the tree holds at its end
    torch.set_num_threads(1)
    tc = train_config(args.set)
    over = {k: json.loads(v) for k, v in (a.split("=", 1) for a in args.adapt)}
    tc = replace(tc, adapt=replace(tc.adapt, **over))
    specs = [_variant(spec, tc.adapt) for spec in args.variant]
    for name, (_, learned, lag_rate, search, *_) in specs:  # refused before any data is read
        if lag_rate != 1.0 and not (learned and tc.learned_lag and tc.adapt.learned_lr):
            p.error(f"--variant {name}: lag_rate scales a learned lag's learned rate")
        if search is not None and (search not in LAG_FITS or not tc.learned_lag):
            p.error(
                f"--variant {name}: lag_search is one of {sorted(LAG_FITS)}, with a learned lag"
            )
    if (args.train_events is None) != (args.test_events is None):
        p.error("--train-events and --test-events go together")
    if args.train_events:
        train, test = (
            group_by_driver(read_events(f)) for f in (args.train_events, args.test_events)
        )
        split = Split(-1, train, test, sorted({vehicle_of(d) for d in test}))
    else:
        drivers = group_by_driver(read_events(args.events))
        split = vehicle_folds(drivers, 5, seed=args.seed)[args.fold]
    t0 = time.perf_counter()
    trained = train_network("lstm_idm", split.train, tc, seed=args.seed,
                            pooled_de=EvalConfig().pooled_de)  # fmt: skip
    adapter = trained.adapter()
    model, start = adapter.model, adapter.start
    options = dict(specs)
    variants: dict[str, Adapter] = {}
    choices: dict[str, list[Adapter]] = {}
    for name, spec in specs:
        config, learned, lag_rate, mode = spec.config, spec.learned, spec.lag_rate, spec.mode
        if mode == "oracle" or (isinstance(mode, tuple) and mode[0] == "crossfit"):
            config = replace(config, validation_share=0.0, max_events=ORACLE_EVENTS)
        rates = trained.inner_lrs if learned else None
        if rates is not None and lag_rate != 1.0:
            rates = dict(rates, b_head=rates["b_head"].clone())
            rates["b_head"][model.config.lag_index] *= lag_rate
        adapter_v = _scaled(Adapter(model, start, config, rates), spec.rate_scale)
        variants[name] = _head_scaled(adapter_v, spec.head_scale)
        if spec.choose:
            choices[name] = [_scaled(variants[name], scale) for scale in spec.choose]
    # the training drivers' median start loss: how far a typical driver is from the start
    reference = (
        float(np.nanmedian([start_loss(adapter, split_support_query(evs)[0]) or np.nan
                            for evs in split.train.values()]))
        if any(o.distance_scale > 1.0 for _, o in specs) else float("nan")
    )  # fmt: skip
    factors: dict[str, dict[str, float]] = {}
    rows: dict[str, list[float]] = {"start": [], "personalised": [], "unguarded": []}
    rows |= {f"personalised[{name}]": [] for name in variants}
    at_bound: list[tuple[int, np.ndarray]] = []
    own: dict[str, dict[str, float]] = {}  # each test driver's adapted static head parameters
    rng = np.random.default_rng(args.seed)
    for evs in split.test.values():
        if args.test_order == "shuffled":
            evs = [evs[i] for i in rng.permutation(len(evs))]
        support, query = split_support_query(evs)
        q = Batch.from_events(query).numpy()

        def score(params: dict[str, torch.Tensor], q: Batch = q) -> float:
            return float(spacing_mse(model.compiled_net(to_numpy(params)).rollout(q), q).mean())

        def rolled(adapter: Adapter, how: str, chunks: int, serve: Serve, support=support,
                   query=query) -> float:  # fmt: skip
            """The query's mean error, each chunk predicted from the support and the chunks
            before it ("rolling") or, unguarded, from the query's other chunks ("crossfit")."""
            total = 0.0
            for part in np.array_split(np.arange(len(query)), chunks):
                if len(part) == 0:
                    continue
                chunk = Batch.from_events([query[i] for i in part]).numpy()
                if how == "crossfit":
                    events = [e for i, e in enumerate(query) if not part[0] <= i <= part[-1]]
                    params = apply_delta(start, adapter.personalize(events).delta)
                else:
                    params = _served(adapter, support + query[: part[0]], serve)
                total += score(params, chunk) * len(part)
            return total / len(query)

        outcome = adapter.personalize(support)
        rows["start"].append(score(start))
        rows["personalised"].append(score(outcome.params))
        rows["unguarded"].append(score(apply_delta(start, outcome.delta)))
        if model.config.kind == "lstm_idm":
            at_bound.append(steps_at_bounds(model, outcome.params, Batch.from_events(query)))
            own[evs[0].driver_id] = static_params(model, outcome.params)
        for name, varied in variants.items():
            mode, serve, search = options[name].mode, options[name].serve, options[name].search
            if isinstance(mode, tuple) and mode[0] == "matched":
                rows[f"personalised[{name}]"].append(
                    matched(varied, mode[1], serve, support, query, score)
                )
                continue
            if isinstance(mode, tuple):
                rows[f"personalised[{name}]"].append(rolled(varied, *mode, serve))
                continue
            if mode == "oracle":
                rows[f"personalised[{name}]"].append(
                    score(apply_delta(start, varied.personalize(query).delta))
                )
                continue
            if name in choices:
                rows[f"personalised[{name}]"].append(score(_chosen(choices[name], support)))
                continue
            if options[name].extrapolate:
                params = _extrapolated(varied, support, options[name].extrapolate)
                rows[f"personalised[{name}]"].append(score(params))
                continue
            how = options[name].standstill
            if how:
                moved = standstill_start(model, start, support, varied.config, how)
                if moved is not None:
                    own.setdefault(evs[0].driver_id, {})[f"s0[{name}]"] = static_params(
                        model, moved
                    )["s0"]
                    rows[f"personalised[{name}]"].append(
                        score(_served(replace(varied, start=moved), support, serve, start))
                    )
                    continue
            cap = options[name].distance_scale
            if cap > 1.0:
                factor = distance_factor(start_loss(varied, support), reference, cap)
                factors.setdefault(name, {})[evs[0].driver_id] = factor
                varied = _scaled(varied, factor)
            params = _served(varied, support, serve)
            if search is not None:
                batch = adaptation_batch(support, model.config, varied.config)
                params = _searched_lag(model, params, batch, search) if batch else params
                lag = static_params(model, params)["lag"]
                own[evs[0].driver_id][f"lag[{name}]"] = lag
            rows[f"personalised[{name}]"].append(score(params))
    info = trained.info
    steps = sum(n for n, _ in at_bound)
    counts = np.sum([c for _, c in at_bound], axis=0) if at_bound else np.zeros(0)
    shares = [float(c) / max(steps, 1) for c in np.atleast_1d(counts)]
    print(json.dumps({
        "fold": split.fold, "seed": args.seed,
        "transfer": [args.train_events, args.test_events] if args.train_events else None,
        "set": args.set, "adapt": args.adapt,
        "variants": args.variant, "test_order": args.test_order, **version,
        "steps_at_bound": dict(zip(model.config.param_names, shares, strict=False)),
        "seconds": time.perf_counter() - t0, "best_iteration": info["meta_best_iteration"],
        "meta_validation": info["meta_validation"],
        "meta_validation_average": info["meta_validation_average"],
        **{f"{k}_mean": float(np.mean(v)) for k, v in rows.items()},
        **{f"{k}_median": float(np.median(v)) for k, v in rows.items()},
        "per_driver": {k: dict(zip(split.test, v, strict=True)) for k, v in rows.items()},
        "static_params": own,
        "distance_reference": reference if factors else None,
        "distance_factors": factors or None,
        "head_rates": (  # the learned inner rates of the head's bias, by head parameter
            dict(zip(model.config.param_names, trained.inner_lrs["b_head"].tolist(), strict=True))
            if trained.inner_lrs is not None and "b_head" in trained.inner_lrs else None
        ),
    }))  # fmt: skip


# where a variant adapts: None (the support), "oracle" (the query itself, unguarded),
# ("rolling", K) (each of K query chunks from the support and the chunks before it) or
# ("crossfit", K) (each of K chunks from the others, unguarded) or ("matched", M) (each query
# event from the M support events whose conditions are nearest to what the service knows of it)
Mode = Literal["oracle"] | tuple[str, int] | None
# how a delta fitted on the support (or a rolling history) is served: as the service does
# ("guarded"), whatever the guard says ("unguarded"), or "refit": once the guard has accepted the
# delta fitted without the held-out events, the delta refitted on all of them, none held out
Serve = Literal["guarded", "unguarded", "refit"]


class Variant(NamedTuple):
    config: AdaptConfig
    learned: bool  # the learned inner rates (else the configuration's one rate)
    lag_rate: float  # factor on a learned lag's learned rate
    search: str | None  # the lag search's fit, or None
    mode: Mode
    serve: Serve
    rate_scale: float  # factor on every inner rate (learned or not)
    choose: tuple[float, ...]  # rate scales to adapt with, the held-out quarter choosing one
    extrapolate: tuple[float, ...]  # factors on the delta, the held-out quarter choosing one
    head_scale: dict[str, float]  # factor on the learned inner rate of named head parameters
    distance_scale: float  # > 1: each driver's rates × clip(√(its start loss / reference), 1, X)
    standstill: str | None  # "s0" / "s0T": start from the support's standstill gap (see help)


ORACLE_EVENTS = 10_000  # an oracle variant's inner loop reads every query window


def _variant(spec: str, base: AdaptConfig) -> tuple[str, Variant]:
    """'NAME:k=v,k=v' -> (NAME, the trained config with those fields and the variant's options)."""
    name, _, body = spec.partition(":")
    fields = re.split(r",(?![^\[{]*[\]}])", body)  # a JSON list's or object's commas stay
    over = {k: json.loads(v) for k, v in (a.split("=", 1) for a in fields if a)}
    learned = over.pop("rates", "learned") != "start"
    lag_rate = float(over.pop("lag_rate", 1.0))
    rate_scale = float(over.pop("rate_scale", 1.0))
    choose = tuple(float(x) for x in over.pop("choose", ()))
    extrapolate = tuple(float(x) for x in over.pop("extrapolate", ()))
    head_scale = {str(k): float(v) for k, v in over.pop("head_scale", {}).items()}
    distance_scale = float(over.pop("distance_scale", 1.0))
    standstill = over.pop("standstill", None)
    if standstill not in (None, *STANDSTILL_MODES):
        raise ValueError(f"variant {name}: standstill is one of {', '.join(STANDSTILL_MODES)}")
    search = over.pop("lag_search", None)
    oracle, chunks = bool(over.pop("oracle", False)), over.pop("rolling", None)
    cross, matched = over.pop("crossfit", None), over.pop("matched", None)
    free, refit = bool(over.pop("unguarded", False)), bool(over.pop("refit", False))
    if oracle + (chunks is not None) + (cross is not None) + (matched is not None) > 1:
        raise ValueError(f"variant {name}: one of oracle, rolling, crossfit, matched, not both")
    if free and refit:
        raise ValueError(f"variant {name}: one of unguarded, refit, not both")
    if (free or refit) and (oracle or cross is not None):
        raise ValueError(f"variant {name}: the oracle and crossfit are served unguarded already")
    mode: Mode = "oracle" if oracle else None
    if chunks is not None:
        mode = ("rolling", int(chunks))
    elif cross is not None:
        mode = ("crossfit", int(cross))
    elif matched is not None:
        mode = ("matched", int(matched))
    serve: Serve = "unguarded" if free else "refit" if refit else "guarded"
    config = replace(base, **over)
    if not learned:
        config = replace(config, learned_lr=False)
    if (choose or extrapolate) and (mode is not None or serve != "guarded"):
        raise ValueError(f"variant {name}: choose and extrapolate adapt on the support, guarded")
    if choose and extrapolate:
        raise ValueError(f"variant {name}: one of choose, extrapolate, not both")
    if head_scale and not (learned and config.learned_lr):
        raise ValueError(f"variant {name}: head_scale scales learned rates")
    if distance_scale < 1.0 or (distance_scale > 1.0 and (mode is not None or choose)):
        raise ValueError(f"variant {name}: distance_scale is a cap ≥ 1, on the support alone")
    if standstill and (mode is not None or choose or extrapolate or distance_scale > 1.0):
        raise ValueError(f"variant {name}: standstill adapts on the support, alone")
    return name, Variant(
        config, learned, lag_rate, search, mode, serve, rate_scale, choose, extrapolate,
        head_scale, distance_scale, standstill,
    )  # fmt: skip


def _scaled(adapter: Adapter, scale: float) -> Adapter:
    """The adapter with every inner rate multiplied by `scale`."""
    if scale == 1.0:
        return adapter
    if adapter.rates is None:
        return replace(adapter, config=replace(adapter.config, lr=adapter.config.lr * scale))
    return replace(adapter, rates={k: v * scale for k, v in adapter.rates.items()})


def _head_scaled(adapter: Adapter, factors: dict[str, float]) -> Adapter:
    """The adapter with the learned inner rate of each named head parameter × its factor."""
    if not factors:
        return adapter
    assert adapter.rates is not None  # refused at parsing otherwise
    names = adapter.model.config.param_names
    unknown = sorted(set(factors) - set(names))
    if unknown:
        raise ValueError(f"head_scale: no head parameter {unknown}; the head has {names}")
    head = adapter.rates["b_head"].clone()
    for k, factor in factors.items():
        head[names.index(k)] *= factor
    return replace(adapter, rates=dict(adapter.rates, b_head=head))


def start_loss(adapter: Adapter, events: list[Event]) -> float | None:
    """The start's spacing MSE on the support the inner loop would read (None: no window)."""
    batch = adaptation_batch(events, adapter.model.config, adapter.config)
    return None if batch is None else _loss(adapter.model, adapter.start, batch)


def distance_factor(loss: float | None, reference: float, cap: float) -> float:
    """How much longer a driver's inner step is: its start RMSE over the training drivers'
    median, clipped to [1, cap]; 1 where nothing is known."""
    if loss is None or not reference > 0 or not np.isfinite(loss):
        return 1.0
    return float(np.clip(np.sqrt(loss / reference), 1.0, cap))


def _chosen(adapters: list[Adapter], events: list[Event]) -> dict[str, torch.Tensor]:
    """Of the guard-accepted deltas, the one with the lowest held-out error; else the start."""
    outcomes = [a.personalize(events) for a in adapters]
    accepted = [(o.validation_after, i) for i, o in enumerate(outcomes) if o.activated]
    if not accepted:
        return adapters[0].start
    return outcomes[min((e, i) for e, i in accepted if e is not None)[1]].params


def _extrapolated(
    adapter: Adapter, events: list[Event], factors: tuple[float, ...]
) -> dict[str, torch.Tensor]:
    """start + c × delta for the c of `factors` with the lowest held-out error, if the guard
    accepts it (its tolerance over the start's error), else the start: a line search along
    the adapted delta, judged on the guard's held-out events."""
    outcome = adapter.personalize(events)
    _, held_out = split_for_guard(events, adapter.config.validation_share)
    batch = windows_batch(held_out, adapter.model.config, cap=adapter.config.max_events)
    if batch is None:
        return adapter.start
    arrays = batch.numpy()

    def error(params: dict[str, torch.Tensor]) -> float:
        net = adapter.model.compiled_net(to_numpy(params))
        return float(spacing_mse(net.rollout(arrays), arrays).mean())

    candidates = [
        apply_delta(adapter.start, {k: factor * v for k, v in outcome.delta.items()})
        for factor in factors
    ]
    errors = [error(p) for p in candidates]
    best = int(np.argmin(errors))
    limit = error(adapter.start) * (1.0 + adapter.config.guard_tolerance)
    return candidates[best] if errors[best] < limit else adapter.start


def _served(
    adapter: Adapter,
    events: list[Event],
    serve: Serve,
    population: dict[str, torch.Tensor] | None = None,
) -> dict[str, torch.Tensor]:
    """What a driver with these events (oldest first) is served under `serve`; `population`
    is what the guard compares with and falls back to, when the adapter starts elsewhere."""
    outcome = adapter.personalize(events, current=population)
    if serve == "unguarded":
        return apply_delta(adapter.start, outcome.delta)
    if serve == "refit" and outcome.activated:
        every = replace(adapter, config=replace(adapter.config, validation_share=0.0))
        return apply_delta(adapter.start, every.personalize(events).delta)
    return outcome.params


# "s0": s0 from the standing samples; "s0T": T moved too; "s0T_out": as "s0T", only for a
# driver whose standing gaps contradict the start (its s0 outside their 10th–90th percentile)
STANDSTILL_MODES = ("s0", "s0T", "s0T_out")


def standstill_start(
    model: CarFollower,
    start: dict[str, torch.Tensor],
    support: list[Event],
    config: AdaptConfig,
    how: str,
) -> dict[str, torch.Tensor] | None:
    """The start with s0 set to the median spacing of the standing samples of the events the
    inner loop reads (the guard's held-out ones excluded); with how="s0T" T moves too, so that
    s0 + v T at their median moving speed v is the start's. None: too few standing samples."""
    events, _ = split_for_guard(support, config.validation_share)
    s = np.concatenate([e.spacing for e in events])
    v = np.concatenate([e.follower_speed for e in events])
    still = standing(v, np.concatenate([e.leader_speed for e in events]))
    if still.sum() < MIN_SAMPLES:  # 2 s at 10 Hz: fewer, and the start's s0 stays
        return None
    names = list(model.config.bounds)
    lo, hi = (np.array(b) for b in zip(*model.config.bounds.values(), strict=True))
    values = squash(start["b_head"].double(), model.config.bounds).numpy()
    old = static_params(model, start)
    p10, gap, p90 = np.percentile(s[still], [10, 50, 90])
    if how == "s0T_out" and p10 <= old["s0"] <= p90:
        return None  # the start agrees with how this driver stands
    values[names.index("s0")] = float(gap)
    if how != "s0" and (v > 0.5).any():
        speed = float(np.median(v[v > 0.5]))
        values[names.index("T")] = old["T"] + (old["s0"] - values[names.index("s0")]) / speed
    margin = 0.01 * (hi - lo)  # off the sigmoid's flat tails
    values = np.clip(values, lo + margin, hi - margin)
    b_head = start["b_head"].clone()
    for n in ("s0", "T") if how != "s0" else ("s0",):
        i = names.index(n)
        b_head[i] = unsquash(torch.tensor(values[i : i + 1]), {n: model.config.bounds[n]})[0]
    return dict(start, b_head=b_head.to(start["b_head"].dtype))


def conditions(event: Event, history: int) -> np.ndarray:
    """What a service knows of an event before predicting it: the leader's whole speed profile
    (its mean and spread) and the follower's state at the end of the warm-up (speed, gap)."""
    lead = event.leader_speed
    return np.array([lead.mean(), lead.std(), event.follower_speed[history - 1],
                     event.spacing[history - 1]])  # fmt: skip


def nearest_in(support: list[Event], history: int) -> Callable[[Event, int], tuple[int, ...]]:
    """A lookup of the `size` support events whose conditions are nearest to an event's (each
    feature in units of its spread over the support), by index, oldest first as stored."""
    known = np.stack([conditions(e, history) for e in support])  # [S, 4]
    scale = known.std(axis=0) + 1e-6

    def nearest(event: Event, size: int) -> tuple[int, ...]:
        distance = np.linalg.norm((known - conditions(event, history)) / scale, axis=1)
        return tuple(sorted(np.argsort(distance, kind="stable")[:size].tolist()))

    return nearest


def matched(
    adapter: Adapter,
    size: int,
    serve: Serve,
    support: list[Event],
    query: list[Event],
    score: Callable[[dict[str, torch.Tensor], Batch], float],
) -> float:
    """The query's mean error, each event predicted after adapting on its nearest support
    events; the same selection adapts once."""
    nearest = nearest_in(support, adapter.model.config.history)
    served: dict[tuple[int, ...], dict[str, torch.Tensor]] = {}
    total = 0.0
    for event in query:
        chosen = nearest(event, size)
        if chosen not in served:
            served[chosen] = _served(adapter, [support[i] for i in chosen], serve)
        total += score(served[chosen], Batch.from_events([event]).numpy())
    return total / len(query)


# A diagnostic, not the service's recipe: after the inner loop, the learned lag set to the value
# of this grid whose rollout on the support fits best; by the speed error, where a delay shows
# directly, or by the spacing error the inner loop descends (ablation round 16).
LAG_GRID = tuple(round(0.1 * k, 1) for k in range(1, 21))  # s
LAG_FITS = {"speed": speed_mse, "spacing": spacing_mse}


def _searched_lag(
    model: CarFollower, params: dict[str, torch.Tensor], batch: Batch, fit: str
) -> dict[str, torch.Tensor]:
    """`params` with the head's lag at the LAG_GRID value whose rollout on `batch` fits best."""
    arrays, i = batch.numpy(), model.config.lag_index
    bounds = {LEARNED_LAG: model.config.bounds[LEARNED_LAG]}

    def with_lag(lag: float) -> dict[str, torch.Tensor]:
        head = params["b_head"].clone()
        head[i] = unsquash(torch.tensor([lag]), bounds)[0]
        return dict(params, b_head=head)

    def error(lag: float) -> float:
        result = model.compiled_net(to_numpy(with_lag(lag))).rollout(arrays)
        return float(LAG_FITS[fit](result, arrays).mean())

    return with_lag(min(LAG_GRID, key=error))


if __name__ == "__main__":
    main()
