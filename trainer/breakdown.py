"""Where each row's error lies: by driving condition, by the query event's observed time gap,
and how much of the mean its worst rollouts carry.

A diagnostic beside the headline mean, not a replacement for it: the groups are properties of
the data (the driver's condition, the event's own spacing and speed), fixed before any model
is scored, so every row is measured on the same events within a group.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable, Sequence
from itertools import pairwise
from typing import Any

import numpy as np

from metafollower.events import Event

SLOW = 5.0  # m/s: below this mean follower speed a time gap says little (stop and go)
TIME_GAP_EDGES = (1.0, 2.0, 3.0, 4.0)  # s
WORST_SHARES = (0.01, 0.05)  # the worst 1 % and 5 % of a row's scored rollouts


def condition_of(driver_id: str) -> str:
    """The part of a driver id after '@' (OpenACC's ACC-S, human, ...), or 'all'."""
    return driver_id.partition("@")[2] or "all"


def band_order() -> list[str]:
    """The bands of `time_gap_band` in reading order."""
    return list(_BANDS)


def _band_labels() -> tuple[str, ...]:
    edges = (0.0, *TIME_GAP_EDGES)
    bands = [f"{lo:g}–{hi:g} s" for lo, hi in pairwise(edges)]
    return (*bands, f"≥ {TIME_GAP_EDGES[-1]:g} s", f"slow (≤ {SLOW:g} m/s)")


_BANDS = _band_labels()  # built once: time_gap_band runs per query event


def time_gap_band(event: Event) -> str:
    """The event's observed time gap (mean spacing / mean follower speed) as a band."""
    speed = float(np.mean(event.follower_speed))
    if speed <= SLOW:
        return _BANDS[-1]
    return _BANDS[bisect_right(TIME_GAP_EDGES, float(np.mean(event.spacing)) / speed)]


def _scores(outputs: Iterable[dict[str, Any]], name: str) -> list[tuple[str, str, float]]:
    """(driver, event id, spacing MSE) of every scored rollout of one row (all folds, seeds)."""
    return [
        (r["driver_id"], event_id, float(mse))
        for out in outputs
        for r in out["results"].get(name, [])
        for event_id, mse in zip(r["event_ids"], r["spacing_mse"], strict=True)
    ]


def _grouped(
    scores: Sequence[tuple[str, str, float]], group: dict[tuple[str, str], str]
) -> dict[str, float]:
    values: dict[str, list[float]] = {}
    for driver, event_id, mse in scores:
        values.setdefault(group[(driver, event_id)], []).append(mse)
    return {g: float(np.mean(v)) for g, v in values.items()}


def worst_shares(values: Sequence[float]) -> dict[str, float]:
    """The share of the sum that the worst 1 % (5 %) of the values carry, at least one value."""
    ordered = np.sort(np.asarray(values, dtype=float))[::-1]
    total = float(ordered.sum())
    out = {}
    for share in WORST_SHARES:
        n = max(1, round(share * len(ordered)))
        out[f"worst_{round(share * 100)}pct"] = float(ordered[:n].sum()) / total if total else 0.0
    return out


def breakdown(
    outputs: Sequence[dict[str, Any]], events: Iterable[Event], models: Sequence[str]
) -> dict[str, Any]:
    """Each row's mean spacing MSE per condition and per time-gap band, with the number of
    distinct query events in each group, and the share of its sum in its worst rollouts."""
    by_key = {(e.driver_id, e.event_id): e for e in events}
    groups = {
        "condition": {k: condition_of(k[0]) for k in by_key},
        "time_gap": {k: time_gap_band(e) for k, e in by_key.items()},
    }
    rows = {name: _scores(outputs, name) for name in models}
    rows = {name: s for name, s in rows.items() if s}
    scored = {(d, e) for s in rows.values() for d, e, _ in s}
    out: dict[str, Any] = {}
    for kind, group in groups.items():
        counts: dict[str, int] = {}
        for key in scored:
            counts[group[key]] = counts.get(group[key], 0) + 1
        out[f"by_{kind}"] = {
            "events": counts,
            "rows": {name: _grouped(s, group) for name, s in rows.items()},
        }
    out["worst_shares"] = {name: worst_shares([m for *_, m in s]) for name, s in rows.items()}
    return out
