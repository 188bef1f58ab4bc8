"""`python -m trainer style`: driving-style figures and the distributions of the paper's 75
car-following modes."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from metafollower.events import Event, EventsError, group_by_driver
from metafollower.style import (
    PAPER,
    SIGN_CONVENTION,
    SPACING_LEVELS,
    StyleProfile,
    Thresholds,
    alike_pairs,
    fit_thresholds,
    pair_distances,
    style_profile,
)
from metafollower.style_plot import dominant_modes_png, profile_png

DOMINANT_FIGURE = "dominant_modes.png"
JSON_NAME = "style.json"
ALIKE_PAIRS = 5  # most and least alike pairs listed in the summary and the JSON
_UNSAFE = re.compile(r"[^A-Za-z0-9@._+=-]")


def safe_filename(driver_id: str, taken: set[str]) -> str:
    """A file stem for the driver: no path separators or spaces, no leading dot, not yet taken."""
    stem = _UNSAFE.sub("_", driver_id).lstrip(".") or "driver"
    candidate, n = stem, 1
    while candidate.lower() in taken:
        n += 1
        candidate = f"{stem}_{n}"
    taken.add(candidate.lower())
    return candidate


def write_atomic(path: Path, data: bytes) -> None:
    """Temp file, then rename: a reader never sees a half-written file."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def select_drivers(
    events: Sequence[Event], wanted: Sequence[str] | None, *, source: str
) -> dict[str, list[Event]]:
    """The wanted drivers in the order given (default: all, file order); EventsError if unknown."""
    drivers = group_by_driver(events)
    if not wanted:
        return drivers
    unknown = [d for d in wanted if d not in drivers]
    if unknown:
        known = ", ".join(list(drivers)[:8]) + (", ..." if len(drivers) > 8 else "")
        raise EventsError(
            f"{source}: unknown driver(s) {', '.join(unknown)}; "
            f"the file has {len(drivers)}: {known}"
        )
    return {d: drivers[d] for d in dict.fromkeys(wanted)}


def choose_thresholds(kind: str, events: Sequence[Event]) -> Thresholds:
    """The paper's table, or gamma fits to every event of the file (whichever drivers are shown)."""
    if kind == "paper":
        return PAPER
    if kind == "fit":
        return fit_thresholds(events)
    raise ValueError(f"unknown thresholds {kind!r}; choose paper or fit")


def threshold_lines(fitted: Thresholds) -> list[str]:
    """Fitted thresholds beside the paper's, one quantity per line."""
    lines = [f"thresholds ({fitted.source}) vs paper:"]
    for name, unit in (("accel", "m/s²"), ("relative_speed", "m/s"), ("spacing", "m")):
        ours = ", ".join(f"{v:.2f}" for v in getattr(fitted, name))
        paper = ", ".join(f"{v:.2f}" for v in getattr(PAPER, name))
        lines.append(f"  {name:<15} fit [{ours}]  paper [{paper}] {unit}")
    return lines


@dataclass
class StyleReport:
    """Everything the command writes, computed before any file is touched."""

    profiles: list[StyleProfile]
    stems: dict[str, str]
    figures: dict[str, bytes]
    document: dict[str, Any]


def _distances(profiles: Sequence[StyleProfile]) -> dict[str, Any]:
    most, least = alike_pairs(profiles, ALIKE_PAIRS)
    return {
        "metric": "Jensen-Shannon distance, base 2 (0 identical, 1 disjoint), over the 75 modes",
        "most_alike": [p.to_dict() for p in most],
        "least_alike": [p.to_dict() for p in least],
        "all_pairs": [[p.a, p.b, round(p.distance, 5)] for p in pair_distances(profiles)],
    }


def build_report(
    drivers: dict[str, list[Event]],
    thresholds: Thresholds,
    *,
    source: str,
    command: str,
    dpi: int = 80,
    columns: int = 5,
) -> StyleReport:
    if dpi < 10 or columns < 1:
        raise ValueError(f"--dpi must be >= 10 and --columns >= 1, got {dpi} and {columns}")
    profiles = [style_profile(evs, thresholds, driver_id=d) for d, evs in drivers.items()]
    taken = {Path(DOMINANT_FIGURE).stem}
    stems = {p.driver_id: safe_filename(p.driver_id, taken) for p in profiles}
    figures = {f"{stems[p.driver_id]}.png": profile_png(p, dpi=dpi) for p in profiles}
    figures[DOMINANT_FIGURE] = dominant_modes_png(profiles, columns=columns, dpi=dpi)
    document = {
        "source": source,
        "command": command,
        "sign_convention": SIGN_CONVENTION,
        "thresholds": thresholds.to_dict(),
        "paper_thresholds": PAPER.to_dict(),
        "figures": {d: f"{s}.png" for d, s in stems.items()} | {"dominant_modes": DOMINANT_FIGURE},
        "distances": _distances(profiles),
        "drivers": {p.driver_id: p.to_dict() for p in profiles},
    }
    return StyleReport(profiles, stems, figures, document)


def write_report(report: StyleReport, out_dir: Path) -> Path:
    """The figures first, style.json last: when the JSON exists, the whole set is complete."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, png in report.figures.items():
        write_atomic(out_dir / name, png)
    path = out_dir / JSON_NAME
    write_atomic(path, (json.dumps(report.document, indent=1) + "\n").encode())
    return path


def summary_lines(profiles: Iterable[StyleProfile]) -> list[str]:
    """Per driver: events, share of samples per spacing level and the dominant modes."""
    lines = []
    for p in profiles:
        shares = "  ".join(
            f"{name.split()[0].lower()} {100 * n / p.n_samples:4.1f}%"
            for name, n in zip(SPACING_LEVELS, p.level_samples, strict=True)
        )
        lines.append(f"{p.driver_id:<24} {p.n_events:4d} events  {shares}")
        for level in range(len(SPACING_LEVELS)):
            dom = p.dominant(level)
            if dom is not None:
                d = dom.to_dict()
                lines.append(
                    f"    {SPACING_LEVELS[level]:<10} {d['acceleration']} / {d['relative_speed']}"
                    f" ({100 * dom.probability:.0f}%)"
                )
    return lines


def distance_lines(document: dict[str, Any]) -> list[str]:
    dist = document["distances"]
    lines = []
    for key in ("most_alike", "least_alike"):
        pairs = ", ".join(f"{p['a']}–{p['b']} {p['distance']:.3f}" for p in dist[key])
        lines.append(f"{key.replace('_', ' ')}: {pairs or '(one driver: no pairs)'}")
    return lines
