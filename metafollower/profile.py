"""A driver's profile: what a (population or personalised) model does in standard manoeuvres.

Each manoeuvre is a closed-loop rollout of `inference.rollout` (the compiled serving loop)
behind a scripted leader: the settled gap behind constant leaders, the standstill gap, the
start-up behind a departing leader, braking behind a braking leader, the response to a leader
speed step and the string-stability gain of a sinusoidal leader. Only the rollout's outputs
(spacing, speed, acceleration, and the interpretable parameters when the model has them,
named after the model config's bounds) are read, so a change of the model's head does not
change this module.

The observed counterparts come from a driver's events: the median time gap per speed bin in
steady following, the standstill gap, and the strongest accelerations and decelerations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from metafollower import inference
from metafollower.events import Event, standing
from metafollower.model import CarFollower

SETTLE_SPEEDS = (5.0, 10.0, 20.0, 30.0)  # m/s, constant leaders
BRAKE_DECELS = (2.0, 4.0, 6.0)  # m/s², leader braking to standstill from BRAKE_SPEED
BRAKE_SPEED = 20.0
START_ACCEL = 2.0  # m/s², the departing leader (to START_SPEED)
START_SPEED = 15.0
STEP_SPEED, STEP_SIZE = 15.0, -2.0  # m/s: leader speed step from 15 to 13 m/s
OSC_SPEED, OSC_AMPLITUDE = 15.0, 1.0  # m/s: leader speed 15 + 1 sin(2π f t)
OSC_FREQS = (0.01, 0.02, 0.04, 0.07, 0.1, 0.15, 0.2)  # Hz
SETTLE_S = 90.0  # s behind a constant leader; the last SETTLED_TAIL_S are averaged
SETTLED_TAIL_S = 10.0
LEAD_IN_S = 60.0  # s at constant speed before an oscillation starts
OSC_PERIODS = 3  # whole periods analysed (at least OSC_MIN_S)
OSC_MIN_S = 60.0
RESPONSE_ACCEL = 0.1  # m/s²: a change of the follower's acceleration that counts as a response
# Observed counterparts: "steady following" samples
SPEED_BIN = 2.5  # m/s either side of a settle speed
STEADY_DV = 0.5  # m/s
STEADY_ACCEL = 0.3  # m/s²
MIN_SAMPLES = 20


# A follower that does not move off behind the departing leader within the manoeuvre: the
# profile says so instead of reporting a peak acceleration that never happened.
STANDSTILL_NOTE = "the follower did not leave standstill behind the departing leader"


def initial_gap(speed: float) -> float:
    """A start gap for a manoeuvre whose settled gap is not known yet (2 m + 1.5 s)."""
    return 2.0 + 1.5 * speed


@dataclass
class Manoeuvre:
    """A scripted leader and the follower's start state (held for the network's window)."""

    name: str
    leader_speed: np.ndarray  # [N] m/s, t = 0 … N−1 steps
    initial_spacing: float
    initial_speed: float
    dt: float


@dataclass
class Trace:
    """The model's answer to a manoeuvre (arrays [N], params [N, P] or None)."""

    manoeuvre: Manoeuvre
    spacing: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    params: np.ndarray | None
    collided: bool

    @property
    def t(self) -> np.ndarray:
        return np.arange(len(self.spacing)) * self.manoeuvre.dt


def run(model: CarFollower, weights: inference.Weights, m: Manoeuvre) -> Trace:
    """One manoeuvre through the serving rollout."""
    result, start = inference.rollout(
        model,
        weights,
        leader_speed=m.leader_speed.tolist(),
        dt=m.dt,
        initial_spacing=m.initial_spacing,
        initial_speed=m.initial_speed,
    )
    n = len(m.leader_speed)
    sl = slice(start, start + n)

    def arr(x: Any) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)

    params = None if result.params is None else arr(result.params[0, sl])
    return Trace(
        m,
        arr(result.spacing[0, sl]),
        arr(result.follower_speed[0, sl]),
        arr(result.follower_accel[0, sl]),
        params,
        bool(np.asarray(result.collided).reshape(-1)[0]),
    )


def _steps(seconds: float, dt: float) -> int:
    return round(seconds / dt)


def constant_leader(speed: float, dt: float, gap: float | None = None) -> Manoeuvre:
    n = _steps(SETTLE_S, dt)
    return Manoeuvre(
        f"constant_{speed:g}", np.full(n, speed), initial_gap(speed) if gap is None else gap,
        speed, dt,
    )  # fmt: skip


def _ramp(v_from: float, v_to: float, rate: float, dt: float) -> np.ndarray:
    n = max(1, math.ceil(abs(v_to - v_from) / rate / dt))
    return np.linspace(v_from, v_to, n + 1)[1:]


def stopping_leader(gap: float, dt: float) -> Manoeuvre:
    """From 10 m/s the leader brakes at 1.5 m/s² to standstill and stands 40 s."""
    lead = np.concatenate(
        [np.full(_steps(5, dt), 10.0), _ramp(10.0, 0.0, 1.5, dt), np.zeros(_steps(40, dt))]
    )
    return Manoeuvre("stop", lead, gap, 10.0, dt)


def departing_leader(gap: float, dt: float) -> Manoeuvre:
    """Both stand; after 3 s the leader accelerates at 2 m/s² to 15 m/s and holds it 30 s."""
    lead = np.concatenate(
        [
            np.zeros(_steps(3, dt)),
            _ramp(0.0, START_SPEED, START_ACCEL, dt),
            np.full(_steps(30, dt), START_SPEED),
        ]
    )
    return Manoeuvre("start", lead, gap, 0.0, dt)


def braking_leader(decel: float, gap: float, dt: float) -> Manoeuvre:
    """At 20 m/s, after 5 s the leader brakes at `decel` to standstill and stands 20 s."""
    lead = np.concatenate(
        [
            np.full(_steps(5, dt), BRAKE_SPEED),
            _ramp(BRAKE_SPEED, 0.0, decel, dt),
            np.zeros(_steps(20, dt)),
        ]
    )
    return Manoeuvre(f"brake_{decel:g}", lead, gap, BRAKE_SPEED, dt)


def speed_step(gap: float, dt: float) -> Manoeuvre:
    """At 15 m/s the leader's speed steps by −2 m/s after 10 s, then holds 30 s."""
    n0 = _steps(10, dt)
    lead = np.concatenate(
        [np.full(n0, STEP_SPEED), np.full(_steps(30, dt), STEP_SPEED + STEP_SIZE)]
    )
    return Manoeuvre("step", lead, gap, STEP_SPEED, dt)


def oscillating_leader(
    freq: float,
    gap: float,
    dt: float,
    *,
    speed: float = OSC_SPEED,
    amplitude: float = OSC_AMPLITUDE,
) -> Manoeuvre:
    """A lead-in at `speed` (15 m/s), then speed + amplitude·sin(2π f t) over whole periods."""
    periods = max(OSC_PERIODS, math.ceil(OSC_MIN_S * freq))
    t = np.arange(_steps(periods / freq, dt)) * dt
    lead = np.concatenate(
        [
            np.full(_steps(LEAD_IN_S, dt), speed),
            speed + amplitude * np.sin(2 * np.pi * freq * t),
        ]
    )
    return Manoeuvre(f"oscillation_{freq:g}", lead, gap, speed, dt)


def oscillation_gain(
    model: CarFollower, weights: inference.Weights, m: Manoeuvre, freq: float
) -> tuple[float | None, float | None, Trace]:
    """Gain and lag of the follower's speed against an oscillating leader's (None after a
    collision), over the last periods − 1 (the transient has gone)."""
    tr = run(model, weights, m)
    periods = max(OSC_PERIODS, math.ceil(OSC_MIN_S * freq))
    keep = _steps((periods - 1) / freq, m.dt)
    g, lag = sine_gain(m.leader_speed[-keep:], tr.speed[-keep:], freq, m.dt)
    if tr.collided:
        return None, None, tr
    return _finite(g), _finite(lag), tr


def sine_gain(x: np.ndarray, y: np.ndarray, freq: float, dt: float) -> tuple[float, float]:
    """Gain |Y|/|X| and phase lag (s) of y against x at `freq`, by least squares on sin, cos
    and a constant over the given samples (whole periods)."""
    t = np.arange(len(x)) * dt
    basis = np.stack(
        [np.sin(2 * np.pi * freq * t), np.cos(2 * np.pi * freq * t), np.ones_like(t)], 1
    )
    cx = np.linalg.lstsq(basis, x, rcond=None)[0]
    cy = np.linalg.lstsq(basis, y, rcond=None)[0]
    zx, zy = complex(cx[0], cx[1]), complex(cy[0], cy[1])
    if abs(zx) == 0:
        return math.nan, math.nan
    ratio = zy / zx
    lag = (-math.atan2(ratio.imag, ratio.real)) % (2 * math.pi) / (2 * math.pi * freq)
    return abs(ratio), lag


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass
class ModelProfile:
    """The manoeuvres' figures for one weight set; `traces` keeps the trajectories."""

    figures: dict[str, Any]
    traces: dict[str, Trace] = field(repr=False)


def model_profile(
    model: CarFollower,
    weights: inference.Weights,
    *,
    param_names: Sequence[str] | None = None,
    freqs: Sequence[float] = OSC_FREQS,
) -> ModelProfile:
    """Drive the model through the standard manoeuvres; figures in SI units."""
    dt = float(model.config.dt)
    names = list(param_names if param_names is not None else model.config.bounds)
    traces: dict[str, Trace] = {}

    def go(m: Manoeuvre) -> Trace:
        traces[m.name] = tr = run(model, weights, m)
        return tr

    tail = _steps(SETTLED_TAIL_S, dt)
    settled = []
    gaps: dict[float, float] = {}
    for v in SETTLE_SPEEDS:
        tr = go(constant_leader(v, dt))
        s_tail, v_tail = tr.spacing[-tail:], tr.speed[-tail:]
        gap = float(s_tail.mean())
        steady = bool(
            not tr.collided
            and np.ptp(s_tail) < max(0.5, 0.02 * gap)
            and abs(float(v_tail.mean()) - v) < 0.2
        )
        gaps[v] = gap if steady and gap > 0 else initial_gap(v)
        row: dict[str, Any] = {
            "leader_speed": v,
            "gap_m": _finite(gap),
            "time_gap_s": _finite(gap / v),
            "settled": steady,
            "follower_speed": float(v_tail.mean()),
        }
        if tr.params is not None and tr.params.shape[-1] == len(names):
            row["params"] = dict(zip(names, map(float, tr.params[-tail:].mean(0)), strict=True))
        settled.append(row)

    gap_at = _interp_gap(gaps)
    stop = go(stopping_leader(gap_at(10.0), dt))
    stand_tail = _steps(5, dt)
    standstill = float(stop.spacing[-stand_tail:].mean())
    stopped = bool(stop.speed[-stand_tail:].max() < 0.1 and not stop.collided)

    start = go(departing_leader(max(standstill, 0.5) if stopped else 2.0, dt))
    depart_at = _steps(3, dt)
    moving = np.nonzero(start.speed[depart_at:] > 0.5)[0]
    left = bool(len(moving))  # see STANDSTILL_NOTE
    start_fig: dict[str, Any] = {
        "peak_accel": float(start.accel.max()) if left else None,
        "start_delay_s": float(moving[0] * dt) if left else None,
        "left_standstill": left,
        "collision": start.collided,
    }
    if not left:
        start_fig["note"] = STANDSTILL_NOTE

    braking = []
    for b in BRAKE_DECELS:
        tr = go(braking_leader(b, gap_at(BRAKE_SPEED), dt))
        braking.append(
            {
                "leader_decel": b,
                "max_decel": float(-tr.accel.min()),
                "min_gap_m": float(tr.spacing.min()),
                "collision": tr.collided,
            }
        )

    step = go(speed_step(gap_at(STEP_SPEED), dt))
    n0 = _steps(10, dt)
    base_accel = float(step.accel[n0 - 1])
    react = np.nonzero(step.accel[n0:] < base_accel - RESPONSE_ACCEL)[0]
    target = step.speed[n0 - 1] + 0.63 * STEP_SIZE
    t63 = np.nonzero(step.speed[n0:] <= target)[0]
    step_fig = {
        "step_mps": STEP_SIZE,
        "onset_s": float((react[0] + 1) * dt) if len(react) else None,
        "t63_s": float((t63[0] + 1) * dt) if len(t63) else None,
        "collision": step.collided,
    }

    gains, lags = [], []
    for f in freqs:
        g, lag, tr = oscillation_gain(
            model, weights, oscillating_leader(f, gap_at(OSC_SPEED), dt), f
        )
        traces[tr.manoeuvre.name] = tr
        gains.append(g)
        lags.append(lag)
    finite_gains = [g for g in gains if g is not None]
    figures: dict[str, Any] = {
        "settled": settled,
        "standstill": {"gap_m": standstill, "stopped": stopped, "collision": stop.collided},
        "start": start_fig,
        "braking": braking,
        "step_response": step_fig,
        "string_stability": {
            "freqs_hz": list(freqs),
            "gain": gains,
            "lag_s": lags,
            "max_gain": max(finite_gains) if finite_gains else None,
            "stable": bool(finite_gains) and max(finite_gains) <= 1.0,
        },
        "collisions": sorted(n for n, tr in traces.items() if tr.collided),
    }
    return ModelProfile(figures, traces)


def _interp_gap(gaps: dict[float, float]):
    speeds = np.array(sorted(gaps))
    values = np.array([gaps[v] for v in speeds])

    def gap_at(v: float) -> float:
        return float(np.interp(v, speeds, values))

    return gap_at


def observed_profile(events: Sequence[Event]) -> dict[str, Any] | None:
    """The driver's own counterparts from its events (None without events)."""
    if not events:
        return None
    s = np.concatenate([e.spacing for e in events])
    v = np.concatenate([e.follower_speed for e in events])
    vl = np.concatenate([e.leader_speed for e in events])
    a = np.concatenate([e.follower_accel for e in events])
    al = np.concatenate(
        [np.gradient(e.leader_speed, e.dt) if len(e) > 1 else [0.0] for e in events]
    )
    steady = (np.abs(v - vl) < STEADY_DV) & (np.abs(a) < STEADY_ACCEL)
    bins = []
    for c in SETTLE_SPEEDS:
        sel = steady & (np.abs(v - c) < SPEED_BIN) & (v > 0.5)
        n = int(sel.sum())
        bins.append(
            {
                "speed": c,
                "samples": n,
                "median_gap_m": float(np.median(s[sel])) if n >= MIN_SAMPLES else None,
                "median_time_gap_s": float(np.median(s[sel] / v[sel]))
                if n >= MIN_SAMPLES
                else None,
            }
        )
    still = standing(v, vl)
    braking = al < -1.0
    return {
        "events": len(events),
        "samples": len(s),
        "time_gap": bins,
        "standstill_gap_m": float(np.median(s[still])) if still.sum() >= MIN_SAMPLES else None,
        "accel_p99": float(np.percentile(a, 99)),
        "decel_p99": float(-np.percentile(a, 1)),
        "max_decel": float(-a.min()),
        "leader_braking_samples": int(braking.sum()),
        "min_gap_leader_braking_m": float(s[braking].min()) if braking.any() else None,
        "speed_range": [float(v.min()), float(v.max())],
    }


@dataclass
class DriverProfile:
    """Population and personal figures side by side, and the observed counterparts."""

    driver_id: str
    model_version: str
    dt: float
    param_names: list[str]
    population: ModelProfile
    personal: ModelProfile | None
    observed: dict[str, Any] | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "driver_id": self.driver_id,
            "model_version": self.model_version,
            "dt": self.dt,
            "param_names": self.param_names,
            "personalized": self.personal is not None,
            "population": self.population.figures,
            "personal": self.personal.figures if self.personal is not None else None,
            "observed": self.observed,
            "manoeuvres": _manoeuvre_notes(),
        }

    @property
    def effective(self) -> ModelProfile:
        """What the driver is served: personal when adapted, else the population model."""
        return self.personal if self.personal is not None else self.population


def _manoeuvre_notes() -> dict[str, str]:
    return {
        "settled": f"constant leader for {SETTLE_S:g} s; mean of the last {SETTLED_TAIL_S:g} s",
        "standstill": "leader brakes from 10 m/s at 1.5 m/s² to standstill; gap after 40 s",
        "start": f"both stand; leader departs at {START_ACCEL:g} m/s² to {START_SPEED:g} m/s; "
        "start delay = leader departure to follower speed > 0.5 m/s",
        "braking": f"leader brakes from {BRAKE_SPEED:g} m/s to standstill at each decel",
        "step_response": f"leader speed steps {STEP_SPEED:g} → {STEP_SPEED + STEP_SIZE:g} m/s; "
        f"onset = first step the follower's accel drops {RESPONSE_ACCEL:g} m/s² below its "
        "value before; t63 = time to 63 % of the speed change",
        "string_stability": f"leader {OSC_SPEED:g} + {OSC_AMPLITUDE:g}·sin(2πft) m/s after "
        f"{LEAD_IN_S:g} s; gain = follower / leader speed amplitude (> 1 amplifies waves)",
        "observed": f"steady following: |Δv| < {STEADY_DV:g} m/s, |a| < {STEADY_ACCEL:g} m/s², "
        f"speed within ±{SPEED_BIN:g} m/s; at least {MIN_SAMPLES} samples",
    }


def driver_profile(
    model: CarFollower,
    population: inference.Weights,
    personal: inference.Weights | None,
    events: Sequence[Event] = (),
    *,
    driver_id: str,
    model_version: str,
    population_profile: ModelProfile | None = None,
) -> DriverProfile:
    """The profile of a driver; `population_profile` reuses a computed population side."""
    names = list(model.config.bounds)
    pop = population_profile or model_profile(model, population, param_names=names)
    mine = model_profile(model, personal, param_names=names) if personal is not None else None
    return DriverProfile(
        driver_id=driver_id,
        model_version=model_version,
        dt=float(model.config.dt),
        param_names=names,
        population=pop,
        personal=mine,
        observed=observed_profile(events),
    )
