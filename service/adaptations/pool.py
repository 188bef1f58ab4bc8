"""Adaptations in worker processes.

The inner loop is CPU-bound (Python and small torch ops). Run in the serving process's thread
pool it held the GIL for most of each adaptation, and the event loop, which answers every
prediction, waited: with 32 clients of which 1 in 8 adapted, 41 % of the event loop's 100 ms
ticks came more than 250 ms late and a prediction's p50 went from 82 ms to 225 ms
(reports/reliability.md, "where the time goes"). In a separate process an adaptation competes
for a core, not for the serving process's GIL; `adapt_processes` bounds how many run at once.

The worker loads the artifact from its path (verified again, cached per version) and reads
the driver's events from the database itself: loading and unpickling a driver's events cost
the serving process CPU (and so its event loop the GIL) for every adaptation, which put a
prediction's p99 above 50 ms under mixed load. It returns plain data (`PackedOutcome`: the
record and the packed delta), no tensors across the process border.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from sqlalchemy import make_url

from metafollower import kernel
from metafollower.events import Event
from service.adaptations.deltas import PackedOutcome, weights_with_delta
from service.db import Database
from service.events.queries import load_events
from service.orm import Driver
from service.registry import ActiveModel, configure_torch

_MODELS: dict[str, ActiveModel] = {}  # in a worker: the artifact it adapts for
_DATABASES: dict[str, Database] = {}  # in a worker: where it reads events from


def _init_worker(threads: int, nice: int, parent: int, adapt_threads: int = 1) -> None:
    configure_torch(threads)
    if adapt_threads > 1:
        kernel.set_threads(adapt_threads)
    if nice > 0:
        os.nice(nice)  # an adaptation yields the cores to the serving process first
    threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()


def _exit_with(parent: int, every_s: float = 0.5) -> None:
    """End this worker once the serving process is gone. A server killed (or stopped while
    its workers were still starting) left them running, ~600 MB each, re-parented to init."""
    while os.getppid() == parent:
        time.sleep(every_s)
    os._exit(0)


def _ready() -> bool:
    return True


def adapt_plain(
    model: ActiveModel, events: list[Event], previous: bytes | None, steps: int | None
) -> PackedOutcome:
    """One adaptation from the driver's previous delta (None: the population model)."""
    current = weights_with_delta(model, previous) if previous is not None else None
    return PackedOutcome.of(model.adapter.personalize(events, current, steps))


def stored_events(db: Database, *, driver_pk: int) -> list[Event]:
    """The driver's stored events (none when the driver is gone)."""
    with db.reading() as s:
        driver = s.get(Driver, driver_pk)
        return load_events(s, driver=driver) if driver is not None else []


def _worker_model(path: str, version: str) -> ActiveModel:
    model = _MODELS.get(version)
    if model is None:
        model = ActiveModel.load(path)
        if model.version != version:
            raise RuntimeError(f"{path} now holds {model.version}, not {version}")
        _MODELS.clear()
        _MODELS[version] = model
    return model


def _adapt_stored_in_worker(
    path: str,
    version: str,
    database_url: str,
    driver_pk: int,
    previous: bytes | None,
    steps: int | None,
) -> PackedOutcome | None:
    model = _worker_model(path, version)
    db = _DATABASES.get(database_url)
    if db is None:
        db = _DATABASES[database_url] = Database(database_url)
    events = stored_events(db, driver_pk=driver_pk)
    return adapt_plain(model, events, previous, steps) if events else None


class AdaptPool:
    """`processes` worker processes (spawned lazily; 0: adapt in the calling thread)."""

    def __init__(
        self, processes: int, torch_threads: int = 1, nice: int = 0, *, adapt_threads: int = 1
    ):
        self.processes, self.torch_threads, self.nice = processes, torch_threads, nice
        self.adapt_threads = adapt_threads  # each adaptation's (`kernel`'s threads)
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    self.processes,
                    mp_context=multiprocessing.get_context("spawn"),  # the server has threads
                    initializer=_init_worker,
                    initargs=(self.torch_threads, self.nice, os.getpid(), self.adapt_threads),
                )
            return self._pool

    def warm_up(self) -> None:
        """Start the workers now, so the first adaptation does not wait for them."""
        if self.processes > 0:
            pool = self._executor()
            for _ in range(self.processes):
                pool.submit(_ready)

    def adapts_here(self, db: Database) -> bool:
        """True when the calling thread adapts: no worker processes, or an in-memory database
        (which another process cannot read)."""
        return self.processes <= 0 or make_url(db.url).database in (None, "", ":memory:")

    def run_stored(
        self,
        db: Database,
        model: ActiveModel,
        *,
        driver_pk: int,
        previous: bytes | None,
        steps: int | None,
        events: list[Event] | None = None,
    ) -> PackedOutcome | None:
        """Adapt on the driver's stored events (None: it has none). `events`: the caller read
        them already (only used when `adapts_here`; a worker process reads its own)."""
        if self.adapts_here(db):
            if events is None:
                events = stored_events(db, driver_pk=driver_pk)
            return adapt_plain(model, events, previous, steps) if events else None
        path = str(model.artifact.path)
        args = (path, model.version, db.url, driver_pk, previous, steps)
        try:
            return self._executor().submit(_adapt_stored_in_worker, *args).result()
        except BrokenProcessPool:  # a worker died (killed, out of memory): start afresh
            with self._lock:
                self._pool = None
            raise RuntimeError("the adaptation worker process died; retry") from None

    def shutdown(self) -> None:
        with self._lock:
            if self._pool is not None:
                # wait: workers still starting up would otherwise outlive the server
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
