"""Personalisation through the HTTP API on real held-out drivers (fold 0's test vehicles).

The service runs with the fold-0 artifact, meta-trained without these vehicles. Each driver's
support events (its earliest third) are posted, the driver is adapted, and every query event
is rolled out from its observed first second, personalised and with the population model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench.common import fresh_sqlite, server
from metafollower.events import Event, group_by_driver, read_events
from trainer.evaluate import vehicle_folds
from trainer.training import split_support_query

WARMUP = 10
POPULATION = "population-reference"  # a driver id never created: served by the meta-init


def _event_body(ev: Event) -> dict[str, Any]:
    return {
        "event_id": ev.event_id,
        "dt": ev.dt,
        "spacing": ev.spacing.tolist(),
        "follower_speed": ev.follower_speed.tolist(),
        "leader_speed": ev.leader_speed.tolist(),
        "follower_accel": np.clip(ev.follower_accel, -30, 30).tolist(),
    }


def _rollout_mse(client: httpx.Client, driver: str, ev: Event) -> tuple[float, bool]:
    body = {
        "dt": ev.dt,
        "leader_speed": ev.leader_speed[WARMUP - 1 :].tolist(),
        "warmup": {
            "dt": ev.dt,
            "spacing": ev.spacing[:WARMUP].tolist(),
            "follower_speed": ev.follower_speed[:WARMUP].tolist(),
            "leader_speed": ev.leader_speed[:WARMUP].tolist(),
        },
    }
    r = client.post(f"/v1/drivers/{driver}/rollout", json=body)
    r.raise_for_status()
    out = r.json()
    sim = np.asarray(out["spacing"])
    return float(np.mean((sim[1:] - ev.spacing[WARMUP:]) ** 2)), out["personalized"]


def run(events_path: Path, *, artifact: Path, work: Path, seed: int) -> dict[str, Any]:
    events = read_events(events_path)
    split = vehicle_folds(group_by_driver(events), 5, seed=seed)[0]
    db = work / "bench-api.db"
    fresh_sqlite(db)
    rows = []
    with (
        server(db, env={"METAFOLLOWER_ARTIFACT": str(artifact)}) as (url, _),
        httpx.Client(base_url=url, timeout=120) as c,
    ):
        for driver in sorted(split.test):
            support, query = split_support_query(split.test[driver])
            c.put(f"/v1/drivers/{driver}").raise_for_status()
            for lo in range(0, len(support), 100):
                c.post(
                    f"/v1/drivers/{driver}/events",
                    json={"events": [_event_body(e) for e in support[lo : lo + 100]]},
                ).raise_for_status()
            adapt = c.post(f"/v1/drivers/{driver}/adapt", json={"wait": True}).json()
            personal = [_rollout_mse(c, driver, ev) for ev in query]
            population = [_rollout_mse(c, POPULATION, ev)[0] for ev in query]
            rows.append(
                {
                    "driver": driver,
                    "support_events": len(support),
                    "query_events": len(query),
                    "activated": adapt["activated"],
                    "reason": adapt["reason"],
                    "adapt_seconds": adapt["duration_s"],
                    "population_mse": float(np.mean(population)),
                    "personalized_mse": float(np.mean([m for m, _ in personal])),
                    "served_personalized": bool(all(p for _, p in personal)),
                }
            )
    pop = np.array([r["population_mse"] for r in rows])
    per = np.array([r["personalized_mse"] for r in rows])
    weights = np.array([r["query_events"] for r in rows])
    return {
        "fold": {"test_vehicles": split.test_vehicles},
        "per_driver": rows,
        "population_mse": float(np.average(pop, weights=weights)),
        "personalized_mse": float(np.average(per, weights=weights)),
        "drivers_improved": int((per < pop).sum()),
        "drivers_activated": int(sum(r["activated"] for r in rows)),
    }
