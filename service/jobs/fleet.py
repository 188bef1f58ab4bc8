"""Fleet-wide re-adaptation: after an artifact switch every driver is re-adapted by the
workers, and each driver keeps being served its old delta (with the old artifact) until its
new one is stored; never a driver without its model.

- the switch (`activate` with `{"readapt": true}`) marks the new artifact active and records
  the previous one as its `fallback_version`; every instance loads both (its model watcher);
- a readapt job plans: one job_items row per driver with stored events (pending), then one
  message per chunk of `readapt_chunk` drivers on PREFIX.fleet, which any worker takes;
- a chunk adapts each of its drivers still pending; the delta and the item's new state
  (activated, kept, failed) are one transaction, conditional on the item being pending;
- serving: a driver with a row for the new version is served that (its delta, or the new
  population model when the guard kept none); a driver with none yet is served its active
  delta of the fallback version with the fallback artifact; the others the new population;
- the chunk that finds no pending item left ends the job (done, failed, drivers per second),
  and, when no driver failed, clears the fallback: every instance drops the old artifact.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import structlog
from sqlalchemy import Connection, func, insert, select, update
from sqlalchemy.orm import Session

from metafollower.artifact import ArtifactError
from service import metrics
from service.adaptations.queries import active_delta
from service.drivers.queries import driver_pk, driver_pks_with_events
from service.models.queries import active_artifact_row, artifact_row, clear_fallback
from service.orm import Adaptation, Driver, Fleet, Job, JobItem, utcnow
from service.registry import ActiveModel, Registry

if TYPE_CHECKING:
    from service.db import Database
    from service.jobs.runner import Claim, JobExecutor

log = structlog.get_logger("metafollower.fleet")

MAX_LISTED_FAILURES = 100  # failed drivers named in a finished job's result
INSERT_BATCH = 10_000


class _Taken(Exception):
    """Another worker stored this driver's result first: roll back, store nothing."""


# -- planning --------------------------------------------------------------------------------


def plan(executor: JobExecutor, claim: Claim) -> None:
    """List the drivers once (a second delivery re-sends only the chunks still pending)."""
    db = executor.db
    with db.writing() as s:
        job = s.get(Job, claim.job_id, with_for_update=True)
        if job is None or job.attempts != claim.attempt:
            return
        progress = dict(job.progress or {})
        if not progress.get("planned"):
            version = claim.params.get("model_version") or executor.models.get(None).version
            pks = driver_pks_with_events(s, fleet_id=claim.params.get("fleet_id"))
            now = utcnow()
            for i in range(0, len(pks), INSERT_BATCH):
                rows = [
                    {"job_id": job.id, "driver_pk": pk, "status": "pending", "created": now}
                    for pk in pks[i : i + INSERT_BATCH]
                ]
                s.execute(insert(JobItem), rows)
            progress = {"planned": True, "total": len(pks), "model_version": version}
            job.progress = progress
    with db.reading() as s:
        pending = list(
            s.scalars(
                select(JobItem.driver_pk)
                .where(JobItem.job_id == claim.job_id, JobItem.status == "pending")
                .order_by(JobItem.driver_pk)
            )
        )
    assert executor.queue is not None
    size = max(1, executor.state.settings.readapt_chunk)
    for i in range(0, len(pending), size):
        executor.queue.send_chunk(claim.job_id, pending[i : i + size])
    log.info("fleet re-adaptation planned", job_id=claim.job_id, pending=len(pending))
    if not pending:
        complete(executor, claim.job_id)


# -- one chunk -------------------------------------------------------------------------------


def run_chunk(executor: JobExecutor, job_id: str, driver_pks: list[int]) -> None:
    from service.adaptations.service import compute_adaptation, store_adaptation
    from service.jobs.runner import TERMINAL, describe, permanent

    state, db = executor.state, executor.db
    with db.reading() as s:
        job = s.get(Job, job_id)
        if job is None or job.status in TERMINAL or not (job.progress or {}).get("planned"):
            return
        version = job.progress["model_version"] if job.progress else None
        todo = s.execute(
            select(JobItem.driver_pk, Driver.external_id, Driver.fleet_id)
            .join(Driver, Driver.id == JobItem.driver_pk)
            .where(
                JobItem.job_id == job_id,
                JobItem.driver_pk.in_(driver_pks),
                JobItem.status == "pending",
            )
            .order_by(JobItem.driver_pk)
        ).all()
    if todo:
        model = executor.models.get(version)
    for pk, external_id, fleet_id in todo:
        try:
            out = compute_adaptation(
                state,
                model=model,
                fleet_id=fleet_id,
                driver_id=external_id,
                driver_pk=pk,
                steps=None,
            ).outcome
        except Exception as e:
            if not permanent(e):
                raise  # the chunk comes back after a back-off; the drivers done stay done
            _set_item(db, job_id, pk, "failed", describe(e))
            metrics.READAPT_DRIVERS.labels(outcome="failed").inc()
            continue
        outcome = "activated" if out.record.activated else "kept"
        try:
            with db.writing() as s:
                moved = s.execute(
                    update(JobItem)
                    .where(
                        JobItem.job_id == job_id,
                        JobItem.driver_pk == pk,
                        JobItem.status == "pending",
                    )
                    .values(status=outcome)
                )
                if getattr(moved, "rowcount", 0) != 1:
                    raise _Taken
                store_adaptation(s, driver_pk=pk, model=model, out=out)
        except _Taken:
            continue
        state.registry.cache.invalidate((fleet_id, external_id))
        metrics.READAPT_DRIVERS.labels(outcome=outcome).inc()
    complete(executor, job_id)


def _set_item(db: Database, job_id: str, pk: int, status: str, error: str | None) -> None:
    with db.writing() as s:
        s.execute(
            update(JobItem)
            .where(JobItem.job_id == job_id, JobItem.driver_pk == pk, JobItem.status == "pending")
            .values(status=status, error=error)
        )


def chunk_dead(executor: JobExecutor, job_id: str, driver_pks: list[int], reason: str) -> None:
    """A chunk the queue gave up on: its drivers still pending fail, so the job can end."""
    with executor.db.writing() as s:
        s.execute(
            update(JobItem)
            .where(
                JobItem.job_id == job_id,
                JobItem.driver_pk.in_(driver_pks),
                JobItem.status == "pending",
            )
            .values(status="failed", error=reason)
        )
    log.error("fleet chunk dead-lettered", job_id=job_id, drivers=len(driver_pks), error=reason)
    complete(executor, job_id)


def complete(executor: JobExecutor, job_id: str) -> bool:
    """End the job when no driver is pending (once: under the job row's lock)."""
    with executor.db.writing() as s:
        job = s.get(Job, job_id, with_for_update=True)
        if job is None or job.status != "running":
            return False
        counts = item_counts(s, job_id)
        if counts.get("pending", 0):
            return False
        failures = [
            {"fleet": fleet_name, "driver_id": driver_id, "error": error}
            for fleet_name, driver_id, error in s.execute(
                select(Fleet.name, Driver.external_id, JobItem.error)
                .join(Driver, Driver.id == JobItem.driver_pk)
                .join(Fleet, Fleet.id == Driver.fleet_id)
                .where(JobItem.job_id == job_id, JobItem.status == "failed")
                .order_by(JobItem.driver_pk)
                .limit(MAX_LISTED_FAILURES)
            )
        ]
        version = (job.progress or {}).get("model_version")
        job.finished = utcnow()
        job.result = {
            "model_version": version,
            "drivers": sum(counts.values()),
            "activated": counts.get("activated", 0),
            "kept": counts.get("kept", 0),
            "failed": failures,
            "failed_count": counts.get("failed", 0),
            **rate(job, counts),
        }
        job.status = "succeeded"
        if not counts.get("failed", 0) and version is not None:
            clear_fallback(s, version=version)
    metrics.JOBS.labels(kind="readapt", outcome="succeeded").inc()
    log.info("fleet re-adaptation finished", job_id=job_id, **counts)
    return True


def item_counts(session: Session, job_id: str) -> dict[str, int]:
    query = (
        select(JobItem.status, func.count())
        .where(JobItem.job_id == job_id)
        .group_by(JobItem.status)
    )
    return {status: int(n) for status, n in session.execute(query).all()}


def rate(job: Job, counts: dict[str, int]) -> dict[str, Any]:
    processed = counts.get("activated", 0) + counts.get("kept", 0) + counts.get("failed", 0)
    if job.started is None:
        return {"elapsed_s": 0.0, "drivers_per_s": None}
    end = job.finished or datetime.now(UTC)
    elapsed = max((end - job.started).total_seconds(), 1e-9)
    return {"elapsed_s": round(elapsed, 3), "drivers_per_s": round(processed / elapsed, 3)}


def progress(session: Session, job: Job) -> dict[str, Any] | None:
    """Done / failed / remaining and drivers per second of a fleet job (None: not planned)."""
    planned = job.progress or {}
    if job.kind != "readapt" or not planned.get("planned"):
        return job.progress
    counts = item_counts(session, job.id)
    done = counts.get("activated", 0) + counts.get("kept", 0)
    return {
        "model_version": planned.get("model_version"),
        "total": sum(counts.values()),
        "done": done,
        "activated": counts.get("activated", 0),
        "kept": counts.get("kept", 0),
        "failed": counts.get("failed", 0),
        "remaining": counts.get("pending", 0),
        **rate(job, counts),
    }


# -- the switch and serving ------------------------------------------------------------------


def fallback_for_switch(session: Session, version: str) -> str | None:
    """The version whose deltas serve until the re-adaptation to `version` reaches a driver:
    the one active now (or, re-activating the active one, the fallback it already has)."""
    active = active_artifact_row(session)
    if active is None:
        return None
    if active.version == version:
        return active.fallback_version
    return active.version


def load_fallback(registry: Registry, db: Database, version: str | None) -> ActiveModel | None:
    """The fallback artifact as a model (the one serving now when it is that version)."""
    if version is None:
        return None
    for model in (registry.active, registry.fallback):
        if model is not None and model.version == version:
            return model
    with db.reading() as s:
        row = artifact_row(s, version=version)
        path = row.path if row is not None else None
    if path is None:
        return None
    try:
        return ActiveModel.load(path)
    except ArtifactError as e:  # the new model serves every driver: no old delta then
        log.error("fallback artifact refused", version=version, error=str(e))
        return None


def sync_fallback(db: Database, registry: Registry) -> None:
    """Follow the active artifact's fallback in the database (the model watcher calls it)."""
    with db.reading() as s:
        active = active_artifact_row(s)
        wanted = active.fallback_version if active is not None else None
        if active is None or registry.active is None or registry.active.version != active.version:
            return
    current = registry.fallback.version if registry.fallback is not None else None
    if wanted == current:
        return
    registry.set_fallback(load_fallback(registry, db, wanted))
    log.info("fallback model followed", version=wanted)


def serving_adaptation(
    conn: Session | Connection, *, fleet_id: int, driver_id: str, version: str, fallback: str
) -> tuple[int | None, str]:
    """(delta id or None, the version it belongs to) for a driver while a fallback exists.

    The driver's rows for the new version decide if it has any (its newest activated delta,
    or None: the guard kept the population model); else its newest activated delta of the
    fallback version. Each is an index-only lookup (ix_adaptations_lookup): one for a driver
    already re-adapted, two for one still waiting."""
    driver = driver_pk(fleet_id, driver_id)
    new = conn.execute(
        select(Adaptation.id, Adaptation.activated)
        .where(Adaptation.driver_pk == driver, Adaptation.artifact_version == version)
        .order_by(Adaptation.activated.desc(), Adaptation.id.desc())
        .limit(1)
    ).first()
    if new is not None:
        return (new.id if new.activated else None), version
    old = conn.execute(active_delta(Adaptation.id, driver=driver, version=fallback)).scalar()
    return (old, fallback) if old is not None else (None, version)
