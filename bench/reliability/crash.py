"""SIGKILL in the middle of writes; restart on the same database; check what survived.

Four cases: concurrent event uploads, adaptations (inline and as jobs), an artifact switch,
a retraining job. After each kill: SQLite's integrity and foreign-key checks, no half-written
row, every acknowledged write present, no job left pending or running, and each driver served
the delta it had (or the one being written when the kill came).
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import httpx

from bench.reliability.common import Store, cautious_events, event_json, history_json
from bench.reliability.server import ADMIN_KEY, KEY_A, Server, base_env

A = {"X-API-Key": KEY_A}
ADMIN = {"X-API-Key": ADMIN_KEY}


def _until_killed(
    server: Server,
    rng: random.Random,
    work: Callable[[threading.Event], None],
    *,
    threads: int,
    after: tuple[float, float],
    first_ack: threading.Event | None = None,
) -> float:
    """Run `work` in threads, SIGKILL the server after a random delay, join the threads.

    With `first_ack`, the delay counts from the first acknowledged write (at most 60 s
    wait): on a loaded machine the writers' first requests can take longer than the delay,
    and a kill before any acknowledgement tests nothing."""
    stop = threading.Event()
    pool = [threading.Thread(target=work, args=(stop,), daemon=True) for _ in range(threads)]
    for t in pool:
        t.start()
    if first_ack is not None:
        first_ack.wait(timeout=60)
    delay = rng.uniform(*after)
    time.sleep(delay)
    server.kill()
    stop.set()
    for t in pool:
        t.join(timeout=60)
    return delay


def uploads(work: Path, db: Store, *, kills: int, seed: int) -> dict[str, Any]:
    """16 writers upload events (2 per request) to their own drivers; kill; check."""
    server = Server(base_env(db.url, work), work / f"crash-uploads-{db.kind}.log")
    rng = random.Random(seed)
    template = cautious_events(4, seed=seed, seconds=6.0)
    acked: set[tuple[str, str]] = set()
    lock = threading.Lock()
    restarts, rounds = [], []
    server.start()
    counter = iter(range(10**9))
    for k in range(kills):
        first_ack = threading.Event()

        def writer(
            stop: threading.Event, k: int = k, first_ack: threading.Event = first_ack
        ) -> None:
            w = next(counter)
            driver = f"w{w}"
            with httpx.Client(base_url=server.url, headers=A, timeout=10) as c:
                try:
                    c.put(f"/v1/drivers/{driver}")
                    i = 0
                    while not stop.is_set():
                        ids = [f"k{k}-{i}-{j}" for j in range(2)]
                        body = {"events": [event_json(template[j], ids[j]) for j in range(2)]}
                        r = c.post(f"/v1/drivers/{driver}/events", json=body)
                        if r.status_code == 201:
                            with lock:
                                acked.update((driver, e) for e in ids)
                            first_ack.set()
                        i += 1
                except httpx.TransportError:
                    return

        delay = _until_killed(
            server, rng, writer, threads=16, after=(0.5, 2.0), first_ack=first_ack
        )
        restarts.append(server.start())
        checks = db.checks()
        lost = len(acked - db.event_ids())
        rounds.append(
            {"killed_after_s": round(delay, 2), "acked": len(acked), "lost": lost, **checks}
        )
    server.stop()
    return _summary("concurrent event uploads (16 writers)", rounds, restarts, acked=len(acked))


def _setup_drivers(server: Server, n: int, seed: int) -> dict[str, bool]:
    """Drivers with 16 events each, adapted once: which got an activated delta."""
    activated = {}
    with httpx.Client(base_url=server.url, headers=A, timeout=120) as c:
        for d in range(n):
            driver = f"adapt{d}"
            events = cautious_events(16, seed=seed + d)
            c.put(f"/v1/drivers/{driver}").raise_for_status()
            body = {"events": [event_json(e, f"e{i}") for i, e in enumerate(events)]}
            c.post(f"/v1/drivers/{driver}/events", json=body).raise_for_status()
            r = c.post(f"/v1/drivers/{driver}/adapt", json={"wait": True})
            r.raise_for_status()
            activated[driver] = r.json()["activated"]
    return activated


def adaptations(work: Path, db: Store, *, kills: int, seed: int) -> dict[str, Any]:
    """Adaptations inline and as jobs, while more events arrive; kill; check each driver is
    still served a delta if it had one acknowledged, and no job is left running."""
    server = Server(base_env(db.url, work), work / f"crash-adapt-{db.kind}.log")
    rng = random.Random(seed)
    server.start()
    drivers = _setup_drivers(server, 4, seed)
    probe = history_json(cautious_events(1, seed=seed + 99)[0])
    extra = cautious_events(2, seed=seed + 50)
    restarts, rounds = [], []
    interrupted_total = 0
    counter = iter(range(10**9))
    for k in range(kills):

        def adapter(stop: threading.Event, k: int = k) -> None:
            w = next(counter)
            driver = f"adapt{w % len(drivers)}"
            with httpx.Client(base_url=server.url, headers=A, timeout=60) as c:
                try:
                    i = 0
                    while not stop.is_set():
                        ids = [f"x{k}-{w}-{i}-{j}" for j in range(2)]
                        body = {"events": [event_json(extra[j], ids[j]) for j in range(2)]}
                        c.post(f"/v1/drivers/{driver}/events", json=body)
                        r = c.post(f"/v1/drivers/{driver}/adapt", json={"wait": i % 2 == 0})
                        if r.status_code == 200 and r.json()["activated"]:
                            drivers[driver] = True
                        i += 1
                except httpx.TransportError:
                    return

        delay = _until_killed(server, rng, adapter, threads=4, after=(0.5, 3.0))
        unfinished_before = db.checks()["unfinished_jobs"]
        restarts.append(server.start())
        checks = db.checks()
        interrupted = db.scalar("SELECT count(*) FROM jobs WHERE error LIKE 'interrupted%'")
        interrupted_total = interrupted
        regressed = []
        with httpx.Client(base_url=server.url, headers=A, timeout=30) as c:
            for driver, had in drivers.items():
                p = c.post(f"/v1/drivers/{driver}/predict", json=probe)
                if p.status_code != 200 or (had and not p.json()["personalized"]):
                    regressed.append(driver)
        rounds.append(
            {
                "killed_after_s": round(delay, 2),
                "jobs_unfinished_at_kill": unfinished_before,
                "drivers_not_served_their_delta": len(regressed),
                "lost": len(regressed),
                **checks,
            }
        )
    server.stop()
    out = _summary("adaptations (inline and jobs, 4 clients)", rounds, restarts)
    out["jobs_marked_interrupted"] = interrupted_total
    out["drivers_with_delta"] = sum(drivers.values())
    return out


def _second_artifact(work: Path, seed: int) -> Path:
    import torch

    from metafollower.adapt import AdaptConfig
    from metafollower.artifact import DataSummary, load_artifact, save_artifact
    from metafollower.model import CarFollower
    from service.config import DEFAULT_ARTIFACT

    path = work / "artifacts" / f"second-{seed}"
    if path.exists():
        return path
    base = load_artifact(DEFAULT_ARTIFACT)
    torch.manual_seed(seed)
    model = CarFollower(base.config)
    save_artifact(
        path,
        model,
        AdaptConfig(),
        data=DataSummary.of([], source="none: random weights for the reliability harness"),
        training={},
    )
    return path


def artifact_switch(work: Path, db: Store, *, kills: int, seed: int) -> dict[str, Any]:
    """An admin switches between two artifacts over and over while predictions run; kill;
    exactly one artifact is active and it is the one served (the last acknowledged switch, or
    the one in flight)."""
    server = Server(
        base_env(db.url, work, METAFOLLOWER_MODEL_REFRESH_S="0.2"),
        work / f"crash-switch-{db.kind}.log",
    )
    rng = random.Random(seed)
    server.start()
    second = _second_artifact(work, seed)
    with httpx.Client(base_url=server.url, headers=ADMIN, timeout=60) as c:
        first = c.get("/readyz").json()["model_version"]
        other = c.post("/v1/admin/models", json={"path": str(second)}).json()["version"]
    versions = [first, other]
    state: dict[str, Any] = {"acked": first, "in_flight": None}
    probe = history_json(cautious_events(1, seed=seed)[0])
    restarts, rounds = [], []
    for _k in range(kills):

        def switcher(stop: threading.Event) -> None:
            with httpx.Client(base_url=server.url, headers=ADMIN, timeout=60) as c:
                try:
                    while not stop.is_set():
                        target = versions[1 - versions.index(state["acked"])]
                        state["in_flight"] = target
                        r = c.post(f"/v1/admin/models/{target}/activate")
                        if r.status_code == 200:
                            state["acked"] = target
                        state["in_flight"] = None
                except httpx.TransportError:
                    return

        def reader(stop: threading.Event) -> None:
            with httpx.Client(base_url=server.url, headers=A, timeout=60) as c:
                try:
                    while not stop.is_set():
                        c.post("/v1/drivers/reader/predict", json=probe)
                except httpx.TransportError:
                    return

        workers = [switcher, reader, reader]
        stop = threading.Event()
        pool = [threading.Thread(target=w, args=(stop,), daemon=True) for w in workers]
        for t in pool:
            t.start()
        delay = rng.uniform(0.3, 1.5)
        time.sleep(delay)
        server.kill()
        stop.set()
        for t in pool:
            t.join(timeout=60)
        restarts.append(server.start())
        checks = db.checks()
        db_active = db.rows("SELECT version FROM artifacts WHERE active")
        served = httpx.get(f"{server.url}/readyz", timeout=10).json().get("model_version")
        allowed = {state["acked"], state["in_flight"]} - {None}
        wrong = int(len(db_active) != 1 or served != db_active[0][0] or served not in allowed)
        state["acked"] = served if served in versions else state["acked"]
        rounds.append(
            {"killed_after_s": round(delay, 2), "served": served, "lost": wrong, **checks}
        )
    server.stop()
    return _summary("artifact switch (activations while serving)", rounds, restarts)


def retraining(work: Path, db: Store, *, kills: int, seed: int) -> dict[str, Any]:
    """A retraining job (the trainer in a child process) killed with the server; the job is
    marked interrupted at restart, nothing half-trained is registered, the model serves on."""
    server = Server(base_env(db.url, work), work / f"crash-retrain-{db.kind}.log")
    rng = random.Random(seed)
    server.start()
    with httpx.Client(base_url=server.url, headers=A, timeout=60) as c:
        for d in range(3):
            c.put(f"/v1/drivers/r{d}")
            events = cautious_events(6, seed=seed + d)
            body = {"events": [event_json(e, f"e{i}") for i, e in enumerate(events)]}
            c.post(f"/v1/drivers/r{d}/events", json=body).raise_for_status()
        served = c.get("/v1/models/active").json()["version"]
    restarts, rounds = [], []
    for _k in range(kills):
        with httpx.Client(base_url=server.url, headers=ADMIN, timeout=60) as c:
            models_before = len(c.get("/v1/models", headers=A).json())
            job = c.post("/v1/admin/retrain", json={"quick": True, "seed": seed}).json()
            for _ in range(200):
                if c.get(f"/v1/admin/jobs/{job['job_id']}").json()["status"] == "running":
                    break
                time.sleep(0.05)
        delay = rng.uniform(0.5, 3.0)
        time.sleep(delay)
        server.kill()
        restarts.append(server.start())
        checks = db.checks()
        with httpx.Client(base_url=server.url, headers=ADMIN, timeout=60) as c:
            status = c.get(f"/v1/admin/jobs/{job['job_id']}").json()
            models_after = len(c.get("/v1/models", headers=A).json())
            now = c.get("/v1/models/active", headers=A).json()["version"]
        finished = status["status"] == "succeeded"  # the job may have won the race
        marked = status["status"] == "failed" and "interrupted" in (status["error"] or "")
        bad = int(
            not (finished or marked)
            or now != served
            or (not finished and models_after != models_before)
        )
        rounds.append(
            {
                "killed_after_s": round(delay, 2),
                "job": status["status"],
                "marked_interrupted": marked,
                "lost": bad,
                **checks,
            }
        )
    server.stop()
    return _summary("retraining job (trainer process)", rounds, restarts)


def _summary(name: str, rounds: list[dict], restarts: list[float], **extra: Any) -> dict:
    return {
        "case": name,
        "kills": len(rounds),
        "lost": sum(r["lost"] for r in rounds),
        "all_checks_ok": all(r["ok"] and r["unfinished_jobs"] == 0 for r in rounds),
        "restart_s_median": sorted(restarts)[len(restarts) // 2] if restarts else None,
        "rounds": rounds,
        **extra,
    }


CASES = {
    "uploads": uploads,
    "adaptations": adaptations,
    "switch": artifact_switch,
    "retraining": retraining,
}


def run(
    work: Path,
    *,
    kills: int,
    seed: int = 0,
    cases: list[str] | None = None,
    database: Callable[[str], AbstractContextManager[str | None]] | None = None,
) -> dict:
    """Every case on SQLite (a file per case) and, when `database` yields a URL for a case
    name (a fresh PostgreSQL database), on that too."""
    work.mkdir(parents=True, exist_ok=True)
    out: dict[str, Any] = {}
    for name in cases or CASES:
        out[name] = CASES[name](
            work, Store(f"sqlite:///{work / f'crash-{name}.db'}"), kills=kills, seed=seed
        )
        if database is None:
            continue
        with database(name) as url:
            if url is None:
                out[f"{name} (postgresql)"] = {"skipped": "no PostgreSQL server answers"}
                continue
            result = CASES[name](work, Store(url), kills=kills, seed=seed)
            result["case"] += ", PostgreSQL"
            out[f"{name} (postgresql)"] = result
    return out
