"""Every endpoint and its error paths, on SQLite and on PostgreSQL."""

from __future__ import annotations

import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from service_fixtures import ADMIN, A, B, driver_events, event_json, history_json, tiny_artifact

PROBLEM = "application/problem+json"


def _create(
    client: TestClient, driver: str = "alice", headers=A, n: int = 8, seed: int = 11
) -> list:
    assert client.put(f"/v1/drivers/{driver}", headers=headers).status_code in (200, 201)
    events = driver_events(n, seed=seed)
    r = client.post(
        f"/v1/drivers/{driver}/events",
        headers=headers,
        json={"events": [event_json(e) for e in events]},
    )
    assert r.status_code == 201, r.text
    return events


def test_health_ready_and_metrics(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["model_version"]
    client.get("/v1/models/active", headers=A)
    text = client.get("/metrics").text
    assert "metafollower_http_requests_total" in text and 'route="/v1/models/active"' in text


def test_models_list_and_active(client: TestClient) -> None:
    active = client.get("/v1/models/active", headers=A).json()
    assert active["active"] and len(active["weights_sha256"]) == 64 and active["created"]
    listed = client.get("/v1/models", headers=A).json()
    assert [m["version"] for m in listed] == [active["version"]]
    assert active["metrics"]["note"] == "random init, for tests"


def test_keys_are_required_and_checked(client: TestClient) -> None:
    assert client.get("/v1/drivers/x").status_code == 401
    r = client.get("/v1/drivers/x", headers={"X-API-Key": "nope-not-a-key"})
    assert r.status_code == 401 and r.headers["content-type"] == PROBLEM
    assert client.get("/v1/admin/jobs", headers=A).status_code == 403
    assert client.get("/v1/admin/jobs").status_code == 401
    assert client.get("/v1/admin/jobs", headers=ADMIN).status_code == 200
    assert client.get("/v1/drivers/x", headers=ADMIN).status_code == 401  # admin is no fleet


def test_driver_lifecycle(client: TestClient) -> None:
    r = client.put("/v1/drivers/alice", headers=A, json={"metadata": {"vehicle": "van-7"}})
    assert r.status_code == 201 and r.json()["metadata"] == {"vehicle": "van-7"}
    r = client.put("/v1/drivers/alice", headers=A)
    assert r.status_code == 200 and r.json()["metadata"] == {"vehicle": "van-7"}  # no body keeps it
    got = client.get("/v1/drivers/alice", headers=A).json()
    assert (
        got["event_count"] == 0
        and got["adaptation"] is None
        and got["created"].endswith(("Z", "+00:00"))
    )
    assert client.delete("/v1/drivers/alice", headers=A).status_code == 204
    assert client.get("/v1/drivers/alice", headers=A).status_code == 404
    assert client.delete("/v1/drivers/alice", headers=A).status_code == 404
    assert client.put("/v1/drivers/a%20b", headers=A).status_code == 422  # ids without spaces


def test_fleets_never_meet(client: TestClient) -> None:
    _create(client, "shared-id", A)
    assert client.get("/v1/drivers/shared-id", headers=B).status_code == 404
    assert client.get("/v1/drivers/shared-id/events", headers=B).status_code == 404
    assert client.post("/v1/drivers/shared-id/adapt", headers=B).status_code == 404
    assert client.delete("/v1/drivers/shared-id", headers=B).status_code == 404
    assert client.put("/v1/drivers/shared-id", headers=B).status_code == 201  # its own, separate
    assert client.get("/v1/drivers/shared-id", headers=B).json()["event_count"] == 0
    assert client.get("/v1/drivers/shared-id", headers=A).json()["event_count"] == 8


def test_events_are_idempotent_and_conflicts_store_nothing(client: TestClient) -> None:
    events = _create(client)
    again = client.post(
        "/v1/drivers/alice/events", headers=A, json={"events": [event_json(e) for e in events[:3]]}
    )
    assert (
        again.status_code == 201
        and again.json()["accepted"] == 0
        and again.json()["duplicates"] == 3
    )
    changed = event_json(events[0])
    changed["spacing"][5] += 1.0
    new = event_json(driver_events(1, seed=99)[0], event_id="brand-new")
    r = client.post("/v1/drivers/alice/events", headers=A, json={"events": [new, changed]})
    assert r.status_code == 409 and "events[1].event_id" in r.json()["detail"]
    listed = client.get("/v1/drivers/alice/events", headers=A).json()
    assert listed["total"] == 8 and "brand-new" not in [e["event_id"] for e in listed["events"]]
    assert listed["events"][0]["samples"] == 60 and listed["events"][0]["accel_derived"] is True


def test_events_for_unknown_driver_are_404(client: TestClient) -> None:
    body = {"events": [event_json(driver_events(1)[0])]}
    assert client.post("/v1/drivers/ghost/events", headers=A, json=body).status_code == 404


@pytest.mark.parametrize(
    ("mutate", "where"),
    [
        (lambda e: e["spacing"].__setitem__(7, -2.0), "events[1].spacing[7]"),
        (lambda e: e["follower_speed"].__setitem__(3, 95.0), "events[1].follower_speed[3]"),
        (lambda e: e["leader_speed"].pop(), "events[1]"),
        (lambda e: e.__setitem__("dt", 1.5), "events[1].dt"),
        (
            lambda e: e.update(
                spacing=e["spacing"][:5],
                follower_speed=e["follower_speed"][:5],
                leader_speed=e["leader_speed"][:5],
            ),
            "events[1].spacing",
        ),
        (lambda e: e.__setitem__("unexpected", 1), "events[1].unexpected"),
    ],
)
def test_bad_events_are_422_naming_the_field_and_nothing_is_stored(
    client: TestClient, mutate, where
) -> None:
    client.put("/v1/drivers/alice", headers=A)
    good, bad = (event_json(e) for e in driver_events(2))
    mutate(bad)
    r = client.post("/v1/drivers/alice/events", headers=A, json={"events": [good, bad]})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    assert where in r.json()["detail"], r.json()
    assert client.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0


def test_non_finite_numbers_are_refused(client: TestClient) -> None:
    client.put("/v1/drivers/alice", headers=A)
    ev = event_json(driver_events(1)[0])
    text = __import__("json").dumps({"events": [ev]}).replace(str(ev["spacing"][2]), "NaN", 1)
    r = client.post(
        "/v1/drivers/alice/events", headers={**A, "content-type": "application/json"}, content=text
    )
    assert r.status_code == 422 and "events[0].spacing[2]" in r.json()["detail"]


def test_adapt_then_predict_personalised(client: TestClient) -> None:
    events = _create(client)
    before = client.post(
        "/v1/drivers/alice/predict", headers=A, json=history_json(events[0])
    ).json()
    assert before["personalized"] is False and set(before["idm_params"]) == {
        "v0",
        "T",
        "s0",
        "a",
        "b",
        "k_dv",
    }
    r = client.post("/v1/drivers/alice/adapt", headers=A, json={"wait": True})
    assert r.status_code == 200, r.text
    result = r.json()
    assert result["steps"] == 3 and result["validation_events"] == 2 and result["events_used"] == 6
    assert result["support_loss_after"] < result["support_loss_before"]
    assert isinstance(result["activated"], bool) and result["reason"]
    after = client.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0])).json()
    assert after["personalized"] is result["activated"]
    driver = client.get("/v1/drivers/alice", headers=A).json()
    assert (driver["adaptation"] is not None) is result["activated"]


def test_events_at_another_dt_are_stored_and_adapted_at_the_models(
    client: TestClient, tmp_path
) -> None:
    """A fleet logging at 20 Hz posts its events as they are; adapting puts them on the model's
    0.1 s, so the driver adapts as its 10 Hz recording does (to the resampling's error)."""
    from metafollower.events import read_events, resample
    from service.events.service import export_events

    events = _create(client, "tenhz")
    fine = [resample(e, 0.05) for e in events]
    client.put("/v1/drivers/twentyhz", headers=A)
    r = client.post(
        "/v1/drivers/twentyhz/events", headers=A, json={"events": [event_json(e) for e in fine]}
    )
    assert r.status_code == 201, r.text
    listed = client.get("/v1/drivers/twentyhz/events", headers=A).json()["events"]
    assert {e["dt"] for e in listed} == {0.05}  # stored as given
    ten, twenty = (
        client.post(f"/v1/drivers/{d}/adapt", headers=A, json={"wait": True}).json()
        for d in ("tenhz", "twentyhz")
    )
    assert twenty["events_used"] == ten["events_used"]
    assert twenty["support_loss_before"] == pytest.approx(ten["support_loss_before"], rel=0.05)
    path = tmp_path / "export.csv"
    export_events(client.app.state.mf, fleet_id=None, path=path)  # type: ignore[attr-defined]
    assert {e.dt for e in read_events(path)} == {0.1}  # one dt per file, the model's
    # an event must last as long as the model's window + 1 samples, at whatever rate
    short = event_json(fine[0])
    for name in ("spacing", "follower_speed", "leader_speed"):
        short[name] = short[name][:15]  # 0.7 s at 20 Hz; the window is 1 s
    r = client.post("/v1/drivers/twentyhz/events", headers=A, json={"events": [short]})
    assert r.status_code == 422 and "events[0].spacing" in r.json()["detail"], r.text
    assert "at dt 0.05 s" in r.json()["detail"]


def test_adapt_as_a_job(client: TestClient) -> None:
    _create(client)
    r = client.post("/v1/drivers/alice/adapt", headers=A, json={"wait": False})
    assert r.status_code == 202 and r.headers["location"] == f"/v1/jobs/{r.json()['job_id']}"
    for _ in range(300):
        job = client.get(r.headers["location"], headers=A).json()
        if job["status"] in ("succeeded", "failed"):
            break
        time.sleep(0.05)
    assert job["status"] == "succeeded", job
    assert job["result"]["driver_id"] == "alice" and job["kind"] == "adapt"
    assert client.get(r.headers["location"], headers=B).status_code == 404  # another fleet's job


def test_adapt_needs_events_and_a_sane_step_count(client: TestClient) -> None:
    client.put("/v1/drivers/empty", headers=A)
    r = client.post("/v1/drivers/empty/adapt", headers=A)
    assert r.status_code == 409 and "no stored events" in r.json()["detail"]
    assert (
        client.post("/v1/drivers/empty/adapt", headers=A, json={"steps": 10_000}).status_code == 422
    )
    assert client.post("/v1/drivers/ghost/adapt", headers=A).status_code == 404


def test_unknown_driver_gets_the_population_model(client: TestClient) -> None:
    ev = driver_events(1)[0]
    r = client.post(
        "/v1/drivers/never-seen/predict", headers=A, json=history_json(ev, 4)
    )  # shorter than window
    assert r.status_code == 200 and r.json()["personalized"] is False
    assert np.isfinite(r.json()["acceleration"])


def test_batch_predict_matches_single_predictions(client: TestClient) -> None:
    events = driver_events(3)
    histories = [
        history_json(events[0], 10),
        history_json(events[1], 4),
        history_json(events[2], 30),
    ]
    batch = client.post(
        "/v1/drivers/bob/predict/batch", headers=A, json={"histories": histories}
    ).json()["predictions"]
    for h, p in zip(histories, batch, strict=True):
        single = client.post("/v1/drivers/bob/predict", headers=A, json=h).json()
        assert single["acceleration"] == pytest.approx(p["acceleration"], abs=1e-6)
    assert (
        client.post("/v1/drivers/bob/predict/batch", headers=A, json={"histories": []}).status_code
        == 422
    )


def test_predict_validation(client: TestClient) -> None:
    ev = driver_events(1)[0]
    h = history_json(ev)
    assert (
        client.post("/v1/drivers/bob/predict", headers=A, json={**h, "dt": 0.05}).status_code == 422
    )
    bad = {**h, "leader_speed": h["leader_speed"][:-1]}
    r = client.post("/v1/drivers/bob/predict", headers=A, json=bad)
    assert r.status_code == 422 and "equal length" in r.json()["detail"]


def test_rollout_from_initial_state_and_from_warmup(client: TestClient) -> None:
    ev = driver_events(1)[0]
    leader = ev.leader_speed[10:].tolist()
    body = {
        "dt": 0.1,
        "leader_speed": leader,
        "initial_spacing": float(ev.spacing[10]),
        "initial_follower_speed": float(ev.follower_speed[10]),
    }
    r = client.post("/v1/drivers/bob/rollout", headers=A, json=body).json()
    assert len(r["spacing"]) == len(leader) == len(r["idm_params"]["T"]) == len(r["follower_accel"])
    assert r["spacing"][0] == pytest.approx(ev.spacing[10], abs=1e-4) and r["personalized"] is False
    warm = {"dt": 0.1, "leader_speed": leader, "warmup": history_json(ev, 11)}
    w = client.post("/v1/drivers/bob/rollout", headers=A, json=warm).json()
    assert w["spacing"][0] == pytest.approx(ev.spacing[10], abs=1e-4) and len(w["spacing"]) == len(
        leader
    )
    both = {**warm, "initial_spacing": 10.0, "initial_follower_speed": 5.0}
    assert client.post("/v1/drivers/bob/rollout", headers=A, json=both).status_code == 422
    assert (
        client.post(
            "/v1/drivers/bob/rollout", headers=A, json={"dt": 0.1, "leader_speed": leader}
        ).status_code
        == 422
    )


def test_rollout_reports_a_collision(client: TestClient) -> None:
    leader = [20.0] * 5 + [0.0] * 95  # the leader stops dead (a replayed crash)
    body = {
        "dt": 0.1,
        "leader_speed": leader,
        "initial_spacing": 2.0,
        "initial_follower_speed": 20.0,
    }
    r = client.post("/v1/drivers/bob/rollout", headers=A, json=body).json()
    assert r["collision"] is True and 0 < r["collision_step"] < 100
    assert r["spacing"][r["collision_step"]] == 0.0


def test_body_size_cap(db_url, artifact_dir, tmp_path) -> None:
    from service_fixtures import make_settings

    from service.main import create_app

    with TestClient(
        create_app(make_settings(db_url, artifact_dir, tmp_path, max_body_bytes=1000))
    ) as c:
        c.put("/v1/drivers/alice", headers=A)
        r = c.post(
            "/v1/drivers/alice/events",
            headers=A,
            json={"events": [event_json(driver_events(1)[0])]},
        )
        assert r.status_code == 413 and r.headers["content-type"] == PROBLEM
        assert c.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0


def test_admin_switches_models_old_deltas_serve_until_readapted(
    client: TestClient, tmp_path
) -> None:
    events = _create(client)
    old = client.get("/v1/models/active", headers=A).json()["version"]
    adapt = client.post("/v1/drivers/alice/adapt", headers=A).json()
    second = tiny_artifact(tmp_path / "retrained" / "second", seed=5)
    r = client.post("/v1/admin/models", headers=ADMIN, json={"path": str(second)})
    assert r.status_code == 201 and r.json()["active"] is False
    version = r.json()["version"]
    assert client.post("/v1/admin/models", headers=A, json={"path": str(second)}).status_code == 403
    act = client.post(f"/v1/admin/models/{version}/activate", headers=ADMIN, json={"readapt": True})
    assert act.status_code == 200 and act.json()["active"]["version"] == version
    assert client.get("/v1/models/active", headers=A).json()["version"] == version
    job_id = act.json()["readapt_job"]["job_id"]
    p = client.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0])).json()
    # until the re-adaptation reaches her, alice keeps her delta (with its own artifact)
    assert p["model_version"] in (old, version)
    if p["model_version"] == old:
        assert p["personalized"] is adapt["activated"] is True
    for _ in range(300):
        job = client.get(f"/v1/admin/jobs/{job_id}", headers=ADMIN).json()
        if job["status"] in ("succeeded", "failed", "dead"):
            break
        time.sleep(0.05)
    assert job["status"] == "succeeded" and job["result"]["drivers"] == 1, job
    assert job["progress"]["total"] == 1 and job["progress"]["remaining"] == 0
    assert job["progress"]["done"] + job["progress"]["failed"] == 1
    p = client.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0])).json()
    assert p["model_version"] == version
    assert adapt["model_version"] == old != version
    # a switch without re-adaptation: the old deltas stop serving at once
    third = tiny_artifact(tmp_path / "retrained" / "third", seed=6)
    v3 = client.post("/v1/admin/models", headers=ADMIN, json={"path": str(third)}).json()["version"]
    assert client.post(f"/v1/admin/models/{v3}/activate", headers=ADMIN).status_code == 200
    p = client.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0])).json()
    assert p["model_version"] == v3 and p["personalized"] is False


def test_broken_artifacts_are_refused_and_the_old_one_keeps_serving(
    client: TestClient, tmp_path
) -> None:
    active = client.get("/v1/models/active", headers=A).json()["version"]
    broken = tiny_artifact(tmp_path / "retrained" / "broken", seed=7)
    registered = client.post("/v1/admin/models", headers=ADMIN, json={"path": str(broken)}).json()
    weights = broken / "weights.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + b"\x00")
    r = client.post(f"/v1/admin/models/{registered['version']}/activate", headers=ADMIN)
    assert r.status_code == 409 and "keeps serving" in r.json()["detail"]
    assert client.get("/v1/models/active", headers=A).json()["version"] == active
    r = client.post(
        "/v1/admin/models", headers=ADMIN, json={"path": str(tmp_path / "retrained" / "nowhere")}
    )
    assert r.status_code == 422 and "artifact refused" in r.json()["detail"]
    assert client.post("/v1/admin/models/not-a-version/activate", headers=ADMIN).status_code == 404


def test_delete_removes_events_and_deltas(client: TestClient) -> None:
    events = _create(client)
    client.post("/v1/drivers/alice/adapt", headers=A)
    assert client.delete("/v1/drivers/alice", headers=A).status_code == 204
    p = client.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0])).json()
    assert p["personalized"] is False
    client.put("/v1/drivers/alice", headers=A)
    assert client.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0


def test_style_matches_the_cli_for_the_same_events(client: TestClient, tmp_path) -> None:
    import json

    from metafollower.events import read_events, write_events
    from trainer.cli import main

    events = driver_events(6, seed=4)
    client.put("/v1/drivers/stylish", headers=A)
    assert client.get("/v1/drivers/stylish/style", headers=A).status_code == 409  # no events yet
    body = {"events": [event_json(e, with_accel=True) for e in events]}
    assert client.post("/v1/drivers/stylish/events", headers=A, json=body).status_code == 201
    api = client.get("/v1/drivers/stylish/style", headers=A).json()
    # the same numbers, as the API received them, through the trainer CLI
    for ev, sent in zip(events, body["events"], strict=True):
        ev.driver_id = "stylish"
        for name in ("spacing", "follower_speed", "leader_speed", "follower_accel"):
            setattr(ev, name, np.asarray(sent[name], dtype=np.float32).astype(np.float64))
    csv = tmp_path / "stylish.csv"
    write_events(events, csv)
    assert len(read_events(csv)) == 6
    assert main(["style", "--events", str(csv), "--out", str(tmp_path / "style")]) == 0
    cli = json.loads((tmp_path / "style" / "style.json").read_text())
    cli_driver = cli["drivers"]["stylish"]
    assert api["samples"] == cli_driver["samples"] == 6 * 60
    for a, c in zip(api["spacing_levels"], cli_driver["spacing_levels"], strict=True):
        assert a["counts"] == c["counts"]
        assert a["dominant"] == c["dominant"]
    png = client.get("/v1/drivers/stylish/style.png", headers=A)
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.get("/v1/drivers/ghost/style", headers=A).status_code == 404
    assert client.get("/v1/drivers/stylish/style", headers=B).status_code == 404


def test_retrain_job_trains_registers_and_can_activate(db_url, artifact_dir, tmp_path) -> None:
    """The trainer runs in its own process on the stored events plus a base file."""
    from service_fixtures import make_settings

    from metafollower.events import write_events
    from metafollower.synthetic import generate
    from service.main import create_app

    base = tmp_path / "base.csv"
    write_events(generate(drivers=4, events_per_driver=6, seed=8, seconds=4.0), base)
    with TestClient(create_app(make_settings(db_url, artifact_dir, tmp_path))) as c:
        _create(c, "stored", A, n=6)
        body = {
            "base_events": str(base),
            "quick": True,
            "pretrain_iters": 2,
            "meta_iters": 1,
            "learned_lag": True,  # the trainer's options pass through; a lagged model adapts
            "speed_weight": 25.0,  # (with a speed term in its inner loss)
            "standstill_start": False,  # (these drivers never stand: on, were it left to them)
            "activate": True,
        }
        assert c.post("/v1/admin/retrain", headers=A, json=body).status_code == 403
        r = c.post("/v1/admin/retrain", headers=ADMIN, json=body)
        assert r.status_code == 202
        job_url = r.headers["location"]
        for _ in range(1800):
            job = c.get(job_url, headers=ADMIN).json()
            if job["status"] in ("succeeded", "failed"):
                break
            time.sleep(0.1)
        assert job["status"] == "succeeded", job
        result = job["result"]
        assert result["stored_events"] == 6 and result["activated"] is True
        assert c.get("/v1/models/active", headers=A).json()["version"] == result["version"]
        readapt_url = f"/v1/admin/jobs/{result['readapt_job']}"
        for _ in range(600):
            readapt = c.get(readapt_url, headers=ADMIN).json()
            if readapt["status"] in ("succeeded", "failed", "dead"):
                break
            time.sleep(0.1)
        assert readapt["status"] == "succeeded" and readapt["result"]["drivers"] == 1, readapt
        models = c.get("/v1/models", headers=A).json()
        assert len(models) == 2 and models[1]["manifest"]["data"]["drivers"] == 5
        assert "lag" in models[1]["manifest"]["model"]["bounds"]
        assert models[1]["manifest"]["adaptation"]["speed_weight"] == 25.0
        assert models[1]["manifest"]["adaptation"]["standstill_start"] is False


def test_an_activation_elsewhere_reaches_this_instance(db_url, artifact_dir, tmp_path) -> None:
    """Two app instances on one database: the second follows the first's switch."""
    from service_fixtures import make_settings

    from service.main import create_app

    other = tiny_artifact(tmp_path / "retrained" / "other", seed=3)
    settings = make_settings(db_url, artifact_dir, tmp_path, model_refresh_s=0.2)
    with TestClient(create_app(settings)) as one, TestClient(create_app(settings)) as two:
        version = one.post("/v1/admin/models", headers=ADMIN, json={"path": str(other)}).json()[
            "version"
        ]
        one.post(f"/v1/admin/models/{version}/activate", headers=ADMIN).raise_for_status()
        for _ in range(100):
            if two.get("/v1/models/active", headers=A).json()["version"] == version:
                break
            time.sleep(0.05)
        assert two.get("/readyz").json()["model_version"] == version


def test_exported_driver_ids_do_not_collide(db_url, artifact_dir, tmp_path) -> None:
    """Fleet "x.y" driver "z" and fleet "x" driver "y.z" were both "x.y.z" once; the
    trainer would have merged them into one driver."""
    from pydantic import SecretStr
    from service_fixtures import make_settings

    from metafollower.events import group_by_driver, read_events
    from service.events.service import export_events
    from service.main import create_app

    keys = {"x.y": "key-xy-0123456789abcdef", "x": "key-x-0123456789abcdef"}
    settings = make_settings(db_url, artifact_dir, tmp_path).model_copy(
        update={"api_keys": SecretStr(",".join(f"{f}:{k}" for f, k in keys.items()))}
    )
    app = create_app(settings)
    with TestClient(app) as c:
        for fleet, driver in (("x.y", "z"), ("x", "y.z")):
            _create(c, driver, {"X-API-Key": keys[fleet]}, n=2)
        path = tmp_path / "export.csv"
        assert export_events(app.state.mf, fleet_id=None, path=path) == 4
    assert sorted(group_by_driver(read_events(path))) == ["x.y/z", "x/y.z"]
