"""A SUMO vehicle type (carFollowModel="IDM") fitted to a driver profile's manoeuvres.

The plain IDM is simulated here the way SUMO steps it (one IDM evaluation per step at the
model's dt, speed v + a·dt ≥ 0, ballistic position update, the dynamic part of the desired gap
clamped at ≥ 0 before minGap is added), behind the same scripted leaders the profile drove the
model through; scipy's least squares fits accel, decel, tau, minGap, maxSpeed and delta to the
model's spacing and speed trajectories, with the settled gaps weighted up (they are what a
traffic engineer reads first). No SUMO is needed: the result is an XML string.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from metafollower.profile import ModelProfile, Trace

FIT_NAMES = ("accel", "decel", "tau", "minGap", "maxSpeed", "delta")
LOWER = np.array([0.1, 0.1, 0.1, 0.1, 5.0, 1.0])
UPPER = np.array([6.0, 9.0, 4.0, 10.0, 50.0, 10.0])
SUMO_DEFAULT = np.array([2.6, 4.5, 1.0, 2.5, 33.3, 4.0])  # SUMO's IDM defaults (maxSpeed: ours)
EMERGENCY_DECEL = 9.0  # m/s², SUMO's default for passenger cars
SUBSAMPLE = 5  # every 5th step enters the fit
SETTLED_WEIGHT = 20.0  # per unit relative error of a settled gap (and of the standstill gap)
# A plain IDM's settled gap grows with speed; a learned model's need not, so not every settled
# gap can be met. The one at ANCHOR_SPEED (the speed SUMO runs are checked at) counts more.
ANCHOR_SPEED, ANCHOR_WEIGHT = 20.0, 3.0
NOT_FITTED = ("oscillation_",)  # the string-stability runs are a check, not a target


@njit(cache=True)
def _simulate(params, leader, s_init, v_init, lengths, dt, emergency):  # pragma: no cover
    """Plain IDM behind each leader [M, N] (padded); spacing and speed [M, N]."""
    accel, decel, tau, min_gap, v0, delta = params
    two_sqrt_ab = 2.0 * math.sqrt(accel * decel)
    M, N = leader.shape
    out_s = np.zeros((M, N))
    out_v = np.zeros((M, N))
    for m in range(M):
        s, v = s_init[m], v_init[m]
        for t in range(lengths[m]):
            out_s[m, t] = s
            out_v[m, t] = v
            vl = leader[m, t]
            desired = max(0.0, v * tau + v * (v - vl) / two_sqrt_ab) + min_gap
            gap = max(s, 1e-3)
            a = accel * (1.0 - (v / v0) ** delta - (desired / gap) ** 2)
            a = max(a, -emergency)
            v_next = min(max(v + a * dt, 0.0), v0)
            vl_next = leader[m, t + 1] if t + 1 < lengths[m] else vl
            s = s + 0.5 * dt * (vl + vl_next) - 0.5 * dt * (v + v_next)
            v = v_next
    return out_s, out_v


class NotFittable(ValueError):
    """No manoeuvre of the profile can be fitted: nothing an IDM could match."""


@dataclass
class Targets:
    names: list[str]
    leader: np.ndarray  # [M, N]
    spacing: np.ndarray
    speed: np.ndarray
    lengths: np.ndarray  # [M]
    s_init: np.ndarray
    v_init: np.ndarray
    settled: list[tuple[int, float, float]]  # (manoeuvre index, settled gap, weight)
    standstill: tuple[int, float] | None  # (index of "stop", standstill gap) when it stopped
    dt: float


def targets(profile: ModelProfile) -> Targets:
    chosen = [
        (name, tr)
        for name, tr in profile.traces.items()
        if not name.startswith(NOT_FITTED) and not tr.collided and _moved(name, tr)
    ]
    if not chosen:
        raise NotFittable("no manoeuvre of the profile can be fitted (all collided or stuck)")
    N = max(len(tr.spacing) for _, tr in chosen)
    M = len(chosen)
    leader, spacing, speed = np.zeros((M, N)), np.zeros((M, N)), np.zeros((M, N))
    lengths = np.zeros(M, dtype=np.int64)
    for i, (_, tr) in enumerate(chosen):
        n = len(tr.spacing)
        lengths[i] = n
        leader[i, :n] = tr.manoeuvre.leader_speed
        spacing[i, :n], speed[i, :n] = tr.spacing, tr.speed
    settled_rows = {
        f"constant_{r['leader_speed']:g}": r["gap_m"]
        for r in profile.figures["settled"]
        if r["settled"]
    }
    anchor = f"constant_{ANCHOR_SPEED:g}"
    settled = [
        (i, settled_rows[n], SETTLED_WEIGHT * (ANCHOR_WEIGHT if n == anchor else 1.0))
        for i, (n, _) in enumerate(chosen)
        if n in settled_rows
    ]
    names = [n for n, _ in chosen]
    still = profile.figures["standstill"]
    standstill = (
        (names.index("stop"), float(still["gap_m"]))
        if "stop" in names and still["stopped"] and still["gap_m"] > 0
        else None
    )
    return Targets(
        names,
        leader,
        spacing,
        speed,
        lengths,
        np.array([tr.spacing[0] for _, tr in chosen]),
        np.array([tr.speed[0] for _, tr in chosen]),
        settled,
        standstill,
        chosen[0][1].manoeuvre.dt,
    )


def _moved(name: str, tr: Trace) -> bool:
    """A start from standstill the simulator held at v = 0 says nothing about the driver."""
    return not (name == "start" and float(tr.speed.max()) < 0.5)


def simulate(params: np.ndarray, t: Targets) -> tuple[np.ndarray, np.ndarray]:
    return _simulate(
        np.asarray(params, dtype=np.float64), t.leader, t.s_init, t.v_init, t.lengths, t.dt,
        EMERGENCY_DECEL,
    )  # fmt: skip


def _residuals(params: np.ndarray, t: Targets) -> np.ndarray:
    s, v = simulate(params, t)
    parts = []
    for m, n in enumerate(t.lengths):
        idx = np.arange(0, n, SUBSAMPLE)
        ref = t.spacing[m, idx]
        rs = (s[m, idx] - ref) / (1.0 + 0.1 * np.abs(ref))
        rv = (v[m, idx] - t.speed[m, idx]) / 0.5
        scale = 1.0 / math.sqrt(len(idx))
        parts += [rs * scale, rv * scale]
    tail = max(1, round(10.0 / t.dt))
    for m, gap, weight in t.settled:
        n = t.lengths[m]
        parts.append(np.array([weight * (s[m, n - tail : n].mean() - gap) / gap]))
    if t.standstill is not None:
        m, gap = t.standstill
        n = t.lengths[m]
        parts.append(np.array([SETTLED_WEIGHT * (s[m, n - tail : n].mean() - gap) / gap]))
    return np.concatenate(parts)


@dataclass
class IDMFit:
    params: dict[str, float]  # FIT_NAMES → value
    manoeuvres: dict[str, dict[str, float]]  # name → RMS spacing (m), speed (m/s)
    settled: dict[float, tuple[float, float]]  # leader speed → (profile gap, IDM gap)
    rms_spacing: float
    rms_speed: float
    cost: float


def _start_points(profile: ModelProfile) -> list[np.ndarray]:
    starts = [SUMO_DEFAULT.copy()]
    rows = [r for r in profile.figures["settled"] if r["settled"] and "params" in r]
    if rows:  # the model's own mean parameters, when its head has IDM's
        p = {
            k: np.mean([r["params"][k] for r in rows if k in r["params"]])
            for k in rows[0]["params"]
        }
        guess = SUMO_DEFAULT.copy()
        for i, key in enumerate(("a", "b", "T", "s0", "v0")):
            if key in p and np.isfinite(p[key]):
                guess[i] = p[key]
        starts.append(guess)
    gaps = [(r["leader_speed"], r["gap_m"]) for r in profile.figures["settled"] if r["settled"]]
    if len(gaps) >= 2:  # a straight line through the settled gaps: minGap + tau v
        v, g = np.array(gaps).T
        slope, icpt = np.polyfit(v, g, 1)
        guess = SUMO_DEFAULT.copy()
        guess[2], guess[3] = slope, icpt
        starts.append(guess)
    return [np.clip(s, LOWER + 1e-6, UPPER - 1e-6) for s in starts]


def fit_idm(profile: ModelProfile) -> IDMFit:
    """Least squares over the profile's manoeuvres from a few start points; the best wins."""
    t = targets(profile)
    best = None
    for x0 in _start_points(profile):
        res = least_squares(_residuals, x0, bounds=(LOWER, UPPER), args=(t,), x_scale="jac")
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    s, v = simulate(best.x, t)
    per: dict[str, dict[str, float]] = {}
    es, ev = [], []
    for m, name in enumerate(t.names):
        n = t.lengths[m]
        ds, dv = s[m, :n] - t.spacing[m, :n], v[m, :n] - t.speed[m, :n]
        per[name] = {
            "rms_spacing_m": float(np.sqrt(np.mean(ds**2))),
            "rms_speed_mps": float(np.sqrt(np.mean(dv**2))),
        }
        es.append(ds)
        ev.append(dv)
    tail = max(1, round(10.0 / t.dt))
    settled = {}
    for m, gap, _ in t.settled:
        n = t.lengths[m]
        settled[float(t.leader[m, 0])] = (float(gap), float(s[m, n - tail : n].mean()))
    return IDMFit(
        dict(zip(FIT_NAMES, map(float, best.x), strict=True)),
        per,
        settled,
        float(np.sqrt(np.mean(np.concatenate(es) ** 2))),
        float(np.sqrt(np.mean(np.concatenate(ev) ** 2))),
        float(best.cost),
    )


def vtype_id(driver: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.@-]", "_", driver) or "driver"


def _comment_safe(text: str) -> str:
    return text.replace("--", "- -")


def vtype_element(
    fit: IDMFit, *, type_id: str, length: float = 5.0, dt: float = 0.1, indent: str = "    "
) -> str:
    p = fit.params
    attrs = {
        "id": type_id,
        "carFollowModel": "IDM",
        "accel": f"{p['accel']:.4f}",
        "decel": f"{p['decel']:.4f}",
        "emergencyDecel": f"{max(EMERGENCY_DECEL, p['decel']):.4f}",
        "tau": f"{p['tau']:.4f}",
        "minGap": f"{p['minGap']:.4f}",
        "maxSpeed": f"{p['maxSpeed']:.4f}",
        "delta": f"{p['delta']:.4f}",
        "stepping": f"{dt:g}",
        "speedFactor": "1",
        "speedDev": "0",
        "length": f"{length:g}",
    }
    body = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
    return f"{indent}<vType {body}/>"


def fit_comment(fit: IDMFit, *, driver: str, model_version: str, personalized: bool) -> str:
    who = "personalised" if personalized else "population model (driver not adapted)"
    lines = [
        f"MetaFollower vType for {driver}: {who}, model {model_version}.",
        "IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO",
        "does: one evaluation per step, ballistic position update); fit error:",
        f"  RMS spacing {fit.rms_spacing:.3f} m, RMS speed {fit.rms_speed:.3f} m/s over all;",
    ]
    for name, e in fit.manoeuvres.items():
        lines.append(
            f"  {name}: spacing {e['rms_spacing_m']:.3f} m, speed {e['rms_speed_mps']:.3f} m/s"
        )
    for v, (g_prof, g_idm) in sorted(fit.settled.items()):
        lines.append(
            f"  settled gap at {v:g} m/s: profile {g_prof:.2f} m, IDM {g_idm:.2f} m "
            f"({100 * (g_idm - g_prof) / g_prof:+.1f} %)"
        )
    lines.append(
        f"Settled gaps weighted {SETTLED_WEIGHT:g} per unit relative error, the one at "
        f"{ANCHOR_SPEED:g} m/s {ANCHOR_WEIGHT:g} times more; the standstill gap as a settled one."
    )
    lines.append("Run SUMO at the same step length with the option step-method.ballistic on.")
    return "\n".join(_comment_safe(s) for s in lines)


@dataclass
class VTypeSpec:
    """One vType of an additional file: its id, the driver it stands for, and the fit."""

    type_id: str
    driver: str  # e.g. "fleet/driver", named in the comment
    fit: IDMFit
    model_version: str
    personalized: bool


def vtype_xml(specs: list[VTypeSpec], *, length: float = 5.0, dt: float = 0.1) -> str:
    """An additional file with one commented vType per spec."""
    parts = ['<?xml version="1.0" encoding="UTF-8"?>', "<additional>"]
    for sp in specs:
        comment = fit_comment(
            sp.fit, driver=sp.driver, model_version=sp.model_version, personalized=sp.personalized
        )
        parts.append(
            "    <!--\n" + "\n".join("    " + s for s in comment.splitlines()) + "\n    -->"
        )
        parts.append(vtype_element(sp.fit, type_id=vtype_id(sp.type_id), length=length, dt=dt))
    parts.append("</additional>")
    return "\n".join(parts) + "\n"
