"""Canonical car-following events (one row per sample: driver, event, t, spacing, speeds,
acceleration; constant dt): the in-memory form, file I/O and validation."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

COLUMNS = (
    "driver_id",
    "event_id",
    "t",
    "spacing",
    "follower_speed",
    "leader_speed",
    "follower_accel",
)
REQUIRED_COLUMNS = COLUMNS[:-1]
MAX_SPEED = 70.0  # m/s; anything faster is a unit or sensor error
STANDSTILL_SPEED = 0.3  # m/s: both cars below it count as standing
DT_TOLERANCE = 1e-3  # relative deviation of a time step from the event's dt
# Savitzky–Golay derivative: 1.1 s window at 10 Hz, quadratic fit.
SAVGOL_WINDOW_S = 1.1
SAVGOL_ORDER = 2


class EventsError(ValueError):
    """Bad event data; the message names the source, the driver/event and the problem."""


@dataclass
class Event:
    """One follower behind one leader at a fixed dt; arrays of equal length [T]."""

    driver_id: str
    event_id: str
    dt: float
    spacing: np.ndarray
    follower_speed: np.ndarray
    leader_speed: np.ndarray
    follower_accel: np.ndarray
    t0: float = 0.0
    accel_derived: bool = field(default=False, compare=False)

    def __len__(self) -> int:
        return len(self.spacing)

    @property
    def relative_speed(self) -> np.ndarray:
        """Δv = follower − leader speed (the paper's sign: positive when closing in)."""
        return self.follower_speed - self.leader_speed


def standing(follower_speed: Any, leader_speed: Any) -> Any:
    """Samples where both cars stand (NumPy arrays or torch tensors alike)."""
    return (follower_speed < STANDSTILL_SPEED) & (leader_speed < STANDSTILL_SPEED)


def smoothed_accel(speed: np.ndarray, dt: float) -> np.ndarray:
    """Acceleration from speed by a Savitzky–Golay differentiator (plain differences are noisy).

    scipy's `savgol_filter(..., deriv=1, mode="interp")` to ~1e-12, but the same bits on every
    CPU: its least squares run through the BLAS, whose kernel (AVX2, AVX-512) changed the
    imported data's hash between machines. Here the weights are exact fractions rounded once
    and the sum runs in a fixed order, one element-wise operation at a time.
    """
    x = np.asarray(speed, dtype=np.float64)
    n = len(x)
    window = round(SAVGOL_WINDOW_S / dt) | 1  # odd
    window = min(window, n if n % 2 else n - 1)
    if window <= SAVGOL_ORDER:
        return np.gradient(x, dt) if n > 1 else np.zeros(n)
    weights = _savgol_weights(window, SAVGOL_ORDER)  # [window positions, window samples]
    c = window // 2
    out = np.empty(n)
    shifted = [x[k : n - window + 1 + k] for k in range(window)]  # sample k of each window
    out[c : n - c] = _fixed_order_sum(weights[c], shifted)
    # the edges (mode "interp"): the first and the last window's own fit, not the centre
    out[:c] = _fixed_order_sum(weights[:c].T, list(x[:window]))
    out[n - c :] = _fixed_order_sum(weights[c + 1 :].T, list(x[n - window :]))
    return out / dt


def _fixed_order_sum(weights: np.ndarray, terms: list) -> np.ndarray:
    """Σ_k weights[k] · terms[k], accumulated k = 0, 1, … (no BLAS, no reordering)."""
    acc = weights[0] * terms[0]
    for k in range(1, len(terms)):
        acc = acc + weights[k] * terms[k]
    return np.asarray(acc, dtype=np.float64)


@lru_cache(maxsize=16)
def _savgol_weights(window: int, order: int) -> np.ndarray:
    """[window, window]: row j weighs a window's samples into the slope (per sample) at
    position j of their least-squares polynomial of degree `order`; solved in exact rational
    arithmetic, each weight rounded to float64 once."""
    c, zero = window // 2, Fraction(0)
    xs = [Fraction(k - c) for k in range(window)]
    design = [[xk**m for m in range(order + 1)] for xk in xs]  # [window, order + 1]
    # [normal | designᵀ], normal = designᵀ design; Gauss–Jordan leaves normal⁻¹ designᵀ on the right
    aug: list[list[Fraction]] = [
        [sum((row[i] * row[j] for row in design), zero) for j in range(order + 1)]
        + [design[k][i] for k in range(window)]
        for i in range(order + 1)
    ]
    for i in range(order + 1):
        pivot = next(r for r in range(i, order + 1) if aug[r][i] != 0)
        aug[i], aug[pivot] = aug[pivot], aug[i]
        aug[i] = [v / aug[i][i] for v in aug[i]]
        for r in range(order + 1):
            if r != i and aug[r][i] != 0:
                aug[r] = [u - aug[r][i] * w for u, w in zip(aug[r], aug[i], strict=True)]
    coef = [row[order + 1 :] for row in aug]  # [order + 1, window]: the fit's coefficients
    # d/dx of Σ_m β_m x^m at each position: Σ_m m x^(m-1) β_m
    return np.array(
        [
            [
                float(sum((m * xj ** (m - 1) * coef[m][k] for m in range(1, order + 1)), zero))
                for k in range(window)
            ]
            for xj in xs
        ]
    )


def validate_event(event: Event, *, source: str = "events") -> None:
    """Raise EventsError if the event breaks the canonical schema's physical rules."""
    where = f"{source}: driver {event.driver_id!r} event {event.event_id!r}"
    arrays = {
        "spacing": event.spacing,
        "follower_speed": event.follower_speed,
        "leader_speed": event.leader_speed,
        "follower_accel": event.follower_accel,
    }
    lengths = {len(a) for a in arrays.values()}
    if len(lengths) != 1:
        raise EventsError(f"{where}: arrays of unequal length {sorted(lengths)}")
    if not (np.isfinite(event.dt) and 0.0 < event.dt <= 1.0):
        raise EventsError(f"{where}: dt {event.dt} is outside (0, 1] s")
    for name, values in arrays.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise EventsError(f"{where}: non-finite {name} at sample {bad[0]}")
    bad = np.flatnonzero(event.spacing <= 0)
    if bad.size:
        raise EventsError(f"{where}: spacing must be > 0, got {event.spacing[bad[0]]} at {bad[0]}")
    for name in ("follower_speed", "leader_speed"):
        values = arrays[name]
        bad = np.flatnonzero((values < 0) | (values > MAX_SPEED))
        if bad.size:
            raise EventsError(
                f"{where}: {name} {values[bad[0]]} at sample {bad[0]} "
                f"is outside [0, {MAX_SPEED}] m/s"
            )


def require_min_length(events: Iterable[Event], min_len: int, *, source: str) -> None:
    """Every event must cover the model's history plus at least one simulated step."""
    for ev in events:
        if len(ev) < min_len:
            raise EventsError(
                f"{source}: driver {ev.driver_id!r} event {ev.event_id!r}: {len(ev)} samples, "
                f"shorter than the {min_len} the model needs (history + 1)"
            )


def group_by_driver(events: Iterable[Event]) -> dict[str, list[Event]]:
    """Drivers in order of first appearance, each with its events in file order."""
    drivers: dict[str, list[Event]] = {}
    for ev in events:
        drivers.setdefault(ev.driver_id, []).append(ev)
    return drivers


def require_min_events(drivers: dict[str, list[Event]], min_events: int, *, source: str) -> None:
    for driver_id, evs in drivers.items():
        if len(evs) < min_events:
            raise EventsError(
                f"{source}: driver {driver_id!r} has {len(evs)} events, fewer than the "
                f"{min_events} needed (support : query = 1 : 2)"
            )


def _frame(path: Path) -> pd.DataFrame:
    try:
        if path.suffix == ".parquet":
            return pd.read_parquet(path)
        return pd.read_csv(path, dtype={"driver_id": str, "event_id": str})
    except FileNotFoundError:
        raise EventsError(f"{path}: no such file") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise EventsError(f"{path}: not a readable events file ({first})") from None


def read_events(path: str | Path) -> list[Event]:
    """Read a canonical events CSV (or .csv.gz / .parquet); derive missing accelerations."""
    path = Path(path)
    df = _frame(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise EventsError(f"{path}: missing column(s) {', '.join(missing)}")
    if df.empty:
        raise EventsError(f"{path}: no rows")
    for col in ("t", "spacing", "follower_speed", "leader_speed", "follower_accel"):
        if col not in df.columns:
            continue
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna() & df[col].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise EventsError(
                f"{path}: row {row + 2}: driver {df['driver_id'].iloc[row]!r} event "
                f"{df['event_id'].iloc[row]!r}: {col} {df[col].iloc[row]!r} is not a number"
            )
        df[col] = values
    if df["driver_id"].isna().any() or df["event_id"].isna().any():
        row = int(np.flatnonzero((df["driver_id"].isna() | df["event_id"].isna()).to_numpy())[0])
        raise EventsError(f"{path}: row {row + 2}: empty driver_id or event_id")

    keys = df["driver_id"].astype(str) + "\x00" + df["event_id"].astype(str)
    starts = np.flatnonzero(np.r_[True, keys.to_numpy()[1:] != keys.to_numpy()[:-1]])
    ends = np.r_[starts[1:], len(df)]
    seen: set[str] = set()
    events: list[Event] = []
    has_accel = "follower_accel" in df.columns
    cols = {c: df[c].to_numpy(dtype=np.float64) for c in COLUMNS[2:] if c in df.columns}
    for lo, hi in zip(starts, ends, strict=True):
        key = keys.iloc[lo]
        driver_id, event_id = key.split("\x00", 1)
        where = f"{path}: driver {driver_id!r} event {event_id!r}"
        if key in seen:
            raise EventsError(f"{where}: rows of the event are not consecutive")
        seen.add(key)
        t = cols["t"][lo:hi]
        dt = _event_dt(t, where)
        accel = cols["follower_accel"][lo:hi] if has_accel else None
        derived = accel is None or bool(np.isnan(accel).any())
        speed = cols["follower_speed"][lo:hi]
        if derived:
            finite = np.isfinite(speed).all()
            accel = smoothed_accel(speed, dt) if finite else np.full(hi - lo, np.nan)
        assert accel is not None
        ev = Event(
            driver_id=driver_id,
            event_id=event_id,
            dt=dt,
            spacing=cols["spacing"][lo:hi].copy(),
            follower_speed=speed.copy(),
            leader_speed=cols["leader_speed"][lo:hi].copy(),
            follower_accel=np.asarray(accel, dtype=np.float64).copy(),
            t0=float(t[0]),
            accel_derived=derived,
        )
        validate_event(ev, source=str(path))
        events.append(ev)
    return events


def _event_dt(t: np.ndarray, where: str) -> float:
    if len(t) < 2:
        raise EventsError(f"{where}: a single sample, no time step to infer")
    if not np.isfinite(t).all():
        raise EventsError(f"{where}: non-finite t")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if dt <= 0:
        raise EventsError(f"{where}: t is not increasing")
    off = np.flatnonzero(np.abs(steps - dt) > DT_TOLERANCE * max(dt, 1.0))
    if off.size:
        i = int(off[0])
        raise EventsError(
            f"{where}: dt is not constant: step {steps[i]:.4g} s at t={t[i]:.4g} "
            f"against {dt:.4g} s (split the event at gaps)"
        )
    return round(dt, 6)


def write_events(events: Sequence[Event], path: str | Path) -> None:
    """Write events in the canonical schema, atomically (temp file, then rename)."""
    path = Path(path)
    frames = []
    for ev in events:
        n = len(ev)
        frames.append(
            pd.DataFrame(
                {
                    "driver_id": [ev.driver_id] * n,
                    "event_id": [ev.event_id] * n,
                    "t": ev.t0 + ev.dt * np.arange(n),
                    "spacing": ev.spacing,
                    "follower_speed": ev.follower_speed,
                    "leader_speed": ev.leader_speed,
                    "follower_accel": ev.follower_accel,
                }
            )
        )
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(COLUMNS))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    if path.suffix == ".parquet":
        df.to_parquet(tmp, index=False)
    else:
        # t as text: the %.6g used for the measurements would round long time stamps
        df["t"] = np.char.mod("%.4f", df["t"].to_numpy(dtype=np.float64))
        gzipped = path.suffix == ".gz"
        df.to_csv(tmp, index=False, float_format="%.6g", compression="gzip" if gzipped else None)
    tmp.replace(path)


def events_hash(events: Iterable[Event]) -> str:
    """sha256 over ids and arrays, independent of file formatting."""
    h = hashlib.sha256()
    for ev in events:
        h.update(f"{ev.driver_id}\x00{ev.event_id}\x00{ev.dt}\x00".encode())
        for arr in (ev.spacing, ev.follower_speed, ev.leader_speed, ev.follower_accel):
            h.update(np.ascontiguousarray(arr, dtype=np.float32).tobytes())
    return h.hexdigest()


def summarize(events: Sequence[Event]) -> dict:
    """Counts and ranges of an event set, for manifests and reports."""
    drivers = group_by_driver(events)
    samples = sum(len(e) for e in events)
    per_driver = sorted(len(v) for v in drivers.values())
    return {
        "drivers": len(drivers),
        "events": len(events),
        "samples": samples,
        "events_per_driver": {
            "min": per_driver[0] if per_driver else 0,
            "median": float(np.median(per_driver)) if per_driver else 0.0,
            "max": per_driver[-1] if per_driver else 0,
        },
        "dt": sorted({e.dt for e in events}),
    }


def resample(event: Event, dt: float) -> Event:
    """The event on a grid of step `dt` from its first sample to no later than its last.

    Linear interpolation; onto a coarser grid after a centred moving average over `dt`, so that
    what the old rate saw between the new samples is averaged, not aliased. A derived
    acceleration is derived again from the new speeds; a measured one is resampled as the rest.
    """
    if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
        raise EventsError(f"dt {dt} is outside (0, 1] s")
    n_new = resampled_length(len(event), event.dt, dt)
    if n_new == len(event) and math.isclose(dt, event.dt, rel_tol=DT_TOLERANCE):
        return event
    t_old = event.dt * np.arange(len(event))
    t_new = dt * np.arange(n_new)
    width = round(dt / event.dt) | 1  # odd, so that the average stays centred
    if width > 1 and len(event) < width:
        width = len(event) if len(event) % 2 else len(event) - 1

    def onto_grid(values: np.ndarray) -> np.ndarray:
        x = _moving_average(np.asarray(values, dtype=np.float64), width) if width > 1 else values
        return np.interp(t_new, t_old, x)

    speed = onto_grid(event.follower_speed)
    accel = smoothed_accel(speed, dt) if event.accel_derived else onto_grid(event.follower_accel)
    return Event(
        driver_id=event.driver_id,
        event_id=event.event_id,
        dt=dt,
        spacing=onto_grid(event.spacing),
        follower_speed=speed,
        leader_speed=onto_grid(event.leader_speed),
        follower_accel=np.asarray(accel, dtype=np.float64),
        t0=event.t0,
        accel_derived=event.accel_derived,
    )


def resampled_length(n: int, dt_from: float, dt_to: float) -> int:
    """Samples that `resample` gives an event of `n` samples at `dt_from` on `dt_to`."""
    if math.isclose(dt_from, dt_to, rel_tol=DT_TOLERANCE):
        return n
    return math.floor((n - 1) * dt_from / dt_to + 1e-9) + 1


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    """Centred mean over `width` (odd) samples, over fewer at the edges; summed in a fixed
    order, as `smoothed_accel` is, so that every CPU gives the same bits."""
    half = width // 2
    padded = np.concatenate([np.zeros(half), x, np.zeros(half)])
    inside = np.concatenate([np.zeros(half), np.ones(len(x)), np.zeros(half)])
    n = len(x)
    total = _fixed_order_sum(np.ones(width), [padded[k : k + n] for k in range(width)])
    count = _fixed_order_sum(np.ones(width), [inside[k : k + n] for k in range(width)])
    return total / count


def split_windows(event: Event, length: int, *, min_len: int) -> list[Event]:
    """Non-overlapping windows of `length` samples (the trained event length); a remainder of
    at least `min_len` samples is kept as a shorter window."""
    n = len(event)
    if n <= length:
        return [event] if n >= min_len else []
    out = []
    for k, lo in enumerate(range(0, n, length)):
        hi = min(lo + length, n)
        if hi - lo < min_len:
            break
        out.append(
            Event(
                driver_id=event.driver_id,
                event_id=f"{event.event_id}#{k}",
                dt=event.dt,
                spacing=event.spacing[lo:hi],
                follower_speed=event.follower_speed[lo:hi],
                leader_speed=event.leader_speed[lo:hi],
                follower_accel=event.follower_accel[lo:hi],
                t0=event.t0 + lo * event.dt,
                accel_derived=event.accel_derived,
            )
        )
    return out
