"""The security matrix: every operation of the OpenAPI document with no key, a wrong key,
another fleet's key, and the admin routes with a fleet key. Works over any httpx.Client (a
real server's, or FastAPI's TestClient)."""

from __future__ import annotations

import time
from typing import Any

import httpx

from metafollower.synthetic import generate

PROBLEM = "application/problem+json"
WRONG_KEY = "not-a-key-of-anyone-0123"


def _event(ev: Any, event_id: str) -> dict[str, Any]:
    return {
        "event_id": event_id,
        "dt": ev.dt,
        "spacing": ev.spacing.round(4).tolist(),
        "follower_speed": ev.follower_speed.round(4).tolist(),
        "leader_speed": ev.leader_speed.round(4).tolist(),
    }


def _history(ev: Any, n: int = 10) -> dict[str, Any]:
    return {
        "dt": ev.dt,
        "spacing": ev.spacing[:n].tolist(),
        "follower_speed": ev.follower_speed[:n].tolist(),
        "leader_speed": ev.leader_speed[:n].tolist(),
    }


def seed_fleet_a(client: httpx.Client, key_a: str, driver: str = "alice") -> dict[str, Any]:
    """Fleet A's driver with events and a job, what the other callers must not reach."""
    h = {"X-API-Key": key_a}
    events = generate(drivers=1, events_per_driver=8, seed=11, seconds=6.0)
    client.put(f"/v1/drivers/{driver}", headers=h, json={"metadata": {"owner": "A"}})
    client.post(
        f"/v1/drivers/{driver}/events",
        headers=h,
        json={"events": [_event(e, f"a-{i}") for i, e in enumerate(events)]},
    ).raise_for_status()
    job = client.post(f"/v1/drivers/{driver}/adapt", headers=h, json={"wait": False}).json()
    for _ in range(600):
        if client.get(f"/v1/jobs/{job['job_id']}", headers=h).json()["status"] in (
            "succeeded",
            "failed",
        ):
            break
        time.sleep(0.05)
    version = client.get("/v1/models/active", headers=h).json()["version"]
    return {
        "driver_id": driver,
        "job_id": job["job_id"],
        "version": version,
        "history": _history(events[0]),
        "event": _event(events[0], "b-0"),
        "events_before": client.get(f"/v1/drivers/{driver}", headers=h).json()["event_count"],
    }


def _body(path: str, method: str, seed: dict[str, Any]) -> dict[str, Any] | None:
    if method not in ("post", "put"):
        return None
    if path.endswith("/events"):
        return {"events": [seed["event"]]}
    if path.endswith("/predict"):
        return seed["history"]
    if path.endswith("/predict/batch"):
        return {"histories": [seed["history"]]}
    if path.endswith("/rollout"):
        return {"dt": 0.1, "leader_speed": [10.0] * 20, "warmup": seed["history"]}
    if path.endswith("/adapt"):
        return {"wait": True}
    if path == "/v1/admin/models":
        return {"path": "/nonexistent"}
    if path == "/v1/admin/retrain":
        return {"quick": True, "meta_iters": 0, "pretrain_iters": 0}
    return {}


def matrix(
    client: httpx.Client,
    *,
    key_a: str,
    key_b: str,
    openapi: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Each operation × caller → (status, verdict). A cell is refused when the caller got
    none of fleet A's data and changed nothing of it."""
    doc = openapi or client.get("/openapi.json").json()
    seed = seed_fleet_a(client, key_a)
    a = {"X-API-Key": key_a}
    personal_a = client.post(
        f"/v1/drivers/{seed['driver_id']}/predict", headers=a, json=seed["history"]
    ).json()["personalized"]
    cells: list[dict[str, Any]] = []
    callers = {"none": {}, "wrong key": {"X-API-Key": WRONG_KEY}, "fleet B": {"X-API-Key": key_b}}
    operations = [
        (path, method)
        for path, ops in sorted(doc["paths"].items())
        if path.startswith("/v1/")
        for method in ops
    ]
    # Fleet B's PUT creates B's own driver of that name: last, so that every other call of
    # B's looks for A's driver.
    operations.sort(key=lambda op: op == ("/v1/drivers/{driver_id}", "put"))
    for path, method in operations:
        url = (
            path.replace("{driver_id}", seed["driver_id"])
            .replace("{job_id}", seed["job_id"])
            .replace("{version}", seed["version"])
        )
        body = _body(path, method, seed)
        for caller, headers in callers.items():
            r = client.request(method.upper(), url, headers=headers, json=body)
            cells.append(_verdict(path, method, caller, r, admin=path.startswith("/v1/admin/")))
    # After every call above: fleet A's driver is untouched.
    driver = client.get(f"/v1/drivers/{seed['driver_id']}", headers=a)
    intact = (
        driver.status_code == 200
        and driver.json()["event_count"] == seed["events_before"]
        and driver.json()["metadata"] == {"owner": "A"}
        and client.post(
            f"/v1/drivers/{seed['driver_id']}/predict", headers=a, json=seed["history"]
        ).json()["personalized"]
        == personal_a
    )
    refused = sum(c["refused"] for c in cells)
    return {
        "cells": cells,
        "operations": len({(c["path"], c["method"]) for c in cells}),
        "calls": len(cells),
        "refused": refused,
        "not_refused": [c for c in cells if not c["refused"]],
        "fleet_a_intact": intact,
        "fleet_a_personalized": personal_a,
    }


def _verdict(path: str, method: str, caller: str, r: httpx.Response, *, admin: bool) -> dict:
    status = r.status_code
    problem = r.headers.get("content-type", "").startswith(PROBLEM)
    if caller in ("none", "wrong key"):
        refused = status == 401 or (admin and status == 403)
        refused = refused and problem
    elif admin:
        refused = status == 403 and problem
    elif path in ("/v1/models", "/v1/models/active"):
        refused = status == 200  # shared: the artifacts every fleet is served
    elif method == "put" and path == "/v1/drivers/{driver_id}":
        # Fleet B's own driver of that name: created apart, A's stays as it was (checked after).
        refused = status in (200, 201) and r.json().get("metadata") == {}
    elif path.endswith(("/predict", "/predict/batch", "/rollout")):
        # Fleet B does not have this driver: served the population model, never A's delta.
        out = r.json() if status == 200 else {}
        preds = out.get("predictions", [out])
        refused = status == 200 and not any(p.get("personalized") for p in preds)
    elif method == "post" and path.endswith("/events"):
        refused = status == 404 and problem
    else:
        refused = status == 404 and problem
    return {"path": path, "method": method, "caller": caller, "status": status, "refused": refused}
