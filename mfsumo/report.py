"""`metafollower-sumo report`: reports/sumo/README.md and its figures, measured on this machine.

1. Personalised drivers: candidates of the events file adapted (the service's guard); the
   activated ones' profiles, and three of different styles (smallest, middle and largest
   settled time gap at 10 m/s) for the runs. Their fitted vTypes go to vtypes.add.xml.
2. The ring (230 m, 22 vehicles, from rest): (a) SUMO's IDM, (b) the population model,
   (c) the three personalised drivers round-robin, (d) their fitted vTypes in plain SUMO.
3. A platoon of 8 behind a leader replaying the longest contiguous OpenACC leader speed trace
   of the file: the string-stability gain per frequency measured in SUMO (transfer estimate
   between consecutive vehicles) against the profile's prediction (sinusoidal leader).
4. Bridge speed: model vehicle-steps per second of the ring, in-process (LSTM state kept,
   and re-reading a 150-sample window) and over HTTP against a service started for it.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.signal import csd, welch

from metafollower.artifact import Artifact, load_artifact
from metafollower.events import Event, group_by_driver, read_events
from metafollower.inference import Weights
from metafollower.profile import ModelProfile, driver_profile, model_profile
from metafollower.profile_plot import profile_png
from metafollower.vtype import IDMFit, VTypeSpec, fit_idm, vtype_id, vtype_xml
from mfsumo import bridge, ring
from mfsumo import scenario as sc
from mfsumo.controllers import HttpController, StatefulController, WindowController
from mfsumo.drivers import POPULATION, DriverMap, adapted_weights, population_weights

CANDIDATES = (
    "AUDI_A4@human",
    "MERCEDES_GLE450@human",
    "TESLA_MODELS@human",
    "BMW_I3@ACC-S",
    "TESLA_MODEL3@ACC-L",
    "JAGUAR_I_PACE@ACC-L",
)
PLATOON = 8
WELCH_SEGMENT = 1024  # samples: 102.4 s at 10 Hz, ~0.01 Hz resolution
MIN_COHERENCE = 0.5  # a measured gain counts only where the pair's coherence reaches this


@dataclass
class Personal:
    driver: str
    weights: Weights
    profile: ModelProfile
    fit: IDMFit
    reason: str


def _time_gap(p: ModelProfile, v: float) -> float:
    row = next(r for r in p.figures["settled"] if r["leader_speed"] == v)
    return float(row["time_gap_s"]) if row["settled"] else float("nan")


def longest_leader_trace(events: list[Event]) -> tuple[str, np.ndarray, float]:
    """The longest run of back-to-back events of one driver: its leader's speed."""
    best: tuple[int, str, list[Event]] = (0, "", [])
    for d, evs in group_by_driver(events).items():
        evs = sorted(evs, key=lambda e: e.t0)
        run = [evs[0]]
        for a, b in pairwise(evs):
            if abs(b.t0 - (a.t0 + len(a) * a.dt)) < 0.5 * a.dt:
                run.append(b)
            else:
                best = max(best, (len(run), d, run), key=lambda x: x[0])
                run = [b]
        best = max(best, (len(run), d, run), key=lambda x: x[0])
    _, driver, chain = best
    return driver, np.concatenate([e.leader_speed for e in chain]), chain[0].dt


def measured_gains(frame: pd.DataFrame, order: list[str], dt: float, freqs: list[float]):
    """Per-frequency gain |P_xy| / P_xx between consecutive vehicles (geometric mean over
    the pairs with coherence ≥ MIN_COHERENCE), and the pairs' mean coherence."""
    speeds = {v: g.set_index("t")["speed"] for v, g in frame.groupby("vehicle")}
    common = sorted(set.intersection(*(set(speeds[v].index) for v in order)))
    x = {v: speeds[v].loc[common].to_numpy(float) for v in order}
    nper = min(WELCH_SEGMENT, len(common))
    gains, cohs = [], []
    for a, b in pairwise(order):
        f, pxx = welch(x[a], fs=1 / dt, nperseg=nper)
        _, pyy = welch(x[b], fs=1 / dt, nperseg=nper)
        _, pxy = csd(x[a], x[b], fs=1 / dt, nperseg=nper)
        gain = np.abs(pxy) / np.maximum(pxx, 1e-12)
        coh = np.abs(pxy) ** 2 / np.maximum(pxx * pyy, 1e-24)
        gains.append(np.interp(freqs, f, gain))
        cohs.append(np.interp(freqs, f, coh))
    g, c = np.array(gains), np.array(cohs)
    out = []
    for j in range(len(freqs)):
        ok = c[:, j] >= MIN_COHERENCE
        out.append(float(np.exp(np.log(g[ok, j]).mean())) if ok.any() else None)
    return out, c.mean(0).tolist()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_service(artifact: str, tmp: Path) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    env = {
        **os.environ,
        "METAFOLLOWER_DATABASE_URL": f"sqlite:///{tmp / 'bench.db'}",
        "METAFOLLOWER_ARTIFACT": str(Path(artifact).resolve()),
        "METAFOLLOWER_LOG_LEVEL": "WARNING",
    }
    env.pop("METAFOLLOWER_API_KEYS", None)
    cmd = [
        sys.executable,
        "-m",
        "uvicorn",
        "service.main:app",
        "--port",
        str(port),
        "--log-level",
        "warning",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    url = f"http://127.0.0.1:{port}"
    import httpx

    for _ in range(600):
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise RuntimeError(f"service did not start: {proc.stderr.read().decode()[-500:]}")  # type: ignore[union-attr]
        time.sleep(0.2)
    proc.terminate()
    raise RuntimeError("service did not become ready in 120 s")


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=90)


def build(
    *, events: str, artifact: str, out: Path, ring_seconds: float = 300.0, http_steps: int = 300
) -> Path:
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    art = load_artifact(artifact)
    dt = float(art.config.dt)
    all_events = read_events(events)
    by_driver = group_by_driver(all_events)
    population = population_weights(art)
    pop_profile = model_profile(art.model, population)
    pop_fit = fit_idm(pop_profile)

    # 1. personalised drivers
    personal: list[Personal] = []
    adapt_log = []
    for d in CANDIDATES:
        if d not in by_driver:
            adapt_log.append((d, "not in the events file"))
            continue
        w, reason = adapted_weights(art, by_driver[d])
        adapt_log.append((d, reason))
        if w is None:
            continue
        prof = model_profile(art.model, w)
        dp = driver_profile(
            art.model, population, w, by_driver[d], driver_id=d, model_version=art.version,
            population_profile=pop_profile,
        )  # fmt: skip
        (figs / f"profile_{vtype_id(d)}.png").write_bytes(profile_png(dp))
        try:
            fit = fit_idm(prof)
        except ValueError as e:
            adapt_log.append((d, f"no vType: {e}"))
            continue
        personal.append(Personal(d, w, prof, fit, reason))
    ranked = sorted(personal, key=lambda p: np.nan_to_num(_time_gap(p.profile, 10.0), nan=1e9))
    styles = [ranked[0], ranked[len(ranked) // 2], ranked[-1]] if len(ranked) >= 3 else ranked
    styles = list({p.driver: p for p in styles}.values())
    specs = [VTypeSpec(POPULATION, "population model", pop_fit, art.version, False)]
    specs += [VTypeSpec(p.driver, p.driver, p.fit, art.version, True) for p in personal]
    (out / "vtypes.add.xml").write_text(vtype_xml(specs, length=sc.VEHICLE_LENGTH, dt=dt))

    weights = {POPULATION: population, **{p.driver: p.weights for p in styles}}
    tmp = Path(tempfile.mkdtemp(prefix="mfsumo-report-"))

    # 2. the ring
    runs: dict[str, ring.RingRun] = {}
    runs["a. SUMO IDM (defaults)"] = ring.run_ring(tmp / "a", [], None, dt=dt, end=ring_seconds)
    runs["b. population model"] = ring.run_ring(
        tmp / "b", [DriverMap(None, POPULATION, "ring.*")],
        StatefulController(art.model, weights), dt=dt, end=ring_seconds,
    )  # fmt: skip
    mixed_maps = [
        DriverMap("file", p.driver, f"ring.{i:02d}")
        for i in range(sc.RING_VEHICLES)
        for p in [styles[i % len(styles)]]
    ]
    mixed_weights = {m.key: weights[m.driver] for m in mixed_maps}
    if styles:
        runs["c. personalised, mixed"] = ring.run_ring(
            tmp / "c", mixed_maps, StatefulController(art.model, mixed_weights), dt=dt,
            end=ring_seconds,
        )  # fmt: skip
        runs["d. their fitted vTypes in SUMO"] = _vtype_ring(tmp / "d", styles, dt, ring_seconds)
    vmax = max(float(r.result.trajectories["speed"].max()) for r in runs.values())
    fig = Figure(figsize=(15, 9), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    art_ = None
    for ax, (name, r) in zip(axes, runs.items(), strict=False):
        art_ = ring.space_time(
            ax, r.result.trajectories, f"{name}: speed std {r.speed_std:.2f} m/s", vmax=vmax
        )
    if art_ is not None:
        fig.colorbar(art_, ax=list(axes), label="speed [m/s]", shrink=0.6)
    fig.suptitle(
        f"Ring road 230 m, 22 vehicles from rest, {ring_seconds:g} s "
        "(red: a bridged vehicle among SUMO ones)"
    )
    _save(fig, figs / "ring_space_time.png")

    # 3. the platoon behind a real leader
    lead_driver, lead_speed, lead_dt = longest_leader_trace(all_events)
    if abs(lead_dt - dt) > 1e-9:
        raise ValueError(f"events at dt {lead_dt}, the model at {dt}")
    platoon: dict[str, dict[str, Any]] = {}
    freqs = list(pop_profile.figures["string_stability"]["freqs_hz"])
    platoon_sides: list[tuple[str, dict[str, Weights], ModelProfile, IDMFit]] = [
        ("population model", {POPULATION: population}, pop_profile, pop_fit)
    ]
    if styles:
        p0 = styles[0]
        platoon_sides.append((p0.driver, {p0.driver: p0.weights}, p0.profile, p0.fit))
    for label, wts, prof, fit in platoon_sides:
        key = next(iter(wts))
        platoon[label] = {
            "bridge": _platoon(
                tmp / f"p-{vtype_id(label)}", lead_speed, dt, key, wts, art, prof, None
            ),
            "vtype": _platoon(
                tmp / f"v-{vtype_id(label)}", lead_speed, dt, key, wts, art, prof, fit
            ),
            "profile": prof.figures["string_stability"]["gain"],
            "profile_at_platoon_speed": _gains_at(art, wts[key], prof, freqs, lead_speed),
        }
    order = ["leader"] + [f"p{i}" for i in range(PLATOON)]
    gains = {}
    for label, entry in platoon.items():
        gains[label] = {
            "profile": entry["profile"],
            "profile_at_platoon_speed": entry["profile_at_platoon_speed"],
            "sumo_bridge": measured_gains(entry["bridge"].trajectories, order, dt, freqs),
            "sumo_vtype": measured_gains(entry["vtype"].trajectories, order, dt, freqs),
        }
    fig = Figure(figsize=(15, 4.8), layout="constrained")
    axes = fig.subplots(1, 3)
    first = next(iter(platoon.values()))["bridge"].trajectories
    for v in order:
        g = first[first["vehicle"] == v]
        axes[0].plot(
            g["t"],
            g["speed"],
            lw=0.8 if v != "leader" else 1.6,
            label=v if v in ("leader", "p0", f"p{PLATOON - 1}") else None,
        )
    axes[0].set_title(
        f"platoon (population model) behind the OpenACC leader of {lead_driver}", fontsize=9
    )
    axes[0].set_xlabel("time [s]")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend(fontsize=7)
    for ax, (label, g) in zip(axes[1:], gains.items(), strict=False):
        ax.plot(
            freqs,
            [np.nan if x is None else x for x in g["profile_at_platoon_speed"]],
            "o-",
            color="tab:purple",
            label="profile at the platoon's speed (mean ± std sinusoid)",
        )
        ax.plot(
            freqs,
            [np.nan if x is None else x for x in g["profile"]],
            "o-",
            label="profile (15 ± 1 m/s sinusoid)",
        )
        ax.plot(
            freqs,
            [np.nan if x is None else x for x in g["sumo_bridge"][0]],
            "s--",
            label="SUMO, bridged model",
        )
        ax.plot(
            freqs,
            [np.nan if x is None else x for x in g["sumo_vtype"][0]],
            "^:",
            label="SUMO, fitted vType",
        )
        ax.axhline(1.0, color="red", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("speed gain per vehicle")
        ax.set_title(f"string stability: {label}", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    _save(fig, figs / "platoon_string_stability.png")

    # the vTypes in SUMO behind a leader scripted at 20 m/s (the check of the SUMO tests)
    vtype_checks = {}
    for label, prof, fit in [("population model", pop_profile, pop_fit)] + [
        (p.driver, p.profile, p.fit) for p in styles
    ]:
        vtype_checks[label] = _vtype_at_20(tmp / f"check-{vtype_id(label)}", prof, fit, dt)

    # 4. bridge speed
    speed = _bench(art, artifact, weights, dt, tmp, http_steps)

    ring_gap = sc.RING_LENGTH / sc.RING_VEHICLES - sc.VEHICLE_LENGTH
    s_all = np.concatenate([e.spacing for e in all_events])
    v_all = np.concatenate([e.follower_speed for e in all_events])
    doc = {
        "artifact": art.version,
        "data_coverage": {
            "ring_mean_gap_m": ring_gap,
            "share_spacing_below_ring_gap_plus_2m": float(np.mean(s_all < ring_gap + 2.0)),
            "share_speed_below_3mps": float(np.mean(v_all < 3.0)),
            "samples": len(s_all),
        },
        "events": events,
        "adaptation": adapt_log,
        "styles": [p.driver for p in styles],
        "ring": {
            name: {
                "speed_std_mps": r.speed_std,
                "mean_speed_mps": r.mean_speed,
                "min_speed_mps": r.min_speed,
                "sumo_collisions": r.result.collisions,
                "sumo_emergency_braking": r.result.emergency_braking,
                "sumo_emergency_stops": r.result.emergency_stops,
                "model_vehicle_steps": r.result.mapped_steps,
            }
            for name, r in runs.items()
        },
        "platoon": {
            "leader_from": lead_driver,
            "seconds": len(lead_speed) * dt,
            "lead_mean_mps": float(lead_speed.mean()),
            "lead_std_mps": float(lead_speed.std()),
            "freqs_hz": freqs,
            "gains": gains,
            "collisions": {
                label: {k: e[k].collisions for k in ("bridge", "vtype")}
                for label, e in platoon.items()
            },
        },
        "bridge_speed": speed,
        "vtype_check_20mps": vtype_checks,
        "fits": {s.driver: {"params": s.fit.params, "rms_spacing_m": s.fit.rms_spacing,
                            "settled": {str(k): v for k, v in s.fit.settled.items()}}
                 for s in specs},
        "seconds": time.perf_counter() - started,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_avg": os.getloadavg()},
        "command": "metafollower-sumo " + shlex.join(sys.argv[1:]),
    }  # fmt: skip
    (out / "report.json").write_text(json.dumps(doc, indent=1, default=float))
    path = out / "README.md"
    path.write_text(_markdown(doc, styles, pop_profile))
    return path


def _gains_at(
    art: Artifact, w: Weights, prof: ModelProfile, freqs: list[float], lead: np.ndarray
) -> list[float | None]:
    """The profile's sinusoid test at the replayed leader's mean speed and standard deviation."""
    from metafollower.profile import oscillating_leader, oscillation_gain

    v, amp = float(lead.mean()), float(lead.std())
    rows = [r for r in prof.figures["settled"] if r["settled"]]
    gap = (
        float(np.interp(v, [r["leader_speed"] for r in rows], [r["gap_m"] for r in rows]))
        if rows
        else 2 + 1.5 * v
    )
    dt = float(art.config.dt)
    return [
        oscillation_gain(art.model, w, oscillating_leader(f, gap, dt, speed=v, amplitude=amp), f)[0]
        for f in freqs
    ]


def _vtype_at_20(folder: Path, prof: ModelProfile, fit: IDMFit, dt: float) -> dict[str, Any]:
    """The fitted vType driven by SUMO for 150 s behind a leader held at 20 m/s."""
    folder.mkdir(parents=True, exist_ok=True)
    row = next(r for r in prof.figures["settled"] if r["leader_speed"] == 20.0)
    start = row["gap_m"] if row["settled"] else 2 + 1.5 * 20
    add = folder / "check.add.xml"
    add.write_text(
        vtype_xml([VTypeSpec("fitted", "", fit, "", True)], length=sc.VEHICLE_LENGTH, dt=dt)
    )
    net = sc.straight_net(folder)
    routes = sc.straight_routes(
        folder, [sc.sumo_idm()], [("f0", "fitted")], leader_type="sumo_idm", leader_speed=20.0,
        gaps=[1.3 * start],
    )  # fmt: skip
    res = bridge.run(
        net=net, routes=[add, routes], maps=[], controller=None, dt=dt, end=150.0,
        script=sc.leader_script(np.full(round(150 / dt), 20.0), dt),
    )  # fmt: skip
    f = res.trajectories
    lead = f[f["vehicle"] == "leader"].set_index("t")["lane_pos"]
    foll = f[f["vehicle"] == "f0"].set_index("t")["lane_pos"]
    gap = (lead - sc.VEHICLE_LENGTH - foll).dropna()
    tail = gap[gap.index >= 140.0]
    return {
        "profile_gap_m": row["gap_m"] if row["settled"] else None,
        "sumo_gap_m": float(tail.mean()),
        "sumo_gap_range_last_10s_m": float(np.ptp(tail)),
        "collisions": res.collisions,
    }


def _vtype_ring(folder: Path, styles: list[Personal], dt: float, end: float) -> ring.RingRun:
    """The ring with the drivers' fitted vTypes, round-robin, SUMO driving every vehicle."""
    folder.mkdir(parents=True, exist_ok=True)
    add = folder / "vtypes.add.xml"
    specs = [VTypeSpec(p.driver, p.driver, p.fit, "", True) for p in styles]
    add.write_text(vtype_xml(specs, length=sc.VEHICLE_LENGTH, dt=dt))
    net = sc.ring_net(folder)
    types = [vtype_id(styles[i % len(styles)].driver) for i in range(sc.RING_VEHICLES)]
    routes = sc.ring_routes(folder, [], types, duration=end)
    result = bridge.run(net=net, routes=[add, routes], maps=[], controller=None, dt=dt, end=end)
    std, mean, vmin = ring.spread(result.trajectories)
    return ring.RingRun(result, routes, folder, std, mean, vmin)


def _platoon(
    folder: Path, lead: np.ndarray, dt: float, key: str, weights: dict[str, Weights],
    art: Artifact, prof: ModelProfile, fit: IDMFit | None,
) -> bridge.RunResult:  # fmt: skip
    """8 followers behind the replayed leader, starting at the profile's settled gap."""
    folder.mkdir(parents=True, exist_ok=True)
    v0 = float(lead[0])
    rows = [r for r in prof.figures["settled"] if r["settled"]]
    gap0 = (
        float(np.interp(v0, [r["leader_speed"] for r in rows], [r["gap_m"] for r in rows]))
        if rows
        else 2 + 1.5 * v0
    )
    followers = [(f"p{i}", "bridged" if fit is None else "fitted") for i in range(PLATOON)]
    types = [sc.bridged(), sc.sumo_idm()]
    files: list[Path] = []
    if fit is not None:
        add = folder / "fitted.add.xml"
        add.write_text(
            vtype_xml([VTypeSpec("fitted", key, fit, "", True)], length=sc.VEHICLE_LENGTH, dt=dt)
        )
        files.append(add)
    net = sc.straight_net(folder)
    routes = sc.straight_routes(
        folder, types, followers, leader_type="sumo_idm", leader_speed=v0, gaps=[gap0] * PLATOON
    )
    who = DriverMap(None, POPULATION, "p*") if key == POPULATION else DriverMap("file", key, "p*")
    maps = [who] if fit is None else []
    controller = (
        StatefulController(art.model, {m.key: weights[key] for m in maps}) if maps else None
    )
    return bridge.run(
        net=net, routes=[*files, routes], maps=maps, controller=controller, dt=dt,
        end=len(lead) * dt, script=sc.leader_script(lead, dt),
    )  # fmt: skip


def _bench(
    art: Artifact, artifact: str, weights: dict[str, Weights], dt: float, tmp: Path, http_steps: int
) -> dict[str, Any]:
    """Model vehicle-steps per second on the ring (all 22 bridged, population model)."""
    maps = [DriverMap(None, POPULATION, "ring.*")]
    end = http_steps * dt
    out: dict[str, Any] = {"vehicles": sc.RING_VEHICLES, "simulated_s": end}
    controllers: dict[str, Any] = {
        "in-process, LSTM state kept": StatefulController(art.model, weights),
        "in-process, 150-sample window re-read": WindowController(art.model, weights, 150),
    }
    for name, ctrl in controllers.items():
        r = ring.run_ring(tmp / f"bench-{len(out)}", maps, ctrl, dt=dt, end=end)
        out[name] = {"vehicle_steps_per_s": r.result.vehicle_steps_per_s,
                     "model_share": r.result.controller_seconds
                     / r.result.loop_seconds}  # fmt: skip
    proc, url = _start_service(artifact, tmp)
    try:
        for hist in (10, 150):
            ctrl = HttpController(url, api_key=None, history=hist, dt=dt)
            r = ring.run_ring(tmp / f"bench-http-{hist}", maps, ctrl, dt=dt, end=end)
            ctrl.close()
            out[f"over HTTP, {hist}-sample history, 1 request per step"] = {
                "vehicle_steps_per_s": r.result.vehicle_steps_per_s,
                "model_share": r.result.controller_seconds / r.result.loop_seconds,
            }
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return out


def _fmt(x: Any, d: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{d}f}"


def _markdown(doc: dict[str, Any], styles: list[Personal], pop: ModelProfile) -> str:
    L = ["# MetaFollower in SUMO: ring road, platoon, string stability, bridge speed", ""]
    L += [
        f"Generated by `{doc['command']}` in {doc['seconds']:.0f} s (model `{doc['artifact']}`, "
        f"events `{doc['events']}`; {doc['machine']['cpus']} CPUs, load average "
        f"{', '.join(f'{x:.1f}' for x in doc['machine']['load_avg'])} at the end: the CPU was "
        "shared). Every number below is measured by that run; re-run the command after a "
        "model change (the events file comes from `python -m trainer import --source "
        "openacc-zalazone --path ../shared/data/openacc-zalazone --out data/zalazone.csv`; SUMO "
        'from `pip install -e ".[sumo]"`). Bridge speeds depend on the machine\'s load.',
        "",
        "## Drivers",
        "",
        "Candidates adapted with the artifact's inner loop and the service's guard "
        "(the newest quarter of the events held out):",
        "",
        "| driver | adaptation |",
        "|---|---|",
        *[f"| {d} | {r} |" for d, r in doc["adaptation"]],
        "",
        f"Styles used in the runs (smallest, middle and largest settled time gap at 10 m/s among "
        f"the activated ones): {', '.join(doc['styles']) or 'none activated'}. Profiles: "
        + ", ".join(f"[{p.driver}](figures/profile_{vtype_id(p.driver)}.png)" for p in styles)
        + "; vTypes of all activated drivers and the population model: "
        "[vtypes.add.xml](vtypes.add.xml) (fit errors in the comments).",
        "",
        "| driver | time gap 5 / 10 / 20 / 30 m/s [s] | standstill gap [m] | max string gain | "
        "vType tau, minGap, accel, decel, delta | fit RMS spacing [m] |",
        "|---|---|---|---|---|---|",
    ]
    for name, prof, fit in [
        ("population", pop, None),
        *[(p.driver, p.profile, p.fit) for p in styles],
    ]:
        f = fit or _fit_of(doc, "population model")
        tg = " / ".join(_fmt(_time_gap(prof, v)) for v in (5.0, 10.0, 20.0, 30.0))
        fp = f["params"] if isinstance(f, dict) else f.params
        rms = f["rms_spacing_m"] if isinstance(f, dict) else f.rms_spacing
        L.append(
            f"| {name} | {tg} | {_fmt(prof.figures['standstill']['gap_m'])} | "
            f"{_fmt(prof.figures['string_stability']['max_gain'], 3)} | "
            f"{fp['tau']:.2f}, {fp['minGap']:.2f}, {fp['accel']:.2f}, {fp['decel']:.2f}, "
            f"{fp['delta']:.1f} | "
            f"{rms:.2f} |"
        )
    L += ["", "(– : the model did not settle behind that constant leader in 90 s.)", ""]
    L += ["## Ring road (Sugiyama et al. 2008): 230 m, 22 vehicles", "",
          "Generated at run time (plain XML → `netconvert`; four arcs, no internal junction "
          f"lanes, so the lane lengths add up to 230 m); vehicles {sc.VEHICLE_LENGTH:g} m long, "
          "from rest, evenly spaced with a seeded offset of up to 0.5 m each. Speed spread = "
          "standard deviation of all vehicles' speeds over the last half of the run.", "",
          "![ring](figures/ring_space_time.png)", "",
          "| run | speed std [m/s] | mean speed [m/s] | min speed [m/s] | SUMO collisions | "
          "SUMO emergency braking |", "|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in doc["ring"].items():
        L.append(
            f"| {name} | {r['speed_std_mps']:.3f} | {r['mean_speed_mps']:.2f} | "
            f"{r['min_speed_mps']:.2f} | {r['sumo_collisions']} | {r['sumo_emergency_braking']} |"
        )
    p = doc["platoon"]
    L += ["", f"## Platoon of {PLATOON} behind a real OpenACC leader", "",
          f"The leader replays {p['seconds']:.0f} s of the leader speed of `{p['leader_from']}` "
          "(the longest run of back-to-back events in the file); 8 followers start at the "
          "profile's settled gap. Gain per vehicle = |P_xy| / P_xx between consecutive "
          f"vehicles' speeds (Welch, {WELCH_SEGMENT}-sample segments), geometric mean over the "
          f"pairs whose coherence is ≥ {MIN_COHERENCE}; – where no pair reaches it (the leader "
          "has too little power there). The profile's gain is its sinusoid test: 15 ± 1 m/s "
          f"(the profile's own), and at the platoon's operating point ({p['lead_mean_mps']:.1f} ± "
          f"{p['lead_std_mps']:.2f} m/s, the replayed leader's mean and standard deviation).",
          "", "![platoon](figures/platoon_string_stability.png)", ""]  # fmt: skip
    for label, g in p["gains"].items():
        L += [f"**{label}**", "",
              "| f [Hz] | " + " | ".join(f"{f:g}" for f in p["freqs_hz"]) + " |",
              "|---|" + "---|" * len(p["freqs_hz"])]  # fmt: skip
        L.append("| profile (15 ± 1 m/s) | " + " | ".join(_fmt(x, 3) for x in g["profile"]) + " |")
        L.append(
            "| profile at the platoon's speed | "
            + " | ".join(_fmt(x, 3) for x in g["profile_at_platoon_speed"])
            + " |"
        )
        L.append(
            "| SUMO, bridged model | " + " | ".join(_fmt(x, 3) for x in g["sumo_bridge"][0]) + " |"
        )
        L.append(
            "| SUMO, fitted vType | " + " | ".join(_fmt(x, 3) for x in g["sumo_vtype"][0]) + " |"
        )
        L.append(
            "| coherence (bridged) | " + " | ".join(_fmt(x, 2) for x in g["sumo_bridge"][1]) + " |"
        )
        L.append("")
    L.append(f"Collisions in the platoon runs (SUMO): {json.dumps(p['collisions'])}.")
    L += ["", "## The vTypes in SUMO at 20 m/s", "",
          "Each fitted vType driven by SUMO itself for 150 s behind a leader held at 20 m/s, "
          "starting 30 % further back than the profile's gap; the gap over the last 10 s "
          "(the check `tests/test_sumo.py` makes, within 10 %).", "",
          "| driver | profile gap [m] | SUMO gap [m] | difference | range last 10 s [m] |",
          "|---|---|---|---|---|"]  # fmt: skip
    for label, c in doc["vtype_check_20mps"].items():
        diff = (
            f"{100 * (c['sumo_gap_m'] - c['profile_gap_m']) / c['profile_gap_m']:+.1f} %"
            if c["profile_gap_m"]
            else "– (the model did not settle at 20 m/s)"
        )
        L.append(
            f"| {label} | {_fmt(c['profile_gap_m'])} | {c['sumo_gap_m']:.2f} | {diff} | "
            f"{c['sumo_gap_range_last_10s_m']:.3f} |"
        )
    s = doc["bridge_speed"]
    L += ["", "## Bridge speed", "",
          f"The ring with all {s['vehicles']} vehicles bridged (population model), "
          f"{s['simulated_s']:g} s simulated; model vehicle-steps per second of wall time for the "
          "whole loop (SUMO step, TraCI reads and writes, the model), and the model's share of it.",
          "", "| mode | vehicle-steps/s | model's share of the loop |",
          "|---|---|---|"]  # fmt: skip
    for name, r in s.items():
        if isinstance(r, dict):
            L.append(
                f"| {name} | {r['vehicle_steps_per_s']:.0f} | {100 * r['model_share']:.0f} % |"
            )
    L += ["", "## Where SUMO and the model disagree", "", *_disagreements(doc, styles, pop), ""]
    return "\n".join(L) + "\n"


def _fit_of(doc: dict[str, Any], name: str) -> dict[str, Any]:
    return doc["fits"][name]


def _disagreements(doc: dict[str, Any], styles: list[Personal], pop: ModelProfile) -> list[str]:
    """Statements read off the numbers above (each one computed, none written by hand)."""
    out = []
    for name, f in doc["fits"].items():
        for v, (g_prof, g_idm) in f["settled"].items():
            err = (g_idm - g_prof) / g_prof
            if abs(err) > 0.10:
                out.append(
                    f"- {name}: the fitted IDM's settled gap at {float(v):g} m/s is "
                    f"{g_idm:.1f} m against the model's {g_prof:.1f} m ({100 * err:+.0f} %): "
                    "a plain "
                    "IDM's equilibrium gap grows with speed, the model's need not."
                )
    cov = doc["data_coverage"]
    out.append(
        f"- The ring runs at gaps near {cov['ring_mean_gap_m']:.2f} m and low speed: of the "
        f"{cov['samples']:,} samples of the events file, "
        f"{100 * cov['share_spacing_below_ring_gap_plus_2m']:.1f} % "
        f"have a spacing below {cov['ring_mean_gap_m'] + 2:.1f} m and "
        f"{100 * cov['share_speed_below_3mps']:.1f} % a speed below 3 m/s: where these shares "
        "are small, the ring asks the model about situations it has rarely seen."
    )
    ring_gap = cov["ring_mean_gap_m"]
    ring_runs = doc["ring"]
    mixed = ring_runs.get("c. personalised, mixed", {}).get("mean_speed_mps", 0.0)
    bridged = (
        "while the bridged model itself does (run c)"
        if mixed > 0.05
        else "and in run c the bridged model does not move off either"
    )
    for p in styles:
        if p.fit.params["minGap"] >= ring_gap:
            out.append(
                f"- {p.driver}: the fitted minGap {p.fit.params['minGap']:.2f} m is at least the "
                f"ring's mean gap {ring_gap:.2f} m, so SUMO's IDM with that vType cannot start "
                f"from rest on the ring (run d), {bridged}."
            )
    if "c. personalised, mixed" in ring_runs and "d. their fitted vTypes in SUMO" in ring_runs:
        c, d = ring_runs["c. personalised, mixed"], ring_runs["d. their fitted vTypes in SUMO"]
        out.append(
            f"- Ring, the same drivers: bridged model speed std {c['speed_std_mps']:.2f} m/s, mean "
            f"{c['mean_speed_mps']:.2f} m/s; their fitted vTypes in SUMO {d['speed_std_mps']:.2f} "
            f"m/s, mean {d['mean_speed_mps']:.2f} m/s."
        )
    for label, g in doc["platoon"]["gains"].items():
        pairs = [
            (f, a, b)
            for f, a, b in zip(
                doc["platoon"]["freqs_hz"],
                g["profile_at_platoon_speed"],
                g["sumo_bridge"][0],
                strict=True,
            )
            if a is not None and b is not None
        ]
        if pairs:
            worst = max(pairs, key=lambda x: abs(x[2] - x[1]))
            out.append(
                f"- String stability, {label}: the largest profile-vs-SUMO difference is at "
                f"{worst[0]:g} Hz ({worst[1]:.3f} predicted, {worst[2]:.3f} measured in SUMO with "
                "the bridged model; the profile's sinusoid is at the platoon's mean speed and "
                "amplitude here, but the real leader is no sinusoid)."
            )
    start = pop.figures["start"]
    if not start["left_standstill"]:
        out.append(
            "- From standstill the profile's simulator cannot start the follower (its "
            "ballistic step holds v = 0 when a > 0), so the profile has no start-up figure; "
            "in SUMO the bridge integrates v + a·dt itself and vehicles do start (ring runs b, c)."
        )
    return out or ["- none above the thresholds used here"]
