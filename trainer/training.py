"""Pre-training, MAML meta-training and plain fine-tuning of the LSTM(-IDM) network."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm.auto import tqdm

from metafollower.adapt import (
    MIN_STANDING,
    AdaptConfig,
    InnerRates,
    Params,
    adapt,
    compiled_loss_and_grads,
    per_driver,
    support_loss,
)
from metafollower.artifact import DataSummary, Manifest, save_artifact
from metafollower.backend import to_numpy
from metafollower.events import Event, group_by_driver, standing
from metafollower.idm import HEAD_BOUNDS, STATIC_PARAM_NAMES, IDMParams
from metafollower.model import (
    LAG_BOUNDS,
    LEARNED_LAG,
    CarFollower,
    ModelConfig,
    ModelKind,
    equilibrium_gap_of,
)
from metafollower.personalize import Adapter, adaptation_batch, start_of
from metafollower.simulate import Batch, spacing_mse
from trainer.distributed import RowLayout, TaskShare

# the learned lag's inner rate starts at this × the others' by default (round 38: the 5-fold
# level, the human drivers back half of what the lag at 1× cost them)
LAG_RATE_SCALE = 10.0


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one network's training (pre-train, then MAML)."""

    hidden: int = 32
    history: int = 10
    # the physics head's parameters and their bounds (the first five are IDM's)
    head_bounds: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(HEAD_BOUNDS))
    # MetaFollower's handover (s, 0: off; see ModelConfig.handover); the plain LSTM has none:
    # its free output can continue the observed acceleration by itself. 1 s: ablation round 5
    handover: float = 1.0
    lag: float = 0.0  # MetaFollower's acceleration lag (s, 0: off; see ModelConfig.lag)
    # each driver's own lag instead: a static head parameter (model.LEARNED_LAG, from
    # model.LAG_START), pre-trained per driver and adapted by the inner loop with v0, T, s0.
    # On since round 37, beside the gate biases: 5-fold −5.1 % by mean, −4.3 % by driver median
    learned_lag: bool = True
    # the learned lag's inner rate starts at this × adapt.lr (Meta-SGD then learns it): its
    # gradient is small beside v0's, T's and s0's, so at one common start the steps barely move it.
    # None: LAG_RATE_SCALE with a learned lag and learned rates (round 38), else 1 (none to scale)
    lag_rate_scale: float | None = None
    # IDM's acceleration exponent δ in MetaFollower's head (4: Treiber's); a smaller δ weakens
    # the free-road pull below v0, the pull that closes in on a far leader
    idm_delta: float = 4.0
    pretrain_iters: int = 400
    pretrain_batch: int = 128
    pretrain_lr: float = 3e-3
    pretrain_driver_bias: bool = True  # each pre-training driver gets its own head bias
    pretrain_drivers: int = 8  # drivers per pre-training batch (with driver biases)
    driver_bias_lr: float = 3e-2
    meta_iters: int = 150
    meta_batch: int = 12  # drivers per outer step
    support_events: int = 16  # per driver and outer step (second-order path only)
    query_events: int = 16
    meta_lr: float = 1e-3
    eval_every: int = 25  # MAML outer steps between validation checks
    # Checkpoint averaging: the mean of the weights (and log rates) at the validation checks
    # after the start, a variance cut along one outer trajectory. "select": kept where it
    # scores better on the validation drivers than the best single check; "always": kept.
    checkpoint_average: Literal["off", "select", "always"] = "off"
    # Outer loops from the one pre-trained network, each with its own draws of drivers and
    # query samples and its own selection; their kept weights (and log rates) are averaged
    # (1: the single loop). A variance cut across loops where checkpoint averaging cuts it
    # along one; it costs this many outer loops, not pre-trainings.
    outer_loops: int = 1
    meta_validation_share: float = 0.15  # drivers held out to pick the best MAML step
    # Refit: meta-validation only chooses how many outer steps to take; a second run from
    # scratch then trains on every meta-train driver, the held-out ones included, and stops
    # at that step of the same schedule. Round 35: −2.3 % and −1.4 % on the 5-fold's two
    # draws, but +8.2 % (human → ACC) and +5.8 % (≥ 8 → ≤ 6 m/s) on two shifts: off.
    refit: bool = False
    # what the refit's second run pre-trains on: "all" the drivers, or none, keeping the
    # selecting run's pre-trained network ("selecting"; every driver then enters MAML only).
    # Round 36: −1.2 % and −0.4 % on the 5-fold's two draws, human → ACC +10.8 % and +2.0 %
    refit_pretraining: Literal["all", "selecting"] = "all"
    # stop the first-order outer loop after this many steps of its `meta_iters` schedule
    # (None: all of them); the refit's second run sets it
    meta_stop_at: int | None = None
    rate_lr: float = 2e-2  # Meta-SGD: Adam rate of the log inner rates
    outer_clip: float = 10.0
    # Settling: weight of the spacing error, over the tail of 120 s rollouts behind steady
    # leaders, against the driver's own equilibrium gap (0: off). The data alone reward a soft
    # gap pull that settles too slowly; this term asks for a firm one only where the leader is
    # steady, so the LSTM can keep the transient response soft (see `settling_batch`).
    settle_weight: float = 0.3
    first_order: bool = True  # on the compiled loop; False: second order on torch
    # the inner loop of MetaFollower (LSTM-IDM): the driver's own head parameters and the
    # LSTM's gate biases (a constant driver context in every gate; ablation round 30), learned
    # rates, K = 10; the guard refuses only a delta that raises the held-out error by > 50 %
    adapt: AdaptConfig = field(
        default_factory=lambda: AdaptConfig(
            scope="biases",
            lr=1e-2,
            grad_clip=30.0,
            learned_lr=True,
            steps=10,
            max_events=24,
            guard_tolerance=0.5,
            # a standing driver adapted with and without the standstill start, the held-out
            # events choosing (round 31: level on the five checks, −15 % ACC → slow humans)
            standstill_choice=True,
        )
    )
    # the plain LSTM's (its head is one acceleration: nothing driver-like to move but weights)
    lstm_adapt: AdaptConfig = field(
        default_factory=lambda: AdaptConfig(
            scope="all", learned_lr=True, max_events=24, guard_tolerance=0.5
        )
    )
    # Synthetic IDM drivers added to the meta-train drivers (never to meta-validation, the
    # normalisation or the pooled IDM the head starts from), their parameters drawn from
    # `metafollower.synthetic.IDENTIFICATION_RANGES` (T from `synthetic_time_gap`): a prior for
    # behaviour the real training drivers do not span, e.g. ACC gaps from human drivers only.
    # Two by default: enough to carry the prior where the real drivers are narrow, too few to
    # crowd out many real ones (reports/ablation.md, rounds 9, 13 and 24). 0: none.
    synthetic_drivers: int = 2
    synthetic_events: int = 40  # per synthetic driver, 15 s each
    synthetic_time_gap: tuple[float, float] = (0.8, 2.5)  # s: the range their T is drawn from
    # the i-th driver's T drawn inside the i-th of N equal parts of that range (its own uniform
    # draw scaled into the part), so that a few drivers always span it; the other parameters
    # and the leaders are the plain draw's
    synthetic_stratified: bool = False
    # m/s²: the range their IDM a is drawn from (IDENTIFICATION_RANGES' by default); a wider one
    # gives the prior launches harder than the ACC cars' (reports/ablation.md, round 29)
    synthetic_accel: tuple[float, float] = (0.8, 2.0)
    # the same stratification for a: gentle and hard launchers alike (round 29b)
    synthetic_accel_stratified: bool = False
    # s: each synthetic driver's acceleration lag drawn from this range, as real cars and people
    # respond with a delay (`generate(lags=…)`); None: they respond at once
    synthetic_lags: tuple[float, float] | None = None
    # The standstill start (`AdaptConfig.standstill_start`) switched on for a run whose real
    # meta-train drivers mostly never stand: its start cannot have learned s0 apart from T,
    # so a driver's standing gap is the only measure of it (ablation round 31). An explicit
    # `adapt.standstill_start` wins; False here leaves the configured value as it is.
    standstill_auto: bool = True
    # Meta-validation scores each checkpoint by personalising its drivers: with the standstill
    # choice in that personalisation (True) or without it (False, shipped). The choice's
    # per-driver pick moves a checkpoint's score by more than the checkpoints differ: with it,
    # one fold of the second draw kept outer step 0 and lost 25 % (ablation round 32).
    select_with_choice: bool = False
    # The start (outer step 0, the pre-trained network) is kept only where its validation score
    # beats the best later check's by more than this share (0: the plain minimum). The checks
    # after it differ by a few per cent on one or two held-out vehicles, so the plain minimum
    # keeps the start by a noise margin in about one run of four.
    start_margin: float = 0.0
    # More evidence for model selection: from every real meta-train driver this share of its
    # events, its latest, is held back from pre-training and MAML. Meta-validation then also
    # personalises each such driver on its own support and scores these later events; the
    # held-out vehicles and these events share a check's score (0: vehicles only). Round 34:
    # the events cost the training more than they buy selection (+3.5 % on the 5-fold); off.
    validation_events_share: float = 0.0
    # the held-back events' part of that score (0: scored and recorded, but not counted)
    validation_events_weight: float = 0.5
    finetune_steps: int = 20  # baselines: Adam steps on the support events
    finetune_lr: float = 1e-3
    scratch_iters: int = 150  # "LSTM, no pre-train": Adam steps from a random init
    scratch_lr: float = 3e-3

    def __post_init__(self) -> None:
        if self.learned_lag and self.lag > 0:
            raise ValueError("a fixed lag and each driver's own (learned_lag): one or the other")
        lags = self.synthetic_lags
        if lags is not None and not (len(lags) == 2 and 0 <= lags[0] <= lags[1]):
            raise ValueError("synthetic_lags is a range (low, high) of lags ≥ 0 s")
        a_lo, a_hi = self.synthetic_accel
        if not 0 < a_lo <= a_hi:
            raise ValueError("synthetic_accel is a range (low, high) of accelerations > 0 m/s²")
        if self.lag_rate_scale is not None and not self.lag_rate_scale > 0:  # NaN too
            raise ValueError("lag_rate_scale must be positive")
        if not 0 <= self.start_margin < 1:
            raise ValueError("start_margin is a share in [0, 1)")
        if self.outer_loops < 1:
            raise ValueError("outer_loops counts outer loops, at least 1")
        if not 0 <= self.meta_validation_share < 0.5:
            raise ValueError("meta_validation_share is a share in [0, 0.5)")
        if self.meta_stop_at is not None and not (
            0 <= self.meta_stop_at <= self.meta_iters and self.first_order
        ):
            raise ValueError("meta_stop_at is a step of the first-order loop, 0 to meta_iters")
        if self.refit and not (
            self.meta_validation_share > 0
            and self.first_order
            and self.outer_loops == 1
            and self.checkpoint_average == "off"
            and self.validation_events_share == 0
        ):
            raise ValueError(
                "refit chooses one step on held-out drivers (meta_validation_share > 0) of one "
                "first-order loop, without checkpoint averaging or held-back events"
            )
        if self.refit_pretraining != "all" and not self.refit:
            raise ValueError("refit_pretraining is what the refit's second run pre-trains on")
        if not 0 <= self.validation_events_share < 0.5:
            raise ValueError("validation_events_share is a share in [0, 0.5)")
        if not 0 <= self.validation_events_weight <= 1:
            raise ValueError("validation_events_weight is a weight in [0, 1]")
        scalable = self.learned_lag and self.adapt.learned_lr
        if self.lag_rate_scale not in (None, 1.0) and not scalable:
            raise ValueError("lag_rate_scale scales a learned lag's learned inner rate")

    @property
    def lag_rate_start(self) -> float:
        """The factor the learned lag's inner rate starts at (1 where there is none to scale)."""
        if self.lag_rate_scale is not None:
            return self.lag_rate_scale
        return LAG_RATE_SCALE if self.learned_lag and self.adapt.learned_lr else 1.0

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "lag_rate_scale": self.lag_rate_start}  # what was trained


@dataclass
class Task:
    """One meta-training driver: support (its earlier events) and query (its later ones).

    `support` is what the inner loop reads of `support_events`, selected as personalisation
    selects it (`adaptation_batch`)."""

    driver_id: str
    support_events: list[Event]
    support: Batch
    query: Batch

    @property
    def query_np(self) -> Batch:
        return self.query.numpy()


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
    bounds = {k: (float(lo), float(hi)) for k, (lo, hi) in config.head_bounds.items()}
    static: tuple[str, ...] = STATIC_PARAM_NAMES
    if config.learned_lag and kind == "lstm_idm":
        bounds[LEARNED_LAG], static = LAG_BOUNDS, (*static, LEARNED_LAG)
    cfg = ModelConfig(
        kind=kind,
        hidden=config.hidden,
        history=config.history,
        event_window=max(len(e) for e in events),  # the longest event it is trained on
        dt=events[0].dt,
        feature_mean=mean,
        feature_std=std,
        bounds=bounds,
        static_params=static,
        handover=config.handover if kind == "lstm_idm" else 0.0,
        lag=config.lag if kind == "lstm_idm" else 0.0,
        delta=config.idm_delta,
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
    """Pooled training on closed-loop spacing MSE (Adam, random mini-batches of events).

    The gradient comes from the compiled loop (`compiled_loss_and_grads`: autograd's numbers
    within the kernel tests' tolerance, about ten times faster on this machine's CPU)."""
    rng = np.random.default_rng(seed)
    iters = config.pretrain_iters if iters is None else iters
    opt = torch.optim.Adam(model.parameters(), lr=config.pretrain_lr if lr is None else lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(iters, 1))
    arrays = events.numpy()
    n = events.shape[0]
    names = [name for name, _ in model.named_parameters()]
    losses = []
    for _ in tqdm(range(iters), desc=label, disable=not progress, leave=False):
        batch = arrays.index(_sample(rng, n, min(config.pretrain_batch, n)).numpy())
        params = {name: p.detach() for name, p in model.named_parameters()}
        value, grads = compiled_loss_and_grads(model, params, batch, "spacing_mse", names)
        settle = settling_grads(model, params, rng, config.settle_weight)
        for (name, p), g in zip(model.named_parameters(), grads, strict=True):
            p.grad = g + settle[name] if name in settle else g
        _clip_and_step(list(model.parameters()), opt, config.outer_clip)
        sched.step()
        losses.append(value)
    return losses


def pretrain_with_driver_biases(
    model: CarFollower,
    drivers: dict[str, Batch],
    config: TrainConfig,
    *,
    seed: int,
    progress: bool = False,
    label: str = "pre-train",
) -> list[float]:
    """Pre-training in which every driver has its own head bias (its own v0, T, s0, …).

    The shared network learns to drive under whichever driver parameters the bias gives
    (what the inner loop will move), instead of one average; each driver's offset is kept
    centred, so the shared bias stays the population's. Compiled gradients, Adam."""
    rng = np.random.default_rng(seed)
    names = [name for name, _ in model.named_parameters()]
    ids = sorted(drivers)
    arrays = [drivers[d].numpy() for d in ids]
    offsets = torch.zeros(len(ids), model.config.head_size, requires_grad=True)
    opt = torch.optim.Adam(
        [
            {"params": list(model.parameters()), "lr": config.pretrain_lr},
            {"params": [offsets], "lr": config.driver_bias_lr},
        ]
    )
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(config.pretrain_iters, 1))
    k = min(config.pretrain_drivers, len(ids))
    per = max(1, config.pretrain_batch // k)
    losses = []
    for _ in tqdm(range(config.pretrain_iters), desc=label, disable=not progress, leave=False):
        shared = {name: p.detach() for name, p in model.named_parameters()}
        totals = {name: torch.zeros_like(p) for name, p in shared.items()}
        offset_grad = torch.zeros_like(offsets)
        values = []
        for i in rng.choice(len(ids), size=k, replace=False):
            batch = arrays[i].index(_sample(rng, arrays[i].shape[0], per).numpy())
            own = shared | {"b_head": shared["b_head"] + offsets[i].detach()}
            value, grads = compiled_loss_and_grads(model, own, batch, "spacing_mse", names)
            for name, g in zip(names, grads, strict=True):
                totals[name] += g / k
            offset_grad[i] = grads[names.index("b_head")] / k
            values.append(value)
        own = shared | {"b_head": shared["b_head"] + offsets[i].detach()}  # the last driver's
        for name, g in settling_grads(model, own, rng, config.settle_weight).items():
            totals[name] += g
            if name == "b_head":
                offset_grad[i] += g
        for name, p in model.named_parameters():
            p.grad = totals[name]
        offsets.grad = offset_grad
        _clip_and_step([*model.parameters(), offsets], opt, config.outer_clip)
        sched.step()
        with torch.no_grad():  # the mean offset belongs to the shared bias
            mean = offsets.mean(0)
            offsets.sub_(mean)
            model.b_head.add_(mean)
        losses.append(float(np.mean(values)))
    return losses


SETTLE_SECONDS = 120.0  # the rollout a settling check runs (tests/test_equilibrium.py)
SETTLE_TAIL_SECONDS = 70.0  # scored: the last 70 s, i.e. settled within 50 s
SETTLE_STARTS = (0.5, 2.0)  # start gap / equilibrium gap


def settling_batch(
    model: CarFollower, params: Params, rng: np.random.Generator, *, speeds: int = 3
) -> Batch | None:
    """Steady leaders at random speeds (8–28 m/s), the follower starting at half and twice
    the driver's equilibrium gap at the leader's speed; the target spacing over the scored
    tail is that gap (NumPy arrays, for the compiled loop). None where the driver has none."""
    cfg = model.config
    n = round(SETTLE_SECONDS / cfg.dt) + cfg.history
    v = np.repeat(rng.uniform(8.0, 28.0, size=speeds), len(SETTLE_STARTS))  # [B]
    gap = np.array([equilibrium_gap_of(model, params, float(x)) for x in v])
    if not np.isfinite(gap).all():
        return None
    spacing = np.repeat(gap[:, None], n, axis=1).astype(np.float32)  # [B, n]
    spacing[:, : cfg.history] *= np.tile(SETTLE_STARTS, speeds)[:, None]
    speed = np.repeat(v[:, None], n, axis=1).astype(np.float32)
    mask = np.zeros(spacing.shape, bool)
    mask[:, n - round(SETTLE_TAIL_SECONDS / cfg.dt) :] = True
    return Batch(spacing, speed, speed.copy(), np.zeros_like(spacing), mask, cfg.dt)


def settling_grads(
    model: CarFollower, params: Params, rng: np.random.Generator, weight: float
) -> Params:
    """`weight` × the settling loss's gradient by parameter name (empty when off), with none
    for the static head outputs: the gap a driver settles at is the data's to set, only how
    fast it gets there is this term's."""
    if weight <= 0 or model.config.kind != "lstm_idm":  # a plain LSTM has no equilibrium gap
        return {}
    batch = settling_batch(model, params, rng)
    if batch is None:
        return {}
    names = [n for n, _ in model.named_parameters()]
    _, grads = compiled_loss_and_grads(model, params, batch, "spacing_mse", names)
    dynamic = model.get_buffer("head_mask")
    return {
        n: g * weight * (dynamic if n == "b_head" else 1.0)
        for n, g in zip(names, grads, strict=True)
    }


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
    later: Sequence[Task] = (),
) -> dict[str, Any]:
    """MAML: inner loop on support events per driver, outer Adam on the adapted query loss.

    With `rates` (Meta-SGD) the per-weight inner rates are meta-learned alongside. With
    `validation` drivers, the adapted query loss on them is measured every `eval_every`
    outer steps (and before the first) and the best weights are kept: the outer gradient
    is noisy when a few diverging events dominate a batch.
    """
    rng = np.random.default_rng(seed)
    weights = list(model.parameters()) + (list(rates.parameters()) if rates is not None else [])
    opt = _outer_optimizer(model, rates, config)
    selection = _Selection(model, rates, validation, config, later=later)
    history = selection.history
    D = min(config.meta_batch, len(tasks))
    for it in tqdm(range(config.meta_iters + 1), desc=label, disable=not progress, leave=False):
        selection.check(it)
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
        start = {n: p.detach() for n, p in model.named_parameters()}
        for n, g in settling_grads(model, start, rng, config.settle_weight).items():
            p = model.get_parameter(n)
            p.grad = g if p.grad is None else p.grad + g
        history["grad_norm"].append(_clip_and_step(weights, opt, config.outer_clip))
        history["query_loss"].append(float(loss.detach()))
        history["support_before"].append(before[0] if before else math.nan)
    selection.keep_best()
    return history


def meta_train_first_order(
    model: CarFollower,
    tasks: Sequence[Task],
    config: TrainConfig,
    *,
    seed: int,
    progress: bool = False,
    label: str = "MAML (first order)",
    rates: InnerRates | None = None,
    validation: Sequence[Task] = (),
    share: TaskShare | None = None,
    later: Sequence[Task] = (),
) -> dict[str, Any]:
    """First-order MAML on the compiled loop: the service's own inner loop per driver, then
    the query loss's gradient at the adapted weights as the outer gradient.

    The inner loop is `adapt` exactly as personalisation runs it (the same support selection,
    steps, rates and clip); only the outer gradient drops the second-order terms. With
    `rates` (Meta-SGD), a rate's first-order gradient is −Σ_k g_query · g_step_k: a step that
    kept pointing where the query loss falls should have been longer. Validation drivers are
    personalised as the service does it (guard included) every `eval_every` outer steps; the
    best weights are kept.

    `share` spreads each meta-batch's drivers over torch.distributed ranks (`trainer.
    distributed`); the ranks' sum is the single process's, to the bit.
    """
    rng = np.random.default_rng(seed)
    opt = _outer_optimizer(model, rates, config)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(config.meta_iters, 1))
    names = [n for n, _ in model.named_parameters()]
    share = share or TaskShare()
    queries = [t.query.numpy() for t in tasks]
    supports = [t.support.numpy() for t in tasks]
    selection = _Selection(model, rates, validation, config, share, later=later)
    history = selection.history
    D = min(config.meta_batch, len(tasks))
    stop = config.meta_iters if config.meta_stop_at is None else config.meta_stop_at
    for it in tqdm(range(stop + 1), desc=label, disable=not progress, leave=False):
        selection.check(it)
        if it == stop:
            break
        params = {n: p.detach() for n, p in model.named_parameters()}
        lrs = {n: r.detach() for n, r in rates().items()} if rates is not None else None
        rate_names = sorted(lrs or {})  # the adapted tensors, with Meta-SGD
        total = {n: torch.zeros_like(p) for n, p in params.items()}
        rate_total = {n: torch.zeros_like(r) for n, r in (lrs or {}).items()}
        # every rank draws the same drivers and query samples; `share` says who computes which
        picks = [
            (int(i), _sample(rng, queries[i].shape[0], config.query_events).numpy())
            for i in rng.choice(len(tasks), size=D, replace=False)
        ]
        layout = RowLayout(2, [*params.values(), *((lrs or {})[n] for n in rate_names)])
        task_row = partial(
            _first_order_row,
            model,
            config,
            params,
            lrs,
            names,
            rate_names,
            layout,
            supports,
            queries,
            picks,
        )
        q_losses, s_losses = [], []
        for row in share.map(task_row, D, layout.width):  # in the batch's order
            (value, first), parts = layout.unpack(row)
            for n, g in zip(names, parts[: len(names)], strict=True):
                total[n] += torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0) / D
            for n, c in zip(rate_names, parts[len(names) :], strict=True):
                rate_total[n] += c / D
            q_losses.append(value)
            s_losses.append(first)
        for n, g in settling_grads(model, params, rng, config.settle_weight).items():
            total[n] += g
        for n, p in model.named_parameters():
            p.grad = total[n].to(p.dtype)
        if rates is not None:
            for n, p in rates.log_rates.items():
                p.grad = torch.nan_to_num(rate_total[n]).to(p.dtype)
        weights = list(model.parameters()) + (list(rates.parameters()) if rates else [])
        history["grad_norm"].append(_clip_and_step(weights, opt, config.outer_clip))
        sched.step()
        history["query_loss"].append(float(np.mean(q_losses)))
        history["support_before"].append(float(np.mean(s_losses)))
    selection.keep_best()
    return history


def _first_order_row(
    model: CarFollower,
    config: TrainConfig,
    params: Params,
    lrs: Params | None,
    names: list[str],
    rate_names: list[str],
    layout: RowLayout,
    supports: Sequence[Batch],
    queries: Sequence[Batch],
    picks: Sequence[tuple[int, np.ndarray]],
    position: int,
) -> torch.Tensor:
    """One driver of a first-order outer step, as a row: its query loss, its first support
    loss, its meta-gradient and, with Meta-SGD, its rate gradient (before the 1/D)."""
    i, sample = picks[position]
    steps: list[Params] = []
    fast, before = adapt(model, params, supports[i], config.adapt, inner_lrs=lrs, record=steps)
    q = queries[i].index(sample)
    value, grads = compiled_loss_and_grads(model, fast, q, config.adapt.loss, names)
    rate_parts = []
    if lrs is not None:
        g_query = dict(zip(names, grads, strict=True))
        for n in rate_names:  # ∂L/∂log α = α · ∂L/∂α, ∂L/∂α ≈ −Σ_k g_query g_k
            along = sum(step[n] for step in steps)
            rate_parts.append(-(lrs[n] * g_query[n] * along))
    first = before[0] if before else math.nan
    return layout.pack([value, first], [*grads, *rate_parts])


def personalized_validation(
    model: CarFollower,
    tasks: Sequence[Task],
    config: TrainConfig,
    rates: InnerRates | None,
    share: TaskShare | None = None,
) -> float:
    """Mean over drivers of the query spacing MSE after personalisation as the service runs it."""
    lrs = {n: r.detach().clone() for n, r in rates().items()} if rates is not None else None
    adapt = config.adapt
    if not config.select_with_choice:
        adapt = replace(adapt, standstill_choice=False)
    adapter = Adapter(model, start_of(model), adapt, lrs)

    def score(position: int) -> torch.Tensor:
        task = tasks[position]
        outcome = adapter.personalize(task.support_events)
        result = model.compiled_net(to_numpy(outcome.params)).rollout(task.query_np)
        return torch.tensor([float(spacing_mse(result, task.query_np).mean())], dtype=torch.float64)

    rows = (share or TaskShare()).map(score, len(tasks), 1)
    return float(np.mean([float(row[0]) for row in rows]))


def _outer_optimizer(
    model: CarFollower, rates: InnerRates | None, config: TrainConfig
) -> torch.optim.Adam:
    """Adam over the network and, with Meta-SGD, the log inner rates (on their own scale)."""
    groups: list[dict[str, Any]] = [{"params": list(model.parameters()), "lr": config.meta_lr}]
    if rates is not None:
        groups.append({"params": list(rates.parameters()), "lr": config.rate_lr})
    return torch.optim.Adam(groups)


class _Selection:
    """Model selection of the outer loop: the personalised query error of the validation
    drivers every `eval_every` steps (and at the start and the end); the best step is kept.
    With `later` tasks (meta-train drivers' held-back events) a check's score weighs the two
    groups' means by `validation_events_weight`."""

    def __init__(
        self,
        model: CarFollower,
        rates: InnerRates | None,
        validation: Sequence[Task],
        config: TrainConfig,
        share: TaskShare | None = None,
        *,
        later: Sequence[Task] = (),
    ):
        self.model, self.rates, self.validation, self.config = model, rates, validation, config
        self.share, self.later = share, later
        self.history: dict[str, Any] = {
            "query_loss": [],
            "support_before": [],
            "grad_norm": [],
            "validation": [],
        }
        if later:  # (step, held-out vehicles, held-back events) per check
            self.history["validation_groups"] = []
        self.best: tuple[float, int, dict[str, torch.Tensor]] | None = None
        self.start: tuple[float, int, dict[str, torch.Tensor]] | None = None  # with a margin
        self.checkpoints: list[dict[str, torch.Tensor]] = []  # for checkpoint_average

    def check(self, it: int) -> None:
        c = self.config
        if not (self.validation or self.later) or (it % c.eval_every and it != c.meta_iters):
            return
        score = self.score(it)
        self.history["validation"].append((it, score))
        if it == 0 and c.start_margin > 0:  # judged against the later checks in `keep_best`
            self.start = (score, it, _snapshot(self.model, self.rates))
            return
        better = self.best is None or score < self.best[0]
        averaged = it > 0 and c.checkpoint_average != "off"
        if better or averaged:
            snapshot = _snapshot(self.model, self.rates)
            if averaged:
                self.checkpoints.append(snapshot)
            if better:
                self.best = (score, it, snapshot)

    def score(self, it: int | None) -> float:
        """The current weights' validation score; `it` None: not a check of the curve."""
        c = self.config
        vehicles, later = (
            personalized_validation(self.model, tasks, c, self.rates, self.share) if tasks else None
            for tasks in (self.validation, self.later)
        )
        if later is None:
            assert vehicles is not None
            return vehicles
        if it is not None:
            self.history["validation_groups"].append((it, vehicles, later))
        if vehicles is None:
            return later
        w = c.validation_events_weight
        return (1 - w) * vehicles + w * later

    def keep_best(self) -> None:
        start, margin = self.start, self.config.start_margin
        if start is not None and (self.best is None or start[0] < (1 - margin) * self.best[0]):
            self.best = start
        if self.best is None:  # no meta-validation: the weights are the last step's
            stop = self.config.meta_stop_at
            self.history["best_iteration"] = self.config.meta_iters if stop is None else stop
            return
        _restore(self.model, self.rates, self.best[2])
        self.history["best_iteration"] = self.best[1]
        if len(self.checkpoints) < 2:
            return
        mean = {k: torch.stack([s[k] for s in self.checkpoints]).mean(0) for k in self.best[2]}
        _restore(self.model, self.rates, mean)
        c = self.config
        score = self.score(None)
        self.history["validation_average"] = score
        if c.checkpoint_average == "always" or score < self.best[0]:
            self.history["best_iteration"] = "average"
        else:
            _restore(self.model, self.rates, self.best[2])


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


def make_tasks(
    drivers: dict[str, list[Event]], model: ModelConfig, adapt_config: AdaptConfig
) -> list[Task]:
    tasks = []
    for driver_id, evs in drivers.items():
        support, query = split_support_query(evs)
        batch = adaptation_batch(support, model, adapt_config)
        if batch is None:
            continue  # no support event as long as the model's window: nothing to adapt on
        tasks.append(Task(driver_id, support, batch, Batch.from_events(query)))
    return tasks


def finetune(
    model: CarFollower, params: Params, support: Batch, *, steps: int, lr: float
) -> Params:
    """Plain fine-tuning (the baselines): Adam on the support events, all weights."""
    fast = {n: p.detach().clone().requires_grad_() for n, p in params.items()}
    opt = torch.optim.Adam(fast.values(), lr=lr)
    arrays, names = support.numpy(), list(fast)
    for _ in range(steps):  # the compiled gradient, as in pre-training
        _, grads = compiled_loss_and_grads(model, fast, arrays, "spacing_mse", names)
        for n, g in zip(names, grads, strict=True):
            fast[n].grad = g
        _clip_and_step(list(fast.values()), opt, 10.0)  # an inf gradient must not become NaN
    return {n: p.detach() for n, p in fast.items()}


@dataclass
class TrainedNetwork:
    """What the training recipe yields: the meta-trained network and how it got there."""

    model: CarFollower
    config: TrainConfig  # as trained: `adapt` is this kind's inner loop
    rates: InnerRates | None
    pretrained: Params  # the weights after pre-training (the fine-tune baselines' start)
    pooled_idm: dict[str, float] | None
    info: dict[str, Any]

    @property
    def inner_lrs(self) -> Params | None:
        return {n: r.detach() for n, r in self.rates().items()} if self.rates else None

    def meta_init(self) -> Params:
        return start_of(self.model)

    def adapter(self) -> Adapter:
        """Personalisation from the meta-trained start, as the artifact of it will run it."""
        return Adapter(self.model, self.meta_init(), self.config.adapt, self.inner_lrs)

    def training_record(self, *, seed: int, **extra: Any) -> dict[str, Any]:
        """The manifest's training section: the recipe as trained and how the run went."""
        info = self.info
        inner_lrs = self.inner_lrs
        return {
            "config": self.config.to_dict(),
            "seed": seed,
            "pooled_idm": self.pooled_idm,
            "pretrain_loss_last": info["pretrain_final_loss"],
            "meta_train_drivers": info["meta_train_drivers"],
            "meta_validation_drivers": info["meta_validation_drivers"],
            "synthetic_drivers": info["synthetic_drivers"],
            # what `standstill_auto` decided from (the manifest's adaptation says what it did)
            "standing_drivers_share": info.get("standing_drivers_share"),
            "meta_validation": info["meta_validation"],
            "meta_validation_average": info["meta_validation_average"],
            # with held-back events: (step, held-out vehicles, held-back events) per check
            "meta_validation_groups": info.get("meta_validation_groups"),
            "validation_events_held": info.get("validation_events_held"),
            "meta_best_iteration": info["meta_best_iteration"],
            # with `outer_loops` > 1: each loop's seed, curve and kept step, the mean's score
            "outer_loops": info.get("outer_loops"),
            "meta_validation_soup": info.get("meta_validation_soup"),
            # with `refit`: the held-out drivers, curve and step that chose where to stop
            "refit": info.get("refit"),
            "inner_rates": (
                {n: r.flatten().tolist() for n, r in inner_lrs.items()} if inner_lrs else None
            ),
            # the rates (and weights) are the start's unless an outer step after 0 was kept
            "meta_trained": any(
                b not in (None, 0)
                for b in [info["meta_best_iteration"]]
                + [loop["best_iteration"] for loop in info.get("outer_loops") or []]
                if b != "soup"
            ),
            "meta_seconds": info["meta_seconds"],
            **extra,
        }

    def save(
        self,
        out: str | Path,
        *,
        data: DataSummary,
        training: dict[str, Any],
        metrics: dict[str, Any],
    ) -> Manifest:
        """Write the artifact: the network, its inner loop (`config.adapt`) and rates."""
        return save_artifact(
            out,
            self.model,
            self.config.adapt,
            data=data,
            training=training,
            metrics=metrics,
            inner_lrs=self.inner_lrs,
        )


def train_network(
    kind: ModelKind,
    drivers: dict[str, list[Event]],
    config: TrainConfig,
    *,
    seed: int,
    pooled_de: Any = None,
    progress: bool = False,
    share: TaskShare | None = None,
    pretrained_from: TrainedNetwork | None = None,
) -> TrainedNetwork:
    """The one training recipe (train, evaluate and the bench run it).

    Meta-validation drivers are set aside first, so neither pre-training nor MAML sees them;
    the IDM head starts from IDM calibrated on the pooled meta-train drivers; pre-training
    fits the pooled closed loop; MAML (first order on the compiled loop, or second order on
    torch) then learns the start, and the inner rates, that personalisation adapts from.
    `pretrained_from`: skip pre-training and start MAML from that run's pre-trained network.
    """
    from trainer.calibrate import DEConfig, calibrate

    if config.refit:
        return _refit(
            kind, drivers, config, seed=seed, pooled_de=pooled_de, progress=progress, share=share
        )
    if kind == "lstm":
        config = replace(config, adapt=config.lstm_adapt)
    started = time.perf_counter()
    names = sorted(drivers)
    train_ids, val_ids = split_validation_drivers(
        names, share=config.meta_validation_share, seed=seed
    )
    # their latest events held back for selection (`validation_events_share`; none at 0)
    real, held = hold_back_latest(
        {d: drivers[d] for d in train_ids}, share=config.validation_events_share
    )
    events = [e for evs in real.values() for e in evs]  # the real ones
    standing = standing_share(real)
    if kind == "lstm_idm" and config.standstill_auto and standing < STANDSTILL_AUTO_SHARE:
        config = replace(config, adapt=replace(config.adapt, standstill_start=True))
    synthetic = synthetic_drivers(config, events, seed=seed)
    train = real | synthetic
    pool = Batch.from_events(events)
    info: dict[str, Any] = {
        "meta_train_drivers": train_ids,
        "meta_validation_drivers": val_ids,
        "synthetic_drivers": sorted(synthetic),
        "validation_events_held": sum(len(evs) for evs in held.values()),
        "standing_drivers_share": standing,
        "standstill_start": config.adapt.standstill_start,
    }
    common: dict[str, Any] = dict(seed=seed, progress=progress, share=share, started=started)
    if pretrained_from is not None:  # its pooled IDM, normalisation and pre-training
        for key in ("pooled_idm_spacing_mse", "pretrain_final_loss"):
            info[key] = pretrained_from.info.get(key)
        info["pretrain_seconds"] = 0.0
        model = _pretrained_copy(pretrained_from)
        common.update(pooled_idm=pretrained_from.pooled_idm, info=info)
        return _meta_train(kind, model, train, config, validation=[], later=[], **common)
    pooled_idm = None
    init = None
    if kind == "lstm_idm":
        idm = calibrate(
            "idm", pool, warmup=config.history, seed=seed, config=pooled_de or DEConfig()
        )
        pooled_idm = idm.params
        info["pooled_idm_spacing_mse"] = idm.loss
        init = IDMParams(**idm.params)
    model = build_model(kind, events, config, init_idm=init, seed=seed)
    t0 = time.perf_counter()
    if (
        kind == "lstm_idm"
        and config.adapt.scope in ("bias", "biases")
        and config.pretrain_driver_bias
    ):
        losses = pretrain_with_driver_biases(
            model,
            {d: Batch.from_events(evs) for d, evs in train.items()},
            config,
            seed=seed,
            progress=progress,
            label=f"pre-train {kind}",
        )
    else:
        pretrain_pool = (
            Batch.from_events([e for evs in train.values() for e in evs]) if synthetic else pool
        )
        losses = pretrain(
            model, pretrain_pool, config, seed=seed, progress=progress, label=f"pre-train {kind}"
        )
    info["pretrain_seconds"] = time.perf_counter() - t0
    info["pretrain_final_loss"] = float(np.mean(losses[-20:])) if losses else None
    validation = make_tasks({d: drivers[d] for d in val_ids}, model.config, config.adapt)
    later = held_back_tasks(real, held, model.config, config.adapt)
    common.update(pooled_idm=pooled_idm, info=info)
    return _meta_train(kind, model, train, config, validation=validation, later=later, **common)


def _pretrained_copy(run: TrainedNetwork) -> CarFollower:
    """A copy of `run`'s network with the weights it had after pre-training."""
    model = copy.deepcopy(run.model)
    with torch.no_grad():
        for name, param in model.named_parameters():
            param.copy_(run.pretrained[name])
    return model


def _meta_train(
    kind: ModelKind,
    model: CarFollower,
    train: dict[str, list[Event]],
    config: TrainConfig,
    *,
    seed: int,
    progress: bool,
    share: TaskShare | None,
    started: float,
    pooled_idm: dict[str, float] | None,
    info: dict[str, Any],
    validation: Sequence[Task],
    later: Sequence[Task],
) -> TrainedNetwork:
    """MAML from a pre-trained network, and the record of the whole run."""
    pretrained = {n: p.detach().clone() for n, p in model.named_parameters()}
    tasks = make_tasks(train, model.config, config.adapt)
    rates = InnerRates(model, config.adapt) if config.adapt.learned_lr else None
    if rates is not None and model.config.lag_index >= 0:
        with torch.no_grad():
            rates.log_rates["b_head"][model.config.lag_index] += math.log(config.lag_rate_start)
    t0 = time.perf_counter()
    run = partial(_outer_loop, kind, model, tasks, config, rates=rates, progress=progress)
    run = partial(run, validation=validation, later=later, share=share)
    start = _snapshot(model, rates)
    history = run(seed=seed)
    if config.outer_loops > 1:
        history = _soup(run, model, rates, start=start, first=history, seed=seed, config=config)
        if validation:
            score = personalized_validation(model, validation, config, rates, share)
            history["validation_soup"] = score
    info["meta_seconds"] = time.perf_counter() - t0
    info["meta_validation"] = history["validation"]
    info["meta_validation_average"] = history.get("validation_average")
    info["meta_validation_groups"] = history.get("validation_groups")
    info["meta_best_iteration"] = history.get("best_iteration")
    info["outer_loops"] = history.get("outer_loops")  # with several: each loop's curve
    info["meta_validation_soup"] = history.get("validation_soup")
    info["meta_query_loss"] = history["query_loss"]
    info["seconds"] = time.perf_counter() - started
    return TrainedNetwork(model, config, rates, pretrained, pooled_idm, info)


def _refit(
    kind: ModelKind,
    drivers: dict[str, list[Event]],
    config: TrainConfig,
    *,
    seed: int,
    pooled_de: Any,
    progress: bool,
    share: TaskShare | None,
) -> TrainedNetwork:
    """`refit`: a selecting run picks the outer step; a run on every driver stops there."""
    started = time.perf_counter()
    common: dict[str, Any] = dict(seed=seed, pooled_de=pooled_de, progress=progress, share=share)
    single = replace(config, refit=False, refit_pretraining="all")
    probe = train_network(kind, drivers, single, **common)
    step = probe.info["meta_best_iteration"]
    assert isinstance(step, int)  # one loop, no checkpoint mean: a single check was kept
    on_all = replace(single, meta_validation_share=0.0, meta_stop_at=step)
    if config.refit_pretraining == "selecting":
        common["pretrained_from"] = probe
    trained = train_network(kind, drivers, on_all, **common)  # its config: as that run trained
    info = trained.info
    info["refit"] = {
        "validation_drivers": probe.info["meta_validation_drivers"],
        "validation": probe.info["meta_validation"],
        "kept_step": step,
        "pretraining": config.refit_pretraining,
        "probe_seconds": probe.info["seconds"],
    }
    info["meta_seconds"] += probe.info["meta_seconds"]
    info["seconds"] = time.perf_counter() - started
    return trained


def _outer_loop(
    kind: ModelKind,
    model: CarFollower,
    tasks: Sequence[Task],
    config: TrainConfig,
    *,
    seed: int,
    rates: InnerRates | None,
    progress: bool,
    validation: Sequence[Task],
    later: Sequence[Task],
    share: TaskShare | None,
) -> dict[str, Any]:
    """One outer loop with its selection: first order on the compiled loop, or second order."""
    common: dict[str, Any] = dict(seed=seed, progress=progress, label=f"MAML {kind}", rates=rates)
    common.update(validation=validation, later=later)
    if config.first_order:
        return meta_train_first_order(model, tasks, config, share=share, **common)
    if share is not None and share.world > 1:
        raise ValueError("distributed meta-training runs the first-order outer loop only")
    return meta_train(model, tasks, config, **common)


# loop k > 0 of `outer_loops` draws with seed + k · this (loop 0 is the single loop's draw)
OUTER_LOOP_SEED_STRIDE = 1000


def _soup(
    run: Callable[..., dict[str, Any]],
    model: CarFollower,
    rates: InnerRates | None,
    *,
    start: dict[str, torch.Tensor],
    first: dict[str, Any],
    seed: int,
    config: TrainConfig,
) -> dict[str, Any]:
    """The further outer loops, each from the pre-trained `start`, then the mean of all the
    loops' kept weights and log rates; the model ends at that mean."""
    kept, loops = [_snapshot(model, rates)], [first]
    for k in range(1, config.outer_loops):
        _restore(model, rates, start)
        loops.append(run(seed=seed + k * OUTER_LOOP_SEED_STRIDE))
        kept.append(_snapshot(model, rates))
    _restore(model, rates, {n: torch.stack([s[n] for s in kept]).mean(0) for n in start})
    history = dict(first)
    history["best_iteration"] = "soup"
    history["outer_loops"] = [
        {
            "seed": seed + k * OUTER_LOOP_SEED_STRIDE,
            "validation": h["validation"],
            "best_iteration": h.get("best_iteration"),
        }
        for k, h in enumerate(loops)
    ]
    return history


# below this share of standing meta-train drivers `standstill_auto` switches the start on;
# the ZalaZone files have either none (only events ≥ 8 m/s or ≥ 15 m/s) or 78–100 %
STANDSTILL_AUTO_SHARE = 0.1


def standing_share(drivers: dict[str, list[Event]]) -> float:
    """The share of drivers with ≥ MIN_STANDING standing samples over all their events:
    those the start can learn s0 from."""
    if not drivers:
        return 0.0

    def stands(events: list[Event]) -> bool:
        still = sum(int(standing(e.follower_speed, e.leader_speed).sum()) for e in events)
        return still >= MIN_STANDING

    return sum(stands(evs) for evs in drivers.values()) / len(drivers)


def synthetic_params(config: TrainConfig, *, seed: int) -> list[IDMParams]:
    """The synthetic drivers' IDM parameters: IDENTIFICATION_RANGES with T from
    `config.synthetic_time_gap` and a from `config.synthetic_accel`, each T (each a) in its own
    part of that range if stratified."""
    from metafollower.synthetic import IDENTIFICATION_RANGES, identification_drivers

    n = config.synthetic_drivers
    lo, hi = config.synthetic_time_gap
    # the keys keep IDENTIFICATION_RANGES' order, so the draw's stream is the same for any range
    a_lo, a_hi = config.synthetic_accel
    ranges = IDENTIFICATION_RANGES | {"T": (float(lo), float(hi)), "a": (float(a_lo), float(a_hi))}
    params = identification_drivers(n, seed=seed + 104_729, ranges=ranges)
    if config.synthetic_stratified:
        params = [replace(p, T=_in_part(p.T, lo, hi, i, n)) for i, p in enumerate(params)]
    if config.synthetic_accel_stratified:
        params = [replace(p, a=_in_part(p.a, a_lo, a_hi, i, n)) for i, p in enumerate(params)]
    return params


def _in_part(x: float, lo: float, hi: float, i: int, n: int) -> float:
    """A uniform draw x from [lo, hi] placed, as the same fraction, in the i-th of n parts."""
    if hi == lo:
        return x
    width = (hi - lo) / n
    return lo + (i + (x - lo) / (hi - lo)) * width


def synthetic_drivers(
    config: TrainConfig, real: Sequence[Event], *, seed: int
) -> dict[str, list[Event]]:
    """`config.synthetic_drivers` seeded synthetic IDM drivers at the real events' dt and
    length, named synth…@idm so that no real driver id can clash."""
    from metafollower.synthetic import draw_lags, generate

    n = config.synthetic_drivers
    if n <= 0:
        return {}
    dt, samples = real[0].dt, max(len(e) for e in real)
    params = synthetic_params(config, seed=seed)
    lags = None
    if config.synthetic_lags is not None:  # its own stream: the parameters stay as without lags
        lags = draw_lags(n, config.synthetic_lags, seed=[seed + 104_729, 11])
    events = generate(params=params, lags=lags, events_per_driver=config.synthetic_events,
                      seconds=samples * dt, dt=dt, seed=seed + 104_729, prefix="synth")  # fmt: skip
    return group_by_driver(events)


def hold_back_latest(
    drivers: dict[str, list[Event]], *, share: float
) -> tuple[dict[str, list[Event]], dict[str, list[Event]]]:
    """Each driver's latest `share` of events set aside, where that leaves it three or more;
    (kept, held back), in the drivers' own chronological order."""
    kept, held = {}, {}
    for d, evs in drivers.items():
        n = round(len(evs) * share)
        if n >= 1 and len(evs) - n >= 3:
            kept[d], held[d] = evs[:-n], evs[-n:]
        else:
            kept[d] = evs
    return kept, held


def held_back_tasks(
    kept: dict[str, list[Event]],
    held: dict[str, list[Event]],
    model: ModelConfig,
    adapt_config: AdaptConfig,
) -> list[Task]:
    """Validation tasks of seen drivers: adapted on the support they train with, scored on
    their held-back later events."""
    tasks = []
    for driver_id, later in held.items():
        support, _ = split_support_query(kept[driver_id])
        batch = adaptation_batch(support, model, adapt_config)
        if batch is not None:
            tasks.append(Task(driver_id, support, batch, Batch.from_events(later)))
    return tasks


def split_validation_drivers(
    drivers: Sequence[str], *, share: float, seed: int
) -> tuple[list[str], list[str]]:
    """Hold out whole vehicles (every condition of one car, as the test folds do), at least a
    `share` of the drivers and 2, when there are 6 or more; (meta-train, meta-validation)."""
    n_val = max(2, round(len(drivers) * share)) if len(drivers) >= 6 and share > 0 else 0
    vehicles = sorted({d.split("@", 1)[0] for d in drivers})
    held: set[str] = set()
    for i in np.random.default_rng(seed + 7919).permutation(len(vehicles)):
        if len(held) >= n_val:
            break
        held |= {d for d in drivers if d.split("@", 1)[0] == vehicles[i]}
    if len(held) > len(drivers) - 2:  # one vehicle with every driver: fall back to drivers
        order = np.random.default_rng(seed + 7919).permutation(len(drivers))
        held = {drivers[i] for i in order[:n_val]}
    return [d for d in drivers if d not in held], [d for d in drivers if d in held]
