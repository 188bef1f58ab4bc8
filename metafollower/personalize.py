"""A driver's personalisation: the inner loop on its events, activated only if it helps.

A few steps can diverge on an unlucky driver (the simulated gap runs away without any
collision). The newest share of the driver's events is therefore held out: the adapted
weights replace what the driver is served now only if they lower the closed-loop spacing
error there. `Adapter.personalize` is the one way to do it: the service, the evaluation,
meta-training's model selection, the reports and the bench all call it.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace

from pydantic import BaseModel, ConfigDict, Field

from metafollower.adapt import AdaptConfig, Params, adapt, delta, stands
from metafollower.artifact import Artifact
from metafollower.backend import to_numpy
from metafollower.events import Event, resample, split_windows
from metafollower.model import CarFollower, ModelConfig
from metafollower.simulate import Batch, spacing_mse

MIN_HELD_OUT = 1  # held-out windows a delta must improve on (strictly) to be activated


class NotAdaptable(ValueError):
    """The events cannot personalise this model: none is longer than its warm-up window."""


class AdaptationRecord(BaseModel):
    """What one adaptation did; losses are closed-loop spacing MSE, m². The service stores it
    beside the delta and answers it (its schemas extend this class, its table maps it)."""

    model_config = ConfigDict(frozen=True)

    steps: int = Field(description="inner steps run (the artifact's K unless asked otherwise)")
    events_used: int = Field(description="event windows the inner loop ran on")
    validation_events: int = Field(description="newest windows held out to judge the delta")
    support_loss_before: float
    support_loss_after: float
    validation_before: float | None = Field(description="held-out error of what was served")
    validation_after: float | None = Field(description="held-out error of the adapted weights")
    activated: bool = Field(description="the adapted weights replace what was served")
    reason: str
    duration_s: float


class Outcome(AdaptationRecord):
    """An adaptation's record and its result (tensors, left out of `model_dump`)."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    # what the driver should be served: the adapted weights if activated, else `current`
    params: Params = Field(exclude=True, repr=False)
    # adapted − start, for the tensors that moved (also when not activated, for the record)
    delta: Params = Field(exclude=True, repr=False)

    def record(self) -> AdaptationRecord:
        return AdaptationRecord.model_validate(self.model_dump())


def split_for_guard(events: list[Event], share: float) -> tuple[list[Event], list[Event]]:
    """Older events adapt, the newest `share` validate (none with a single event or share 0)."""
    if len(events) < 2 or share <= 0:
        return events, []
    n_val = max(1, round(len(events) * share))
    return events[:-n_val], events[-n_val:]


def windows_batch(events: list[Event], model: ModelConfig, *, cap: int) -> Batch | None:
    """Events cut to the trained event window (windows longer than the model's warm-up), the
    newest `cap` windows, as one padded batch."""
    windows = [
        w for ev in events for w in split_windows(ev, model.event_window, min_len=model.history + 1)
    ]
    return Batch.from_events(windows[-cap:]) if windows else None


def adaptation_batch(events: list[Event], model: ModelConfig, config: AdaptConfig) -> Batch | None:
    """The support the inner loop reads: the events the guard does not hold out, cut to the
    trained window, the newest `max_events` of them. Meta-training's inner loop reads the same."""
    adapt_events, _ = split_for_guard(events, config.validation_share)
    return windows_batch(adapt_events, model, cap=config.max_events)


def _loss(model: CarFollower, params: Params, batch: Batch) -> float:
    """Mean closed-loop spacing MSE, on the compiled loop (no gradient needed, far faster)."""
    arrays = batch.numpy()
    return float(spacing_mse(model.compiled_net(to_numpy(params)).rollout(arrays), arrays).mean())


def start_of(model: CarFollower) -> Params:
    """The network's own weights, detached: the start every personalisation adapts from."""
    return {n: p.detach().clone() for n, p in model.named_parameters()}


@dataclass(frozen=True)
class Adapter:
    """Personalisation with one model: the network, the start it adapts from (the
    meta-initialisation), the inner loop's configuration and its learned rates (Meta-SGD)."""

    model: CarFollower
    start: Params
    config: AdaptConfig
    rates: Params | None = None

    @classmethod
    def of(cls, artifact: Artifact) -> Adapter:
        """The adapter an artifact defines: everything read from its manifest and weights."""
        model = artifact.model
        return cls(model, start_of(model), artifact.adapt_config, artifact.inner_lrs)

    def personalize(
        self, events: list[Event], current: Params | None = None, steps: int | None = None
    ) -> Outcome:
        """Adapt the start to a driver's events (oldest first).

        `current` is what the driver is served now (its previous delta applied); None means
        the population model (the start). `steps` overrides the inner steps; None means the
        configuration's K (the artifact's, for an adapter built from one).
        """
        started = time.perf_counter()
        config = self.config if steps is None else replace(self.config, steps=steps)
        cfg = self.model.config
        events = [resample(e, cfg.dt) for e in events]  # the model runs at its own dt
        _, validation_events = split_for_guard(events, config.validation_share)
        support = adaptation_batch(events, cfg, config)
        if support is None:
            raise NotAdaptable(
                f"no event is longer than the model's window ({cfg.history} samples)"
            )
        validation = windows_batch(validation_events, cfg, cap=config.max_events)
        net = copy.deepcopy(self.model)  # adapt() swaps weights inside the module: a private copy
        fast, losses = adapt(net, self.start, support, config, inner_lrs=self.rates)
        if config.standstill_choice and validation is not None and stands(net, support):
            flipped = replace(config, standstill_start=not config.standstill_start)
            other, other_losses = adapt(net, self.start, support, flipped, inner_lrs=self.rates)
            if _loss(net, other, validation) < _loss(net, fast, validation):
                fast, losses, config = other, other_losses, flipped
        after = _loss(net, fast, support)
        # both the support's spacing MSE of the start: the inner loss's first value is that,
        # unless it carries a speed term or starts from the driver's standstill gap
        plain_first = losses and config.speed_weight == 0 and not config.standstill_start
        before = losses[0] if plain_first else _loss(net, self.start, support)
        baseline = current if current is not None else self.start
        served = "its previous delta" if current is not None else "the population model"
        val_before = val_after = None
        if validation is not None and validation.shape[0] < MIN_HELD_OUT:
            validation = None
        if validation is not None:
            val_before, val_after = _loss(net, baseline, validation), _loss(net, fast, validation)
            limit = val_before * (1.0 + config.guard_tolerance)
            activated = math.isfinite(val_after) and val_after < limit
            factor = f"{1.0 + config.guard_tolerance:.3g} × " if config.guard_tolerance else ""
            bound = f"{factor}{val_before:.3g} m² of {served}"
            reason = (
                f"validation spacing MSE {val_after:.3g} m² < {bound}"
                if activated
                else f"kept {served}: validation spacing MSE {val_after:.3g} m² "
                f"is not below {bound}"
            )
            if config.standstill_start:
                reason += "; adapted from the driver's standstill gap"
        else:  # no evidence: the adaptation events cannot judge the weights fitted to them
            activated = False
            reason = (
                f"kept {served}: no held-out events to judge the delta "
                f"(at least {MIN_HELD_OUT} needed; store more events)"
            )
        return Outcome(
            params=fast if activated else baseline,
            delta=delta(fast, self.start),
            steps=config.steps,
            events_used=support.shape[0],
            validation_events=validation.shape[0] if validation is not None else 0,
            support_loss_before=before,
            support_loss_after=after,
            validation_before=val_before,
            validation_after=val_after,
            activated=activated,
            reason=reason,
            duration_s=time.perf_counter() - started,
        )
