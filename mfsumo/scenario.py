"""Networks and demand written at run time: plain XML, converted by SUMO's own netconvert.

- a straight single-lane road (a scripted leader and followers behind it);
- the single-lane ring road of Sugiyama et al. (2008): 230 m, 22 vehicles, evenly spaced at
  rest, one seeded sub-metre offset each so that an unstable flow has something to grow from.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from mfsumo.sumo import binary

RING_LENGTH = 230.0
RING_VEHICLES = 22
RING_EDGES = 4
VEHICLE_LENGTH = 4.5  # m; Sugiyama's cars were ordinary passenger cars
ROAD_SPEED = 50.0  # m/s: the limit never binds, the drivers' own speeds do


def _netconvert(nodes: Path, edges: Path, out: Path, *extra: str) -> Path:
    cmd = [
        binary("netconvert"),
        "--node-files", str(nodes),
        "--edge-files", str(edges),
        "--output-file", str(out),
        "--no-turnarounds", "true",
        "--offset.disable-normalization", "true",
        *extra,
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed: {proc.stderr.strip()[-500:]}")
    return out


def straight_net(folder: Path, *, length: float = 20_000.0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    nodes, edges = folder / "straight.nod.xml", folder / "straight.edg.xml"
    nodes.write_text(
        f'<nodes>\n  <node id="a" x="0" y="0"/>\n  <node id="b" x="{length:g}" y="0"/>\n</nodes>\n'
    )
    edges.write_text(
        '<edges>\n  <edge id="road" from="a" to="b" numLanes="1" '
        f'speed="{ROAD_SPEED:g}"/>\n</edges>\n'
    )
    return _netconvert(nodes, edges, folder / "straight.net.xml")


def ring_net(folder: Path, *, length: float = RING_LENGTH, n_edges: int = RING_EDGES) -> Path:
    """A one-lane circle of `length` m in `n_edges` arcs, without internal junction lanes (so
    the lane lengths add up to exactly `length`)."""
    folder.mkdir(parents=True, exist_ok=True)
    r = length / (2 * math.pi)
    pts = [
        (r * math.cos(2 * math.pi * k / n_edges), r * math.sin(2 * math.pi * k / n_edges))
        for k in range(n_edges)
    ]
    nodes, edges = folder / "ring.nod.xml", folder / "ring.edg.xml"
    nodes.write_text(
        "<nodes>\n"
        + "".join(f'  <node id="n{k}" x="{x:.4f}" y="{y:.4f}"/>\n' for k, (x, y) in enumerate(pts))
        + "</nodes>\n"
    )
    lines = []
    for k in range(n_edges):
        a0, a1 = 2 * math.pi * k / n_edges, 2 * math.pi * (k + 1) / n_edges
        shape = " ".join(
            f"{r * math.cos(a):.4f},{r * math.sin(a):.4f}" for a in np.linspace(a0, a1, 12)
        )
        lines.append(
            f'  <edge id="e{k}" from="n{k}" to="n{(k + 1) % n_edges}" numLanes="1" '
            f'speed="{ROAD_SPEED:g}" length="{length / n_edges:.6f}" shape="{shape}"/>\n'
        )
    edges.write_text("<edges>\n" + "".join(lines) + "</edges>\n")
    return _netconvert(nodes, edges, folder / "ring.net.xml", "--no-internal-links", "true")


def ring_edge_offsets(length: float = RING_LENGTH, n_edges: int = RING_EDGES) -> dict[str, float]:
    return {f"e{k}": k * length / n_edges for k in range(n_edges)}


@dataclass
class VType:
    id: str
    attrs: dict[str, str]  # XML attributes besides the id

    def xml(self) -> str:
        body = " ".join(f"{k}={quoteattr(v)}" for k, v in {"id": self.id, **self.attrs}.items())
        return f"  <vType {body}/>\n"


def sumo_idm(type_id: str = "sumo_idm") -> VType:
    """SUMO's IDM with its default parameters (no speed deviation)."""
    return VType(
        type_id,
        {
            "carFollowModel": "IDM",
            "length": f"{VEHICLE_LENGTH:g}",
            "speedDev": "0",
            "maxSpeed": "50",
        },
    )


def bridged(type_id: str = "bridged") -> VType:
    """A type for bridge-driven vehicles: IDM (for the idm-params mode), nothing capping speed."""
    return VType(
        type_id,
        {"carFollowModel": "IDM", "length": f"{VEHICLE_LENGTH:g}", "speedDev": "0",
         "maxSpeed": "50", "accel": "5", "decel": "9", "emergencyDecel": "9"},
    )  # fmt: skip


def ring_routes(
    folder: Path,
    types: Sequence[VType],
    vehicle_types: Sequence[str],
    *,
    duration: float,
    length: float = RING_LENGTH,
    n_edges: int = RING_EDGES,
    seed: int = 0,
    jitter: float = 0.5,
) -> Path:
    """22 vehicles (`ring.00` … `ring.21`) evenly spaced at rest, each with a seeded offset in
    [−jitter, jitter] m; routes go around often enough for `duration` at 20 m/s."""
    n = len(vehicle_types)
    edge_len = length / n_edges
    laps = math.ceil(duration * 20.0 / length) + 2
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-jitter, jitter, n)
    lines = ["<routes>\n", *(t.xml() for t in types)]
    vehicles = []
    for i, vt in enumerate(vehicle_types):
        pos = (i * length / n + offsets[i]) % length
        k = int(pos // edge_len)
        edges = " ".join(f"e{(k + j) % n_edges}" for j in range(laps * n_edges))
        vehicles.append(
            f'  <vehicle id="ring.{i:02d}" type="{vt}" depart="0" '
            f'departPos="{pos - k * edge_len:.3f}" '
            f'departSpeed="0" insertionChecks="none">\n    <route edges="{edges}"/>\n  </vehicle>\n'
        )
    lines += vehicles
    lines.append("</routes>\n")
    out = folder / "ring.rou.xml"
    out.write_text("".join(lines))
    return out


def straight_routes(
    folder: Path,
    types: Sequence[VType],
    followers: Sequence[tuple[str, str]],  # (vehicle id, type)
    *,
    leader_type: str,
    leader_speed: float,
    gaps: Sequence[float],
    follower_speed: float | None = None,
) -> Path:
    """A `leader` and followers behind it, all on `road`, at the given initial gaps (m)."""
    n = len(followers)
    positions = [0.0] * (n + 1)
    # the last follower starts at 10 m; each vehicle ahead one gap + one length further
    positions[n] = 10.0
    for i in range(n - 1, -1, -1):
        positions[i] = positions[i + 1] + gaps[i] + VEHICLE_LENGTH
    lines = ["<routes>\n", *(t.xml() for t in types), '  <route id="r" edges="road"/>\n']
    v0 = leader_speed if follower_speed is None else follower_speed
    # SUMO inserts in order of depart time, then file order: the leader first
    lines.append(
        f'  <vehicle id="leader" type="{leader_type}" route="r" depart="0" '
        f'departPos="{positions[0]:.3f}" departSpeed="{leader_speed:.3f}" '
        'insertionChecks="none"/>\n'
    )
    for i, (vid, vt) in enumerate(followers):
        lines.append(
            f'  <vehicle id="{vid}" type="{vt}" route="r" depart="0" '
            f'departPos="{positions[i + 1]:.3f}" departSpeed="{v0:.3f}" insertionChecks="none"/>\n'
        )
    lines.append("</routes>\n")
    out = folder / "straight.rou.xml"
    out.write_text("".join(lines))
    return out


def leader_script(speeds: np.ndarray, dt: float, vehicle: str = "leader"):
    """A `bridge.run` script that drives `vehicle` along `speeds` (one per step; then the last)."""

    def script(sim, t: float) -> None:
        k = min(round(t / dt), len(speeds) - 1)
        if vehicle in sim.vehicle.getIDList():
            if k == 0:
                sim.vehicle.setSpeedMode(vehicle, 0)
                sim.vehicle.setLaneChangeMode(vehicle, 0)
            sim.vehicle.setSpeed(vehicle, float(speeds[k]))

    return script
