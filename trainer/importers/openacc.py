"""Importer for the raw OpenACC ZalaZone platoon files (gzip CSV, five header rows).

Pairs every follower with its leader from the column layout, removes glitches, splits runs
at gaps and jumps, cuts non-overlapping windows, checks each window's consistency and writes
canonical events per driver (= follower vehicle × condition) in chronological order.

Chronological order, in the data card's terms. `Time` is not a clock of the day: it restarts
in many files (dynamic_part1, _part2, _part4, _part10 and _part18 all start near 0 s on
8 October), and the same cars appear in files whose `Time` ranges overlap (handling_part5 at
2000–2300 s and handling_part17 at 2130–2460 s hold the same platoon), which no single clock
allows. The file name's part number is the recording order on a day: where `Time` does not
restart it runs on from one part into the next (dynamic_part18 ends at 249.9 s and part19
starts at 250.1 s; handling_part1 → part2 at 480.0 → 480.1 s, part15 → part16 at
1700.0 → 1700.1 s, part19 → part20 at 3523.0 s). So a driver's events are ordered by
  1. the recording's date (header row `Date`; the dynamic tests are on 8 Oct 2019, the
     handling-track runs on 9 Oct 2019),
  2. the test part on that day: dynamic tests before handling-track runs (their order in the
     campaign; with one test type per day it never decides between two real files), then the
     part number N of `dynamic_partN` / `handling_partN` (files without one come last, by name),
  3. `Time` within the file.
Event ids (`<folder>.<file>.ivs<k>.t<Time>`) name the source file, so `source_type` can tell a
dynamic from a handling event without another column. Some moments are in two files
(dynamic_part22 repeats the first 33 s of dynamic_part23 with the same speeds): a window whose
follower and leader speeds and start `Time` equal an earlier window of the same driver on the
same day is dropped as a duplicate, so one moment cannot be both support and query.
"""

from __future__ import annotations

import gzip
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from metafollower.events import MAX_SPEED, Event, EventsError, group_by_driver, smoothed_accel
from metafollower.simulate import Batch, rollout, spacing_mse

DT = 0.1
TEST_TYPES = ("dynamic", "handling")  # in their order on the campaign's days
_PART = re.compile(r"(?:^|[./_-])(dynamic|handling)_part(\d+)(?:$|[./_-])")


def source_type(name: str) -> str:
    """ "dynamic", "handling" or "other", from a raw file name or an event id naming it."""
    m = _PART.search(name)
    return m.group(1) if m else "other"


def part_order(name: str) -> tuple[int, int]:
    """(test rank, part number) of a raw file name: the order of the parts on one day."""
    m = _PART.search(name)
    if m is None:
        return len(TEST_TYPES), 0
    return TEST_TYPES.index(m.group(1)), int(m.group(2))


@dataclass(frozen=True)
class ImportConfig:
    window_s: float = 15.0  # event length; long stretches are cut into non-overlapping windows
    min_spacing: float = 0.5  # m; glitch below
    max_spacing: float = 150.0  # m; glitch above
    car_following_ceiling: float = 80.0  # m; a window reaching beyond is not car-following
    max_fill: int = 2  # samples; shorter holes are interpolated, longer ones split the run
    max_jump: float = 1.0  # m between consecutive samples; larger splits the run
    max_rate_rms: float = 1.0  # m/s; RMS of ds/dt − (v_leader − v_follower) over a window
    max_replay_mse: float = 4.0  # m²; observed accel replayed in closed loop vs measured spacing
    min_events: int = 20  # per driver


@dataclass
class FileHeader:
    date: tuple[int, int, int]  # (year, month, day)
    vehicles: list[str]  # those with columns in this file, in platoon order (1-based k → [k-1])
    condition: str  # "ACC-S", "ACC-L", ..., or "human"


@dataclass
class ImportReport:
    files: int = 0
    follower_samples: int = 0
    dropped: Counter = field(default_factory=Counter)  # samples, by reason
    windows_dropped: Counter = field(default_factory=Counter)  # windows, by reason
    filled: int = 0
    jumps: int = 0
    drivers_dropped: dict[str, int] = field(default_factory=dict)  # driver → its events

    def lines(self, events: list[Event]) -> list[str]:
        drivers = group_by_driver(events)
        kept = sum(len(e) for e in events)
        out = [
            f"files read: {self.files}; follower samples: {self.follower_samples:,}; "
            f"in events: {kept:,} ({kept / max(self.follower_samples, 1):.0%})",
            f"drivers: {len(drivers)}; events: {len(events)}",
        ]
        for driver_id, evs in sorted(drivers.items()):
            out.append(f"  {driver_id:<28} {len(evs):>4} events")
        for reason, n in self.dropped.most_common():
            out.append(f"samples dropped, {reason}: {n:,}")
        out.append(
            f"of the dropped samples, interpolated back across holes ≤ 2 samples: {self.filled:,}"
        )
        out.append(f"runs split at a spacing jump > 1 m between samples: {self.jumps:,}")
        for reason, n in self.windows_dropped.most_common():
            out.append(f"windows dropped, {reason}: {n:,}")
        for driver_id, n in sorted(self.drivers_dropped.items()):
            out.append(f"driver dropped, too few events: {driver_id} ({n})")
        return out


def read_header(path: Path) -> tuple[FileHeader, int]:
    """Parse the five header rows; returns the header and the number of rows before the data."""
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as f:
            rows = [next(f).strip().split(",") for _ in range(5)]
    except (OSError, StopIteration, UnicodeDecodeError, EOFError) as e:
        raise EventsError(f"{path}: cannot read the OpenACC header ({type(e).__name__})") from None
    fields = {r[0]: r[1:] for r in rows}
    try:
        day, month, year = (int(x) for x in fields["Date"][:3])
        n = int(fields["Number_of_vehicles"][0])
        acc = int(fields["ACC"][0])
        setting = (fields.get("Distance_setting") or [""])[0].strip()
        names = [v.strip() for v in fields["Vehicle_order"] if v.strip()]
    except (KeyError, ValueError, IndexError):
        raise EventsError(f"{path}: header rows are not in the OpenACC layout") from None
    condition = f"ACC-{setting}" if acc == 1 and setting else ("human" if acc == 0 else "ACC")
    return FileHeader((year, month, day), names[:n], condition), 5


def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of the True runs."""
    edges = np.flatnonzero(np.diff(np.r_[0, valid.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _fill_short_holes(
    x: np.ndarray, valid: np.ndarray, max_fill: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Interpolate holes of ≤ max_fill samples between valid samples; longer ones stay holes."""
    x, valid = x.copy(), valid.copy()
    filled = 0
    for lo, hi in _runs(~valid):
        if lo == 0 or hi == len(x) or hi - lo > max_fill:
            continue
        x[lo:hi] = np.interp(np.arange(lo, hi), [lo - 1, hi], [x[lo - 1], x[hi]])
        valid[lo:hi] = True
        filled += hi - lo
    return x, valid, filled


def _pairs(columns: list[str]) -> list[int]:
    """Leader indices k with IVSk, Speedk and Speed(k+1) present."""
    ks = [int(m.group(1)) for c in columns if (m := re.fullmatch(r"IVS(\d+)", c))]
    return [k for k in ks if f"Speed{k}" in columns and f"Speed{k + 1}" in columns]


def _replay_mse(windows: list[Event]) -> np.ndarray:
    """Closed-loop spacing MSE of replaying each window's own observed acceleration."""

    class Replay:
        stateful = True

        def __init__(self, accel: torch.Tensor):
            self.accel = accel

        def initial_carry(self, shape):
            return 0

        def step(self, spacing, speed, leader_speed, t):
            return self.accel[:, t], t + 1, None

    batch = Batch.from_events(windows, dtype=torch.float64)
    with torch.no_grad():
        result = rollout(Replay(batch.follower_accel), batch, warmup=1)
    return spacing_mse(result, batch).numpy()


def import_file(
    path: Path, config: ImportConfig, report: ImportReport, *, label: str
) -> list[Event]:
    header, skip = read_header(path)
    try:
        df = pd.read_csv(path, skiprows=skip)
    except (pd.errors.ParserError, OSError, UnicodeDecodeError, EOFError) as e:
        raise EventsError(f"{path}: cannot parse the data rows ({type(e).__name__})") from None
    if "Time" not in df.columns:
        raise EventsError(f"{path}: no Time column")
    report.files += 1
    time = pd.to_numeric(df["Time"], errors="coerce").to_numpy()
    step_ok = np.r_[True, np.abs(np.diff(time) - DT) < 1e-3]  # False where a time gap starts
    n_win = round(config.window_s / DT)
    events: list[Event] = []
    for k in _pairs(list(df.columns)):
        if k >= len(header.vehicles):
            continue  # columns beyond Number_of_vehicles
        follower = header.vehicles[k]  # vehicle k+1, 1-based
        s = pd.to_numeric(df[f"IVS{k}"], errors="coerce").to_numpy()
        vl = pd.to_numeric(df[f"Speed{k}"], errors="coerce").to_numpy()
        vf = pd.to_numeric(df[f"Speed{k + 1}"], errors="coerce").to_numpy()
        present = np.isfinite(s) | np.isfinite(vf)
        if not present.any():
            continue  # the follower was not in this run
        report.follower_samples += int(present.sum())
        finite = np.isfinite(s) & np.isfinite(vl) & np.isfinite(vf) & np.isfinite(time)
        in_range = (s > config.min_spacing) & (s < config.max_spacing)
        speeds_ok = (vl >= 0) & (vl <= MAX_SPEED) & (vf >= 0) & (vf <= MAX_SPEED)
        report.dropped["missing value"] += int((present & ~finite).sum())
        report.dropped[f"spacing outside ({config.min_spacing}, {config.max_spacing}) m"] += int(
            (present & finite & ~in_range).sum()
        )
        report.dropped["implausible speed"] += int((present & finite & in_range & ~speeds_ok).sum())
        valid = finite & in_range & speeds_ok
        s, valid_filled, filled = _fill_short_holes(s, valid, config.max_fill)
        vl, _, _ = _fill_short_holes(vl, valid, config.max_fill)
        vf, _, _ = _fill_short_holes(vf, valid, config.max_fill)
        report.filled += filled
        valid = valid_filled
        jump = np.r_[False, np.abs(np.diff(s)) > config.max_jump] & valid & np.r_[False, valid[:-1]]
        report.jumps += int(jump.sum())
        breaks = ~step_ok | jump
        # A run is a stretch of valid samples with no time gap and no jump inside it.
        segment_id = np.cumsum(breaks | ~valid)
        for lo, hi in _runs(valid):
            for seg in np.split(np.arange(lo, hi), np.flatnonzero(np.diff(segment_id[lo:hi])) + 1):
                a, b = int(seg[0]), int(seg[-1]) + 1
                n = b - a
                accel = smoothed_accel(vf[a:b], DT) if n >= n_win else None
                usable = (n // n_win) * n_win
                if usable < n:
                    reason = "in runs shorter than a window" if usable == 0 else "run remainder"
                    report.dropped[reason] += n - usable
                for w in range(0, usable, n_win):
                    i0 = a + w
                    assert accel is not None
                    events.append(
                        Event(
                            driver_id=f"{follower}@{header.condition}",
                            event_id=f"{label}.ivs{k}.t{time[i0]:.1f}",
                            dt=DT,
                            spacing=s[i0 : i0 + n_win].copy(),
                            follower_speed=vf[i0 : i0 + n_win].copy(),
                            leader_speed=vl[i0 : i0 + n_win].copy(),
                            follower_accel=accel[w : w + n_win].copy(),
                            t0=float(time[i0]),
                        )
                    )
    for ev in events:
        ev.t0 = _day_seconds(header.date) + ev.t0
    return events


def _day_seconds(date: tuple[int, int, int]) -> float:
    """Seconds of the date since 2019-01-01: an event's t0 is that plus the file's `Time`.

    t0 orders the windows of one file; across files of one day it does not (`Time` restarts),
    the file order of `import_openacc` does."""
    return float((pd.Timestamp(*date) - pd.Timestamp(2019, 1, 1)).total_seconds())


def check_windows(events: list[Event], config: ImportConfig, report: ImportReport) -> list[Event]:
    """Drop windows that are not car-following or whose spacing disagrees with the speeds."""
    if not events:
        return []
    replay = _replay_mse(events)
    kept = []
    for ev, mse in zip(events, replay, strict=True):
        rate = np.gradient(ev.spacing, ev.dt) - (ev.leader_speed - ev.follower_speed)
        rate_rms = float(np.sqrt(np.mean(rate**2)))
        if ev.spacing.max() > config.car_following_ceiling:
            report.windows_dropped[
                f"not car-following (spacing > {config.car_following_ceiling:g} m)"
            ] += 1
        elif rate_rms > config.max_rate_rms:
            report.windows_dropped[
                f"spacing rate vs relative speed RMS > {config.max_rate_rms:g} m/s"
            ] += 1
        elif mse > config.max_replay_mse:
            report.windows_dropped[
                f"observed accel replay misses spacing (MSE > {config.max_replay_mse:g} m²)"
            ] += 1
        else:
            kept.append(ev)
    return kept


def import_openacc(
    root: str | Path, config: ImportConfig = ImportConfig()
) -> tuple[list[Event], ImportReport]:
    """All raw files under `root` → canonical events, chronological per driver (module doc)."""
    root = Path(root)
    if not root.is_dir():
        raise EventsError(f"{root}: not a directory")
    paths = sorted(p for p in root.rglob("*.csv*") if p.suffix in (".gz", ".csv"))
    if not paths:
        raise EventsError(f"{root}: no OpenACC .csv or .csv.gz files found")
    labels = {p: ".".join(p.relative_to(root).with_suffix("").with_suffix("").parts) for p in paths}
    dates = {p: read_header(p)[0].date for p in paths}
    files = sorted(paths, key=lambda p: (dates[p], *part_order(p.name), labels[p]))
    report = ImportReport()
    events: list[Event] = []
    rank: dict[str, int] = {}  # event id → its file's place in the chronological order
    for i, path in enumerate(files):
        got = import_file(path, config, report, label=labels[path])
        rank.update((ev.event_id, i) for ev in got)
        events.extend(got)
    events = check_windows(events, config, report)
    events = sorted(events, key=lambda e: (e.driver_id, rank[e.event_id], e.t0))
    events = _drop_duplicates(events, report)
    drivers = group_by_driver(events)
    out: list[Event] = []
    for driver_id in sorted(drivers):
        evs = drivers[driver_id]
        if len(evs) < config.min_events:
            report.drivers_dropped[driver_id] = len(evs)
            continue
        out.extend(evs)
    return out, report


def _drop_duplicates(events: list[Event], report: ImportReport) -> list[Event]:
    """Drop a window of a driver recorded again in a later file: same day and start `Time`
    (t0) and the same follower and leader speeds."""
    seen: set[tuple[str, float, bytes]] = set()
    kept = []
    for ev in events:
        key = (
            ev.driver_id,
            round(ev.t0, 1),
            np.concatenate([ev.follower_speed, ev.leader_speed]).tobytes(),
        )
        if key in seen:
            report.windows_dropped["duplicate of an earlier file's window (same time, speeds)"] += 1
            continue
        seen.add(key)
        kept.append(ev)
    return kept
