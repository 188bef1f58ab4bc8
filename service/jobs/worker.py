"""`metafollower-service worker`: a process that runs jobs from RabbitMQ.

It builds the same state as a serving process (migrations under the lock, the active model
and its watcher, the fallback model during a fleet re-adaptation) but answers no HTTP: it
adapts in its own process (no adaptation pool) and consumes PREFIX.jobs, PREFIX.fleet and
PREFIX.train (or the ones given). Start as many as there are cores to spare, on any machine
that reaches the database, the broker and the artifact directory.

SIGTERM or SIGINT: the job at hand is finished (up to `--grace` seconds), prefetched
messages go back to the broker. SIGKILL or a lost machine: RabbitMQ hands the unacknowledged
messages to another worker, and the job table's fencing (service.jobs.runner) completes each
job once.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

import structlog

from service import logs, metrics
from service.config import Settings

log = structlog.get_logger("metafollower.worker")


def run(
    settings: Settings,
    *,
    queues: list[str] | None = None,
    threads: int = 1,
    metrics_port: int | None = None,
    grace_s: float = 60.0,
) -> int:
    from service.startup import build_state

    logs.configure(settings.log_level, settings.log_json)
    if settings.broker_url is None:
        log.error(
            "a worker needs a broker: set METAFOLLOWER_BROKER_URL=amqp://… (without one, "
            "`metafollower-service serve` runs the jobs itself)"
        )
        return 2
    # adapt here: this process is the worker (no pool of processes under it)
    state = build_state(settings.model_copy(update={"adapt_processes": 0}))
    jobs = state.jobs
    assert jobs.queue is not None and jobs.executor is not None
    worker = jobs.queue.worker(threads, queues)
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("stopping", signal=signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if metrics_port:
        from prometheus_client import start_http_server

        start_http_server(metrics_port)
    jobs.executor.start_heartbeat()
    worker.start()
    log.info(
        "worker ready",
        worker=jobs.executor.worker,
        queues=sorted(worker.consumer_whitelist or jobs.queue.queues),
        threads=threads,
    )
    while not stop.wait(15.0):
        metrics.observe_queues(jobs)
    worker.stop(timeout=int(grace_s * 1000))
    jobs.shutdown(wait=False)
    if state.watcher is not None:
        state.watcher.stop()
    state.db.dispose()
    log.info("worker stopped")
    return 0
