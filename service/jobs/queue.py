"""The message queue under the jobs: Dramatiq, on RabbitMQ or in-process.

A message carries only a job id (and, for a fleet re-adaptation, a chunk of driver ids); the
job itself, its parameters, status, attempts and progress are rows in the database
(service.jobs.runner). What the broker adds is delivery:

- RabbitMQ (METAFOLLOWER_BROKER_URL=amqp://…): durable queues, a message is acknowledged only
  after its job returned, so a worker that dies (SIGKILL, a lost machine) leaves its messages
  unacknowledged and RabbitMQ hands them to another worker when the connection drops. Failed
  messages come back after an exponential back-off (Dramatiq's Retries, through a delay queue)
  and after `job_retries` retries go to the dead-letter queue PREFIX.jobs.XQ (and the job row
  is marked `dead`).
- in-process (no broker URL): Dramatiq's StubBroker and a worker thread in the serving
  process: the same actors, retries, back-off and dead-letter state, but a message lives in
  that process's memory only.

Queues: PREFIX.jobs (adaptations, the start of a fleet re-adaptation), PREFIX.fleet (its
chunks: a fleet of 10,000 drivers is 400 messages, which must not hold up a single driver's
adaptation queued behind them) and PREFIX.train (retraining: hours of one core), so that a
worker can also be kept for one of them (`metafollower-service worker --queues train`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import dramatiq
import structlog
from dramatiq.brokers.stub import StubBroker
from dramatiq.middleware import Middleware, Retries

from service.config import Settings

log = structlog.get_logger("metafollower.queue")

# Dramatiq's TimeLimit interrupts an actor after this long (its default is 10 minutes: a
# fleet chunk or a retraining takes longer). RabbitMQ's own consumer_timeout (30 min by
# default) must exceed the longest job too: see compose.yaml.
JOB_TIME_LIMIT_MS = 2 * 3600 * 1000
TRAIN_TIME_LIMIT_MS = 24 * 3600 * 1000

OnJob = Callable[[str], None]
OnChunk = Callable[[str, list[int]], None]
OnDead = Callable[[str, list[int] | None, BaseException], None]


class _DeadLetters(Middleware):
    """After Dramatiq's Retries gave up on a message (it is then dead-lettered), tell the job
    table: the job's row, or a chunk's drivers, must not wait for it forever."""

    def __init__(self, on_dead: OnDead):
        self.on_dead = on_dead

    def after_process_message(
        self, broker: Any, message: Any, *, result: Any = None, exception: Any = None
    ) -> None:
        if exception is None or not message.failed:
            return
        job_id = message.args[0]
        chunk = list(message.args[1]) if len(message.args) > 1 else None
        try:
            self.on_dead(job_id, chunk, exception)
        except Exception as e:  # the message is dead-lettered all the same
            log.error("could not mark a dead job", job_id=job_id, error=str(e))


def make_broker(settings: Settings) -> dramatiq.Broker:
    if settings.broker_url is None:
        return StubBroker()
    from dramatiq.brokers.rabbitmq import RabbitmqBroker

    # confirm_delivery: an enqueue returns once RabbitMQ has the message (persistent, on a
    # durable queue), so a job answered 202 is not lost in a socket buffer.
    return RabbitmqBroker(url=settings.broker_url.get_secret_value(), confirm_delivery=True)


class JobQueue:
    """The broker and the three actors; `on_*` run the work (service.jobs.runner.JobExecutor)."""

    def __init__(
        self,
        settings: Settings,
        *,
        on_job: OnJob,
        on_chunk: OnChunk,
        on_dead: OnDead,
        broker: dramatiq.Broker | None = None,
    ):
        self.settings = settings
        self.broker = broker or make_broker(settings)
        # "after" hooks run in reverse order: placed before Retries, ours runs after it decided
        self.broker.add_middleware(_DeadLetters(on_dead), before=Retries)
        self.jobs_queue = f"{settings.queue_prefix}.jobs"
        self.fleet_queue = f"{settings.queue_prefix}.fleet"
        self.train_queue = f"{settings.queue_prefix}.train"
        retry = {
            "max_retries": settings.job_retries,
            "min_backoff": settings.job_backoff_ms,
            "max_backoff": settings.job_backoff_max_ms,
        }
        prefix = settings.queue_prefix

        def actor(fn, name: str, queue: str, priority: int, limit_ms: int) -> dramatiq.Actor:
            options = {**retry, "time_limit": limit_ms}
            return dramatiq.Actor(
                fn,
                broker=self.broker,
                actor_name=f"{prefix}.{name}",
                queue_name=queue,
                priority=priority,
                options=options,
            )

        self._job = actor(on_job, "run_job", self.jobs_queue, 0, JOB_TIME_LIMIT_MS)
        self._train = actor(on_job, "run_training", self.train_queue, 0, TRAIN_TIME_LIMIT_MS)
        # a worker holding a job and a chunk runs the job first
        self._chunk = actor(on_chunk, "run_chunk", self.fleet_queue, 10, JOB_TIME_LIMIT_MS)

    @property
    def in_process(self) -> bool:
        return isinstance(self.broker, StubBroker)

    @property
    def queues(self) -> list[str]:
        return [self.jobs_queue, self.fleet_queue, self.train_queue]

    def send_job(self, job_id: str, kind: str) -> None:
        (self._train if kind == "retrain" else self._job).send(job_id)

    def send_chunk(self, job_id: str, driver_pks: list[int]) -> None:
        self._chunk.send(job_id, driver_pks)

    def depth(self) -> dict[str, int]:
        """Messages waiting (ready + delayed for a retry) and dead-lettered, per queue."""
        out: dict[str, int] = {}
        for name in self.queues:
            if self.in_process:
                assert isinstance(self.broker, StubBroker)
                ready = self.broker.queues.get(name)
                delayed = self.broker.queues.get(f"{name}.DQ")
                out[name] = (ready.qsize() if ready else 0) + (delayed.qsize() if delayed else 0)
                out[f"{name}.XQ"] = len(self.broker.dead_letters_by_queue.get(name, []))
            else:
                ready_n, delayed_n, dead_n = self.broker.get_queue_message_counts(name)  # type: ignore[attr-defined]
                out[name], out[f"{name}.XQ"] = ready_n + delayed_n, dead_n
        return out

    def worker(self, threads: int, queues: list[str] | None = None) -> dramatiq.Worker:
        """A Dramatiq worker over `queues` (short names: jobs, fleet, train; default all)."""
        names = [f"{self.settings.queue_prefix}.{q}" for q in queues] if queues else self.queues
        unknown = set(names) - set(self.queues)
        if unknown:
            raise ValueError(f"unknown queue(s) {sorted(unknown)}: choose from jobs, fleet, train")
        worker = dramatiq.Worker(self.broker, queues=set(names), worker_threads=max(1, threads))
        # Dramatiq prefetches 2 messages per thread and queue; a CPU-bound worker holding a
        # second chunk while another worker idles only slows a fleet job down: one at a time.
        worker.queue_prefetch = max(1, threads)
        return worker

    def close(self) -> None:
        self.broker.close()
