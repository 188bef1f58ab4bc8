"""Personalisation: the artifact's own inner loop on a driver's stored events, with a guard."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np
import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from metafollower.adapt import Params, adapt, apply_delta, delta, support_loss
from metafollower.artifact import sha256_bytes
from metafollower.events import Event, split_windows
from metafollower.inference import MAX_HISTORY
from metafollower.simulate import Batch
from service.registry import ActiveModel

VALIDATION_SHARE = 0.25  # the newest quarter of a driver's events judges a new delta


@dataclass
class Outcome:
    delta: Params
    steps: int
    events_used: int
    validation_events: int
    support_loss_before: float
    support_loss_after: float
    validation_before: float | None
    validation_after: float | None
    activated: bool
    reason: str
    duration_s: float


def split_for_guard(events: list[Event]) -> tuple[list[Event], list[Event]]:
    """Older events adapt, the newest VALIDATION_SHARE validate (none with a single event)."""
    if len(events) < 2:
        return events, []
    n_val = max(1, round(len(events) * VALIDATION_SHARE))
    return events[:-n_val], events[-n_val:]


def _windows(events: list[Event], model: ActiveModel, cap: int) -> Batch | None:
    """Events cut to the trained length, newest `cap` of them, as one padded batch."""
    windows = [w for ev in events for w in split_windows(ev, MAX_HISTORY, min_len=model.window + 1)]
    return Batch.from_events(windows[-cap:]) if windows else None


def _loss(model: ActiveModel, params: Params, batch: Batch) -> float:
    with torch.no_grad():
        return float(support_loss(model.model, params, batch))


def personalize(model: ActiveModel, events: list[Event], *, current: Params | None, steps: int | None) -> Outcome:
    """Adapt the meta-initialisation to the driver; activate only if validation improves.

    `current` is what the driver is served now (its previous delta applied), or None for the
    population model.
    """
    started = time.perf_counter()
    cfg = model.adapt_config
    support_events, validation_events = split_for_guard(events)
    support = _windows(support_events, model, cfg.max_events)
    if support is None:
        raise ValueError(f"no stored event is longer than the model's window ({model.window} samples)")
    validation = _windows(validation_events, model, cfg.max_events)
    net = copy.deepcopy(model.model)  # adapt() swaps weights inside the module: a private copy
    fast, losses = adapt(net, model.meta_init, support, cfg, steps=steps, inner_lrs=model.artifact.inner_lrs)
    steps_run = cfg.steps if steps is None else steps
    before = losses[0] if losses else _loss(model, model.meta_init, support)
    after = _loss(model, fast, support)
    baseline = current if current is not None else model.meta_init
    served = "its previous delta" if current is not None else "the population model"
    if validation is not None:
        val_before, val_after = _loss(model, baseline, validation), _loss(model, fast, validation)
        activated = bool(np.isfinite(val_after) and val_after < val_before)
        reason = (
            f"validation spacing MSE {val_after:.3g} m² < {val_before:.3g} m² of {served}"
            if activated
            else f"kept {served}: validation spacing MSE {val_after:.3g} m² is not below {val_before:.3g} m²"
        )
    else:
        val_before = val_after = None
        ref = _loss(model, baseline, support) if current is not None else before
        activated = bool(np.isfinite(after) and after < ref)
        reason = (
            f"one event only: judged on it (spacing MSE {after:.3g} m² vs {ref:.3g} m²)"
            if activated
            else f"kept {served}: one event only and no improvement on it"
        )
    return Outcome(
        delta=delta(fast, model.meta_init),
        steps=steps_run,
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


def pack_delta(d: Params) -> tuple[bytes, str]:
    data = save_tensors({n: t.contiguous() for n, t in d.items()}) if d else save_tensors({"_empty": torch.zeros(0)})
    return data, sha256_bytes(data)


def unpack_delta(data: bytes) -> Params:
    return {n: t for n, t in load_tensors(data).items() if n != "_empty"}


def weights_with_delta(model: ActiveModel, data: bytes | None) -> Params:
    return apply_delta(model.meta_init, unpack_delta(data)) if data else model.meta_init


__all__ = ["Outcome", "pack_delta", "personalize", "unpack_delta", "weights_with_delta"]
