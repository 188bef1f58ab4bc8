"""Background jobs: rows in the jobs table, delivered as messages on a queue
(service.jobs.queue).

The row is the truth: kind, parameters, status, attempts, progress, result. A message only
says "run job X" (or "run these drivers of fleet job X"), and may arrive more than once: after
a worker died holding it, after a retry, after a duplicate send. What makes a job complete
exactly once:

- claim: a worker takes the row (status → running) and increments `attempts`; a job already
  succeeded, failed or dead is not run again (idempotent on its id);
- fence: the transaction that stores a job's effect (a delta, a registered artifact) is the one
  that marks the job succeeded, and only if `attempts` still equals the claim's: a worker
  that was taken for dead, and woke up, finds another claim and discards its result;
- fleet jobs: one job_items row per driver, pending until the transaction that stores the
  driver's delta turns it from pending to done; a second worker on the same driver finds it
  no longer pending and stores nothing.

Failures: a permanent one (the job's own input: a 4xx problem, a ValueError) fails the job at
once; any other exception is transient: the job is marked `retrying`, the message comes back
after an exponential back-off, and after `job_retries` retries it is dead-lettered and the
job marked `dead`.

Without a broker the same executor runs on an in-process worker (StubBroker): a job then
lives only as long as the serving process, and a restart marks the jobs it held as failed
("interrupted"), as before; with RabbitMQ a killed worker's message is delivered again.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import structlog
from sqlalchemy import update
from sqlalchemy.orm import Session

from metafollower.artifact import ArtifactError
from service import metrics
from service.db import Database
from service.errors import Conflict, DomainError, Unavailable
from service.jobs.queue import JobQueue
from service.orm import Job, utcnow
from service.registry import ActiveModel

if TYPE_CHECKING:
    from service.state import AppState

log = structlog.get_logger("metafollower.jobs")

TERMINAL = ("succeeded", "failed", "dead")
UNFINISHED = ("pending", "running", "retrying")


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class Claim:
    """A worker's hold on a job: `attempt` fences what it may write."""

    job_id: str
    attempt: int
    kind: str
    fleet_id: int | None
    params: dict[str, Any]


def permanent(error: BaseException) -> bool:
    """The job's own input is wrong (a domain error other than Unavailable, a ValueError, a
    KeyError): retrying cannot help."""
    if isinstance(error, DomainError):
        return not isinstance(error, Unavailable)
    return isinstance(error, (ValueError, KeyError))


def describe(error: BaseException) -> str:
    if isinstance(error, DomainError):
        return error.detail
    return f"{type(error).__name__}: {error}"


class ModelStore:
    """Artifacts by version for jobs: the registry's active or fallback model when it is that
    version, else loaded from the artifacts table's path (and kept, one extra version)."""

    def __init__(self, state: AppState):
        self.state = state
        self._loaded: dict[str, ActiveModel] = {}
        self._lock = threading.Lock()

    def get(self, version: str | None) -> ActiveModel:
        from service.models.queries import artifact_row
        from service.models.service import active_model

        registry = self.state.registry
        for model in (registry.active, getattr(registry, "fallback", None)):
            if model is not None and (version is None or model.version == version):
                return model
        if version is None:
            return active_model(self.state)
        with self._lock:
            if version in self._loaded:
                return self._loaded[version]
        with self.state.db.reading() as s:
            row = artifact_row(s, version=version)
            if row is None:
                raise Conflict(f"model version {version!r} is not registered")
            path = row.path
        try:
            model = ActiveModel.load(path)
        except ArtifactError as e:  # may be transient: a volume not mounted yet
            raise RuntimeError(f"artifact {version} not loadable here: {e}") from None
        with self._lock:
            self._loaded = {version: model}
        return model


class JobExecutor:
    """Runs jobs from their rows (any process: the serving one or a worker)."""

    def __init__(self, state: AppState, queue: JobQueue | None = None):
        self.state = state
        self.db: Database = state.db
        self.queue = queue
        self.worker = worker_id()
        self.models = ModelStore(state)
        self._held: dict[str, int] = {}  # job id → attempt, for the heartbeat
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None

    # -- the queue's callbacks ---------------------------------------------------------------

    def run_job(self, job_id: str) -> None:
        claim = self.claim(job_id)
        if claim is None:
            return  # finished already (a duplicate delivery) or deleted with its fleet
        started = time.perf_counter()
        with self._holding(claim):
            try:
                handler = self._handlers()[claim.kind]
                handler(claim)
            except Exception as e:
                if permanent(e):
                    self.finish(claim, "failed", error=describe(e))
                    metrics.JOBS.labels(kind=claim.kind, outcome="failed").inc()
                    return
                self.retrying(claim, e)
                metrics.JOBS.labels(kind=claim.kind, outcome="retried").inc()
                raise  # the queue retries it with back-off, or dead-letters it
        metrics.JOB_SECONDS.labels(kind=claim.kind).observe(time.perf_counter() - started)

    def run_chunk(self, job_id: str, driver_pks: list[int]) -> None:
        from service.jobs import fleet

        fleet.run_chunk(self, job_id, driver_pks)

    def dead(self, job_id: str, chunk: list[int] | None, error: BaseException) -> None:
        """The queue gave up on a message: mark its job dead, or a chunk's drivers failed."""
        from service.jobs import fleet

        reason = f"dead-lettered after {self.state.settings.job_retries + 1} attempts: "
        reason += describe(error)
        if chunk is not None:
            fleet.chunk_dead(self, job_id, chunk, reason)
            return
        with self.db.writing() as s:
            job = s.get(Job, job_id, with_for_update=True)
            if job is None or job.status in TERMINAL:
                return
            job.status, job.error, job.finished = "dead", reason, utcnow()
            kind = job.kind
        metrics.JOBS.labels(kind=kind, outcome="dead").inc()
        log.error("job dead-lettered", job_id=job_id, error=reason)

    # -- the row ---------------------------------------------------------------------------

    def claim(self, job_id: str) -> Claim | None:
        with self.db.writing() as s:
            job = s.get(Job, job_id, with_for_update=True)
            if job is None or job.status in TERMINAL:
                return None
            job.attempts = (job.attempts or 0) + 1
            job.status, job.heartbeat, job.worker = "running", utcnow(), self.worker
            job.started = job.started or utcnow()
            return Claim(job.id, job.attempts, job.kind, job.fleet_id, dict(job.params or {}))

    def finish(
        self,
        claim: Claim,
        status: str,
        *,
        result: dict[str, Any] | None = None,
        error: str | None = None,
        within: Callable[[Session], None] | None = None,
    ) -> bool:
        """End the job, with `within` (its effect) in the same transaction; False (and nothing
        written) when another claim has taken the job since."""
        with self.db.writing() as s:
            job = s.get(Job, claim.job_id, with_for_update=True)
            if job is None or job.attempts != claim.attempt or job.status in TERMINAL:
                log.warning("job taken over; result discarded", job_id=claim.job_id)
                return False
            if within is not None:
                within(s)
            job.status, job.error, job.finished = status, error, utcnow()
            if result is not None:
                job.result = json.loads(json.dumps(result, default=str))
        if status == "succeeded":
            metrics.JOBS.labels(kind=claim.kind, outcome="succeeded").inc()
        return True

    def retrying(self, claim: Claim, error: BaseException) -> None:
        with self.db.writing() as s:
            s.execute(
                update(Job)
                .where(Job.id == claim.job_id, Job.attempts == claim.attempt)
                .where(Job.status.in_(UNFINISHED))
                .values(status="retrying", error=describe(error))
            )
        log.warning("job failed, will be retried", job_id=claim.job_id, error=describe(error))

    def progress(self, claim: Claim, progress: dict[str, Any]) -> None:
        with self.db.writing() as s:
            s.execute(
                update(Job)
                .where(Job.id == claim.job_id, Job.attempts == claim.attempt)
                .values(progress=progress)
            )

    # -- the heartbeat: which worker holds a running job, and that it is alive -----------------

    @contextmanager
    def _holding(self, claim: Claim) -> Iterator[None]:
        with self._lock:
            self._held[claim.job_id] = claim.attempt
        try:
            yield
        finally:
            with self._lock:
                self._held.pop(claim.job_id, None)

    def start_heartbeat(self) -> None:
        self._beat = threading.Thread(target=self._heartbeat, name="job-heartbeat", daemon=True)
        self._beat.start()

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.state.settings.job_heartbeat_s):
            with self._lock:
                held = dict(self._held)
            for job_id, attempt in held.items():
                try:
                    with self.db.writing() as s:
                        s.execute(
                            update(Job)
                            .where(Job.id == job_id, Job.attempts == attempt)
                            .values(heartbeat=utcnow())
                        )
                except Exception as e:  # the next beat tries again
                    log.warning("heartbeat failed", job_id=job_id, error=str(e))

    def stop(self) -> None:
        self._stop.set()

    # -- the kinds ---------------------------------------------------------------------------

    def _handlers(self) -> dict[str, Callable[[Claim], None]]:
        from service.jobs import fleet

        return {
            "adapt": self._adapt,
            "readapt": lambda claim: fleet.plan(self, claim),
            "retrain": self._retrain,
        }

    def _adapt(self, claim: Claim) -> None:
        from service.adaptations.service import (
            adaptation_answer,
            compute_adaptation,
            store_adaptation,
        )

        assert claim.fleet_id is not None
        driver_id = claim.params["driver_id"]
        model = self.models.get(claim.params.get("model_version"))
        done = compute_adaptation(
            self.state,
            model=model,
            fleet_id=claim.fleet_id,
            driver_id=driver_id,
            steps=claim.params.get("steps"),
        )

        def store_delta(s: Session) -> None:
            store_adaptation(s, driver_pk=done.driver_pk, model=model, out=done.outcome)

        answer = adaptation_answer(driver_id=driver_id, model=model, out=done.outcome)
        result = answer.model_dump(mode="json")
        if self.finish(claim, "succeeded", result=result, within=store_delta):
            self.state.registry.cache.invalidate((claim.fleet_id, driver_id))

    def _retrain(self, claim: Claim) -> None:
        from service.jobs.service import retrain

        result = retrain(
            self.state,
            params=claim.params,
            fleet_id=claim.params.get("fleet_id"),
            job_id=claim.job_id,
        )
        self.finish(claim, "succeeded", result=result.model_dump(mode="json", exclude_unset=True))


class JobRunner:
    """Submits jobs (a row, then a message) and, without a broker, runs them in-process."""

    def __init__(self, db: Database, workers: int):
        self.db = db
        self.threads = workers
        self.queue: JobQueue | None = None
        self.executor: JobExecutor | None = None
        self._worker: Any = None

    def start(self, state: AppState, *, in_process_worker: bool | None = None) -> None:
        """Bind to the app's state; with no broker (or when asked) start a worker thread."""
        self.executor = JobExecutor(state)
        self.queue = JobQueue(
            state.settings,
            on_job=self.executor.run_job,
            on_chunk=self.executor.run_chunk,
            on_dead=self.executor.dead,
        )
        self.executor.queue = self.queue
        run_here = self.queue.in_process if in_process_worker is None else in_process_worker
        if run_here:
            self._worker = self.queue.worker(self.threads)
            self._worker.start()
            self.executor.start_heartbeat()

    @property
    def in_process(self) -> bool:
        return self._worker is not None

    def recover(self) -> int:
        """In-process jobs left unfinished by a previous process cannot resume (their messages
        died with it): mark them failed. With a broker the messages wait there: nothing to do."""
        if self.queue is not None and not self.queue.in_process:
            return 0
        with self.db.writing() as s:
            result = s.execute(
                update(Job)
                .where(Job.status.in_(UNFINISHED))
                .values(
                    status="failed", error="interrupted: the service restarted", finished=utcnow()
                )
            )
        return int(getattr(result, "rowcount", 0) or 0)

    def submit(
        self,
        *,
        kind: str,
        fleet_id: int | None,
        params: dict[str, Any],
        job_id: str | None = None,
    ) -> str:
        """Record the job, then send its message; 503 (and the row failed) when the broker
        does not take it."""
        if self.queue is None:
            raise RuntimeError("JobRunner.start() was not called")
        job_id = job_id or str(uuid.uuid4())
        with self.db.writing() as s:
            if s.get(Job, job_id) is None:
                s.add(Job(id=job_id, kind=kind, status="pending", fleet_id=fleet_id, params=params))
        try:
            self.queue.send_job(job_id, kind)
        except Exception as e:
            log.error("job not queued", job_id=job_id, error=str(e))
            with self.db.writing() as s:
                s.execute(
                    update(Job)
                    .where(Job.id == job_id, Job.status == "pending")
                    .values(status="failed", error=f"not queued: {e}", finished=utcnow())
                )
            raise Unavailable("the job queue is unavailable; the job was not started") from None
        metrics.JOBS.labels(kind=kind, outcome="submitted").inc()
        return job_id

    def depth(self) -> dict[str, int]:
        return self.queue.depth() if self.queue is not None else {}

    def shutdown(self, wait: bool = True) -> None:
        if self.executor is not None:
            self.executor.stop()
        if self._worker is not None:
            self._worker.stop(timeout=30_000 if wait else 1_000)
            self._worker = None
        if self.queue is not None:
            self.queue.close()
