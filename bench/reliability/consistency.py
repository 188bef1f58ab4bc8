"""Cross-worker consistency: a deletion or an activation made through one worker or instance,
then the next request on every instance (a new connection each time, so any worker may take
it): is the answer stale? And what the per-request check costs."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench.reliability.common import cautious_events, event_json, history_json
from bench.reliability.server import ADMIN_KEY, KEY_A

A = {"X-API-Key": KEY_A}


def _fresh(url: str, path: str, body: dict[str, Any]) -> httpx.Response:
    with httpx.Client(base_url=url, headers=A, timeout=60) as c:  # a new connection
        return c.post(path, json=body)


def _activating_events(url: str, seed: int) -> dict[str, Any]:
    """Events whose adaptation gets activated (the delta helps on the held-out ones)."""
    with httpx.Client(base_url=url, headers=A, timeout=120) as c:
        for s in range(seed, seed + 20):
            events = cautious_events(16, seed=s)
            upload = {"events": [event_json(e, f"e{i}") for i, e in enumerate(events)]}
            c.delete("/v1/drivers/probe-seed")
            c.put("/v1/drivers/probe-seed").raise_for_status()
            c.post("/v1/drivers/probe-seed/events", json=upload).raise_for_status()
            if c.post("/v1/drivers/probe-seed/adapt", json={"wait": True}).json()["activated"]:
                c.delete("/v1/drivers/probe-seed")
                return upload
    raise RuntimeError("no adaptation was activated in 20 seeds")


def run(urls: list[str], *, tries: int, seed: int) -> dict[str, Any]:
    """Cycles of adapt (expect personalised), delete (expect not), re-create with the same
    events (expect not: a new driver has no delta), each checked on every instance."""
    upload = _activating_events(urls[0], seed)
    probe = history_json(cautious_events(1, seed=seed + 7)[0])
    checks = stale = cycles = not_activated = 0
    stale_cases: list[dict[str, Any]] = []
    started = time.perf_counter()

    def check(expect: bool, what: str) -> None:
        nonlocal checks, stale
        for url in urls:
            r = _fresh(url, "/v1/drivers/dana/predict", probe)
            checks += 1
            got = r.status_code == 200 and r.json()["personalized"]
            if r.status_code != 200 or got != expect:
                stale += 1
                stale_cases.append({"after": what, "url": url, "status": r.status_code})

    mutate = httpx.Client(base_url=urls[0], headers=A, timeout=120)
    with mutate:
        mutate.delete("/v1/drivers/dana")
        mutate.put("/v1/drivers/dana").raise_for_status()
        mutate.post("/v1/drivers/dana/events", json=upload).raise_for_status()
        while checks < tries:
            cycles += 1
            m = httpx.Client(base_url=urls[cycles % len(urls)], headers=A, timeout=120)
            with m:
                r = m.post("/v1/drivers/dana/adapt", json={"wait": True})
                r.raise_for_status()
                if r.json()["activated"]:
                    check(True, "activation")
                else:
                    not_activated += 1
                    check(False, "adaptation not activated")
                assert m.delete("/v1/drivers/dana").status_code == 204
                check(False, "deletion")
                m.put("/v1/drivers/dana").raise_for_status()
                m.post("/v1/drivers/dana/events", json=upload).raise_for_status()
                check(False, "re-creation")
    return {
        "instances": len(urls),
        "checks": checks,
        "stale": stale,
        "cycles": cycles,
        "adaptations_not_activated": not_activated,
        "stale_cases": stale_cases[:20],
        "seconds": round(time.perf_counter() - started, 1),
    }


def predict_cost(url: str, *, n: int, seed: int) -> dict[str, Any]:
    """Sequential predictions of one driver with a delta on one keep-alive connection:
    the median and p99 latency as seen by the client (compare strict and ttl servers)."""
    events = cautious_events(16, seed=seed)
    probe = history_json(events[0])
    with httpx.Client(base_url=url, headers=A, timeout=60) as c:
        c.put("/v1/drivers/cost")
        c.post(
            "/v1/drivers/cost/events",
            json={"events": [event_json(e, f"e{i}") for i, e in enumerate(events)]},
        )
        c.post("/v1/drivers/cost/adapt", json={"wait": True})
        for _ in range(20):
            personalized = c.post("/v1/drivers/cost/predict", json=probe).json()["personalized"]
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            c.post("/v1/drivers/cost/predict", json=probe).raise_for_status()
            times.append(time.perf_counter() - t0)
    a = np.asarray(times) * 1e3
    return {
        "n": n,
        "personalized": personalized,
        "p50_ms": round(float(np.median(a)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
    }


def switches(urls: list[str], *, cycles: int, second: Path, seed: int) -> dict[str, Any]:
    """Artifact switches made through one instance (round robin), each followed by two
    predictions on a new connection to every instance: is the answer from the model just
    activated? The watcher's interval (10 s) is far longer than the next request comes."""
    probe = history_json(cautious_events(1, seed=seed)[0])
    admin = {"X-API-Key": ADMIN_KEY}
    with httpx.Client(base_url=urls[0], headers=admin, timeout=60) as c:
        first = c.get("/v1/models/active", headers=A).json()["version"]
        r = c.post("/v1/admin/models", json={"path": str(second)})
        r.raise_for_status()
        other = r.json()["version"]
    versions = [first, other]
    checks = stale = 0
    cases: list[dict[str, Any]] = []
    started = time.perf_counter()
    for i in range(cycles):
        target = versions[(i + 1) % 2]
        with httpx.Client(base_url=urls[i % len(urls)], headers=admin, timeout=60) as c:
            c.post(f"/v1/admin/models/{target}/activate").raise_for_status()
        for url in urls:
            for _ in range(2):
                r = _fresh(url, "/v1/drivers/switch-probe/predict", probe)
                checks += 1
                if r.status_code != 200 or r.json()["model_version"] != target:
                    stale += 1
                    cases.append({"cycle": i, "url": url, "status": r.status_code})
    with httpx.Client(base_url=urls[0], headers=admin, timeout=60) as c:  # as it was
        c.post(f"/v1/admin/models/{first}/activate").raise_for_status()
    return {
        "switches": cycles,
        "checks": checks,
        "stale": stale,
        "stale_cases": cases[:20],
        "seconds": round(time.perf_counter() - started, 1),
    }


def lookup_cost(url: str, *, n: int) -> dict[str, Any]:
    """What the per-request read costs in-process (the database the servers used, a driver
    with an active delta): the one statement every prediction runs (active model version +
    the driver's delta id), the version alone, and the former ORM-built delta-id query."""
    from bench.reliability.common import Store
    from service.adaptations.queries import active_adaptation_id
    from service.db import Database
    from service.lookup import Lookup

    rows = Store(url).rows(
        "SELECT d.fleet_id, d.external_id, a.artifact_version FROM adaptations a "
        "JOIN drivers d ON d.id = a.driver_pk JOIN artifacts r ON r.version = a.artifact_version "
        "WHERE a.activated AND r.active ORDER BY a.id DESC LIMIT 1"
    )
    if not rows:
        return {"skipped": "no driver with an active delta"}
    fleet_id, driver_id, version = rows[0]
    db = Database(url)
    lookup = Lookup(db)

    def former() -> int | None:
        with db.engine.connect() as conn:
            return active_adaptation_id(
                conn, fleet_id=fleet_id, driver_id=driver_id, version=version
            )

    calls = {
        "version_and_delta_id": lambda: lookup.current(
            fleet_id=fleet_id, driver_id=driver_id, version=version
        ),
        "version_only": lookup.active_version,
        "former_delta_id_only": former,
    }
    out: dict[str, Any] = {"n": n}
    try:
        assert lookup.current(fleet_id=fleet_id, driver_id=driver_id, version=version)[1]
        for name, call in calls.items():
            for _ in range(20):
                call()
            times = []
            for _ in range(n):
                t0 = time.perf_counter()
                call()
                times.append(time.perf_counter() - t0)
            a = np.asarray(times) * 1e6
            out[name] = {
                "p50_us": round(float(np.median(a)), 1),
                "p99_us": round(float(np.percentile(a, 99)), 1),
            }
    finally:
        db.dispose()
    return out
