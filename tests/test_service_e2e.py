"""The real server (uvicorn on a free port) driven over HTTP, as a fleet backend would."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from service_fixtures import event_json

from metafollower.idm import IDMParams
from metafollower.synthetic import generate
from service.config import DEFAULT_ARTIFACT
from service.devserver import running_server

KEY = "e2e-fleet-key-0123456789"
HEADERS = {"X-API-Key": KEY}
# A driver unlike the population: long headway, large minimum gap, gentle acceleration.
CAUTIOUS = IDMParams(v0=26.0, T=2.4, s0=5.0, a=0.7, b=1.2)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    db = tmp_path_factory.mktemp("e2e") / "service.db"
    env = {
        "METAFOLLOWER_DATABASE_URL": f"sqlite:///{db}",
        "METAFOLLOWER_ARTIFACT": str(DEFAULT_ARTIFACT),
        "METAFOLLOWER_API_KEYS": f"e2e:{KEY}",
        "METAFOLLOWER_LOG_LEVEL": "WARNING",
    }
    with running_server(env) as (url, _pid):
        yield url


def _rollout_mse(client: httpx.Client, driver: str, ev) -> tuple[float, bool]:
    warm = 10
    body = {
        "dt": ev.dt,
        "leader_speed": ev.leader_speed[warm - 1 :].tolist(),
        "warmup": {
            "dt": ev.dt,
            "spacing": ev.spacing[:warm].tolist(),
            "follower_speed": ev.follower_speed[:warm].tolist(),
            "leader_speed": ev.leader_speed[:warm].tolist(),
        },
    }
    r = client.post(f"/v1/drivers/{driver}/rollout", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    sim = np.asarray(out["spacing"])
    return float(np.mean((sim - ev.spacing[warm - 1 :]) ** 2)), out["personalized"]


def test_personalisation_over_http_beats_the_population_model(server: str) -> None:
    events = generate(drivers=1, events_per_driver=24, seed=21, driver=CAUTIOUS)
    history, held_out = events[:16], events[16:]
    with httpx.Client(base_url=server, headers=HEADERS, timeout=60) as client:
        assert (
            client.put("/v1/drivers/cautious", json={"metadata": {"note": "e2e"}}).status_code
            == 201
        )
        r = client.post(
            "/v1/drivers/cautious/events", json={"events": [event_json(e) for e in history]}
        )
        assert r.status_code == 201 and r.json()["accepted"] == 16
        population = [_rollout_mse(client, "cautious", ev) for ev in held_out]
        assert not any(p for _, p in population)
        r = client.post("/v1/drivers/cautious/adapt", json={"wait": True})
        assert r.status_code == 200, r.text
        assert r.json()["activated"], r.json()
        personal = [_rollout_mse(client, "cautious", ev) for ev in held_out]
        assert all(p for _, p in personal)
        before = np.mean([m for m, _ in population])
        after = np.mean([m for m, _ in personal])
        assert after < before, (before, after)


def test_concurrent_writers_never_see_database_locked(server: str) -> None:
    events = generate(drivers=1, events_per_driver=4, seed=5, seconds=3.0)

    def one_driver(i: int) -> list[int]:
        with httpx.Client(base_url=server, headers=HEADERS, timeout=60) as client:
            codes = [client.put(f"/v1/drivers/load-{i}").status_code]
            for ev in events:
                body = {"events": [event_json(ev, event_id=f"{ev.event_id}-{i}")]}
                codes.append(client.post(f"/v1/drivers/load-{i}/events", json=body).status_code)
            codes.append(
                client.put(f"/v1/drivers/load-{i}", json={"metadata": {"i": i}}).status_code
            )
            return codes

    with ThreadPoolExecutor(max_workers=16) as pool:
        results = list(pool.map(one_driver, range(32)))
    for codes in results:
        assert codes == [201, 201, 201, 201, 201, 200], codes
