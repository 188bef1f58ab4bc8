"""Issue 13's found items, each reproduced: bounds, precision, evidence, secrets, body limits,
strict numbers, 405, ids, derived accelerations, the OpenAPI document, cross-instance state."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from service_fixtures import ADMIN, A, driver_events, event_json, history_json, make_settings

from bench.reliability.artifacts import FAULTS
from metafollower.idm import HEAD_BOUNDS
from metafollower.simulate import MAX_ACCEL, MAX_DECEL
from service.config import Settings, SettingsError
from service.main import create_app

PROBLEM = "application/problem+json"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def sqlite_client(artifact_dir: Path, tmp_path: Path) -> Iterator[TestClient]:
    url = f"sqlite:///{tmp_path / 'service.db'}"
    with TestClient(create_app(make_settings(url, artifact_dir, tmp_path))) as c:
        yield c


# 1 ------------------------------------------------------------------------------------------


def test_huge_offset_or_limit_is_a_422_not_a_500(client: TestClient) -> None:
    client.put("/v1/drivers/alice", headers=A)
    for query in ("offset=9223372036854775808", "offset=9223372036854775807", "limit=10001"):
        r = client.get(f"/v1/drivers/alice/events?{query}", headers=A)
        assert r.status_code == 422, (query, r.text)
        assert r.headers["content-type"] == PROBLEM
    r = client.get("/v1/drivers/alice/events?offset=1000000", headers=A)
    assert r.status_code == 200 and r.json()["events"] == []


# 2 ------------------------------------------------------------------------------------------


def _assert_physical(p: dict) -> None:
    assert -MAX_DECEL <= p["acceleration"] <= MAX_ACCEL, p
    for name, (lo, hi) in HEAD_BOUNDS.items():
        assert lo <= p["idm_params"][name] <= hi, (name, p)


@pytest.mark.parametrize("spacing", [0.5, 1e-30])
def test_predict_answers_stay_within_the_physical_limits(
    sqlite_client: TestClient, spacing: float
) -> None:
    body = {
        "dt": 0.1,
        "spacing": [spacing, spacing],
        "follower_speed": [15.0, 15.0],
        "leader_speed": [0.0, 0.0],
    }
    r = sqlite_client.post("/v1/drivers/bob/predict", headers=A, json=body)
    assert r.status_code == 200, r.text
    _assert_physical(r.json())
    assert r.json()["acceleration"] == -MAX_DECEL  # far past hard braking: clamped to it
    batch = sqlite_client.post(
        "/v1/drivers/bob/predict/batch", headers=A, json={"histories": [body, body]}
    )
    for p in batch.json()["predictions"]:
        _assert_physical(p)


_spacing = st.floats(min_value=1e-3, max_value=1000.0, allow_nan=False)
_speed = st.floats(min_value=0.0, max_value=70.0, allow_nan=False)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.integers(min_value=1, max_value=40).flatmap(
        lambda n: st.tuples(
            st.lists(_spacing, min_size=n, max_size=n),
            st.lists(_speed, min_size=n, max_size=n),
            st.lists(_speed, min_size=n, max_size=n),
        )
    )
)
def test_any_valid_history_gets_a_physically_bounded_answer(
    sqlite_client: TestClient, series: tuple[list[float], list[float], list[float]]
) -> None:
    s, v, vl = series
    body = {"dt": 0.1, "spacing": s, "follower_speed": v, "leader_speed": vl}
    r = sqlite_client.post("/v1/drivers/fuzz/predict", headers=A, json=body)
    assert r.status_code == 200, r.text
    _assert_physical(r.json())


# 3 ------------------------------------------------------------------------------------------


def test_spacing_that_underflows_float32_is_refused_and_nothing_stored(
    sqlite_client: TestClient,
) -> None:
    c = sqlite_client
    c.put("/v1/drivers/alice", headers=A)
    ev = event_json(driver_events(1)[0])
    ev["spacing"][3] = 1e-46  # > 0 as a double, 0.0 as the float32 the service stores
    r = c.post("/v1/drivers/alice/events", headers=A, json={"events": [ev]})
    assert r.status_code == 422 and "events[0].spacing[3]" in r.json()["detail"], r.text
    assert c.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0
    h = {"dt": 0.1, "spacing": [1e-46], "follower_speed": [1.0], "leader_speed": [1.0]}
    assert c.post("/v1/drivers/alice/predict", headers=A, json=h).status_code == 422


def test_a_delta_is_activated_only_on_held_out_evidence(sqlite_client: TestClient) -> None:
    """One event leaves nothing to hold out: the delta is recorded but not served."""
    c = sqlite_client
    c.put("/v1/drivers/solo", headers=A)
    ev = driver_events(1)[0]
    assert c.post(
        "/v1/drivers/solo/events", headers=A, json={"events": [event_json(ev)]}
    ).is_success
    r = c.post("/v1/drivers/solo/adapt", headers=A, json={"wait": True}).json()
    assert r["validation_events"] == 0 and r["activated"] is False, r
    assert "held-out" in r["reason"]
    p = c.post("/v1/drivers/solo/predict", headers=A, json=history_json(ev)).json()
    assert p["personalized"] is False


def test_personalize_needs_strictly_better_held_out_error(small_model) -> None:
    from metafollower.adapt import AdaptConfig
    from metafollower.personalize import Adapter, start_of

    adapter = Adapter(small_model, start_of(small_model), AdaptConfig(steps=2, lr=1e-3))
    events = driver_events(8, seed=3)
    # Zero inner steps leave the weights as they are: equal error is no evidence.
    out = adapter.personalize(events, steps=0)
    assert out.steps == 0 and out.validation_events > 0
    assert out.validation_after == out.validation_before and out.activated is False
    single = adapter.personalize(events[:1])
    assert single.validation_events == 0 and single.activated is False


def test_the_guard_tolerance_refuses_only_a_rise_beyond_it(small_model) -> None:
    from metafollower.adapt import AdaptConfig
    from metafollower.personalize import Adapter, start_of

    events = driver_events(8, seed=3)

    def adapter(lr: float, tolerance: float) -> Adapter:
        config = AdaptConfig(steps=3, lr=lr, scope="bias", guard_tolerance=tolerance)
        return Adapter(small_model, start_of(small_model), config)

    good = adapter(0.1, 0.0).personalize(events)  # served now: a delta that fits well
    assert good.activated
    for tolerance, accepted in [(0.0, False), (0.5, False), (50.0, True)]:
        # a timid adaptation from the start: worse than what is served, by a known factor
        out = adapter(1e-3, tolerance).personalize(events, current=good.params)
        rise = out.validation_after / out.validation_before
        assert 1.5 < rise < 51, rise
        assert out.activated is accepted, (tolerance, out.reason)
        assert torch.equal(out.params["b_head"], good.params["b_head"]) is not accepted
    # zero steps: the same error; no evidence at 0, within any positive tolerance
    assert not adapter(1e-3, 0.0).personalize(events, steps=0).activated
    assert adapter(1e-3, 0.5).personalize(events, steps=0).activated


# 4 ------------------------------------------------------------------------------------------

SECRET = "VerySecretFleetKey-123456"


@pytest.mark.parametrize(
    "env",
    [
        {"api_keys": f"fleetA:{SECRET},fleetB:short"},
        {"api_keys": f"fleetA:{SECRET},fleetA2:{SECRET}"},
        {"api_keys": f"fleetA:{SECRET}", "admin_key": SECRET},
        {"api_keys": f"fleetA:{SECRET}", "admin_key": "changeme"},
    ],
)
def test_settings_errors_never_echo_a_key(env: dict[str, str]) -> None:
    with pytest.raises(SettingsError) as info:
        Settings(**env)  # type: ignore[arg-type]
    assert SECRET not in str(info.value) and SECRET not in repr(info.value)
    assert info.value.__cause__ is None and SECRET not in str(info.value.__context__)
    assert "METAFOLLOWER_" in str(info.value)


def test_a_start_up_error_prints_no_key(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "METAFOLLOWER_API_KEYS": f"fleetA:{SECRET},fleetB:short",
        "METAFOLLOWER_DATABASE_URL": f"sqlite:///{tmp_path / 'x.db'}",
    }
    proc = subprocess.run(
        [sys.executable, "-c", "import service.main"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "METAFOLLOWER_API_KEYS" in proc.stderr or "api_keys" in proc.stderr
    assert SECRET not in proc.stderr + proc.stdout


def test_fleet_keys_have_no_plain_repr() -> None:
    s = Settings(api_keys=f"fleetA:{SECRET}", admin_key="admin-key-0123456789")  # type: ignore[arg-type]
    assert SECRET not in repr(s) and SECRET not in str(s.model_dump())


# 6 ------------------------------------------------------------------------------------------


def test_an_oversized_chunked_body_is_413_while_streaming(artifact_dir, tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'service.db'}"
    settings_ = make_settings(url, artifact_dir, tmp_path, max_body_bytes=10_000)
    with TestClient(create_app(settings_)) as c:
        c.put("/v1/drivers/alice", headers=A)
        sent = 0

        def chunks() -> Iterator[bytes]:
            nonlocal sent
            yield b'{"events": ['
            for _ in range(1000):
                sent += 1
                yield b'{"event_id": "x", "dt": 0.1, "spacing": [1, 2, 3]},' * 10

        r = c.post(
            "/v1/drivers/alice/events",
            headers={**A, "content-type": "application/json"},
            content=chunks(),
        )
        assert "content-length" not in r.request.headers
        assert r.status_code == 413 and r.headers["content-type"] == PROBLEM, r.text
        assert c.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0


# 8 ------------------------------------------------------------------------------------------


def test_booleans_are_not_numbers(sqlite_client: TestClient) -> None:
    body = {"dt": 0.1, "spacing": [10, 10], "follower_speed": [False, True], "leader_speed": [1, 1]}
    r = sqlite_client.post("/v1/drivers/bob/predict", headers=A, json=body)
    assert r.status_code == 422 and "follower_speed[0]" in r.json()["detail"], r.text
    assert (
        sqlite_client.post("/v1/drivers/bob/predict", headers=A, json={**body, "dt": True})
    ).status_code == 422
    ints = {**body, "follower_speed": [10, 11]}  # JSON integers are numbers
    assert sqlite_client.post("/v1/drivers/bob/predict", headers=A, json=ints).status_code == 200


def test_405_lists_every_method_of_the_path(sqlite_client: TestClient) -> None:
    r = sqlite_client.post("/v1/drivers/alice", headers=A)
    assert r.status_code == 405 and r.headers["content-type"] == PROBLEM
    assert {m.strip() for m in r.headers["allow"].split(",")} >= {"GET", "PUT", "DELETE"}
    r = sqlite_client.get("/v1/drivers/alice/predict", headers=A)
    assert r.status_code == 405 and r.headers["allow"] == "POST"


@pytest.mark.parametrize("raw", ["a%C2%84b", "a%00b", "a%7Fb", "a%E2%80%A8b", "a%09b"])
def test_driver_ids_refuse_control_characters(sqlite_client: TestClient, raw: str) -> None:
    r = sqlite_client.put(f"/v1/drivers/{raw}", headers=A)
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM, (raw, r.text)


def test_event_ids_refuse_control_characters(sqlite_client: TestClient) -> None:
    sqlite_client.put("/v1/drivers/alice", headers=A)
    ev = event_json(driver_events(1)[0], event_id="e\u0084")
    r = sqlite_client.post("/v1/drivers/alice/events", headers=A, json={"events": [ev]})
    assert r.status_code == 422


def test_derived_accelerations_are_bounded_before_storage(sqlite_client: TestClient) -> None:
    c = sqlite_client
    c.put("/v1/drivers/alice", headers=A)
    ev = event_json(driver_events(1)[0])
    n = len(ev["follower_speed"])
    ev["follower_speed"] = [0.0] * (n // 2) + [60.0] * (n - n // 2)  # 0 → 60 m/s in 0.1 s
    r = c.post("/v1/drivers/alice/events", headers=A, json={"events": [ev]})
    assert r.status_code == 422 and "events[0].follower_speed" in r.json()["detail"], r.text
    assert c.get("/v1/drivers/alice", headers=A).json()["event_count"] == 0


def test_openapi_declares_problem_documents_and_error_answers(sqlite_client: TestClient) -> None:
    doc = sqlite_client.get("/openapi.json").json()
    assert "Problem" in doc["components"]["schemas"]
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for status, resp in op["responses"].items():
                if status.startswith(("4", "5")):
                    assert list(resp.get("content", {})) == [PROBLEM], (method, path, status)
    events = doc["paths"]["/v1/drivers/{driver_id}/events"]["post"]["responses"]
    assert {"401", "404", "409", "413", "422", "429"} <= set(events)
    assert "404" in doc["paths"]["/v1/drivers/{driver_id}"]["get"]["responses"]
    assert "403" in doc["paths"]["/v1/admin/jobs"]["get"]["responses"]
    adapt = doc["paths"]["/v1/drivers/{driver_id}/adapt"]["post"]
    assert "409" in adapt["responses"]
    schemas = doc["components"]["schemas"]
    assert "the active model's dt" in json.dumps(schemas["History"]["properties"]["dt"])
    assert "at most" in json.dumps(schemas["AdaptIn"]["properties"]["steps"])
    assert "warmup" in schemas["RolloutIn"].get("description", "")


# 5 ------------------------------------------------------------------------------------------


def test_deletion_and_activation_reach_another_instance_at_once(db_url, artifact_dir, tmp_path):
    """Two app instances on one database (as two workers): no cache TTL to wait for."""
    from service.adaptations.deltas import pack_delta
    from service.drivers.queries import get_driver
    from service.orm import Adaptation

    settings_ = make_settings(db_url, artifact_dir, tmp_path, cache_ttl_s=3600)
    ev = driver_events(1)[0]
    h = history_json(ev)
    with TestClient(create_app(settings_)) as one, TestClient(create_app(settings_)) as two:
        two.put("/v1/drivers/dana", headers=A)
        assert (
            one.post("/v1/drivers/dana/predict", headers=A, json=h).json()["personalized"] is False
        )
        state = two.app.state.mf  # type: ignore[attr-defined]
        model = state.registry.active
        delta = {n: torch.full_like(p, 0.01) for n, p in model.meta_init.items()}
        data, digest = pack_delta(delta)
        with state.db.writing() as s:
            driver = get_driver(s, fleet_id=state.keys.fleet_id("fleet-a"), driver_id="dana")
            s.add(
                Adaptation(
                    driver_pk=driver.id,
                    artifact_version=model.version,
                    delta=data,
                    delta_sha256=digest,
                    steps=1,
                    events_used=1,
                    validation_events=1,
                    support_loss_before=1.0,
                    support_loss_after=0.5,
                    validation_before=1.0,
                    validation_after=0.5,
                    activated=True,
                    reason="test",
                    duration_s=0.0,
                )
            )
        p = one.post("/v1/drivers/dana/predict", headers=A, json=h).json()
        assert p["personalized"] is True
        assert two.delete("/v1/drivers/dana", headers=A).status_code == 204
        t0 = time.perf_counter()
        p = one.post("/v1/drivers/dana/predict", headers=A, json=h).json()
        assert p["personalized"] is False and time.perf_counter() - t0 < 5
        assert np.isfinite(p["acceleration"])
        assert one.get("/v1/admin/jobs", headers=ADMIN).status_code == 200


# The docs page ------------------------------------------------------------------------------


def test_docs_page_and_its_assets_are_served_locally(sqlite_client: TestClient) -> None:
    import re

    page = sqlite_client.get("/docs")
    assert page.status_code == 200 and "SwaggerUIBundle" in page.text
    assert "cdn" not in page.text.lower() and "https://" not in page.text
    assets = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert len(assets) >= 2
    for url in assets:
        assert url.startswith("/docs/assets/"), url
        r = sqlite_client.get(url)
        assert r.status_code == 200 and len(r.content) > 100, url
    assert "'/openapi.json'" in page.text or '"/openapi.json"' in page.text
    redoc = sqlite_client.get("/redoc")
    assert redoc.status_code == 200 and "https://" not in redoc.text


# Keys: rotation, rate limits, the security matrix ------------------------------------------


def test_a_fleet_may_have_two_keys_at_once_for_rotation(artifact_dir, tmp_path) -> None:
    from service_fixtures import ADMIN_KEY, FLEET_A, FLEET_B, KEY_A, KEY_B

    url = f"sqlite:///{tmp_path / 'service.db'}"
    new_a = "key-a-new-0123456789abcdef"
    keys = f"{FLEET_A}:{KEY_A},{FLEET_B}:{KEY_B},{FLEET_A}:{new_a}"
    s = make_settings(url, artifact_dir, tmp_path).model_copy(
        update={"api_keys": Settings(api_keys=keys, admin_key=ADMIN_KEY).api_keys}
    )
    with TestClient(create_app(s)) as c:
        assert c.put("/v1/drivers/alice", headers=A).status_code == 201
        r = c.get("/v1/drivers/alice", headers={"X-API-Key": new_a})
        assert r.status_code == 200  # the same fleet's driver under its new key
        assert c.get("/v1/drivers/alice", headers={"X-API-Key": KEY_B}).status_code == 404
    with pytest.raises(SettingsError, match="listed twice"):
        Settings(api_keys=f"{FLEET_A}:{KEY_A},{FLEET_B}:{KEY_A}")


def test_each_key_is_rate_limited_with_a_429_problem(artifact_dir, tmp_path) -> None:
    from service_fixtures import B

    url = f"sqlite:///{tmp_path / 'service.db'}"
    with TestClient(
        create_app(make_settings(url, artifact_dir, tmp_path, rate_limit="5/minute"))
    ) as c:
        codes = [c.get("/v1/drivers/x", headers=A).status_code for _ in range(7)]
        assert codes[:5] == [404] * 5 and codes[5:] == [429, 429]
        r = c.get("/v1/drivers/x", headers=A)
        assert r.status_code == 429 and r.headers["content-type"] == PROBLEM
        assert 1 <= int(r.headers["retry-after"]) <= 60
        assert c.get("/v1/drivers/x", headers=B).status_code == 404  # B has its own budget
    with pytest.raises(SettingsError, match="RATE_LIMIT"):
        Settings(rate_limit="lots per hour")


def test_security_matrix_every_route_refuses_other_callers(sqlite_client: TestClient) -> None:
    from service_fixtures import KEY_A, KEY_B

    from bench.reliability.security import matrix

    out = matrix(sqlite_client, key_a=KEY_A, key_b=KEY_B)
    assert out["operations"] >= 20 and out["calls"] == 3 * out["operations"]
    assert out["not_refused"] == [] and out["fleet_a_intact"]


def test_artifacts_register_only_from_the_artifact_directory(artifact_dir, tmp_path) -> None:
    from service_fixtures import tiny_artifact

    url = f"sqlite:///{tmp_path / 'service.db'}"
    outside = tiny_artifact(tmp_path / "elsewhere", seed=4)
    inside = tiny_artifact(tmp_path / "retrained" / "ok", seed=4)
    with TestClient(create_app(make_settings(url, artifact_dir, tmp_path))) as c:
        r = c.post("/v1/admin/models", headers=ADMIN, json={"path": str(outside)})
        assert r.status_code == 422 and "outside the artifact directory" in r.json()["detail"]
        sneaky = str(tmp_path / "retrained" / ".." / "elsewhere")
        assert c.post("/v1/admin/models", headers=ADMIN, json={"path": sneaky}).status_code == 422
        assert c.post("/v1/admin/models", headers=ADMIN, json={"path": str(inside)}).is_success
    s = make_settings(url, artifact_dir, tmp_path, allow_any_artifact_path=True)
    with TestClient(create_app(s)) as c:
        assert c.post("/v1/admin/models", headers=ADMIN, json={"path": str(outside)}).is_success


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_every_artifact_fault_is_refused_at_activation_and_start_up(
    fault: str, artifact_dir: Path, tmp_path: Path
) -> None:
    from service_fixtures import tiny_artifact

    from bench.reliability.artifacts import broken_copy

    url = f"sqlite:///{tmp_path / 'service.db'}"
    good = tiny_artifact(tmp_path / "retrained" / "good", seed=9)
    with TestClient(create_app(make_settings(url, artifact_dir, tmp_path))) as c:
        active = c.get("/readyz").json()["model_version"]
        version = c.post("/v1/admin/models", headers=ADMIN, json={"path": str(good)}).json()[
            "version"
        ]
        shutil.rmtree(good)
        broken_copy(artifact_dir, fault, good)  # the registered path now holds a broken one
        r = c.post(f"/v1/admin/models/{version}/activate", headers=ADMIN)
        assert r.status_code in (404, 409) and r.headers["content-type"] == PROBLEM, r.text
        assert c.get("/readyz").json()["model_version"] == active
        h = history_json(driver_events(1)[0])
        assert c.post("/v1/drivers/x/predict", headers=A, json=h).json()["model_version"] == active
        fresh = tmp_path / "retrained" / "fresh"
        broken_copy(artifact_dir, fault, fresh)
        r = c.post("/v1/admin/models", headers=ADMIN, json={"path": str(fresh)})
        assert r.status_code in (409, 422) and r.headers["content-type"] == PROBLEM, r.text
    start_url = f"sqlite:///{tmp_path / 'fresh.db'}"
    with TestClient(create_app(make_settings(start_url, fresh, tmp_path))) as c:
        ready = c.get("/readyz")
        assert ready.status_code == 503 and "configured artifact refused" in ready.json()["detail"]
        h = history_json(driver_events(1)[0])
        r = c.post("/v1/drivers/x/predict", headers=A, json=h)
        assert r.status_code == 503 and r.headers["content-type"] == PROBLEM


def test_an_adaptation_in_a_worker_process_equals_one_in_process(artifact_dir, tmp_path):
    """The default runs adaptations in a worker process (off the serving process's GIL); one
    on two threads there serves the very same numbers."""
    events = driver_events(8)
    out = {}
    for processes, threads in ((0, 1), (1, 1), (1, 2)):
        url = f"sqlite:///{tmp_path / f'p{processes}-{threads}.db'}"
        s = make_settings(
            url, artifact_dir, tmp_path, adapt_processes=processes, adapt_threads=threads
        )
        with TestClient(create_app(s)) as c:
            c.put("/v1/drivers/alice", headers=A)
            body = {"events": [event_json(e) for e in events]}
            assert c.post("/v1/drivers/alice/events", headers=A, json=body).is_success
            r = c.post("/v1/drivers/alice/adapt", headers=A, json={"wait": True})
            assert r.status_code == 200, r.text
            out[processes, threads] = r.json()
            p = c.post("/v1/drivers/alice/predict", headers=A, json=history_json(events[0]))
            assert p.json()["personalized"] is out[processes, threads]["activated"]
    keys = ("support_loss_before", "support_loss_after", "validation_after", "activated")
    for key in keys:
        assert out[0, 1][key] == pytest.approx(out[1, 1][key], rel=1e-6), key
        assert out[1, 2][key] == out[1, 1][key], key


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.integers(min_value=2, max_value=60).flatmap(
        lambda n: st.lists(_speed, min_size=n, max_size=n)
    ),
    _spacing,
    _speed,
)
def test_any_rollout_stays_within_the_physical_limits(
    sqlite_client: TestClient, leader: list[float], spacing: float, speed: float
) -> None:
    body = {
        "dt": 0.1,
        "leader_speed": leader,
        "initial_spacing": spacing,
        "initial_follower_speed": speed,
    }
    r = sqlite_client.post("/v1/drivers/fuzz/rollout", headers=A, json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert all(-MAX_DECEL <= a <= MAX_ACCEL for a in out["follower_accel"])
    assert all(s >= 0 for s in out["spacing"]) and all(v >= 0 for v in out["follower_speed"])
    for name, (lo, hi) in HEAD_BOUNDS.items():
        assert all(lo <= x <= hi for x in out["idm_params"][name])


@given(st.floats(min_value=0.0, max_value=1000.0, allow_nan=False))
def test_a_spacing_is_accepted_exactly_when_it_is_positive_in_float32(value: float) -> None:
    from service.schemas import History

    body = {"dt": 0.1, "spacing": [value], "follower_speed": [1.0], "leader_speed": [1.0]}
    try:
        History.model_validate(body)
        accepted = True
    except ValueError:
        accepted = False
    assert accepted == bool(np.float32(value) > 0)


def test_workers_starting_together_on_a_fresh_database_all_migrate(db_url: str) -> None:
    """Several workers start at once on an empty database: one migrates, the others wait."""
    from concurrent.futures import ThreadPoolExecutor

    from sqlalchemy import create_engine, text

    from service.db import upgrade

    with ThreadPoolExecutor(4) as pool:
        for f in [pool.submit(upgrade, db_url) for _ in range(4)]:
            f.result()  # raises what a worker's start-up would have
    engine = create_engine(db_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM alembic_version")).scalar() == 1
    engine.dispose()


@pytest.mark.parametrize("path", ["/tmp/a\u0000b", "a\nb", "\u0000"])
def test_a_registration_path_with_control_characters_is_a_422(
    sqlite_client: TestClient, path: str
) -> None:
    """Found by the fuzzer: a NUL in the path was a 500."""
    r = sqlite_client.post("/v1/admin/models", headers=ADMIN, json={"path": path})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM, r.text


def test_apps_starting_together_on_a_fresh_database_all_start(
    db_url: str, artifact_dir: Path, tmp_path: Path
) -> None:
    """Workers start at once: migrations, fleet rows and the artifact row are made once."""
    from concurrent.futures import ThreadPoolExecutor

    from service.startup import build_state

    settings_ = make_settings(db_url, artifact_dir, tmp_path)
    with ThreadPoolExecutor(3) as pool:
        states = [f.result() for f in [pool.submit(build_state, settings_) for _ in range(3)]]
    try:
        assert all(s.registry.active is not None for s in states)
        with states[0].db.reading() as s:
            from service.models.queries import artifact_rows

            assert len(artifact_rows(s)) == 1
    finally:
        for st_ in states:
            if st_.watcher is not None:
                st_.watcher.stop()
            st_.jobs.shutdown(wait=False)
            st_.db.dispose()
