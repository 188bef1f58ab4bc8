"""Checks that depend on the active artifact or the configured caps (422 naming the field)."""

from __future__ import annotations

import math

import numpy as np

from metafollower.events import resampled_length
from service.config import Settings
from service.errors import invalid
from service.events.queries import PreparedEvent
from service.registry import ActiveModel
from service.schemas import MAX_ACCEL_STORED, EventIn, History, RolloutIn


def check_dt(dt: float, model: ActiveModel, field: str) -> None:
    if not math.isclose(dt, model.dt, rel_tol=1e-6):
        raise invalid(field, f"dt {dt} s does not match the model's {model.dt} s")


def check_events(events: list[EventIn], model: ActiveModel, settings: Settings) -> None:
    if len(events) > settings.max_events_per_request:
        raise invalid(
            "events", f"{len(events)} events; at most {settings.max_events_per_request} per request"
        )
    shortest = model.window + 1
    for i, ev in enumerate(events):
        n = len(ev.spacing)
        # at another dt the event is resampled to the model's when adapting: it must keep the
        # model's window + 1 samples there
        if resampled_length(n, ev.dt, model.dt) < shortest:
            at = "" if math.isclose(ev.dt, model.dt, rel_tol=1e-6) else f" at dt {ev.dt} s"
            raise invalid(
                f"events[{i}].spacing",
                f"{n} samples{at}; an event needs at least {shortest} at the model's "
                f"{model.dt} s (its window + 1), {model.window * model.dt:g} s",
            )
        if n > settings.max_event_samples:
            raise invalid(
                f"events[{i}].spacing",
                f"{n} samples; at most {settings.max_event_samples} per event",
            )


def check_history(h: History, model: ActiveModel, settings: Settings, field: str) -> None:
    check_dt(h.dt, model, f"{field}dt")
    if len(h.spacing) > settings.max_event_samples:
        raise invalid(
            f"{field}spacing", f"{len(h.spacing)} samples; at most {settings.max_event_samples}"
        )


def check_histories(histories: list[History], model: ActiveModel, settings: Settings) -> None:
    if len(histories) > settings.max_histories:
        raise invalid(
            "histories", f"{len(histories)} histories; at most {settings.max_histories} per request"
        )
    for i, h in enumerate(histories):
        check_history(h, model, settings, f"histories[{i}].")


def check_rollout(body: RolloutIn, model: ActiveModel, settings: Settings) -> None:
    check_dt(body.dt, model, "dt")
    if len(body.leader_speed) > settings.max_rollout_steps:
        raise invalid(
            "leader_speed", f"{len(body.leader_speed)} steps; at most {settings.max_rollout_steps}"
        )
    if body.warmup is not None:
        check_history(body.warmup, model, settings, "warmup.")


def check_derived_accel(prepared: list[PreparedEvent]) -> None:
    """An acceleration derived from the speeds is held to the bounds of a given one."""
    for i, ev in enumerate(prepared):
        if not ev.accel_derived:
            continue
        accel = ev.series[3]
        j = int(np.argmax(np.abs(accel)))
        if not abs(float(accel[j])) <= MAX_ACCEL_STORED:
            raise invalid(
                f"events[{i}].follower_speed",
                f"implies an acceleration of {float(accel[j]):.1f} m/s² around sample {j} "
                f"(at most {MAX_ACCEL_STORED:g} in magnitude): check the units, or send "
                "follower_accel",
            )
