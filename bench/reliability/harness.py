"""The whole harness: each section on its own servers and databases under the work directory."""

from __future__ import annotations

import contextlib
import shutil
import time
import traceback
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import create_engine, text

from bench.reliability import bodies, consistency, crash, fuzz, load, security_http
from bench.reliability.artifacts import FAULTS, broken_copy
from bench.reliability.common import cautious_events, history_json, stored_event_ids
from bench.reliability.server import ADMIN_KEY, KEY_A, Server, base_env, metrics_5xx
from service.config import DEFAULT_ARTIFACT

POSTGRES = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


@contextlib.contextmanager
def postgres_database() -> Iterator[str | None]:
    """A fresh database on the local PostgreSQL server (None when none answers)."""
    try:
        admin = create_engine(
            POSTGRES, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": 2}
        )
        with admin.connect() as c:
            name = f"mf_rel_{uuid.uuid4().hex[:10]}"
            c.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception:
        yield None
        return
    try:
        yield POSTGRES.rsplit("/", 1)[0] + f"/{name}"
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def section_fuzz(work: Path, *, examples: int, seed: int) -> dict[str, Any]:
    db = work / "fuzz.db"
    with Server(base_env(f"sqlite:///{db}", work), work / "fuzz.log") as s:
        out = fuzz.run(s.url, db=db, examples=examples, seed=seed)
        out["server_5xx_by_metrics"] = metrics_5xx(s.url)
    return out


def section_security(work: Path, *, seed: int, postgres: bool) -> dict[str, Any]:
    out = security_http.run(work, seed=seed)
    with contextlib.ExitStack() as stack:
        url = stack.enter_context(postgres_database()) if postgres else None
        label = "postgresql 2 instances x 2 workers"
        if url is None:
            url, label = f"sqlite:///{work / 'shared-limit.db'}", "sqlite 2 instances x 2 workers"
        out["shared_rate_limit"] = security_http.shared_rate_limit(work, url, label=label)
    return out


def section_artifacts(work: Path, *, faults: list[str]) -> dict[str, Any]:
    """Each fault at start-up (a fresh database, the broken artifact configured) and at
    activation (registered while good, broken on disk, then activated)."""
    startup, activation = {}, {}
    probe = history_json(cautious_events(1, seed=3)[0])
    A = {"X-API-Key": KEY_A}
    for i, fault in enumerate(faults):
        broken = broken_copy(DEFAULT_ARTIFACT, fault, work / "faults" / f"start-{i}")
        env = base_env(
            f"sqlite:///{work / f'fault-{i}.db'}", work, METAFOLLOWER_ARTIFACT=str(broken)
        )
        s = Server(env, work / "artifacts-startup.log")
        s.start(expect_ready=False)
        try:
            ready = httpx.get(f"{s.url}/readyz", timeout=10)
            predict = httpx.post(f"{s.url}/v1/drivers/x/predict", headers=A, json=probe, timeout=10)
            startup[fault] = {
                "readyz": ready.status_code,
                "reason": ready.json().get("detail", "")[:160],
                "predict": predict.status_code,
                "refused": ready.status_code == 503 and predict.status_code == 503,
            }
        finally:
            s.stop()
    env = base_env(f"sqlite:///{work / 'faults-activation.db'}", work)
    with Server(env, work / "artifacts-activation.log") as s:
        c = httpx.Client(base_url=s.url, headers={"X-API-Key": ADMIN_KEY}, timeout=60)
        serving = c.get("/readyz").json()["model_version"]
        for i, fault in enumerate(faults):
            target = work / "artifacts" / f"switch-{i}"
            good = crash._second_artifact(work, 100 + i)
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(good, target)
            version = c.post("/v1/admin/models", json={"path": str(target)}).json()["version"]
            shutil.rmtree(target)
            broken_copy(good, fault, target)
            r = c.post(f"/v1/admin/models/{version}/activate")
            after = c.get("/readyz").json()["model_version"]
            p = httpx.post(f"{s.url}/v1/drivers/x/predict", headers=A, json=probe, timeout=10)
            fresh = broken_copy(good, fault, work / "artifacts" / f"fresh-{i}")
            reg = c.post("/v1/admin/models", json={"path": str(fresh)})
            activation[fault] = {
                "activate": r.status_code,
                "register": reg.status_code,
                "still_serving": after == serving and p.json().get("model_version") == serving,
                "refused": r.status_code == 409
                and reg.status_code in (409, 422)
                and after == serving,
            }
        c.close()
    return {
        "startup": startup,
        "activation": activation,
        "all_refused": all(v["refused"] for v in [*startup.values(), *activation.values()]),
    }


def section_load(
    work: Path, *, clients: int, seconds: float, seed: int, postgres: bool, compare: bool
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    db = work / "load.db"
    with Server(
        base_env(f"sqlite:///{db}", work, METAFOLLOWER_LOG_LEVEL="WARNING"),
        work / "load-sqlite.log",
    ) as s:
        load.setup_drivers(s.url, 32, seed=seed)
        runs: dict[str, tuple[tuple[str, float], ...]] = {"mixed": load.MIX}
        if compare:  # where the time goes: the same clients with one kind of work removed
            runs |= {
                "predict only": (("predict", 1.0),),
                "predict + uploads": (("predict", 0.78), ("upload", 0.22)),
                "predict + adaptations": (("predict", 0.875), ("adapt", 0.125)),
            }
        sqlite: dict[str, Any] = {}
        for name, mix in runs.items():
            length = seconds if name == "mixed" else max(5.0, seconds / 3)
            r = load.run(
                [s.url],
                clients=clients,
                seconds=length,
                seed=seed,
                drivers=32,
                mix=mix,
                tag=name[:3],
            )
            acked = set(r.pop("acked_uploads"))
            r["acked_uploads"] = len(acked)
            r["acked_uploads_lost"] = len(acked - stored_event_ids(db))
            sqlite[name] = r
        sqlite["database_locked_lines"] = _count(work / "load-sqlite.log", "database is locked")
        sqlite["lookup_cost"] = consistency.lookup_cost(f"sqlite:///{db}", n=2000)
        out["sqlite_1_worker"] = sqlite
    if postgres:
        with postgres_database() as url:
            if url is None:
                out["postgresql"] = "skipped: no PostgreSQL server answers"
                return out
            servers = [
                Server(
                    base_env(url, work, METAFOLLOWER_LOG_LEVEL="WARNING"),
                    work / f"load-pg-{i}.log",
                    workers=2,
                )
                for i in range(2)
            ]
            try:
                for sv in servers:
                    sv.start()
                load.setup_drivers(servers[0].url, 32, seed=seed)
                r = load.run(
                    [sv.url for sv in servers],
                    clients=clients,
                    seconds=seconds,
                    seed=seed,
                    drivers=32,
                    tag="pg",
                )
                acked = set(r.pop("acked_uploads"))
                r["acked_uploads"] = len(acked)
                r["acked_uploads_lost"] = len(acked - _pg_event_ids(url))
                out["postgresql_2_instances_x_2_workers"] = r
            finally:
                for sv in servers:
                    sv.stop()
    return out


def _pg_event_ids(url: str) -> set[tuple[str, str]]:
    engine = create_engine(url)
    with engine.connect() as c:
        rows = c.execute(
            text(
                "SELECT d.external_id, e.event_id FROM events e "
                "JOIN drivers d ON d.id = e.driver_pk"
            )
        )
        ids = {(d, e) for d, e in rows}
    engine.dispose()
    return ids


def _count(path: Path, needle: str) -> int:
    return (
        sum(needle in line for line in path.read_text(errors="replace").splitlines())
        if path.exists()
        else 0
    )


def section_consistency(
    work: Path, *, tries: int, ttl_tries: int, cost_n: int, seed: int, postgres: bool
) -> dict[str, Any]:
    out: dict[str, Any] = {}

    def on(url: str, label: str) -> None:
        for mode, n in (("strict", tries), ("ttl", ttl_tries)):
            if n <= 0:
                continue
            env = base_env(
                url, work, METAFOLLOWER_CONSISTENCY=mode, METAFOLLOWER_LOG_LEVEL="WARNING"
            )
            servers = [
                Server(env, work / f"consistency-{label}-{mode}-{i}.log", workers=2)
                for i in range(2)
            ]
            try:
                for sv in servers:
                    sv.start()
                r = consistency.run([sv.url for sv in servers], tries=n, seed=seed)
                r["cost"] = consistency.predict_cost(servers[0].url, n=cost_n, seed=seed + 1)
                r["switches"] = consistency.switches(
                    [sv.url for sv in servers],
                    cycles=max(3, n // 40),
                    second=crash._second_artifact(work, 7),
                    seed=seed,
                )
                if mode == "strict":
                    r["lookup_cost"] = consistency.lookup_cost(url, n=cost_n * 4)
                out[f"{label}, {mode}"] = r
            finally:
                for sv in servers:
                    sv.stop()

    if postgres:
        with postgres_database() as url:
            if url is not None:
                on(url, "postgresql 2 instances x 2 workers")
                return out
    on(f"sqlite:///{work / 'consistency.db'}", "sqlite 2 instances x 2 workers")
    return out


def section_bodies(work: Path, *, big_mb: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    raised = base_env(
        f"sqlite:///{work / 'bodies-raised.db'}",
        work,
        METAFOLLOWER_MAX_BODY_BYTES=str(64 * 2**20),
        METAFOLLOWER_LOG_LEVEL="WARNING",
    )
    s = Server(raised, work / "bodies.log")
    s.start()
    try:
        assert s.proc is not None
        out["cap_raised_to_64MiB"] = bodies.one_large_body(s.url, s.proc.pid, int(big_mb * 1e6))
    finally:
        s.stop()
    default = base_env(f"sqlite:///{work / 'bodies.db'}", work, METAFOLLOWER_LOG_LEVEL="WARNING")
    s = Server(default, work / "bodies.log")
    s.start()
    try:
        assert s.proc is not None
        out["default_cap_15MB"] = bodies.one_large_body(s.url, s.proc.pid, 15_000_000)
        out["default_cap_oversized"] = bodies.oversized(s.url, 16 * 2**20)
    finally:
        s.stop()
    return out


def run(
    work: Path,
    *,
    quick: bool,
    seed: int = 0,
    only: list[str] | None = None,
    checkpoint: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    work.mkdir(parents=True, exist_ok=True)
    plan = {
        # Load first: its latencies are the figures the rest of the run (servers still
        # winding down, PostgreSQL databases being dropped) would disturb.
        "load": lambda: section_load(
            work,
            clients=8 if quick else 32,
            seconds=5 if quick else 60,
            seed=seed,
            postgres=not quick,
            compare=not quick,
        ),
        "fuzz": lambda: section_fuzz(work, examples=5 if quick else 30, seed=seed),
        "security": lambda: section_security(work, seed=seed, postgres=not quick),
        "artifacts": lambda: section_artifacts(
            work, faults=sorted(FAULTS)[:2] if quick else sorted(FAULTS)
        ),
        "crash": lambda: crash.run(
            work,
            kills=1 if quick else 10,
            seed=seed,
            database=None if quick else (lambda _case: postgres_database()),
        ),
        "consistency": lambda: section_consistency(
            work,
            tries=24 if quick else 1000,
            ttl_tries=0 if quick else 120,
            cost_n=50 if quick else 500,
            seed=seed,
            postgres=not quick,
        ),
        "bodies": lambda: section_bodies(work, big_mb=20 if quick else 60),
    }
    result: dict[str, Any] = {}
    timings = {}
    for name, fn in plan.items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        print(f"[reliability] {name} …", flush=True)
        try:
            result[name] = fn()
        except Exception as e:  # a section that breaks is reported, the others still run
            traceback.print_exc()
            result[name] = {"error": f"{type(e).__name__}: {e}"[:500]}
        timings[name] = round(time.perf_counter() - t0, 1)
        if checkpoint is not None:
            checkpoint({**result, "section_seconds": timings})
    result["logs"] = security_http.scan_logs(work)
    result["section_seconds"] = timings
    return result
