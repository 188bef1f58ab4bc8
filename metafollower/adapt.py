"""The adaptation step: K inner SGD steps on a driver's support events.

The same function serves MAML meta-training (differentiable, second- or first-order) and
the personalisation the service runs for a new driver, with the hyper-parameters the
artifact stores, so both always agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from torch.func import functional_call

from metafollower import kernel
from metafollower.backend import Array, to_numpy
from metafollower.events import standing
from metafollower.idm import bounds_tensors, squash, unsquash
from metafollower.model import CarFollower
from metafollower.simulate import MAX_ACCEL, MAX_DECEL, Batch, spacing_mse, speed_mse

Params = dict[str, torch.Tensor]
MIN_STANDING = 20  # standing samples (2 s at 10 Hz) a standstill start needs
MOVING_SPEED = 0.5  # m/s: the samples whose median speed T is moved for
HEAD = ("w_head", "b_head")  # the layer that outputs the IDM parameters
# What the inner loop moves: every weight, the head, or the head's bias alone: the driver's
# own IDM parameters (v0, T, s0 exactly; a, b, k_dv as offsets of what the LSTM varies);
# "biases" adds the LSTM's gate biases: a constant driver context entering every gate.
AdaptScope = Literal["all", "head", "bias", "biases"]


@dataclass(frozen=True)
class AdaptConfig:
    """Inner-loop hyper-parameters; stored in the artifact and used verbatim by the service."""

    steps: int = 5
    lr: float = 1e-3  # the inner rate; with learned_lr, the rates' starting value
    grad_clip: float = 10.0  # max global grad norm per driver and step
    scope: AdaptScope = "all"  # which tensors move (see AdaptScope)
    # inner loss over the support events: "spacing_mse" (closed-loop, m², the headline metric)
    # or "spacing_rmse" (mean of per-event RMSE, m: less dominated by one diverging event)
    loss: Literal["spacing_mse", "spacing_rmse"] = "spacing_mse"
    # the inner loss adds speed_weight × the closed-loop speed MSE (m²/s²): the speed shows a
    # driver's response (its delay, its gain) before the spacing integrates it; 0: off. The
    # query loss that meta-training descends stays the spacing loss alone.
    speed_weight: float = 0.0
    max_events: int = 64  # support events used per adaptation (the latest ones)
    learned_lr: bool = False  # Meta-SGD: per-weight inner rates, meta-learned, in the artifact
    # newest share of a driver's events held out to accept a delta (0: none held out, none
    # activated); not to be confused with training's meta_validation_share (whole drivers)
    validation_share: float = 0.25
    # the guard refuses a delta only if its held-out error exceeds (1 + guard_tolerance) × the
    # error of what is served: 0 refuses any increase; larger values catch divergence only
    guard_tolerance: float = 0.0
    # before the steps, a driver whose support stands ≥ 2 s starts from its own standstill gap
    # as s0 (where IDM's gap is s0 alone), T moved so that s0 + vT at its median moving speed
    # stays the start's: read off the data, where the steps would have to find it
    standstill_start: bool = False
    # for a driver who stands, adapt both from the standstill start and without it, and serve
    # whichever has the lower held-out error (then guarded as usual); meta-training's inner loop
    # takes `standstill_start` as it is, like the guard it is a step of personalisation
    standstill_choice: bool = False

    def __post_init__(self) -> None:
        if not self.speed_weight >= 0:  # NaN too
            raise ValueError("speed_weight must be ≥ 0")


def adapted_names(model: CarFollower, scope: AdaptScope) -> list[str]:
    """The tensors the inner loop moves: every weight, or only the head's."""
    names = [n for n, _ in model.named_parameters()]
    if scope == "bias":
        return ["b_head"]
    if scope == "biases":
        return ["b_gates", "b_head"]
    return [n for n in names if n in HEAD] if scope == "head" else names


def support_loss(
    model: CarFollower,
    params: Params,
    batch: Batch,
    loss: str = "spacing_mse",
    speed_weight: float = 0.0,
) -> torch.Tensor:
    """Mean closed-loop spacing loss over the events (plus speed_weight × the speed MSE);
    [D] for per-driver params [D, ...]."""
    result = functional_call(model, params, (batch,))
    mse = spacing_mse(result, batch)
    per_event = torch.sqrt(mse + 1e-6) if loss == "spacing_rmse" else mse
    if speed_weight > 0:
        per_event = per_event + speed_weight * speed_mse(result, batch)
    return per_event.mean(-1)


def per_driver(params: Params, drivers: int) -> Params:
    """Give every tensor a leading driver dim [D, ...] (views; gradients flow to the originals)."""
    return {n: p.unsqueeze(0).expand(drivers, *p.shape) for n, p in params.items()}


def _flat(x: Array) -> torch.Tensor:  # [*, E, T] → [*, E·T]
    return torch.as_tensor(x).flatten(-2)


def _still(support: Batch) -> torch.Tensor:
    """[*, E·T]: the support's real samples where both cars stand."""
    real = _flat(support.mask) > 0
    return real & standing(_flat(support.follower_speed), _flat(support.leader_speed))


def stands(model: CarFollower, support: Batch) -> bool:
    """Whether the standstill start moves this (one) driver's start."""
    movable = {"s0", "T"} <= set(model.config.static_params)
    return movable and int(_still(support).sum()) >= MIN_STANDING


def standstill_start(model: CarFollower, params: Params, support: Batch) -> Params:
    """The start with each standing driver's s0 read off its support (`AdaptConfig.
    standstill_start`); per driver for params [D, ...] and a support [D, E, T]. Drivers with
    fewer than MIN_STANDING standing samples, and models without s0 and T, keep theirs."""
    bounds = model.config.bounds
    if not {"s0", "T"} <= set(model.config.static_params):
        return params
    s, v = _flat(support.spacing).double(), _flat(support.follower_speed).double()
    still = _still(support)
    moving = (_flat(support.mask) > 0) & (v > MOVING_SPEED)
    nan = torch.tensor(math.nan, dtype=torch.float64)
    enough = still.sum(-1) >= MIN_STANDING  # [*]
    gap = torch.where(still, s, nan).nanmedian(-1).values.nan_to_num()  # [*] m
    speed = torch.where(moving, v, nan).nanmedian(-1).values  # [*] m/s
    raw = params["b_head"]  # [*, P]
    values = squash(raw.double(), bounds)
    lo, hi = bounds_tensors(bounds, torch.float64)
    margin = 0.01 * (hi - lo)  # off the sigmoid's flat tails, where the steps still move it
    i_s0, i_T = list(bounds).index("s0"), list(bounds).index("T")
    s0, T = values[..., i_s0], values[..., i_T]
    # no NaN on either side of a `where`: its backward would spread it to the kept values
    gap = torch.where(enough, gap, s0)
    shift = torch.where(speed.isnan(), 0.0, (s0 - gap) / speed.nan_to_num(1.0))
    moved = raw.clone()
    for name, i, value in (("s0", i_s0, gap), ("T", i_T, T + shift)):
        value = value.clamp(float(lo[i] + margin[i]), float(hi[i] - margin[i]))
        new = unsquash(value.unsqueeze(-1), {name: bounds[name]})[..., 0].to(raw.dtype)
        moved[..., i] = torch.where(enough, new, raw[..., i])
    return {**params, "b_head": moved}


def adapt(
    model: CarFollower,
    params: Params,
    support: Batch,
    config: AdaptConfig,
    *,
    differentiable: bool = False,
    first_order: bool = False,
    inner_lrs: Params | None = None,
    record: list[Params] | None = None,
) -> tuple[Params, list[float]]:
    """Run the inner loop (`config.steps` steps); returns the adapted params and the support
    loss before each step.

    `params` may be per-driver [D, ...] with a support batch [D, E, T]: each driver's loss
    depends only on its own slice, so one backward gives every driver's gradient.
    differentiable=False: plain adaptation (no graph kept). differentiable=True: MAML, with
    second-order gradients unless first_order (then the outer gradient flows through the
    identity path only, i.e. first-order MAML). `inner_lrs` (Meta-SGD) replaces the scalar
    rate by one rate per weight, shaped like the weights. `record` receives each step's
    (clipped) gradient of the adapted tensors: first-order MAML's rate gradient needs them.
    """
    if config.learned_lr and inner_lrs is None:
        raise ValueError("this adaptation uses learned inner rates (Meta-SGD): pass inner_lrs")
    names = adapted_names(model, config.scope)
    batched = params[names[0]].dim() > dict(model.named_parameters())[names[0]].dim()
    create_graph = differentiable and not first_order
    fast = dict(params)
    if config.standstill_start and "b_head" in names:
        with torch.set_grad_enabled(differentiable and torch.is_grad_enabled()):
            fast = standstill_start(model, fast, support)
    if not differentiable:
        fast = {n: p.detach().requires_grad_(n in names) for n, p in fast.items()}
    losses: list[float] = []
    # Plain adaptation of one driver (the service's) takes the compiled gradient: the same
    # numbers as autograd's (tests hold them to a tolerance), several times faster.
    compiled = support.numpy() if not differentiable and not batched else None
    for _ in range(config.steps):
        if compiled is not None:
            value, raw = compiled_loss_and_grads(
                model, fast, compiled, config.loss, names, speed_weight=config.speed_weight
            )
            losses.append(value)
        else:
            loss = support_loss(model, fast, support, config.loss, config.speed_weight)
            losses.append(float(loss.detach().mean()))
            raw = list(
                torch.autograd.grad(loss.sum(), [fast[n] for n in names], create_graph=create_graph)
            )
        grads = clip_grads(raw, config.grad_clip, batched=batched)
        if record is not None:
            record.append({n: g.detach() for n, g in zip(names, grads, strict=True)})
        for n, g in zip(names, grads, strict=True):
            lr = inner_lrs[n] if inner_lrs is not None else config.lr
            updated = fast[n] - lr * g
            fast[n] = updated if differentiable else updated.detach().requires_grad_()
    if not differentiable:
        fast = {n: p.detach() for n, p in fast.items()}
    return fast, losses


def compiled_loss_and_grads(
    model: CarFollower,
    params: Params,
    support: Batch,
    loss: str,
    names: list[str],
    *,
    speed_weight: float = 0.0,
) -> tuple[float, list[torch.Tensor]]:
    """`support_loss` and its gradient for the named tensors, from `kernel` (NumPy batch)."""
    net = model.compiled_net(to_numpy(params)).kernel_net()
    limits = kernel.Limits(float(support.dt), -MAX_DECEL, MAX_ACCEL)
    value, grads = kernel.loss_and_grad(
        net,
        limits,
        support.spacing,
        support.follower_speed,
        support.leader_speed,
        support.mask,
        warmup=model.config.history,
        rmse=loss == "spacing_rmse",
        speed_weight=speed_weight,
        gate_weights="w_gates" in names,
    )
    # the static head outputs read the bias only: their w_head columns get no gradient
    grads["w_head"] = grads["w_head"] * model.get_buffer("head_mask").numpy()
    return value, [torch.from_numpy(grads[n]).to(params[n].dtype) for n in names]


def clip_grads(
    grads: Sequence[torch.Tensor], max_norm: float, *, batched: bool
) -> list[torch.Tensor]:
    """Scale gradients to a global norm ≤ max_norm (per driver when batched); NaNs become 0."""
    clean = [torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0) for g in grads]
    if batched:
        sq = torch.stack([g.pow(2).flatten(1).sum(1) for g in clean]).sum(0)  # [D]
        scale = (max_norm / (torch.sqrt(sq) + 1e-12)).clamp(max=1.0)
        return [g * scale.view(-1, *([1] * (g.dim() - 1))) for g in clean]
    norm = torch.sqrt(torch.stack([g.pow(2).sum() for g in clean]).sum())
    scale = (max_norm / (norm + 1e-12)).clamp(max=1.0)
    return [g * scale for g in clean]


def delta(adapted: Params, meta_init: Params) -> Params:
    """What is stored per driver: adapted − meta-init, for the tensors that moved."""
    return {
        n: (adapted[n] - meta_init[n]).detach().contiguous()
        for n in adapted
        if not torch.equal(adapted[n], meta_init[n])
    }


def apply_delta(meta_init: Params, d: Params) -> Params:
    return {n: (p + d[n]) if n in d else p for n, p in meta_init.items()}


class InnerRates(torch.nn.Module):
    """Meta-SGD's per-weight inner rates, kept positive as exp(log_rate)."""

    def __init__(self, model: CarFollower, config: AdaptConfig):
        super().__init__()
        names = adapted_names(model, config.scope)
        shapes = dict(model.named_parameters())
        self.log_rates = torch.nn.ParameterDict(
            {
                n: torch.nn.Parameter(torch.full_like(shapes[n].detach(), math.log(config.lr)))
                for n in names
            }
        )

    def forward(self) -> Params:
        return {n: torch.exp(p) for n, p in self.log_rates.items()}

    @classmethod
    def from_rates(cls, model: CarFollower, config: AdaptConfig, rates: Params) -> InnerRates:
        obj = cls(model, config)
        with torch.no_grad():
            for n, r in rates.items():
                obj.log_rates[n].copy_(torch.log(r))
        return obj
