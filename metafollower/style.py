"""Driving-style analysis (the paper's section "Driving Style Analysis").

Every sample is discretised by spacing (3 levels), acceleration (5) and relative speed (5) into
one of the paper's 75 car-following modes. A driver's style is the distribution of their samples
over these modes: per spacing level a 5 × 5 matrix (acceleration × relative speed) and its
dominant mode. Intervals are closed on the left, as in the paper's table: a sample exactly on a
threshold belongs to the upper level (the table prints the top levels as "(0.46, +∞)", but its
"[0.16, 0.46)" already leaves 0.46 out, so 0.46 can only be in the top level).

Relative speed follows the paper's sign: Δv = follower − leader speed (positive when closing in).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats
from scipy.spatial.distance import jensenshannon

from metafollower.events import Event

SIGN_CONVENTION = "relative_speed = follower_speed - leader_speed (positive when closing in)"

# The paper's semantic names, verbatim (its "positive deceleration" included).
ACCEL_LEVELS = (
    "Aggressive positive deceleration",
    "Gentle negative deceleration",
    "Keeping acceleration",
    "Gentle positive acceleration",
    "Aggressive positive acceleration",
)
RELATIVE_SPEED_LEVELS = (
    "Aggressive negative relative speed",
    "Gentle negative relative speed",
    "Keeping relative speed",
    "Gentle positive relative speed",
    "Aggressive positive relative speed",
)
SPACING_LEVELS = ("Close gap", "Normal gap", "Long gap")
N_MODES = len(SPACING_LEVELS) * len(ACCEL_LEVELS) * len(RELATIVE_SPEED_LEVELS)

# Gamma quantiles behind fit_thresholds. The paper does not state its quantiles; these put the
# smallest third of each sign's magnitudes in "keeping", the largest quarter in "aggressive",
# the closest 15 % of spacings in "close gap" and the longest 30 % in "long gap". On the OpenACC
# ZalaZone data they land near the paper's table (see reports/style/README.md).
INNER_QUANTILE = 1 / 3
OUTER_QUANTILE = 0.75
SPACING_QUANTILES = (0.15, 0.70)
MIN_FIT_SAMPLES = 10


def _check_edges(name: str, edges: Sequence[float], count: int) -> None:
    values = np.asarray(edges, dtype=np.float64)
    if values.shape != (count,):
        raise ValueError(f"thresholds: {name} needs {count} values, got {len(edges)}")
    if not np.isfinite(values).all() or not (np.diff(values) > 0).all():
        raise ValueError(f"thresholds: {name} must be finite and increasing, got {list(edges)}")


@dataclass(frozen=True)
class Thresholds:
    """Level boundaries: 4 for acceleration [m/s²], 4 for relative speed [m/s], 2 for spacing [m].

    source says where they come from ("paper", or the gamma-fit scheme).
    """

    accel: tuple[float, float, float, float]
    relative_speed: tuple[float, float, float, float]
    spacing: tuple[float, float]
    source: str = "custom"

    def __post_init__(self) -> None:
        _check_edges("accel", self.accel, 4)
        _check_edges("relative_speed", self.relative_speed, 4)
        _check_edges("spacing", self.spacing, 2)
        if self.spacing[0] <= 0:
            raise ValueError(f"thresholds: spacing boundaries must be > 0, got {self.spacing}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "accel": list(self.accel),
            "relative_speed": list(self.relative_speed),
            "spacing": list(self.spacing),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Thresholds:
        """The inverse of to_dict (e.g. thresholds sent to the service); ValueError if malformed."""
        try:
            accel, rel, spacing = (
                tuple(float(v) for v in data[k]) for k in ("accel", "relative_speed", "spacing")
            )
        except (KeyError, TypeError) as e:
            raise ValueError(f"thresholds: need accel, relative_speed, spacing lists ({e})") from e
        return cls(accel, rel, spacing, str(data.get("source", "custom")))  # type: ignore[arg-type]


PAPER = Thresholds(
    accel=(-0.39, -0.08, 0.16, 0.46),
    relative_speed=(-0.82, -0.21, 0.28, 0.89),
    spacing=(10.11, 24.70),
    source="paper",
)


def level_intervals(edges: Sequence[float]) -> list[tuple[float | None, float | None]]:
    """[lo, hi) per level; None stands for an infinite end."""
    bounds: list[float | None] = [None, *edges, None]
    return list(itertools.pairwise(bounds))


def classify(
    spacing: np.ndarray,
    accel: np.ndarray,
    relative_speed: np.ndarray,
    thresholds: Thresholds = PAPER,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Level indices (spacing 0-2, acceleration 0-4, relative speed 0-4) of every sample.

    side="right" makes each interval closed on the left: a value equal to a threshold goes up.
    """
    return (
        np.searchsorted(thresholds.spacing, spacing, side="right"),
        np.searchsorted(thresholds.accel, accel, side="right"),
        np.searchsorted(thresholds.relative_speed, relative_speed, side="right"),
    )


def mode_counts(events: Iterable[Event], thresholds: Thresholds = PAPER) -> np.ndarray:
    """Samples per mode, int64 [3 spacing, 5 acceleration, 5 relative speed]."""
    shape = (len(SPACING_LEVELS), len(ACCEL_LEVELS), len(RELATIVE_SPEED_LEVELS))
    counts = np.zeros(shape, dtype=np.int64)
    for ev in events:
        s, a, r = classify(ev.spacing, ev.follower_accel, ev.relative_speed, thresholds)
        np.add.at(counts, (s, a, r), 1)
    return counts


@dataclass(frozen=True)
class DominantMode:
    """The most frequent (acceleration, relative speed) cell of one spacing level."""

    spacing_level: int
    accel_level: int
    relative_speed_level: int
    probability: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "spacing": SPACING_LEVELS[self.spacing_level],
            "acceleration": ACCEL_LEVELS[self.accel_level],
            "relative_speed": RELATIVE_SPEED_LEVELS[self.relative_speed_level],
            "acceleration_index": self.accel_level,
            "relative_speed_index": self.relative_speed_level,
            "probability": self.probability,
        }


@dataclass(frozen=True, eq=False)
class StyleProfile:
    """One driver's (or one group's) distribution over the 75 modes."""

    driver_id: str
    counts: np.ndarray  # int64 [3, 5, 5]
    n_events: int
    thresholds: Thresholds = field(default=PAPER)

    @property
    def n_samples(self) -> int:
        return int(self.counts.sum())

    @property
    def level_samples(self) -> np.ndarray:
        """Samples per spacing level [3]."""
        return self.counts.sum(axis=(1, 2))

    def is_empty(self, level: int) -> bool:
        return bool(self.level_samples[level] == 0)

    def matrix(self, level: int) -> np.ndarray | None:
        """P(acceleration, relative speed | spacing level) [5, 5], summing to 1; None if empty."""
        n = self.level_samples[level]
        return None if n == 0 else self.counts[level] / n

    def dominant(self, level: int) -> DominantMode | None:
        """The most probable cell; ties go to the first in row-major order (np.argmax)."""
        m = self.matrix(level)
        if m is None:
            return None
        a, r = np.unravel_index(int(np.argmax(m)), m.shape)
        return DominantMode(level, int(a), int(r), float(m[a, r]))

    @property
    def distribution(self) -> np.ndarray:
        """Joint probabilities of the 75 modes, flattened in (spacing, acceleration, rel. speed)."""
        return (self.counts / self.n_samples).ravel()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: self-describing (thresholds, level names, sign convention) for the API."""
        return {
            "driver_id": self.driver_id,
            "events": self.n_events,
            "samples": self.n_samples,
            "sign_convention": SIGN_CONVENTION,
            "thresholds": self.thresholds.to_dict(),
            "intervals": "closed on the left: a value equal to a threshold is in the upper level",
            "matrix_axes": ["acceleration", "relative_speed"],
            "levels": {
                "acceleration": list(ACCEL_LEVELS),
                "relative_speed": list(RELATIVE_SPEED_LEVELS),
                "spacing": list(SPACING_LEVELS),
            },
            "spacing_levels": [self._level_dict(i) for i in range(len(SPACING_LEVELS))],
        }

    def _level_dict(self, level: int) -> dict[str, Any]:
        m = self.matrix(level)
        dom = self.dominant(level)
        n = int(self.level_samples[level])
        return {
            "name": SPACING_LEVELS[level],
            "interval": list(level_intervals(self.thresholds.spacing)[level]),
            "samples": n,
            "share": n / self.n_samples,
            "empty": m is None,
            "counts": self.counts[level].tolist(),
            "probabilities": None if m is None else m.tolist(),
            "dominant": None if dom is None else dom.to_dict(),
        }


def style_profile(
    events: Sequence[Event], thresholds: Thresholds = PAPER, *, driver_id: str | None = None
) -> StyleProfile:
    """The mode distribution of a set of events (usually one driver's); ValueError if empty.

    driver_id labels the profile; by default the events' common driver id, or "pooled" if mixed.
    """
    counts = mode_counts(events, thresholds)
    if counts.sum() == 0:
        raise ValueError("style profile: no samples")
    if driver_id is None:
        ids = {ev.driver_id for ev in events}
        driver_id = ids.pop() if len(ids) == 1 else f"pooled ({len(ids)} drivers)"
    return StyleProfile(driver_id, counts, len(events), thresholds)


def _edges(t: Thresholds) -> tuple[tuple[float, ...], ...]:
    return (t.accel, t.relative_speed, t.spacing)


def style_distance(a: StyleProfile, b: StyleProfile) -> float:
    """Jensen–Shannon distance (base 2, so within [0, 1]) between two 75-mode distributions."""
    if _edges(a.thresholds) != _edges(b.thresholds):
        raise ValueError("style distance: the two profiles use different thresholds")
    return float(jensenshannon(a.distribution, b.distribution, base=2))


@dataclass(frozen=True)
class PairDistance:
    a: str
    b: str
    distance: float

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "distance": self.distance}


def pair_distances(profiles: Sequence[StyleProfile]) -> list[PairDistance]:
    """Every unordered pair, most alike first."""
    pairs = [
        PairDistance(p.driver_id, q.driver_id, style_distance(p, q))
        for p, q in itertools.combinations(profiles, 2)
    ]
    return sorted(pairs, key=lambda d: (d.distance, d.a, d.b))


def alike_pairs(
    profiles: Sequence[StyleProfile], k: int = 5
) -> tuple[list[PairDistance], list[PairDistance]]:
    """The k most alike (smallest distance first) and k least alike (largest first) pairs."""
    pairs = pair_distances(profiles)
    return pairs[:k], pairs[::-1][:k]


def _samples(events: Iterable[Event]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    evs = list(events)
    if not evs:
        raise ValueError("fit thresholds: no events")
    return (
        np.concatenate([e.spacing for e in evs]),
        np.concatenate([e.follower_accel for e in evs]),
        np.concatenate([e.relative_speed for e in evs]),
    )


def _gamma_quantiles(values: np.ndarray, quantiles: Sequence[float], what: str) -> list[float]:
    """Quantiles of a gamma (location fixed at 0) fitted by maximum likelihood to values > 0."""
    values = values[values > 0]
    if len(values) < MIN_FIT_SAMPLES or np.ptp(values) == 0:
        raise ValueError(f"fit thresholds: too few distinct {what} samples ({len(values)})")
    shape, _, scale = stats.gamma.fit(values, floc=0)
    return [float(v) for v in stats.gamma.ppf(quantiles, shape, scale=scale)]


def _signed_edges(values: np.ndarray, what: str) -> tuple[float, float, float, float]:
    """Negative and positive parts fitted separately: the two signs need not be symmetric."""
    q = (INNER_QUANTILE, OUTER_QUANTILE)
    neg_inner, neg_outer = _gamma_quantiles(-values[values < 0], q, f"negative {what}")
    pos_inner, pos_outer = _gamma_quantiles(values[values > 0], q, f"positive {what}")
    return (-neg_outer, -neg_inner, pos_inner, pos_outer)


def fit_thresholds(events: Iterable[Event]) -> Thresholds:
    """Thresholds from gamma fits to the data, in the paper's manner.

    Signed quantities (acceleration, relative speed): a gamma per sign, fitted to the magnitudes;
    the inner boundary is its INNER_QUANTILE, the outer its OUTER_QUANTILE. Spacing: one gamma,
    boundaries at SPACING_QUANTILES.
    """
    spacing, accel, rel = _samples(events)
    low, high = _gamma_quantiles(spacing, SPACING_QUANTILES, "spacing")
    return Thresholds(
        accel=_signed_edges(accel, "acceleration"),
        relative_speed=_signed_edges(rel, "relative speed"),
        spacing=(low, high),
        source=(
            f"gamma fit (quantiles {INNER_QUANTILE:.2f}/{OUTER_QUANTILE:.2f}; "
            f"spacing {SPACING_QUANTILES[0]:.2f}/{SPACING_QUANTILES[1]:.2f})"
        ),
    )
