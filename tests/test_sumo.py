"""End to end against a real SUMO (the `.[sumo]` extra): the bridge, the vType, the ring.

Every test skips, naming the missing piece, where SUMO is not installed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fastapi.testclient import TestClient

from metafollower.artifact import load_artifact
from metafollower.inference import Weights
from metafollower.simulate import MAX_ACCEL, MAX_DECEL, Batch
from mfsumo.sumo import missing_reason

REASON = missing_reason("libsumo")
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"SUMO not available: {REASON}")

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "service" / "artifacts" / "default"
DT = 0.1


@pytest.fixture(scope="module")
def bundled():
    return load_artifact(BUNDLED)


def _population(artifact) -> Weights:
    from mfsumo.drivers import population_weights

    return population_weights(artifact)


def _straight(tmp: Path, leader_speed: float, gap: float, followers=(("f0", "bridged"),)):
    from mfsumo import scenario as sc

    net = sc.straight_net(tmp)
    routes = sc.straight_routes(
        tmp, [sc.bridged(), sc.sumo_idm()], list(followers), leader_type="sumo_idm",
        leader_speed=leader_speed, gaps=[gap] * len(followers),
    )  # fmt: skip
    return net, routes


def _model_on_log(artifact, weights: Weights, g: pd.DataFrame) -> np.ndarray:
    """The model read along the logged states, the first one held for the window (as the
    bridge's warm start): what the network says at each step, by the compiled kernel."""
    L = artifact.config.history

    def col(name: str) -> np.ndarray:
        x = g[name].to_numpy(np.float64)
        return np.concatenate([np.full(L - 1, x[0]), x]).astype(np.float32)[None]

    s, v, vl = col("gap"), col("speed"), col("leader_speed")
    batch = Batch(s, v, vl, np.zeros_like(s), np.ones_like(s, dtype=bool), artifact.config.dt)
    read = artifact.model.compiled_net(weights.arrays).observe(batch)
    law = np.asarray(read.accel[0, L - 1 :], dtype=np.float64)
    params = None if read.params is None else np.asarray(read.params[0, L - 1 :], np.float64)
    return _through_lag(artifact, law, params)


def _through_lag(artifact, law: np.ndarray, params: np.ndarray | None) -> np.ndarray:
    """What a vehicle applies: with a lag (fixed, or the driver's own in the head) each step
    closes the lag's share of the gap to the law's acceleration, the first step the law's."""
    from metafollower.model import lag_gains

    gains = lag_gains(artifact.config, params, len(law), artifact.config.dt)
    applied = law.copy()
    for t in range(1, len(law)):
        applied[t] = applied[t - 1] + gains[t] * (law[t] - applied[t - 1])
    return applied


def test_bridge_applies_the_models_accelerations_and_no_collision(tmp_path, bundled) -> None:
    from mfsumo import bridge
    from mfsumo import scenario as sc
    from mfsumo.controllers import StatefulController
    from mfsumo.drivers import DriverMap

    weights = _population(bundled)
    net, routes = _straight(tmp_path, 20.0, 25.0)
    ctrl = StatefulController(bundled.model, {"population": weights})
    result = bridge.run(
        net=net, routes=[routes], maps=[DriverMap.parse("population=f0")], controller=ctrl,
        dt=DT, end=60.0, script=sc.leader_script(np.full(600, 20.0), DT),
    )  # fmt: skip
    g = result.trajectories[result.trajectories["vehicle"] == "f0"]
    assert len(g) > 500 and (g["driver"] == "population").all()
    # the network's answers, step by step, as the compiled kernel computes them on the log
    np.testing.assert_allclose(g["model_accel"], _model_on_log(bundled, weights, g), atol=1e-4)
    # and SUMO did exactly that (within the simulator's limits)
    done = g["sumo_accel"].notna().to_numpy()
    commanded = g["model_accel"].clip(-MAX_DECEL, MAX_ACCEL).to_numpy()
    np.testing.assert_allclose(g["sumo_accel"].to_numpy()[done], commanded[done], atol=1e-6)
    # behind a constant-speed leader: no collision, in SUMO's count or in the gaps
    assert result.collisions == 0 and result.collision_events == []
    assert g["gap"].min() > 0.5
    assert result.sim_seconds == pytest.approx(60.0)
    assert result.vehicle_steps_per_s > 0


def test_http_bridge_equals_the_in_process_window(tmp_path, bundled) -> None:
    """Over HTTP (the service's predict route) and in-process with the same window."""
    from service_fixtures import make_settings

    from mfsumo import bridge
    from mfsumo import scenario as sc
    from mfsumo.controllers import HttpController, WindowController
    from mfsumo.drivers import DriverMap
    from service.main import create_app

    net, routes = _straight(tmp_path, 15.0, 20.0)
    lead = np.concatenate([np.full(50, 15.0), np.linspace(15, 9, 60), np.full(100, 9.0)])
    maps = [DriverMap.parse("population=f0")]
    runs = {}
    settings = make_settings(f"sqlite:///{tmp_path / 's.db'}", BUNDLED, tmp_path)
    with TestClient(create_app(settings)) as client:
        for name in ("http", "window"):
            ctrl = (
                HttpController(
                    "", api_key="key-a-0123456789abcdef", history=30, dt=DT, client=client
                )
                if name == "http"
                else WindowController(bundled.model, {"population": _population(bundled)}, 30)
            )
            res = bridge.run(
                net=net, routes=[routes], maps=maps, controller=ctrl, dt=DT, end=20.0,
                script=sc.leader_script(lead, DT),
            )  # fmt: skip
            runs[name] = res.trajectories[res.trajectories["vehicle"] == "f0"]
    http, local = runs["http"], runs["window"]
    assert len(http) == len(local) > 150
    # the service rounds nothing: the same float32 network on the same histories
    np.testing.assert_allclose(http["model_accel"], local["model_accel"], atol=1e-5)
    np.testing.assert_allclose(http["speed"], local["speed"], atol=1e-4)


def test_vtype_parses_with_sumolib_and_settles_at_the_profile_gap(tmp_path, bundled) -> None:
    import sumolib

    from metafollower.profile import model_profile
    from metafollower.vtype import VTypeSpec, fit_idm, vtype_xml
    from mfsumo import bridge
    from mfsumo import scenario as sc

    prof = model_profile(bundled.model, _population(bundled))
    row = next(r for r in prof.figures["settled"] if r["leader_speed"] == 20.0)
    assert row["settled"], "the model does not settle at 20 m/s: no gap to check the vType at"
    fit = fit_idm(prof)
    path = tmp_path / "driver.add.xml"
    path.write_text(vtype_xml([VTypeSpec("drv", "test/drv", fit, bundled.version, False)]))
    (vt,) = list(sumolib.xml.parse(str(path), "vType"))
    assert vt.id == "drv" and vt.carFollowModel == "IDM"
    assert float(vt.tau) == pytest.approx(fit.params["tau"], abs=1e-4)
    # SUMO drives the vType itself behind a leader scripted at 20 m/s
    net = sc.straight_net(tmp_path)
    routes = sc.straight_routes(
        tmp_path, [sc.sumo_idm()], [("f0", "drv")], leader_type="sumo_idm", leader_speed=20.0,
        gaps=[row["gap_m"] * 1.3],
    )  # fmt: skip
    result = bridge.run(
        net=net, routes=[path, routes], maps=[], controller=None, dt=DT, end=150.0,
        script=sc.leader_script(np.full(1500, 20.0), DT),
    )  # fmt: skip
    f = result.trajectories
    lead = f[f["vehicle"] == "leader"].set_index("t")["lane_pos"]
    foll = f[f["vehicle"] == "f0"].set_index("t")["lane_pos"]
    gap = (lead - sc.VEHICLE_LENGTH - foll).dropna()
    settled = float(gap[gap.index >= 140.0].mean())
    assert np.ptp(gap[gap.index >= 140.0]) < 0.2  # settled
    assert settled == pytest.approx(row["gap_m"], rel=0.10)
    assert result.collisions == 0


def test_ring_is_230_m_with_22_vehicles_and_runs(tmp_path) -> None:
    import sumolib

    from mfsumo import ring
    from mfsumo import scenario as sc

    net = sumolib.net.readNet(str(sc.ring_net(tmp_path)))
    lanes = [lane for e in net.getEdges() for lane in e.getLanes()]
    assert len(lanes) == sc.RING_EDGES
    assert sum(lane.getLength() for lane in lanes) == pytest.approx(sc.RING_LENGTH, abs=0.01)
    run = ring.run_ring(tmp_path / "ring", [], None, dt=DT, end=30.0)
    f = run.result.trajectories
    assert f["vehicle"].nunique() == sc.RING_VEHICLES
    assert run.result.collisions == 0 and run.result.mapped_steps == 0
    assert run.figure.read_bytes()[:4] == b"\x89PNG"
    last = f[f["t"] == f["t"].max()]
    assert (last["speed"] > 0).all()  # SUMO's IDM got everyone moving from rest


def test_cli_run_with_a_driver_from_the_service_database(tmp_path, bundled) -> None:
    from service_fixtures import A, driver_events, event_json, make_settings

    from mfsumo.cli import main
    from service.main import create_app

    db = f"sqlite:///{tmp_path / 'svc.db'}"
    with TestClient(create_app(make_settings(db, BUNDLED, tmp_path))) as client:
        client.put("/v1/drivers/dana", headers=A)
        body = {"events": [event_json(e) for e in driver_events(8, seed=2)]}
        assert client.post("/v1/drivers/dana/events", headers=A, json=body).status_code == 201
        adapted = client.post("/v1/drivers/dana/adapt", headers=A, json={"wait": True}).json()
        vt = client.get("/v1/drivers/dana/sumo-vtype", headers=A)
        assert vt.status_code == 200
    net, routes = _straight(tmp_path, 15.0, 20.0)
    out = tmp_path / "traj.parquet"
    argv = ["run", "--net", str(net), "--routes", str(routes), "--driver", "fleet-a/dana=f0",
            "--artifact", str(BUNDLED), "--db", db, "--end", "15", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    frame = pd.read_parquet(out)
    summary = json.loads(Path(f"{out}.summary.json").read_text())
    assert summary["sumo_collisions"] == 0 and summary["model_vehicle_steps"] == len(
        frame[frame["vehicle"] == "f0"]
    )
    assert set(frame.loc[frame["vehicle"] == "f0", "driver"]) == {"fleet-a/dana"}
    assert main([*argv[:-6], "--driver", "nofleet/x=f0", *argv[-6:]]) == 2
    assert isinstance(adapted["activated"], bool)
    # the time-varying mode: SUMO's own IDM with the model's per-step parameters
    argv_tv = [*argv[:-2], "--control", "idm-params", "--out", str(tmp_path / "tv.csv")]
    assert main(argv_tv) == 0
    tv = pd.read_csv(tmp_path / "tv.csv")
    f0 = tv[tv["vehicle"] == "f0"]
    assert f0["param_T"].notna().all() and (f0["gap"] > 0).all()
    # the README's ring command, with that driver on two of the 22 vehicles
    ring_out = tmp_path / "ring"
    ring_argv = ["ring", "--driver", "fleet-a/dana=ring.0[0-1]", "--artifact", str(BUNDLED),
                 "--db", db, "--end", "10", "--out", str(ring_out)]  # fmt: skip
    assert main(ring_argv) == 0
    ring_frame = pd.read_csv(ring_out / "trajectories.csv")
    drivers = ring_frame.groupby("vehicle")["driver"].first().fillna("")
    assert drivers[["ring.00", "ring.01"]].tolist() == ["fleet-a/dana"] * 2
    assert (drivers.drop(["ring.00", "ring.01"]) == "").all()
    assert (ring_out / "space_time.png").is_file()


@pytest.mark.skipif(
    missing_reason("traci") is not None, reason=f"no traci: {missing_reason('traci')}"
)
def test_traci_backend_gives_the_same_run_as_libsumo(tmp_path, bundled) -> None:
    from mfsumo import bridge
    from mfsumo import scenario as sc
    from mfsumo.controllers import StatefulController
    from mfsumo.drivers import DriverMap

    net, routes = _straight(tmp_path, 18.0, 22.0)
    lead = np.concatenate([np.full(40, 18.0), np.linspace(18, 12, 40), np.full(40, 12.0)])
    frames = {}
    for backend in ("libsumo", "traci"):
        ctrl = StatefulController(bundled.model, {"population": _population(bundled)})
        res = bridge.run(
            net=net, routes=[routes], maps=[DriverMap.parse("population=f0")], controller=ctrl,
            dt=DT, end=12.0, backend=backend, script=sc.leader_script(lead, DT),
        )  # fmt: skip
        frames[backend] = res.trajectories[res.trajectories["vehicle"] == "f0"]
    a, b = frames["libsumo"], frames["traci"]
    assert len(a) == len(b) > 100
    np.testing.assert_allclose(a["model_accel"], b["model_accel"], atol=1e-6)
    np.testing.assert_allclose(a["gap"], b["gap"], atol=1e-6)
