"""What each driver's support and query events are made of: test type and speed range.

The evaluation splits every test driver's events chronologically (`split_support_query`:
the earliest third is support, the rest query). This module says what that split puts on
each side: the share of events by test type (dynamic / handling / other, read from the source
file named in the event id) and the follower's speed (median, 10th–90th percentile over the
samples), so a reader can see where support and query differ in kind and not only in time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from metafollower.events import Event, events_hash, group_by_driver
from trainer.importers.openacc import source_type
from trainer.training import split_support_query

TYPES = ("dynamic", "handling", "other")


@dataclass(frozen=True)
class Side:
    """One side (support or query) of one driver's split."""

    events: int
    shares: dict[str, float]  # test type → share of the events
    speed_median: float
    speed_p10: float
    speed_p90: float


def describe(events: Sequence[Event]) -> Side:
    if not events:
        raise ValueError("no events to describe")
    kinds = [source_type(e.event_id) for e in events]
    speed = np.concatenate([e.follower_speed for e in events])
    p10, median, p90 = (float(x) for x in np.percentile(speed, [10, 50, 90]))
    return Side(
        events=len(events),
        shares={t: kinds.count(t) / len(events) for t in TYPES},
        speed_median=median,
        speed_p10=p10,
        speed_p90=p90,
    )


def composition(events: Sequence[Event]) -> dict[str, tuple[Side, Side]]:
    """Driver → (support, query) description, drivers sorted, each split as the evaluation
    splits it (events in file order)."""
    out = {}
    for driver, evs in sorted(group_by_driver(events).items()):
        support, query = split_support_query(evs)
        out[driver] = (describe(support), describe(query))
    return out


def _speed(side: Side) -> str:
    return f"{side.speed_median:.1f} ({side.speed_p10:.1f}–{side.speed_p90:.1f})"


def _shares(side: Side) -> str:
    return " / ".join(f"{100 * side.shares[t]:.0f}" for t in TYPES)


def markdown(events: Sequence[Event], *, source: str, command: str) -> str:
    table = composition(events)
    support = [e for evs in group_by_driver(events).values() for e in split_support_query(evs)[0]]
    query = [e for evs in group_by_driver(events).values() for e in split_support_query(evs)[1]]
    pooled_s, pooled_q = describe(support), describe(query)
    gap = [d for d, (s, q) in table.items() if abs(s.shares["dynamic"] - q.shares["dynamic"]) > 0.5]
    lines = [
        "# Support and query composition per driver",
        "",
        f"Command: `{command}`",
        "",
        f"Data: `{source}` ({len(table)} drivers, {len(events)} events, "
        f"sha256 {events_hash(events)[:12]}…). Split as in the evaluation: per driver, events in "
        "file order, the earliest third is support and the rest query.",
        "",
        "Test type from the source file in the event id (`dynamic_partN`, `handling_partN`, "
        "anything else = other); shares in % of the side's events as dynamic / handling / other. "
        "Follower speed in m/s over all samples of the side: median (10th–90th percentile).",
        "",
        f"All drivers pooled: support {pooled_s.events} events, {_shares(pooled_s)} %, speed "
        f"{_speed(pooled_s)}; query {pooled_q.events} events, {_shares(pooled_q)} %, speed "
        f"{_speed(pooled_q)}.",
        "",
        f"Drivers whose dynamic share differs by more than 50 points between support and query: "
        f"{len(gap)} of {len(table)}.",
        "",
        "| driver | support n | support % dyn / hand / other | support speed | query n "
        "| query % dyn / hand / other | query speed |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for driver, (s, q) in table.items():
        lines.append(
            f"| {driver} | {s.events} | {_shares(s)} | {_speed(s)} | {q.events} | {_shares(q)} "
            f"| {_speed(q)} |"
        )
    return "\n".join([*lines, ""])
