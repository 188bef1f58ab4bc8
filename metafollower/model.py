"""The MetaFollower network: an LSTM cell that outputs time-varying IDM parameters.

Two kinds share one cell:
- "lstm_idm" (PIDL, the paper's model): the head gives the IDM parameters and a relative-speed
  gain, squashed into their physical bounds; IDM plus the gain's linear response turn them
  into an acceleration. The parameters that fix the equilibrium gap (v0, T, s0) come from the
  head's bias alone: they are the driver's, constant in time, so a rollout behind a steady
  leader settles to a gap that depends on the speed and the driver, never on elapsed time.
  The LSTM varies the dynamic ones (a, b, k_dv), which shape the approach, not the gap.
- "lstm": the head gives the acceleration directly (bounded by tanh).

The cell is written with plain matmuls so that every parameter may carry a leading
per-driver dimension [D, ...]: MAML adapts D drivers at once through
`torch.func.functional_call` without vmap, and double backward works everywhere.

Two engines run it, chosen by name, each with a rollout (the closed loop) and an observation
(the network reading observed states, as a prediction does): `CarFollower.torch_net(params)`
on torch (autograd: training, second-order MAML, the tests' reference) and
`CarFollower.compiled_net(arrays)` on NumPy weights through `kernel` (serving, scoring and the
compiled gradient; the same numbers, held to torch's by the kernel tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch import nn

from metafollower import kernel
from metafollower.backend import Array, linear, lstm_cell
from metafollower.idm import (
    DEFAULT_DELTA,
    HEAD_BOUNDS,
    STATIC_PARAM_NAMES,
    IDMParams,
    bounds_tensors,
    ghr_accel,
    idm_accel,
    relative_speed_term,
    unsquash,
)
from metafollower.simulate import MAX_ACCEL, MAX_DECEL, Batch, Rollout, rollout

ModelKind = Literal["lstm", "lstm_idm"]
N_FEATURES = 3  # spacing, follower speed, Δv (follower − leader)
TYPICAL_IDM = IDMParams(v0=30.0, T=1.5, s0=2.0, a=1.0, b=1.5)
# A head parameter of this name is the lag's time constant (s), the driver's own: a static
# head output, so the inner loop adapts it with v0, T, s0 (see ModelConfig.lag)
LEARNED_LAG = "lag"
LAG_BOUNDS = (0.05, 3.0)  # s: from next to none (a 0.1 s step closes 86 %) to a slow response
LAG_START = 0.5  # s: the best fixed lag of reports/ablation.md, round 14


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild the network from an artifact alone."""

    kind: ModelKind = "lstm_idm"
    hidden: int = 32
    history: int = 10  # L: observed warm-up steps before the closed loop starts
    # samples of the longest event trained on (the importer's 15 s windows at 10 Hz): the LSTM
    # state never ran longer, so adaptation cuts events and prediction cuts histories to it
    event_window: int = 150
    dt: float = 0.1
    delta: float = DEFAULT_DELTA
    accel_limit: float = 5.0  # m/s², "lstm" output bound
    feature_mean: tuple[float, float, float] = (20.0, 15.0, 0.0)
    feature_std: tuple[float, float, float] = (10.0, 7.0, 1.0)
    # the head's parameters, in order (the first five are IDM's; "k_dv" adds the gain)
    bounds: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(HEAD_BOUNDS))
    static_params: tuple[str, ...] = STATIC_PARAM_NAMES  # per driver, not per step
    # Handover (s; 0: off): a closed loop starts at the follower's observed acceleration (its
    # last speed change in the warm-up) and relaxes to the law's with this time constant. The
    # LSTM state after a short warm-up does not yet know what the driver is doing; the law's
    # first steps were the largest acceleration errors of the rollout (reports/ablation.md,
    # round 5). It decays to nothing, so the equilibrium stays the law's.
    handover: float = 0.0
    # Lag (s; 0: off): the applied acceleration follows the law's through a first-order lag
    # with this time constant, from the follower's observed acceleration at the warm-up's end.
    # A car responds to its leader with a delay (powertrain, a driver's reaction) that a law
    # of the current state cannot express; at rest the lag is spent, so the gap is the law's.
    # A head with a parameter named LEARNED_LAG takes each driver's own lag from it instead
    # (then this stays 0).
    lag: float = 0.0

    def __post_init__(self) -> None:
        if LEARNED_LAG not in self.bounds:
            return
        names = list(self.bounds)
        if self.kind != "lstm_idm" or LEARNED_LAG not in self.static_params or self.lag > 0:
            raise ValueError("a learned lag needs kind lstm_idm, a static lag and lag = 0")
        if names.index(LEARNED_LAG) < (6 if "k_dv" in names else 5):
            raise ValueError("the learned lag must follow IDM's parameters and k_dv in the head")

    @property
    def lag_index(self) -> int:
        """The head parameter that is each driver's lag (−1: none; the fixed `lag` if any)."""
        names = self.param_names
        return names.index(LEARNED_LAG) if LEARNED_LAG in names else -1

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(self.bounds) if self.kind == "lstm_idm" else ()

    @property
    def head_size(self) -> int:
        return len(self.bounds) if self.kind == "lstm_idm" else 1

    def head_mask(self) -> torch.Tensor:
        """[P]: 1 where the LSTM moves a head output, 0 where the bias alone sets it."""
        if self.kind != "lstm_idm":
            return torch.ones(1)
        return torch.tensor([0.0 if n in self.static_params else 1.0 for n in self.bounds])


class CarFollower(nn.Module):
    """LSTM(-IDM) car-following network; `forward(batch)` is the closed-loop rollout."""

    def __init__(self, config: ModelConfig, init_idm: IDMParams | None = None):
        super().__init__()
        self.config = config
        H, P = config.hidden, config.head_size
        self.w_gates = nn.Parameter(torch.empty(N_FEATURES + H, 4 * H))  # [in+H, 4H]: i, f, o, g
        self.b_gates = nn.Parameter(torch.zeros(4 * H))
        self.w_head = nn.Parameter(torch.empty(H, P))
        self.b_head = nn.Parameter(torch.zeros(P))
        mean, std = torch.tensor(config.feature_mean), torch.tensor(config.feature_std)
        self.register_buffer("feat_scale", 1.0 / std, persistent=False)  # x_norm = x·scale + shift
        self.register_buffer("feat_shift", -mean / std, persistent=False)
        lo, hi = bounds_tensors(config.bounds)
        self.register_buffer("bound_lo", lo, persistent=False)
        self.register_buffer("bound_span", hi - lo, persistent=False)
        self.register_buffer("head_mask", config.head_mask(), persistent=False)
        self.reset_parameters(init_idm or TYPICAL_IDM)

    def reset_parameters(self, init_idm: IDMParams) -> None:
        H = self.config.hidden
        k = 1.0 / math.sqrt(H)
        with torch.no_grad():
            self.w_gates.uniform_(-k, k)
            self.b_gates.zero_()
            self.b_gates[H : 2 * H] = 1.0  # forget gate (i, f, o, g order) open by default
            self.w_head.uniform_(-0.1 * k, 0.1 * k)  # start near the head bias
            self.w_head.mul_(self.get_buffer("head_mask"))
            if self.config.kind == "lstm_idm":
                start = init_idm.as_dict() | {"k_dv": 0.3, LEARNED_LAG: LAG_START}
                lo, hi = bounds_tensors(self.config.bounds)
                values = torch.tensor([start[n] for n in self.config.bounds])
                # inside the bounds, off the sigmoid's flat tails, where gradients still move it
                values = torch.minimum(
                    torch.maximum(values, lo + 0.05 * (hi - lo)), hi - 0.05 * (hi - lo)
                )
                self.b_head.copy_(unsquash(values, self.config.bounds))
            else:
                self.b_head.zero_()

    def torch_net(self, params: dict[str, torch.Tensor] | None = None) -> TorchNet:
        """This network on torch with explicit weights (the module's own when None): autograd,
        per-driver weights [D, ...]; training, second-order MAML and the tests' reference.

        A bound network reads only `params` and the module's constant buffers, so several
        threads may serve different drivers' weights from one module at once.
        """
        return TorchNet(self, dict(self.named_parameters()) if params is None else params)

    def compiled_net(self, arrays: dict[str, np.ndarray]) -> CompiledNet:
        """This network with NumPy weights on the compiled loop of `kernel`: no gradients, the
        same numbers (serving, scoring, and the compiled gradient's forward)."""
        return CompiledNet(self, arrays)

    def forward(self, batch: Batch, warmup: int | None = None) -> Rollout:
        """Closed-loop rollout after `warmup` observed steps (default: the window L), on torch.
        Under `functional_call` the substituted weights are the ones bound here."""
        return self.torch_net().rollout(batch, warmup=warmup)


@dataclass(frozen=True)
class Observed:
    """The network reading observed states only (no simulation): the acceleration it would
    command after each step [*, T], and its head parameters [*, T, P] (None for "lstm")."""

    accel: Array
    params: Array | None


_BUFFERS = ("feat_shift", "feat_scale", "bound_lo", "bound_span", "head_mask")


class TorchNet:
    """A CarFollower's computation with given torch weights (possibly per-driver [D, ...]).

    One step reads (spacing, speed, Δv) [*], normalises them [*, 3], runs the LSTM cell
    (h, c [*, H]) and the head [*, P]; "lstm_idm" squashes the head into its bounds and
    turns the parameters into IDM's acceleration plus the relative-speed term.
    """

    stateful = True

    def __init__(self, net: CarFollower, params: dict[str, torch.Tensor]):
        self.config = net.config
        self.w_gates, self.b_gates = params["w_gates"], params["b_gates"]  # [3+H, 4H], [4H]
        self.w_head, self.b_head = params["w_head"], params["b_head"]  # [H, P], [P]
        buffer = net.get_buffer  # constants of the module: normalisation, bounds, head mask
        self.feat_shift, self.feat_scale = buffer("feat_shift"), buffer("feat_scale")  # [3]
        self.bound_lo, self.bound_span = buffer("bound_lo"), buffer("bound_span")  # [P]
        self.head_mask = buffer("head_mask")  # [P]
        self.relative_gain = self.config.kind == "lstm_idm" and "k_dv" in self.config.bounds
        self.handover = self.config.handover  # read by `simulate.rollout`, as `lag`
        self.lag = self.config.lag
        self.lag_index = self.config.lag_index

    def initial_carry(self, shape: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        zeros = self.w_gates.new_zeros(*shape, self.config.hidden)
        return zeros, zeros

    def step(
        self,
        spacing: torch.Tensor,
        speed: torch.Tensor,
        leader_speed: torch.Tensor,
        carry: tuple[torch.Tensor, torch.Tensor],
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor], torch.Tensor | None]:
        h, c = carry  # [*, H]
        dv = speed - leader_speed
        x = torch.addcmul(self.feat_shift, torch.stack([spacing, speed, dv], -1), self.feat_scale)
        x = x.expand(*h.shape[:-1], N_FEATURES)  # [*, 3], normalised
        h, c = lstm_cell(torch.cat([x, h], -1), c, self.w_gates, self.b_gates)  # [*, H]
        if self.config.kind == "lstm":
            raw = linear(h, self.w_head, self.b_head)  # [*, 1]
            return self.config.accel_limit * torch.tanh(raw[..., 0]), (h, c), None
        raw = linear(h, self.w_head * self.head_mask, self.b_head)  # [*, P]; static: bias only
        params = torch.addcmul(
            self.bound_lo, self.bound_span, torch.sigmoid(raw)
        )  # [*, P] in bounds
        accel = idm_accel(spacing, speed, dv, params[..., :5], self.config.delta)
        if self.relative_gain:
            accel = accel + relative_speed_term(spacing, speed, dv, params)
        return accel, (h, c), params

    def rollout(self, batch: Batch, *, warmup: int | None = None) -> Rollout:
        """The closed loop [*, T] after `warmup` observed steps (default: the window L)."""
        return rollout(self, batch, warmup=self.config.history if warmup is None else warmup)

    def observe(self, batch: Batch) -> Observed:
        """Read the observed states of a batch [*, T], step by step."""
        carry = self.initial_carry(batch.shape)
        accels, params = [], []
        for t in range(batch.steps):
            a, carry, p = self.step(
                batch.spacing[..., t],
                batch.follower_speed[..., t],
                batch.leader_speed[..., t],
                carry,
            )
            accels.append(a)
            if p is not None:
                params.append(p)
        return Observed(torch.stack(accels, -1), torch.stack(params, -2) if params else None)


class CompiledNet:
    """A CarFollower's computation with NumPy weights, run by the compiled loop of `kernel`
    (float32; any batch shape [*, T])."""

    def __init__(self, net: CarFollower, arrays: dict[str, np.ndarray]):
        self.config = net.config
        buffers = {n: net.get_buffer(n).numpy() for n in _BUFFERS}

        def f32(x: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(x, dtype=np.float32)

        cfg = self.config
        self.net = kernel.Net(
            f32(arrays["w_gates"]), f32(arrays["b_gates"]),
            f32(arrays["w_head"] * buffers["head_mask"]), f32(arrays["b_head"]),
            f32(buffers["feat_shift"]), f32(buffers["feat_scale"]), f32(buffers["bound_lo"]),
            f32(buffers["bound_span"]),
            kernel.KIND_LSTM_IDM if cfg.kind == "lstm_idm" else kernel.KIND_LSTM,
            float(cfg.delta), float(cfg.accel_limit),
            bool(cfg.kind == "lstm_idm" and "k_dv" in cfg.bounds), float(cfg.handover),
            float(cfg.lag), int(cfg.lag_index),
        )  # fmt: skip

    def kernel_net(self) -> kernel.Net:
        return self.net

    def _flat(self, batch: Batch) -> list[np.ndarray]:
        T = batch.steps
        return [np.reshape(x, (-1, T)) for x in
                (batch.spacing, batch.follower_speed, batch.leader_speed, batch.mask)]  # fmt: skip

    def _params(self, p: np.ndarray | None, shape: tuple[int, ...], T: int) -> np.ndarray | None:
        return None if p is None else p.reshape(*shape, T, self.config.head_size)

    def rollout(self, batch: Batch, *, warmup: int | None = None) -> Rollout:
        """The closed loop [*, T] after `warmup` observed steps (default: the window L)."""
        warmup = self.config.history if warmup is None else warmup
        shape, T = batch.shape, batch.steps
        if not 1 <= warmup < T:
            raise ValueError(f"warmup {warmup} must be in [1, {T - 1}] for events of {T} samples")
        limits = kernel.Limits(float(batch.dt), -MAX_DECEL, MAX_ACCEL)
        s, v, a, p, hit = kernel.rollout(self.net, limits, *self._flat(batch), warmup=warmup)
        return Rollout(
            s.reshape(*shape, T),
            v.reshape(*shape, T),
            a.reshape(*shape, T),
            self._params(p, shape, T),
            (hit >= 0).reshape(shape),
            hit.reshape(shape),
            warmup,
        )

    def observe(self, batch: Batch) -> Observed:
        """Read the observed states of a batch [*, T]."""
        shape, T = batch.shape, batch.steps
        a, p = kernel.observed(self.net, *self._flat(batch)[:3])
        return Observed(a.reshape(*shape, T), self._params(p, shape, T))


class FixedLaw:
    """A stateless classical law (IDM or GHR) with fixed parameters [..., P] that broadcast;
    `handover` as `ModelConfig.handover` (0: the law as published)."""

    stateful = False

    def __init__(
        self,
        kind: Literal["idm", "ghr"],
        params: torch.Tensor,
        delta: float = DEFAULT_DELTA,
        handover: float = 0.0,
    ):
        self.kind = kind
        self.params = params
        self.delta = delta
        self.handover = handover

    def initial_carry(self, shape: tuple[int, ...]) -> None:
        return None

    def step(
        self, spacing: torch.Tensor, speed: torch.Tensor, leader_speed: torch.Tensor, carry: None
    ) -> tuple[torch.Tensor, None, None]:
        dv = speed - leader_speed
        if self.kind == "idm":
            return idm_accel(spacing, speed, dv, self.params, self.delta), None, None
        return ghr_accel(spacing, speed, dv, self.params), None, None


def lag_gains(config: ModelConfig, params: np.ndarray | None, n: int, dt: float) -> np.ndarray:
    """[n]: the share of the gap to the law's acceleration that one step of the lag closes, per
    row of the head parameters `params` [n, P] (a learned lag) or the fixed lag; 1: no lag."""
    if config.lag_index >= 0 and params is not None:
        tau = np.asarray(params, dtype=np.float64)[:, config.lag_index]
        return 1.0 - np.exp(-dt / tau)
    return np.full(n, 1.0 - math.exp(-dt / config.lag) if config.lag > 0 else 1.0)


def static_params(model: CarFollower, params: dict[str, Array]) -> dict[str, float]:
    """The head parameters that the bias alone sets (v0, T, s0 by default): the driver's own."""
    cfg = model.config
    lo, hi = bounds_tensors(cfg.bounds)
    values = lo + (hi - lo) * torch.sigmoid(torch.as_tensor(params["b_head"]).float())
    return {n: float(values[i]) for i, n in enumerate(cfg.bounds) if n in cfg.static_params}


def equilibrium_gap_of(model: CarFollower, params: dict[str, Array], speed: float) -> float:
    """The gap a driver settles at behind a leader at constant `speed`, from its head: where
    IDM's acceleration is 0 with dv = 0 (the relative-speed term vanishes there)."""
    p = static_params(model, params)
    free = (speed / p["v0"]) ** model.config.delta
    return math.inf if free >= 1.0 else (p["s0"] + speed * p["T"]) / math.sqrt(1.0 - free)
