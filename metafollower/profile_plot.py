"""A driver profile as one PNG: population, personal and observed side by side.

matplotlib's object API on the Agg canvas (no pyplot state): safe in server threads.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from metafollower.profile import DriverProfile, ModelProfile

POP = ("population", "tab:gray", "--")
MINE = ("personal", "tab:blue", "-")
OBS = "tab:orange"


def _sides(profile: DriverProfile) -> list[tuple[ModelProfile, tuple[str, str, str]]]:
    sides = [(profile.population, POP)]
    if profile.personal is not None:
        sides.append((profile.personal, MINE))
    return sides


def _settled(ax: Axes, profile: DriverProfile) -> None:
    for side, (label, colour, style) in _sides(profile):
        rows = side.figures["settled"]
        v = [r["leader_speed"] for r in rows]
        tg = [r["time_gap_s"] if r["settled"] else np.nan for r in rows]
        ax.plot(v, tg, style, marker="o", color=colour, label=f"{label} (settled)")
        for r in rows:
            if r["settled"] and r["gap_m"] is not None:
                ax.annotate(
                    f"{r['gap_m']:.0f} m", (r["leader_speed"], r["time_gap_s"]),
                    textcoords="offset points", xytext=(4, 4), fontsize=7, color=colour,
                )  # fmt: skip
    obs = profile.observed
    if obs is not None:
        pts = [(b["speed"], b["median_time_gap_s"]) for b in obs["time_gap"]]
        pts = [p for p in pts if p[1] is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), "s", color=OBS, label="observed median")
    ax.set_xlabel("leader speed [m/s]")
    ax.set_ylabel("time gap [s]")
    ax.set_title("Settled time gap behind a constant leader", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _braking(ax: Axes, profile: DriverProfile) -> None:
    twin = ax.twinx()
    for side, (label, colour, style) in _sides(profile):
        rows = side.figures["braking"]
        b = [r["leader_decel"] for r in rows]
        ax.plot(b, [r["max_decel"] for r in rows], style, marker="o", color=colour, label=label)
        twin.plot(b, [r["min_gap_m"] for r in rows], style, marker="x", color=colour, alpha=0.6)
        for r in rows:
            if r["collision"]:
                ax.annotate(
                    "collision", (r["leader_decel"], r["max_decel"]), color="red", fontsize=8
                )
    b_all = [r["leader_decel"] for r in profile.population.figures["braking"]]
    ax.plot(b_all, b_all, ":", color="black", lw=0.8, label="= leader's decel")
    obs = profile.observed
    if obs is not None:
        ax.axhline(obs["decel_p99"], color=OBS, lw=1, label="observed decel (p99)")
    ax.set_xlabel("leader deceleration [m/s²] (from 20 m/s to 0)")
    ax.set_ylabel("follower max deceleration [m/s²] (o)")
    twin.set_ylabel("minimum gap [m] (x)")
    ax.set_title("Braking behind a braking leader", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)


def _string(ax: Axes, profile: DriverProfile) -> None:
    for side, (label, colour, style) in _sides(profile):
        ss = side.figures["string_stability"]
        g = [np.nan if x is None else x for x in ss["gain"]]
        ax.plot(ss["freqs_hz"], g, style, marker="o", color=colour, label=label)
    ax.axhline(1.0, color="red", lw=0.8)
    ax.text(0.011, 1.005, "> 1: amplifies stop-and-go waves", color="red", fontsize=7, va="bottom")
    ax.set_xscale("log")
    ax.set_xlabel("leader speed oscillation frequency [Hz]")
    ax.set_ylabel("speed gain follower / leader")
    ax.set_title("String stability (15 ± 1 m/s leader)", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")


def _trace(ax: Axes, profile: DriverProfile, name: str, title: str) -> None:
    for side, (label, colour, style) in _sides(profile):
        tr = side.traces[name]
        ax.plot(tr.t, tr.speed, style, color=colour, label=f"{label} speed")
    tr0 = profile.population.traces[name]
    ax.plot(tr0.t, tr0.manoeuvre.leader_speed, ":", color="black", label="leader speed")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _fmt(x: Any, unit: str = "", digits: int = 2) -> str:
    if x is None:
        return "–"
    return f"{x:.{digits}f}{unit}"


def _table(ax: Axes, profile: DriverProfile) -> None:
    ax.axis("off")
    cols = ["population"] + (["personal"] if profile.personal is not None else []) + ["observed"]
    sides = [s for s, _ in _sides(profile)]
    obs = profile.observed or {}

    def row(name: str, values: list[str], observed: str = "–") -> list[str]:
        return [name, *values, observed]

    def tg(side: ModelProfile, v: float) -> str:
        r = next(r for r in side.figures["settled"] if r["leader_speed"] == v)
        return _fmt(r["time_gap_s"], " s") if r["settled"] else "not settled"

    def obs_tg(v: float) -> str:
        bins = {b["speed"]: b for b in obs.get("time_gap", [])}
        return _fmt(bins[v]["median_time_gap_s"], " s") if v in bins else "–"

    speeds = [r["leader_speed"] for r in profile.population.figures["settled"]]
    rows = [row(f"time gap @ {v:g} m/s", [tg(s, v) for s in sides], obs_tg(v)) for v in speeds]
    rows.append(
        row(
            "standstill gap",
            [_fmt(s.figures["standstill"]["gap_m"], " m") for s in sides],
            _fmt(obs.get("standstill_gap_m"), " m"),
        )
    )
    rows.append(
        row(
            "peak accel from stop",
            [_fmt(s.figures["start"]["peak_accel"], " m/s²") for s in sides],
            _fmt(obs.get("accel_p99"), " m/s² (p99)"),
        )
    )
    rows.append(
        row(
            "response onset / t63",
            [
                f"{_fmt(s.figures['step_response']['onset_s'], ' s', 1)} / "
                f"{_fmt(s.figures['step_response']['t63_s'], ' s', 1)}"
                for s in sides
            ],
        )
    )
    rows.append(
        row(
            "max string gain",
            [_fmt(s.figures["string_stability"]["max_gain"], "", 3) for s in sides],
        )
    )
    rows.append(row("collisions", [", ".join(s.figures["collisions"]) or "none" for s in sides]))
    table = ax.table(cellText=rows, colLabels=["", *cols], loc="center", cellLoc="left")
    table.auto_set_font_size(False)
    table.set_fontsize(7.5)
    table.scale(1.0, 1.35)
    ax.set_title("Summary", fontsize=10)


def profile_png(profile: DriverProfile, *, dpi: int = 80) -> bytes:
    """Six panels: settled time gap, braking, string stability, start/stop and step traces,
    and a summary table."""
    fig = Figure(figsize=(17, 9.5), layout="constrained")
    axes = fig.subplots(2, 3)
    _settled(axes[0, 0], profile)
    _braking(axes[0, 1], profile)
    _string(axes[0, 2], profile)
    stuck = not profile.effective.figures["start"]["left_standstill"]
    start_title = "Start behind a departing leader (2 m/s²)"
    if stuck:
        start_title += "\nfollower held at v = 0 by the simulator's step (see profile note)"
    _trace(axes[1, 0], profile, "start", start_title)
    _trace(axes[1, 1], profile, "step", "Leader speed step 15 → 13 m/s")
    _table(axes[1, 2], profile)
    who = "personalised" if profile.personal is not None else "population model only (not adapted)"
    fig.suptitle(
        f"Driver profile: {profile.driver_id} — {who} — model {profile.model_version}", fontsize=12
    )
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
