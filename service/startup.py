"""Start-up: migrate, sync fleets, load the model, recover jobs."""

from __future__ import annotations

import threading
import time

import structlog

from metafollower import kernel
from metafollower.artifact import ArtifactError
from service.adaptations.pool import AdaptPool
from service.config import Settings
from service.db import Database, migration_lock, upgrade
from service.drivers.queries import ensure_fleets
from service.jobs import fleet
from service.jobs.runner import JobRunner
from service.lookup import Lookup
from service.models.queries import active_artifact_row, mark_active
from service.models.service import follow_model, record_artifact
from service.registry import ActiveModel, DriverCache, Registry, configure_torch
from service.security import DEFAULT_FLEET, KeyRing, RateLimiter
from service.state import AppState

log = structlog.get_logger("metafollower.service")


def build_state(settings: Settings) -> AppState:
    configure_torch(settings.torch_threads)
    db = Database(settings.database_url)
    fleet_keys = settings.fleet_keys
    registry = Registry(DriverCache(settings.cache_size, settings.cache_ttl_s))
    with migration_lock(settings.database_url):  # other workers wait: no start-up races
        if settings.auto_migrate:
            upgrade(settings.database_url, lock=False)
        with db.writing() as s:
            fleet_ids = ensure_fleets(s, sorted(fleet_keys) or [DEFAULT_FLEET])
        load_model(db, registry, settings)
    admin = settings.admin_key.get_secret_value() if settings.admin_key else None
    limiter = RateLimiter(settings.rate_limit, settings.rate_limit_storage, db)
    keys = KeyRing(fleet_keys, admin, fleet_ids, limiter if limiter.items else None)
    if keys.open:
        log.warning(
            "no METAFOLLOWER_API_KEYS: the service runs open, every caller is fleet 'default'"
        )
    if admin is None:
        log.info("no METAFOLLOWER_ADMIN_KEY: the admin API is disabled")
    started = time.perf_counter()
    kernel.warm_up()  # compiled once per machine (Numba's disk cache), loaded in ~1 s after
    log.info("serving kernels ready", seconds=round(time.perf_counter() - started, 2))
    fleet.sync_fallback(db, registry)  # a fleet re-adaptation under way: the old model too
    jobs = JobRunner(db, settings.job_workers)
    adapter = AdaptPool(
        settings.adapt_processes,
        settings.torch_threads,
        settings.adapt_nice,
        adapt_threads=settings.adapt_threads,
    )
    adapter.warm_up()
    state = AppState(
        settings=settings,
        db=db,
        registry=registry,
        keys=keys,
        jobs=jobs,
        lookup=Lookup(db),
        adapter=adapter,
    )
    jobs.start(state)  # no broker: an in-process worker; with one, this process only sends
    if recovered := jobs.recover():
        log.warning("jobs interrupted by a restart marked failed", count=recovered)
    if settings.model_refresh_s > 0:
        state.watcher = ModelWatcher(db, registry, settings.model_refresh_s)
        state.watcher.start()
    return state


class ModelWatcher(threading.Thread):
    """Follows the active model in the database every `every_s` seconds. Predictions and
    rollouts read the active version themselves (service.adaptations.service.driver_weights);
    this keeps /readyz, the uploads' and styles' checks of an idle worker current too."""

    def __init__(self, db: Database, registry: Registry, every_s: float):
        super().__init__(name="model-watcher", daemon=True)
        self.db, self.registry, self.every_s = db, registry, every_s
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(self.every_s):
            try:
                self.check()
            except Exception as e:  # a failed check leaves the current model serving
                log.warning("model check failed", error=str(e))

    def check(self) -> None:
        with self.db.reading() as s:
            row = active_artifact_row(s)
            if row is None:
                return
            version, path = row.version, row.path
        follow_model(self.registry, version, lambda: path)
        if self.registry.active is not None and self.registry.active.version == version:
            fleet.sync_fallback(self.db, self.registry)  # a fleet re-adaptation's old model

    def stop(self) -> None:
        self.stopped.set()


def load_model(db: Database, registry: Registry, settings: Settings) -> None:
    """Serve the model marked active in the database; the configured artifact is registered
    at every start and becomes active when none is. A broken artifact never serves."""
    try:
        configured = ActiveModel.load(settings.artifact)
    except ArtifactError as e:
        configured = None
        log.error("configured artifact refused", path=str(settings.artifact), error=str(e))
        registry.load_error = f"configured artifact refused: {e}"
    with db.writing() as s:
        if configured is not None:
            record_artifact(
                s, manifest=configured.artifact.manifest, path=str(settings.artifact.resolve())
            )
        active = active_artifact_row(s)
        if active is None and configured is not None:
            mark_active(s, version=configured.version)
            active_path, active_version = str(settings.artifact.resolve()), configured.version
        elif active is not None:
            active_path, active_version = active.path, active.version
        else:
            return
    if configured is not None and configured.version == active_version:
        registry.activate(configured)
    else:
        try:
            registry.activate(ActiveModel.load(active_path))
        except ArtifactError as e:
            registry.load_error = f"active model {active_version} refused: {e}"
            log.error("active artifact refused", version=active_version, error=str(e))
            return
    log.info("model loaded", version=active_version)
