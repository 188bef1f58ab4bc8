"""Scale-out figures on PostgreSQL + RabbitMQ: fleet re-adaptation throughput with 1 and N
worker processes, storage per driver, and the per-request cost of serving old deltas.

`python -m bench.scaleout --drivers 10000 --workers 1 2` creates a fresh database on the
server of METAFOLLOWER_TEST_POSTGRES_URL (default postgres@127.0.0.1:5432), stores N synthetic
drivers (12 events of 15 s each, the README's example size; 500 distinct drivers' events
reused), and then, for each worker count K: starts K `metafollower-service worker` processes,
switches to a new artifact with `readapt` (the bundled artifact's weights saved under a new
version: the same per-driver work as a real switch), and follows the fleet job's progress
until every driver is done. Then: table and index sizes, bytes per stored delta, and the
strict per-request delta check with and without a fallback model. Writes PREFIX.json.
Needs a RabbitMQ at METAFOLLOWER_TEST_BROKER_URL (default guest@127.0.0.1:5672).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import create_engine, insert, select, text

from bench.common import ROOT, stats
from trainer.report import code_version

POSTGRES = os.environ.get(
    "METAFOLLOWER_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)
BROKER = os.environ.get("METAFOLLOWER_TEST_BROKER_URL", "amqp://guest:guest@127.0.0.1:5672/%2F")
TEMPLATES = 500


def populate(url: str, drivers: int, events: int, seed: int) -> dict[str, Any]:
    """N drivers of fleet 'default', `events` stored events each (bulk, as the API stores them)."""
    from metafollower.synthetic import generate
    from service.db import Database
    from service.drivers.queries import ensure_fleets
    from service.events.queries import prepare_event
    from service.orm import Driver, StoredEvent

    db = Database(url)
    with db.writing() as s:
        fleet_id = ensure_fleets(s, ["default"])["default"]
    t0 = time.perf_counter()
    templates = generate(
        drivers=min(drivers, TEMPLATES), events_per_driver=events, seed=seed, seconds=15.0
    )
    prepared = [
        prepare_event(
            event_id=e.event_id,
            dt=e.dt,
            spacing=e.spacing.tolist(),
            follower_speed=e.follower_speed.tolist(),
            leader_speed=e.leader_speed.tolist(),
            follower_accel=None,
        )
        for e in templates
    ]
    per = len(prepared) // min(drivers, TEMPLATES)
    for start in range(0, drivers, 1000):
        ids = range(start, min(start + 1000, drivers))
        with db.writing() as s:
            s.execute(
                insert(Driver),
                [{"fleet_id": fleet_id, "external_id": f"d{i:07d}", "meta": {}} for i in ids],
            )
            pks = dict(
                s.execute(
                    select(Driver.external_id, Driver.id).where(
                        Driver.external_id.in_([f"d{i:07d}" for i in ids])
                    )
                ).all()
            )
            rows = []
            for i in ids:
                t = i % TEMPLATES
                for ev in prepared[t * per : (t + 1) * per]:
                    rows.append(
                        {
                            "driver_pk": pks[f"d{i:07d}"],
                            "event_id": ev.event_id,
                            "dt": ev.dt,
                            "n_samples": ev.series.shape[1],
                            "data": ev.series.tobytes(),
                            "accel_derived": ev.accel_derived,
                            "content_sha256": ev.content_sha256,
                        }
                    )
            s.execute(insert(StoredEvent), rows)
    db.dispose()
    return {"drivers": drivers, "events_per_driver": per, "seconds": time.perf_counter() - t0}


def copy_artifact(source: Path, out: Path) -> Path:
    """The source artifact's network under a new version (a new manifest, the same weights)."""
    from metafollower.artifact import load_artifact, save_artifact

    art = load_artifact(source)
    time.sleep(1.1)  # versions carry the second they were written
    save_artifact(
        out,
        art.model,
        art.adapt_config,
        data=art.manifest.data,
        training={"note": f"copy of {art.version} (bench.scaleout)"},
        metrics={"note": "the bundled weights under a new version"},
        inner_lrs=art.inner_lrs,
    )
    return out


class Workers:
    def __init__(self, env: dict[str, str], logs: Path):
        self.env, self.logs, self.procs = env, logs, []  # type: ignore[var-annotated]

    def start(self, n: int) -> None:
        for _ in range(n):
            log = self.logs / f"worker-{len(self.procs)}.log"
            proc = subprocess.Popen(
                [sys.executable, "-m", "service", "worker"],
                cwd=ROOT,
                env=self.env,
                stdout=log.open("wb"),
                stderr=subprocess.STDOUT,
            )
            self.procs.append((proc, log))
        deadline = time.monotonic() + 300
        for proc, log in self.procs[-n:]:
            while "worker ready" not in log.read_text():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"worker did not start: {log.read_text()[-2000:]}")
                time.sleep(0.2)

    def cpu_seconds(self) -> float:
        """User + system CPU time of the running workers (what they got of the machine)."""
        tick = os.sysconf("SC_CLK_TCK")
        total = 0.0
        for proc, _ in self.procs:
            fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
        return total

    def stop(self) -> None:
        for proc, _ in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc, _ in self.procs:
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.procs = []


def readapt_run(state: Any, artifact: Path, poll_s: float) -> dict[str, Any]:
    """Switch to `artifact` with a fleet re-adaptation; follow it to the end."""
    from service.jobs import fleet
    from service.models.service import activate_model, register_model
    from service.orm import Job

    version = register_model(state, path=str(artifact)).version
    activate_model(state, version=version, readapt=True)
    job_id = state.jobs.submit(kind="readapt", fleet_id=None, params={"model_version": version})
    curve = []
    t0 = time.monotonic()
    while True:
        with state.db.reading() as s:
            job = s.get(Job, job_id)
            progress = fleet.progress(s, job) or {}
            status, result = job.status, job.result
        curve.append(
            {
                "t": round(time.monotonic() - t0, 1),
                "done": progress.get("done", 0),
                "failed": progress.get("failed", 0),
                "remaining": progress.get("remaining"),
            }
        )
        if status in ("succeeded", "failed", "dead"):
            break
        time.sleep(poll_s)
    return {"job_id": job_id, "status": status, "result": result, "curve": curve}


def check_cost(url: str, drivers: int, version: str, fallback: str, n: int) -> dict[str, Any]:
    """The strict per-request lookup: the plain one, and the one with a fallback version."""
    from service.adaptations.queries import active_adaptation_id
    from service.db import Database
    from service.jobs import fleet

    db = Database(url)
    rng = np.random.default_rng(0)
    names = [f"d{i:07d}" for i in rng.integers(0, drivers, n)]
    out = {}
    with db.engine.connect() as conn:
        fleet_id = conn.execute(text("SELECT id FROM fleets WHERE name = 'default'")).scalar_one()
        for label, fn in (
            (
                "plain",
                lambda d: active_adaptation_id(
                    conn, fleet_id=fleet_id, driver_id=d, version=version
                ),
            ),
            (  # during a fleet job, a driver already re-adapted: one lookup
                "with_fallback_readapted",
                lambda d: fleet.serving_adaptation(
                    conn, fleet_id=fleet_id, driver_id=d, version=version, fallback=fallback
                ),
            ),
            (  # a driver still waiting (no row of the new version): two lookups
                "with_fallback_waiting",
                lambda d: fleet.serving_adaptation(
                    conn, fleet_id=fleet_id, driver_id=d, version="none-yet", fallback=version
                ),
            ),
        ):
            for d in names[:50]:
                fn(d)
            times = []
            for d in names:
                t = time.perf_counter()
                fn(d)
                times.append(time.perf_counter() - t)
            out[label] = stats(times)
    db.dispose()
    return out


def sizes(url: str) -> dict[str, Any]:
    engine = create_engine(url)
    with engine.connect() as conn:
        conn.execute(text("ANALYZE"))
        tables = {}
        for table in ("drivers", "events", "adaptations", "job_items", "jobs", "artifacts"):
            rows = conn.execute(text(f"SELECT count(*) FROM {table}")).scalar_one()
            total = conn.execute(text(f"SELECT pg_total_relation_size('{table}')")).scalar_one()
            heap = conn.execute(text(f"SELECT pg_relation_size('{table}')")).scalar_one()
            tables[table] = {
                "rows": rows,
                "total_bytes": total,
                "heap_bytes": heap,
                "index_bytes": conn.execute(
                    text(f"SELECT pg_indexes_size('{table}')")
                ).scalar_one(),
                "bytes_per_row": total / rows if rows else None,
            }
        delta = conn.execute(
            text(
                "SELECT avg(octet_length(delta)), avg(pg_column_size(adaptations.*)) "
                "FROM adaptations"
            )
        ).one()
        database = conn.execute(text("SELECT pg_database_size(current_database())")).scalar_one()
    engine.dispose()
    return {
        "tables": tables,
        "delta_bytes": float(delta[0]) if delta[0] is not None else None,
        "adaptation_row_bytes": float(delta[1]) if delta[1] is not None else None,
        "database_bytes": database,
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.scaleout", description=__doc__)
    p.add_argument("--drivers", type=int, default=10_000)
    p.add_argument("--events", type=int, default=12, help="stored events per driver (12)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--chunk", type=int, default=25, help="drivers per fleet message (25)")
    p.add_argument("--out", default=str(ROOT / "runs" / "scaleout"))
    p.add_argument("--keep", action="store_true", help="keep the database afterwards")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    from service.config import DEFAULT_ARTIFACT, Settings
    from service.db import upgrade
    from service.startup import build_state

    work = Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    name = f"mf_bench_{uuid.uuid4().hex[:10]}"
    admin = create_engine(POSTGRES, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    url = POSTGRES.rsplit("/", 1)[0] + f"/{name}"
    prefix = f"mfbench-{uuid.uuid4().hex[:8]}"
    artifacts = work / "artifacts"
    shutil.rmtree(artifacts, ignore_errors=True)
    artifacts.mkdir()
    env_settings = {
        "METAFOLLOWER_DATABASE_URL": url,
        "METAFOLLOWER_BROKER_URL": BROKER,
        "METAFOLLOWER_QUEUE_PREFIX": prefix,
        "METAFOLLOWER_ARTIFACT": str(DEFAULT_ARTIFACT),
        "METAFOLLOWER_ARTIFACT_DIR": str(artifacts),
        "METAFOLLOWER_READAPT_CHUNK": str(args.chunk),
        "METAFOLLOWER_LOG_LEVEL": "WARNING",
        "METAFOLLOWER_RATE_LIMIT": "",
    }
    env = {
        **os.environ,
        **env_settings,
        "METAFOLLOWER_LOG_LEVEL": "INFO",  # the workers say "worker ready"
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    report: dict[str, Any] = {
        "command": "python -m bench.scaleout " + " ".join(sys.argv[1:] if argv is None else argv),
        **code_version(),  # which code made the figures
        "cpus": os.cpu_count(),
        "load_average_before": os.getloadavg(),
    }
    workers = Workers(env, work)
    try:
        upgrade(url)
        report["population"] = populate(url, args.drivers, args.events, args.seed)
        print(f"stored {args.drivers} drivers", flush=True)
        settings = Settings(
            **{k.removeprefix("METAFOLLOWER_").lower(): v for k, v in env_settings.items()},
            adapt_processes=0,
            log_json=False,
        )
        state = build_state(settings)
        runs = []
        assert state.registry.active is not None
        previous = state.registry.active.version
        for i, k in enumerate(args.workers):
            workers.start(k)
            load = os.getloadavg()
            artifact = copy_artifact(DEFAULT_ARTIFACT, artifacts / f"copy-{i}-{k}")
            cpu_before = workers.cpu_seconds()
            run = readapt_run(state, artifact, poll_s=2.0)
            cpu = workers.cpu_seconds() - cpu_before
            workers.stop()
            result = run["result"] or {}
            runs.append(
                {
                    "workers": k,
                    "status": run["status"],
                    "drivers": result.get("drivers"),
                    "activated": result.get("activated"),
                    "kept": result.get("kept"),
                    "failed": result.get("failed_count"),
                    "elapsed_s": result.get("elapsed_s"),
                    "drivers_per_s": result.get("drivers_per_s"),
                    "load_average_at_start": load,
                    "load_average_at_end": os.getloadavg(),
                    "worker_cpu_s": round(cpu, 1),
                    # load-independent: drivers per CPU-second the workers were given
                    "drivers_per_cpu_s": round((result.get("drivers") or 0) / cpu, 3)
                    if cpu
                    else None,
                    "curve": run["curve"],
                }
            )
            print(
                f"{k} worker(s): {result.get('drivers_per_s')} drivers/s "
                f"({result.get('elapsed_s')} s, {run['status']})",
                flush=True,
            )
            assert state.registry.active is not None
            current = state.registry.active.version
            report["check_cost_ms"] = check_cost(url, args.drivers, current, previous, 2000)
            previous = current
        base = runs[0]["drivers_per_s"] or 0
        for run in runs:
            run["speed_up"] = (run["drivers_per_s"] or 0) / base if base else None
        report["runs"] = runs
        report["storage"] = sizes(url)
        report["load_average_after"] = os.getloadavg()
        state.jobs.shutdown(wait=False)
        if state.watcher is not None:
            state.watcher.stop()
        state.db.dispose()
    finally:
        workers.stop()
        _delete_queues(prefix)
        if not args.keep:
            with admin.connect() as conn:
                conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()
    path = work / "scaleout.json"
    path.write_text(json.dumps(report, indent=2))
    print(f"wrote {path}")
    return 0


def _delete_queues(prefix: str) -> None:
    import pika

    conn = pika.BlockingConnection(pika.URLParameters(BROKER))
    channel = conn.channel()
    for q in ("jobs", "fleet", "train"):
        for suffix in ("", ".DQ", ".XQ"):
            channel.queue_delete(f"{prefix}.{q}{suffix}")
    conn.close()


if __name__ == "__main__":
    raise SystemExit(main())
