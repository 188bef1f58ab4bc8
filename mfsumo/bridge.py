"""The bridge: SUMO drives the traffic, the model drives the mapped vehicles.

Each step, for every mapped vehicle in the network: its leader's gap (SUMO's leader distance +
the vehicle's minGap = bumper to bumper, the model's spacing) and speed are read, the controller
gives the next acceleration, and

- `control="speed"`: the vehicle is set to v + a·dt (a within the simulator's limits, v ≥ 0),
  with SUMO's own checks off for it (speed mode 0), so SUMO does what the model says and
  counts the collisions that follow;
- `control="idm-params"`: the model's per-step IDM parameters are written to the vehicle
  (setTau, setAccel, setDecel, setMinGap, and setMaxSpeed for v0) and SUMO's own IDM drives it:
  the time-varying mode (the vehicle's vType should use carFollowModel="IDM").

SUMO runs with the model's step length and the ballistic position update (the model's own
simulator's). Without a leader within LOOKAHEAD, the vehicle sees FREE_GAP at its own speed.
"""

from __future__ import annotations

import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from metafollower.simulate import MAX_ACCEL, MAX_DECEL
from mfsumo.controllers import Controller
from mfsumo.drivers import DriverMap, match
from mfsumo.sumo import backend_module, binary

LOOKAHEAD = 200.0  # m
FREE_GAP = 150.0  # m: the importer's largest spacing; "no leader" beyond it
IDM_SETTERS = {
    "T": "setTau",
    "a": "setAccel",
    "b": "setDecel",
    "s0": "setMinGap",
    "v0": "setMaxSpeed",
}


@dataclass
class RunResult:
    trajectories: pd.DataFrame  # one row per vehicle and step (all vehicles)
    collisions: int  # SUMO's collision count (statistic output)
    emergency_braking: int | None  # SUMO's emergency-braking count (statistic output)
    emergency_stops: int | None
    collision_events: list[dict[str, Any]]  # from getCollisions, per step
    mapped_steps: int  # vehicle-steps computed by the model
    loop_seconds: float  # wall time of the stepping loop
    controller_seconds: float  # of which the model's
    sim_seconds: float  # simulated time
    safety: dict[str, str] = field(default_factory=dict)

    @property
    def vehicle_steps_per_s(self) -> float:
        return self.mapped_steps / self.loop_seconds if self.loop_seconds > 0 else float("nan")


def sumo_command(
    net: str | Path,
    routes: Sequence[str | Path],
    *,
    dt: float,
    stats: Path,
    extra: Sequence[str] = (),
) -> list[str]:
    return [
        binary("sumo"),
        "-n", str(net),
        "-r", ",".join(str(r) for r in routes),
        "--step-length", f"{dt:g}",
        "--step-method.ballistic", "true",
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision.mingap-factor", "0",
        "--time-to-teleport", "-1",
        "--statistic-output", str(stats),
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
        "--seed", "0",
        *extra,
    ]  # fmt: skip


def _read_stats(path: Path) -> dict[str, str]:
    if not path.is_file():
        return {}
    root = ET.parse(path).getroot()
    node = root.find("safety")
    return dict(node.attrib) if node is not None else {}


def _int(d: dict[str, str], key: str) -> int | None:
    return int(float(d[key])) if key in d else None


def run(
    *,
    net: str | Path,
    routes: Sequence[str | Path],
    maps: list[DriverMap],
    controller: Controller | None,
    dt: float,
    end: float,
    control: str = "speed",
    backend: str = "libsumo",
    extra_args: Sequence[str] = (),
    script: Any = None,
) -> RunResult:
    """Run SUMO to `end` s (or until no vehicle is left); `script(sim, t)` is called before
    each step (a scripted leader, a perturbation)."""
    if control not in ("speed", "idm-params"):
        raise ValueError(f"control must be speed or idm-params, not {control!r}")
    sim = backend_module(backend)
    rows: list[tuple] = []
    assigned: dict[str, str] = {}  # vehicle → driver key
    collision_events: list[dict[str, Any]] = []
    mapped_steps = 0
    ctrl_s = 0.0
    with tempfile.TemporaryDirectory(prefix="mfsumo-") as tmp:
        stats = Path(tmp) / "stats.xml"
        sim.start(sumo_command(net, routes, dt=dt, stats=stats, extra=extra_args))
        try:
            sim_dt = sim.simulation.getDeltaT()
            if abs(sim_dt - dt) > 1e-9:
                raise RuntimeError(f"SUMO steps {sim_dt} s, the model {dt} s")
            started = time.perf_counter()
            while True:
                t = sim.simulation.getTime()
                if t >= end - 1e-9 or (t > 0 and sim.simulation.getMinExpectedNumber() == 0):
                    break
                if script is not None:
                    script(sim, t)
                ids = list(sim.vehicle.getIDList())
                present = set(ids)
                for gone in [v for v in assigned if v not in present]:
                    if controller is not None:
                        controller.forget(gone)
                    del assigned[gone]
                mapped: list[str] = []
                for veh in ids:
                    if veh not in assigned:
                        m = match(maps, veh)
                        if m is None:
                            continue
                        assigned[veh] = m.key
                        sim.vehicle.setLaneChangeMode(veh, 0)
                        if control == "speed":
                            sim.vehicle.setSpeedMode(veh, 0)
                    mapped.append(veh)
                n = len(mapped)
                gap = np.empty(n)
                speed = np.empty(n)
                lead_v = np.empty(n)
                for i, veh in enumerate(mapped):
                    speed[i] = sim.vehicle.getSpeed(veh)
                    leader = sim.vehicle.getLeader(veh, LOOKAHEAD)
                    if leader and leader[0]:
                        gap[i] = leader[1] + sim.vehicle.getMinGap(veh)
                        lead_v[i] = sim.vehicle.getSpeed(leader[0])
                    else:
                        gap[i], lead_v[i] = FREE_GAP, speed[i]
                cmd = np.zeros(n)
                params = None
                if n and controller is not None:
                    c0 = time.perf_counter()
                    decision = controller.step(
                        mapped, [assigned[v] for v in mapped], gap, speed, lead_v
                    )
                    ctrl_s += time.perf_counter() - c0
                    mapped_steps += n
                    cmd, params = decision.accel, decision.params
                    names = controller.param_names
                    for i, veh in enumerate(mapped):
                        if control == "speed":
                            a = min(max(float(cmd[i]), -MAX_DECEL), MAX_ACCEL)
                            sim.vehicle.setSpeed(veh, max(speed[i] + a * dt, 0.0))
                        elif params is not None:
                            for j, name in enumerate(names):
                                setter = IDM_SETTERS.get(name)
                                if setter:
                                    getattr(sim.vehicle, setter)(veh, float(params[i, j]))
                index = {v: i for i, v in enumerate(mapped)}
                for veh in ids:
                    i = index.get(veh, -1)
                    rows.append(
                        (
                            t, veh, assigned.get(veh, ""), sim.vehicle.getRoadID(veh),
                            sim.vehicle.getLanePosition(veh), sim.vehicle.getDistance(veh),
                            speed[i] if i >= 0 else sim.vehicle.getSpeed(veh),
                            sim.vehicle.getAcceleration(veh),
                            gap[i] if i >= 0 else np.nan, lead_v[i] if i >= 0 else np.nan,
                            float(cmd[i]) if i >= 0 else np.nan,
                            *(params[i] if (i >= 0 and params is not None) else ()),
                        )
                    )  # fmt: skip
                sim.simulationStep()
                for col in sim.simulation.getCollisions():
                    collision_events.append(
                        {
                            "t": t + dt,
                            "collider": col.collider,
                            "victim": col.victim,
                            "type": col.type,
                        }
                    )
            loop_s = time.perf_counter() - started
            sim_t = sim.simulation.getTime()
        finally:
            sim.close()
        safety = _read_stats(stats)
    names = controller.param_names if controller is not None else []
    cols = ["t", "vehicle", "driver", "road", "lane_pos", "distance", "speed", "sumo_accel",
            "gap", "leader_speed", "model_accel"]  # fmt: skip
    width = max((len(r) for r in rows), default=len(cols))
    extra = [f"param_{n}" for n in names][: width - len(cols)]
    extra += [f"param_{k}" for k in range(len(extra), width - len(cols))]
    pad = (np.nan,) * width
    frame = pd.DataFrame([r + pad[len(r) :] for r in rows], columns=cols + extra)
    return RunResult(
        _align_sumo_accel(frame, dt),
        _int(safety, "collisions") or 0,
        _int(safety, "emergencyBraking"),
        _int(safety, "emergencyStops"),
        collision_events,
        mapped_steps,
        loop_s,
        ctrl_s,
        sim_t,
        safety,
    )


def _align_sumo_accel(frame: pd.DataFrame, dt: float) -> pd.DataFrame:
    """`sumo_accel` as SUMO reports it after the step the command was given in: the row of
    step k gets the acceleration SUMO reports at step k + 1 (NaN at a vehicle's last row)."""
    if frame.empty:
        return frame
    frame = frame.sort_values(["vehicle", "t"], kind="stable")
    nxt = frame.groupby("vehicle")["sumo_accel"].shift(-1)
    same = np.isclose(frame.groupby("vehicle")["t"].shift(-1) - frame["t"], dt)
    frame["sumo_accel"] = np.where(same, nxt, np.nan)
    return frame.sort_values(["t", "vehicle"], kind="stable").reset_index(drop=True)


def write_trajectories(frame: pd.DataFrame, path: str | Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        frame.to_parquet(path, index=False)
    else:
        frame.to_csv(path, index=False, float_format="%.6g")
