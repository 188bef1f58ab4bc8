"""The ring-road run (Sugiyama et al., 2008) and its figures: space-time diagram, speed spread."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsumo import bridge
from mfsumo import scenario as sc
from mfsumo.drivers import DriverMap, match

SETTLED_SHARE = 0.5  # the speed spread is measured over the last half of a run


@dataclass
class RingRun:
    result: bridge.RunResult
    trajectories: Path
    figure: Path
    speed_std: float  # m/s, all vehicles, last half of the run
    mean_speed: float
    min_speed: float


def ring_position(frame: pd.DataFrame) -> np.ndarray:
    offsets = sc.ring_edge_offsets()
    return (
        frame["road"].map(offsets).to_numpy(float) + frame["lane_pos"].to_numpy(float)
    ) % sc.RING_LENGTH


def spread(frame: pd.DataFrame) -> tuple[float, float, float]:
    t_end = frame["t"].max()
    late = frame[frame["t"] >= SETTLED_SHARE * t_end]
    v = late["speed"].to_numpy(float)
    return float(v.std()), float(v.mean()), float(v.min())


def space_time(ax: Axes, frame: pd.DataFrame, title: str, *, vmax: float | None = None) -> Any:
    pos = ring_position(frame)
    mapped = frame["driver"].astype(str).str.len().to_numpy() > 0
    art = ax.scatter(
        frame["t"], pos, c=frame["speed"], s=0.6, cmap="viridis_r", vmin=0, vmax=vmax, linewidths=0
    )
    if mapped.any() and not mapped.all():  # mark one personalised vehicle's path
        first = frame.loc[mapped, "vehicle"].iloc[0]
        sel = (frame["vehicle"] == first).to_numpy()
        ax.scatter(frame["t"][sel], pos[sel], s=0.6, color="red", linewidths=0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position on the ring [m]")
    ax.set_ylim(0, sc.RING_LENGTH)
    ax.set_title(title, fontsize=9)
    return art


def run_ring(
    out: Path,
    maps: list[DriverMap],
    controller: Any,
    *,
    dt: float,
    end: float,
    backend: str = "libsumo",
    seed: int = 0,
    title: str | None = None,
) -> RingRun:
    """22 vehicles on the 230 m ring: those matching `maps` bridged, the others SUMO's IDM."""
    out.mkdir(parents=True, exist_ok=True)
    net = sc.ring_net(out)
    ids = [f"ring.{i:02d}" for i in range(sc.RING_VEHICLES)]
    types = ["bridged" if match(maps, v) else "sumo_idm" for v in ids]
    routes = sc.ring_routes(out, [sc.sumo_idm(), sc.bridged()], types, duration=end, seed=seed)
    result = bridge.run(
        net=net, routes=[routes], maps=maps, controller=controller, dt=dt, end=end, backend=backend
    )
    traj = out / "trajectories.csv"
    bridge.write_trajectories(result.trajectories, traj)
    std, mean, vmin = spread(result.trajectories)
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    label = title or f"ring: {sum(t == 'bridged' for t in types)} of 22 vehicles bridged"
    art = space_time(ax, result.trajectories, f"{label}; speed std {std:.2f} m/s (last half)")
    fig.colorbar(art, ax=ax, label="speed [m/s]")
    figure = out / "space_time.png"
    FigureCanvasAgg(fig)
    fig.savefig(figure, dpi=90)
    return RingRun(result, traj, figure, std, mean, vmin)
