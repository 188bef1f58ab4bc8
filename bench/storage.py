"""Service memory and storage: bytes per delta and per event, RSS with 10,000 drivers' deltas."""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import httpx
import torch
from sqlalchemy import insert

from bench.common import ROOT, fresh_sqlite, rss_bytes, server
from metafollower.adapt import adapted_names
from metafollower.artifact import load_artifact
from metafollower.synthetic import generate
from service.adaptations.deltas import pack_delta
from service.config import DEFAULT_ARTIFACT
from service.db import Database, upgrade
from service.drivers.queries import ensure_fleets, upsert_driver
from service.events.queries import prepare_event
from service.events.service import add_events
from service.orm import Adaptation, Driver

EXAMPLES = ROOT / "examples"


def run(*, work: Path, drivers: int, quick: bool) -> dict[str, Any]:
    art = load_artifact(DEFAULT_ARTIFACT)
    moved = set(adapted_names(art.model, art.adapt_config.scope))
    delta = {  # what the artifact's inner loop moves (the head bias: 6 floats), all of it
        n: torch.randn_like(p) * 1e-3 for n, p in art.model.named_parameters() if n in moved
    }
    delta_bytes, digest = pack_delta(delta)
    db_path = work / "bench-storage.db"
    fresh_sqlite(db_path)
    url = f"sqlite:///{db_path}"
    upgrade(url)
    db = Database(url)
    with db.writing() as s:
        fleet_id = ensure_fleets(s, ["default"])["default"]
    empty_size = db_path.stat().st_size
    events = generate(drivers=1, events_per_driver=200, seed=3)
    with db.writing() as s:
        driver, _ = upsert_driver(s, fleet_id=fleet_id, driver_id="events-only", metadata=None)
        prepared = [
            prepare_event(
                event_id=e.event_id,
                dt=e.dt,
                spacing=e.spacing.tolist(),
                follower_speed=e.follower_speed.tolist(),
                leader_speed=e.leader_speed.tolist(),
                follower_accel=None,
            )
            for e in events
        ]
        add_events(s, driver=driver, events=prepared)
    db.engine.dispose()
    _checkpoint(db_path)
    per_event = (db_path.stat().st_size - empty_size) / len(events)
    before_deltas = db_path.stat().st_size
    db = Database(url)
    with db.writing() as s:
        s.execute(
            insert(Driver),
            [
                {"fleet_id": fleet_id, "external_id": f"d{i:05d}", "meta": {}}
                for i in range(drivers)
            ],
        )
    with db.writing() as s:
        ids = [d.id for d in s.query(Driver).filter(Driver.external_id.like("d%")).all()]
        s.execute(
            insert(Adaptation),
            [
                {
                    "driver_pk": pk,
                    "artifact_version": art.version,
                    "delta": delta_bytes,
                    "delta_sha256": digest,
                    "steps": 5,
                    "events_used": 10,
                    "validation_events": 3,
                    "support_loss_before": 1.0,
                    "support_loss_after": 0.5,
                    "validation_before": 1.0,
                    "validation_after": 0.8,
                    "activated": True,
                    "reason": "bench",
                    "duration_s": 0.1,
                }
                for pk in ids
            ],
        )
    db.engine.dispose()
    _checkpoint(db_path)
    per_delta_db = (db_path.stat().st_size - before_deltas) / drivers
    history = json.loads((EXAMPLES / "history.json").read_text())
    touched = 200 if quick else 2000
    with (
        server(db_path, env={"METAFOLLOWER_ARTIFACT": str(DEFAULT_ARTIFACT)}) as (url_http, pid),
        httpx.Client(base_url=url_http, timeout=30) as c,
    ):
        idle = rss_bytes(pid)
        for name in random.Random(0).sample(range(drivers), touched):
            r = c.post(f"/v1/drivers/d{name:05d}/predict", json=history)
            assert r.json()["personalized"], r.text
        busy = rss_bytes(pid)
    return {
        "delta_bytes": len(delta_bytes),
        "delta_db_bytes_per_driver": per_delta_db,
        "event_samples": len(events[0]),
        "event_payload_bytes": 4 * 4 * len(events[0]),
        "event_db_bytes": per_event,
        "drivers_with_deltas": drivers,
        "db_file_bytes": db_path.stat().st_size,
        "service_rss_idle_bytes": idle,
        "service_rss_after_bytes": busy,
        "drivers_served": touched,
    }


def _checkpoint(db_path: Path) -> None:
    """Fold the WAL into the main file so that file sizes are comparable."""
    import sqlite3

    con = sqlite3.connect(db_path)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
