"""Schemathesis against the service's own OpenAPI document, on a real server: every operation,
valid and invalid inputs, a fixed seed and a bounded number of examples per operation.

Counted: server errors (5xx, also from the server's own metrics), rejections that are not
problem documents, accepted answers outside the physical limits, and after the run whether the
database holds exactly the events the accepted uploads acknowledged (nothing stored from a
rejected request).
"""

from __future__ import annotations

import random
import sqlite3
from collections import Counter
from pathlib import Path
from typing import Any

import hypothesis
import hypothesis.errors
import requests
import schemathesis
from hypothesis import HealthCheck, Phase
from schemathesis import GenerationMode
from schemathesis.core.result import Err

from bench.reliability.common import cautious_events, event_json, physical
from bench.reliability.server import ADMIN_KEY, KEY_A

PROBLEM = "application/problem+json"
KNOWN = "fuzz-known"  # a driver that exists, so that deeper paths are reached too
# The admin key reaches every admin route but one: retraining would start trainer processes
# for minutes; it is fuzzed with a fleet key (input handling and the 403).
NOT_AS_ADMIN = {("POST", "/v1/admin/retrain")}


def seed_known_driver(url: str) -> None:
    h = {"X-API-Key": KEY_A}
    requests.put(f"{url}/v1/drivers/{KNOWN}", headers=h, timeout=30).raise_for_status()
    events = cautious_events(4, seed=1, seconds=6.0)
    body = {"events": [event_json(e, f"seed-{i}") for i, e in enumerate(events)]}
    requests.post(f"{url}/v1/drivers/{KNOWN}/events", headers=h, json=body, timeout=30)


SERIES = ("spacing", "follower_speed", "leader_speed", "follower_accel")
DT = 0.1  # the bundled artifact's
MIN_SAMPLES = 12  # past the bundled artifact's window (10) + 1


def steer(body: Any) -> Any:
    """Nudge a generated body towards acceptance (dt of the model, series of one length and
    long enough), so that valid inputs reach the model and its answers get checked."""
    if isinstance(body, list):
        return [steer(b) for b in body]
    if not isinstance(body, dict):
        return body
    out = {k: steer(v) for k, v in body.items()}
    if "dt" in out:
        out["dt"] = DT
    lists = [k for k in SERIES if isinstance(out.get(k), list) and out[k]]
    if lists:
        n = min(len(out[k]) for k in lists)
        for k in lists:
            values = out[k][:n]
            out[k] = (values * (MIN_SAMPLES // n + 1))[: max(n, MIN_SAMPLES)]
    return out


class Fuzzer:
    def __init__(self, url: str, seed: int):
        self.url = url
        self.session = requests.Session()
        self.rng = random.Random(seed)
        self.statuses: Counter[str] = Counter()
        self.per_op: dict[str, Counter[str]] = {}
        self.failures: list[dict[str, Any]] = []
        self.accepted: dict[str, int] = {KNOWN: 4}  # events acknowledged per driver
        self.calls = 0

    def one(self, case: Any, op: Any, mode: GenerationMode) -> None:
        label = f"{op.method.upper()} {op.path}"
        counts = self.per_op.setdefault(label, Counter())
        admin = (
            op.path.startswith("/v1/admin/") and (op.method.upper(), op.path) not in NOT_AS_ADMIN
        )
        key = ADMIN_KEY if admin else KEY_A
        if "driver_id" in (case.path_parameters or {}) and self.rng.random() < 0.5:
            case.path_parameters["driver_id"] = KNOWN
        if mode == GenerationMode.POSITIVE and self.rng.random() < 0.5:
            case.body = steer(case.body)
        sent = {k: v for k, v in (case.headers or {}).items() if k.lower() != "x-api-key"}
        sent["X-API-Key"] = key
        try:
            r = case.call(base_url=self.url, session=self.session, headers=sent, timeout=60)
        except requests.RequestException as e:
            self.failures.append({"op": label, "error": f"{type(e).__name__}: {e}"[:300]})
            return
        self.calls += 1
        code = str(r.status_code)
        self.statuses[code[0] + "xx"] += 1
        counts[code] += 1
        ctype = r.headers.get("content-type") or [""]
        problem = (ctype[0] if isinstance(ctype, list) else ctype).startswith(PROBLEM)
        served = op.path.endswith(("/predict", "/batch", "/rollout"))
        if r.status_code >= 500:
            self.failures.append({"op": label, "status": code, "body": r.text[:300]})
        elif r.status_code >= 400 and not problem:
            self.failures.append({"op": label, "status": code, "why": "not problem+json"})
        elif r.status_code == 200 and served and not physical(r.json()):
            self.failures.append({"op": label, "why": "outside physical limits"})
        driver = str((case.path_parameters or {}).get("driver_id"))
        if op.method.upper() == "POST" and op.path.endswith("/events") and code == "201":
            self.accepted[driver] = self.accepted.get(driver, 0) + r.json()["accepted"]
        if op.method.upper() == "DELETE" and code == "204":
            self.accepted.pop(driver, None)

    def operation(self, op: Any, mode: GenerationMode, examples: int, seed: int) -> None:
        @hypothesis.settings(
            max_examples=examples,
            database=None,
            deadline=None,
            phases=[Phase.generate],
            suppress_health_check=list(HealthCheck),
            print_blob=False,
        )
        @hypothesis.seed(seed)
        @hypothesis.given(case=op.as_strategy(generation_mode=mode))
        def fuzz(case: Any) -> None:
            self.one(case, op, mode)

        try:
            fuzz()
        except hypothesis.errors.Unsatisfiable:  # e.g. no invalid input for GET /healthz
            label = f"{op.method.upper()} {op.path}"
            self.per_op.setdefault(label, Counter())[f"no {mode.value} input"] += 1


def run(url: str, *, db: Path | None, examples: int, seed: int = 0) -> dict[str, Any]:
    seed_known_driver(url)
    schema = schemathesis.openapi.from_url(f"{url}/openapi.json")
    f = Fuzzer(url, seed)
    for result in schema.get_all_operations():
        if isinstance(result, Err):  # an operation schemathesis cannot read: reported
            f.failures.append({"op": "?", "why": f"unreadable operation: {result.err()}"})
            continue
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            f.operation(result.ok(), mode, examples, seed)
    stored = None
    if db is not None:
        with sqlite3.connect(db) as conn:
            stored = {
                d: n
                for d, n in conn.execute(
                    "SELECT d.external_id, count(e.id) FROM drivers d JOIN fleets f "
                    "ON f.id = d.fleet_id LEFT JOIN events e ON e.driver_pk = d.id "
                    "WHERE f.name = 'fleet-a' GROUP BY d.external_id"
                )
                if n
            }
    expected = {d: n for d, n in f.accepted.items() if n}
    return {
        "operations": len(f.per_op),
        "examples_per_operation_and_mode": examples,
        "seed": seed,
        "calls": f.calls,
        "by_class": dict(f.statuses),
        "server_errors": f.statuses.get("5xx", 0),
        "failures": f.failures[:50],
        "failure_count": len(f.failures),
        "stored_matches_acknowledged": stored == expected if stored is not None else None,
        "events_stored": sum(stored.values()) if stored else 0,
        "per_operation": {k: dict(v) for k, v in sorted(f.per_op.items())},
    }
