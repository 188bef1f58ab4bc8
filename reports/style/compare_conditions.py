"""Numbers behind reports/style/README.md: driving style per ZalaZone condition (ACC setting/human).

Run from the project root:
    .venv/bin/python reports/style/compare_conditions.py data/zalazone.csv DRIVER DRIVER DRIVER
Driver ids look like VEHICLE@CONDITION; prints Markdown tables.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Sequence

import numpy as np

from metafollower.events import Event, group_by_driver, read_events
from metafollower.style import (
    PAPER,
    SPACING_LEVELS,
    StyleProfile,
    Thresholds,
    classify,
    fit_thresholds,
    style_distance,
    style_profile,
)
from metafollower.style_plot import ACCEL_SHORT, RELSPEED_SHORT

MOVING_SPEED = 1.0  # m/s; the time gap of a (nearly) standing follower is meaningless


def condition(driver_id: str) -> str:
    return driver_id.split("@", 1)[1]


def vehicle(driver_id: str) -> str:
    return driver_id.split("@", 1)[0]


def short_mode(p: StyleProfile, level: int) -> str:
    dom = p.dominant(level)
    if dom is None:
        return "—"
    accel = ACCEL_SHORT[dom.accel_level].replace("\n", " ")
    rel = RELSPEED_SHORT[dom.relative_speed_level].replace("\n", " ")
    return f"{accel} / {rel} Δv ({100 * dom.probability:.0f} %)"


def profile_rows(profiles: Sequence[StyleProfile]) -> list[str]:
    head = (
        "| | events | close / normal / long gap [% samples] | entropy [bits] "
        "| dominant: close | normal | long |"
    )
    rows = [head, "|---" * 7 + "|"]
    for p in profiles:
        shares = " / ".join(f"{100 * n / p.n_samples:.1f}" for n in p.level_samples)
        modes = " | ".join(short_mode(p, i) for i in range(len(SPACING_LEVELS)))
        rows.append(f"| {p.driver_id} | {p.n_events} | {shares} | {entropy(p):.2f} | {modes} |")
    return rows


def entropy(p: StyleProfile) -> float:
    """Of the 75-mode distribution: 0 = always one mode, log2(75) = 6.23 = all modes alike."""
    q = p.distribution[p.distribution > 0]
    return float(-(q * np.log2(q)).sum())


def distance_table(profiles: Sequence[StyleProfile]) -> list[str]:
    names = [p.driver_id for p in profiles]
    rows = ["| JS distance | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for p in profiles:
        cells = " | ".join(f"{style_distance(p, q):.3f}" for q in profiles)
        rows.append(f"| {p.driver_id} | {cells} |")
    return rows


def within_vs_between(profiles: dict[str, StyleProfile]) -> list[str]:
    """Mean distance of pairs sharing the vehicle (other condition) vs sharing the condition."""
    same_vehicle, same_condition, neither = [], [], []
    for a, b in itertools.combinations(profiles, 2):
        d = style_distance(profiles[a], profiles[b])
        if vehicle(a) == vehicle(b):
            same_vehicle.append(d)
        elif condition(a) == condition(b):
            same_condition.append(d)
        else:
            neither.append(d)
    groups = {
        "same vehicle, other condition": same_vehicle,
        "same condition, other vehicle": same_condition,
        "other vehicle and condition": neither,
    }
    rows = ["| driver pairs | n | mean JS distance |", "|---|---|---|"]
    return rows + [f"| {k} | {len(v)} | {np.mean(v):.3f} |" for k, v in groups.items()]


def speed_rows(groups: dict[str, list[Event]]) -> list[str]:
    """Mean follower speed per spacing level, and the median time gap s/v while moving."""
    head = "| | mean speed close / normal / long gap [m/s] | median time gap [s] |"
    rows = [head, "|---|---|---|"]
    for name, events in groups.items():
        s = np.concatenate([e.spacing for e in events])
        v = np.concatenate([e.follower_speed for e in events])
        level = np.searchsorted(PAPER.spacing, s, side="right")  # as style.classify
        means = " / ".join(
            f"{v[level == i].mean():.1f}" if (level == i).any() else "—"
            for i in range(len(SPACING_LEVELS))
        )
        moving = v > MOVING_SPEED
        rows.append(f"| {name} | {means} | {np.median(s[moving] / v[moving]):.2f} |")
    return rows


def mode_agreement(events: Sequence[Event], a: Thresholds, b: Thresholds) -> float:
    """Share of samples that fall in the same one of the 75 modes under both thresholds."""
    same = total = 0
    for ev in events:
        ma = np.stack(classify(ev.spacing, ev.follower_accel, ev.relative_speed, a))
        mb = np.stack(classify(ev.spacing, ev.follower_accel, ev.relative_speed, b))
        same += int((ma == mb).all(axis=0).sum())
        total += len(ev)
    return same / total


def threshold_rows(fitted: Thresholds) -> list[str]:
    rows = ["| quantity | paper | gamma fit on ZalaZone |", "|---|---|---|"]
    for name in ("accel", "relative_speed", "spacing"):
        paper = ", ".join(f"{v:.2f}" for v in getattr(PAPER, name))
        fit = ", ".join(f"{v:.2f}" for v in getattr(fitted, name))
        rows.append(f"| {name} | {paper} | {fit} |")
    return rows


def main(path: str, chosen: Sequence[str]) -> None:
    events = read_events(path)
    drivers = group_by_driver(events)
    by_condition: dict[str, list[Event]] = {}
    for d, evs in drivers.items():
        by_condition.setdefault(condition(d), []).extend(evs)
    pooled = [style_profile(evs, driver_id=c) for c, evs in sorted(by_condition.items())]
    per_driver = {d: style_profile(evs) for d, evs in drivers.items()}
    fitted = fit_thresholds(events)
    sections = {
        "Pooled per condition": profile_rows(pooled),
        "Distances between conditions (pooled)": distance_table(pooled),
        "Vehicle or condition?": within_vs_between(per_driver),
        "Speeds per condition": speed_rows(dict(sorted(by_condition.items()))),
        "Three drivers": profile_rows([per_driver[d] for d in chosen]),
        "Speeds of the three": speed_rows({d: drivers[d] for d in chosen}),
        "Distances between the three": distance_table([per_driver[d] for d in chosen]),
        "Thresholds": threshold_rows(fitted),
    }
    for title, rows in sections.items():
        print(f"### {title}\n")
        print("\n".join(rows) + "\n")
    agreement = mode_agreement(events, PAPER, fitted)
    print(f"samples in the same mode under paper and fitted thresholds: {100 * agreement:.1f} %")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
