"""What each driver's support and query events are made of: test type, speed, acceleration.

The evaluation splits every test driver's events chronologically (`split_support_query`:
the earliest third is support, the rest query). This module says what that split puts on
each side: the share of events by test type (dynamic / handling / other, read from the source
file named in the event id), the follower's speed (median, 10th–90th percentile over the
samples) and its strongest accelerations (99th percentile, maximum), so a reader can see where
support and query differ in kind and not only in time, and whether a driver's support shows
what its query asks of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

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
    accel_p99: float  # m/s², over the samples
    accel_max: float


def describe(events: Sequence[Event]) -> Side:
    if not events:
        raise ValueError("no events to describe")
    kinds = [source_type(e.event_id) for e in events]
    speed = np.concatenate([e.follower_speed for e in events])
    p10, median, p90 = (float(x) for x in np.percentile(speed, [10, 50, 90]))
    accel = np.concatenate([e.follower_accel for e in events])
    return Side(
        events=len(events),
        shares={t: kinds.count(t) / len(events) for t in TYPES},
        speed_median=median,
        speed_p10=p10,
        speed_p90=p90,
        accel_p99=float(np.percentile(accel, 99)),
        accel_max=float(accel.max()),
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


def _accel(side: Side) -> str:
    return f"{side.accel_p99:.2f} / {side.accel_max:.2f}"


def accel_rank_correlation(table: dict[str, tuple[Side, Side]]) -> tuple[float, float]:
    """Spearman's ρ over drivers between support and query: of the 99th-percentile
    accelerations, and of the maxima (NaN with fewer than 3 drivers). A high ρ says a driver's
    support tells how hard its query will accelerate; near 0 or below, it does not."""
    if len(table) < 3:
        return math.nan, math.nan
    sides = list(table.values())
    p99 = spearmanr([s.accel_p99 for s, _ in sides], [q.accel_p99 for _, q in sides])
    peak = spearmanr([s.accel_max for s, _ in sides], [q.accel_max for _, q in sides])
    return float(p99.statistic), float(peak.statistic)


def markdown(events: Sequence[Event], *, source: str, command: str, code: str | None = None) -> str:
    """The report; `code` is a line naming the commit it was made at, if known."""
    table = composition(events)
    support = [e for evs in group_by_driver(events).values() for e in split_support_query(evs)[0]]
    query = [e for evs in group_by_driver(events).values() for e in split_support_query(evs)[1]]
    pooled_s, pooled_q = describe(support), describe(query)
    rho_p99, rho_max = accel_rank_correlation(table)
    gap = [d for d, (s, q) in table.items() if abs(s.shares["dynamic"] - q.shares["dynamic"]) > 0.5]
    lines = [
        "# Support and query composition per driver",
        "",
        f"Command: `{command}`",
        "",
        *([code, ""] if code else []),
        f"Data: `{source}` ({len(table)} drivers, {len(events)} events, "
        f"sha256 {events_hash(events)[:12]}…). Split as in the evaluation: per driver, events in "
        "file order, the earliest third is support and the rest query.",
        "",
        "Test type from the source file in the event id (`dynamic_partN`, `handling_partN`, "
        "anything else = other); shares in % of the side's events as dynamic / handling / other. "
        "Follower speed in m/s over all samples of the side: median (10th–90th percentile). "
        "Follower acceleration in m/s² over the same samples: 99th percentile / maximum.",
        "",
        f"All drivers pooled: support {pooled_s.events} events, {_shares(pooled_s)} %, speed "
        f"{_speed(pooled_s)}; query {pooled_q.events} events, {_shares(pooled_q)} %, speed "
        f"{_speed(pooled_q)}.",
        "",
        f"Drivers whose dynamic share differs by more than 50 points between support and query: "
        f"{len(gap)} of {len(table)}.",
        "",
        "Does a driver's support show how hard it accelerates in its query? Spearman's ρ over "
        f"the drivers, support against query: {rho_p99:.2f} for the 99th percentiles, "
        f"{rho_max:.2f} for the maxima.",
        "",
        "| driver | support n | support % dyn / hand / other | support speed | support accel "
        "| query n | query % dyn / hand / other | query speed | query accel |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for driver, (s, q) in table.items():
        lines.append(
            f"| {driver} | {s.events} | {_shares(s)} | {_speed(s)} | {_accel(s)} | {q.events} "
            f"| {_shares(q)} | {_speed(q)} | {_accel(q)} |"
        )
    return "\n".join([*lines, ""])
