"""Pre-training, MAML meta-training and plain fine-tuning of the LSTM(-IDM) network."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from metafollower.adapt import AdaptConfig, InnerRates, Params, adapt, per_driver, support_loss
from metafollower.events import Event
from metafollower.idm import IDMParams
from metafollower.model import CarFollower, ModelConfig, ModelKind
from metafollower.simulate import Batch


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one network's training (pre-train, then MAML)."""

    hidden: int = 32
    history: int = 10
    pretrain_iters: int = 400
    pretrain_batch: int = 128
    pretrain_lr: float = 3e-3
    meta_iters: int = 40
    meta_batch: int = 10  # drivers per outer step
    support_events: int = 16  # per driver and outer step
    query_events: int = 32
    meta_lr: float = 2e-4
    eval_every: int = 10  # MAML outer steps between validation checks
    validation_share: float = 0.15  # meta-train drivers held out to pick the best MAML step
    rate_lr: float = 1e-2  # Meta-SGD: Adam rate of the log inner rates
    outer_clip: float = 10.0
    first_order: bool = False
    adapt: AdaptConfig = field(default_factory=lambda: AdaptConfig(learned_lr=True))
    finetune_steps: int = 20  # baselines: Adam steps on the support events
    finetune_lr: float = 1e-3
    scratch_iters: int = 150  # "LSTM, no pre-train": Adam steps from a random init
    scratch_lr: float = 3e-3

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        d["adapt"] = AdaptConfig.from_dict(d["adapt"])
        return cls(**d)


@dataclass
class Task:
    """One meta-training driver: support (its earlier events) and query (its later ones)."""

    driver_id: str
    support: Batch
    query: Batch


def split_support_query(events: Sequence[Event]) -> tuple[list[Event], list[Event]]:
    """Chronological 1 : 2 split: the first third is support (the past), the rest query."""
    n_support = max(1, round(len(events) / 3))
    return list(events[:n_support]), list(events[n_support:])


def feature_stats(
    events: Sequence[Event],
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Mean and std of (spacing, follower speed, Δv) over all samples."""
    s = np.concatenate([e.spacing for e in events])
    v = np.concatenate([e.follower_speed for e in events])
    dv = np.concatenate([e.relative_speed for e in events])
    mean = tuple(float(x.mean()) for x in (s, v, dv))
    std = tuple(float(max(x.std(), 1e-3)) for x in (s, v, dv))
    return mean, std  # type: ignore[return-value]


def build_model(
    kind: ModelKind,
    events: Sequence[Event],
    config: TrainConfig,
    *,
    init_idm: IDMParams | None,
    seed: int,
) -> CarFollower:
    mean, std = feature_stats(events)
    cfg = ModelConfig(
        kind=kind,
        hidden=config.hidden,
        history=config.history,
        dt=events[0].dt,
        feature_mean=mean,
        feature_std=std,
    )
    torch.manual_seed(seed)
    return CarFollower(cfg, init_idm=init_idm)


def _sample(rng: np.random.Generator, n: int, k: int) -> torch.Tensor:
    return torch.as_tensor(rng.choice(n, size=k, replace=n < k))


def pretrain(
    model: CarFollower,
    events: Batch,
    config: TrainConfig,
    *,
    seed: int,
    iters: int | None = None,
    lr: float | None = None,
    progress: bool = False,
    label: str = "pre-train",
) -> list[float]:
    """Pooled training on closed-loop spacing MSE (Adam, random mini-batches of events)."""
    rng = np.random.default_rng(seed)
    iters = config.pretrain_iters if iters is None else iters
    opt = torch.optim.Adam(model.parameters(), lr=config.pretrain_lr if lr is None else lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(iters, 1))
    n = events.shape[0]
    losses = []
    for _ in tqdm(range(iters), desc=label, disable=not progress, leave=False):
        batch = events.index(_sample(rng, n, min(config.pretrain_batch, n)))
        loss = support_loss(model, dict(model.named_parameters()), batch)
        opt.zero_grad()
        loss.backward()
        _clip_and_step(list(model.parameters()), opt, config.outer_clip)
        sched.step()
        losses.append(float(loss.detach()))
    return losses


def _clip_and_step(
    weights: Sequence[torch.Tensor], opt: torch.optim.Optimizer, clip: float
) -> float:
    for p in weights:
        if p.grad is not None:
            torch.nan_to_num_(p.grad, nan=0.0, posinf=0.0, neginf=0.0)
    norm = float(torch.nn.utils.clip_grad_norm_(weights, clip))
    opt.step()
    return norm


def meta_train(
    model: CarFollower,
    tasks: Sequence[Task],
    config: TrainConfig,
    *,
    seed: int,
    progress: bool = False,
    label: str = "MAML",
    rates: InnerRates | None = None,
    validation: Sequence[Task] = (),
) -> dict[str, Any]:
    """MAML: inner loop on support events per driver, outer Adam on the adapted query loss.

    With `rates` (Meta-SGD) the per-weight inner rates are meta-learned alongside. With
    `validation` drivers, the adapted query loss on them is measured every `eval_every`
    outer steps (and before the first) and the best weights are kept: the outer gradient
    is noisy when a few diverging events dominate a batch.
    """
    rng = np.random.default_rng(seed)
    weights = list(model.parameters()) + (list(rates.parameters()) if rates is not None else [])
    groups: list[dict[str, Any]] = [{"params": list(model.parameters()), "lr": config.meta_lr}]
    if rates is not None:  # log-rates move on their own scale
        groups.append({"params": list(rates.parameters()), "lr": config.rate_lr})
    opt = torch.optim.Adam(groups)
    history: dict[str, Any] = {
        "query_loss": [],
        "support_before": [],
        "grad_norm": [],
        "validation": [],
    }
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    D = min(config.meta_batch, len(tasks))
    for it in tqdm(range(config.meta_iters + 1), desc=label, disable=not progress, leave=False):
        if validation and (it % config.eval_every == 0 or it == config.meta_iters):
            score = validation_loss(model, validation, config, rates)
            history["validation"].append((it, score))
            if best is None or score < best[0]:
                best = (score, it, _snapshot(model, rates))
        if it == config.meta_iters:
            break
        chosen = rng.choice(len(tasks), size=D, replace=False)
        support = Batch.stack(
            [
                tasks[i].support.index(
                    _sample(rng, tasks[i].support.shape[0], config.support_events)
                )
                for i in chosen
            ]
        )
        query = Batch.stack(
            [
                tasks[i].query.index(_sample(rng, tasks[i].query.shape[0], config.query_events))
                for i in chosen
            ]
        )
        params = per_driver(dict(model.named_parameters()), D)
        fast, before = adapt(
            model,
            params,
            support,
            config.adapt,
            differentiable=True,
            first_order=config.first_order,
            inner_lrs=rates() if rates is not None else None,
        )
        loss = support_loss(model, fast, query).mean()
        opt.zero_grad()
        loss.backward()
        history["grad_norm"].append(_clip_and_step(weights, opt, config.outer_clip))
        history["query_loss"].append(float(loss.detach()))
        history["support_before"].append(before[0] if before else math.nan)
    if best is not None:
        _restore(model, rates, best[2])
        history["best_iteration"] = best[1]
    return history


def validation_loss(
    model: CarFollower, tasks: Sequence[Task], config: TrainConfig, rates: InnerRates | None
) -> float:
    """Mean over drivers of the query spacing MSE after the inner loop on their support."""
    params = {n: p.detach() for n, p in model.named_parameters()}
    lrs = {n: r.detach() for n, r in rates().items()} if rates is not None else None
    scores = []
    for task in tasks:
        support = task.support.index(
            slice(max(0, task.support.shape[0] - config.adapt.max_events), None)
        )
        fast, _ = adapt(model, params, support, config.adapt, inner_lrs=lrs)
        with torch.no_grad():
            scores.append(float(support_loss(model, fast, task.query)))
    return float(np.mean(scores))


def _snapshot(model: CarFollower, rates: InnerRates | None) -> dict[str, torch.Tensor]:
    state = {f"net.{n}": p.detach().clone() for n, p in model.named_parameters()}
    if rates is not None:
        state.update({f"rate.{n}": p.detach().clone() for n, p in rates.named_parameters()})
    return state


def _restore(model: CarFollower, rates: InnerRates | None, state: dict[str, torch.Tensor]) -> None:
    with torch.no_grad():
        for n, p in model.named_parameters():
            p.copy_(state[f"net.{n}"])
        if rates is not None:
            for n, p in rates.named_parameters():
                p.copy_(state[f"rate.{n}"])


def split_validation(
    tasks: Sequence[Task], *, share: float, seed: int
) -> tuple[list[Task], list[Task]]:
    """Hold out a share of the meta-train drivers (at least 2, if 6 or more) for model selection."""
    n_val = max(2, round(len(tasks) * share)) if len(tasks) >= 6 and share > 0 else 0
    order = np.random.default_rng(seed + 7919).permutation(len(tasks))
    held = set(order[:n_val].tolist())
    return [t for i, t in enumerate(tasks) if i not in held], [
        t for i, t in enumerate(tasks) if i in held
    ]


def make_tasks(drivers: dict[str, list[Event]]) -> list[Task]:
    tasks = []
    for driver_id, evs in drivers.items():
        support, query = split_support_query(evs)
        tasks.append(Task(driver_id, Batch.from_events(support), Batch.from_events(query)))
    return tasks


def finetune(
    model: CarFollower, params: Params, support: Batch, *, steps: int, lr: float
) -> Params:
    """Plain fine-tuning (the baselines): Adam on the support events, all weights."""
    fast = {n: p.detach().clone().requires_grad_() for n, p in params.items()}
    opt = torch.optim.Adam(fast.values(), lr=lr)
    for _ in range(steps):
        loss = support_loss(model, fast, support)
        opt.zero_grad()
        loss.backward()
        _clip_and_step(list(fast.values()), opt, 10.0)  # an inf gradient must not become NaN
    return {n: p.detach() for n, p in fast.items()}
