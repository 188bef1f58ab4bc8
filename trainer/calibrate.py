"""Calibration of IDM and GHR by differential evolution on closed-loop spacing MSE."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from scipy.optimize import differential_evolution

from metafollower.idm import GHR_BOUNDS, GHR_PARAM_NAMES, IDM_BOUNDS, IDM_PARAM_NAMES
from metafollower.model import FixedLaw
from metafollower.simulate import Batch, rollout, spacing_mse

LawKind = Literal["idm", "ghr"]


@dataclass(frozen=True)
class DEConfig:
    popsize: int = 15
    maxiter: int = 60
    tol: float = 1e-4
    polish: bool = False
    max_events: int = 300  # pooled calibration subsamples this many events (seeded)


@dataclass
class Calibration:
    kind: LawKind
    params: dict[str, float]
    loss: float
    evaluations: int
    handover: float = 0.0  # s: the closed loop's start it was calibrated and is rolled with

    def law(self) -> FixedLaw:
        names = IDM_PARAM_NAMES if self.kind == "idm" else GHR_PARAM_NAMES
        params = torch.tensor([self.params[n] for n in names])
        return FixedLaw(self.kind, params, handover=self.handover)


def _bounds(kind: LawKind) -> tuple[tuple[str, ...], list[tuple[float, float]]]:
    if kind == "idm":
        return IDM_PARAM_NAMES, [IDM_BOUNDS[n] for n in IDM_PARAM_NAMES]
    return GHR_PARAM_NAMES, [GHR_BOUNDS[n] for n in GHR_PARAM_NAMES]


def law_loss(
    kind: LawKind, params: torch.Tensor, batch: Batch, warmup: int, handover: float = 0.0
) -> torch.Tensor:
    """Mean closed-loop spacing MSE over the batch for each parameter set in params [S, P]."""
    law = FixedLaw(kind, params[:, None, :], handover=handover)  # [S, E] by broadcasting
    with torch.no_grad():
        result = rollout(law, batch, warmup=warmup)
    mse = spacing_mse(result, batch)  # [S, E]
    return torch.nan_to_num(mse, nan=1e6, posinf=1e6).mean(-1)


def calibrate(
    kind: LawKind,
    batch: Batch,
    *,
    warmup: int,
    seed: int,
    config: DEConfig = DEConfig(),
    handover: float = 0.0,
) -> Calibration:
    """Global search over the law's bounds; the whole population is simulated as one batch,
    each rollout started with `handover` (s, as `ModelConfig.handover`; 0: none)."""
    names, bounds = _bounds(kind)
    if batch.shape[0] > config.max_events:
        idx = np.random.default_rng(seed).choice(batch.shape[0], config.max_events, replace=False)
        batch = batch.index(torch.as_tensor(np.sort(idx)))
    batch64 = Batch(
        batch.spacing.double(),
        batch.follower_speed.double(),
        batch.leader_speed.double(),
        batch.follower_accel.double(),
        batch.mask,
        batch.dt,
    )

    def objective(x: np.ndarray) -> np.ndarray | float:
        # x [P, S] in scipy's vectorised layout; [P] when polishing
        pop = torch.as_tensor(np.atleast_2d(x.T))
        losses = law_loss(kind, pop, batch64, warmup, handover).numpy()
        return losses if x.ndim == 2 else float(losses[0])

    result = differential_evolution(
        objective,
        bounds,
        popsize=config.popsize,
        maxiter=config.maxiter,
        tol=config.tol,
        polish=config.polish,
        seed=seed,
        vectorized=True,
        updating="deferred",
    )
    return Calibration(
        kind=kind,
        params={n: float(v) for n, v in zip(names, result.x, strict=True)},
        loss=float(result.fun),
        evaluations=int(result.nfev),
        handover=handover,
    )
