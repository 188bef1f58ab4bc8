"""What the routes do, as plain functions over the app state (keyword-only arguments)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import structlog
from sqlalchemy.orm import Session

from metafollower.artifact import ArtifactError, read_manifest
from metafollower.events import read_events, write_events
from metafollower.inference import Weights
from metafollower.personalize import NotAdaptable
from service import fleet, metrics, store
from service.db import Database
from service.deltas import PackedOutcome, weights_with_delta
from service.problems import Problem, invalid, not_found
from service.registry import ActiveModel, DriverWeights, Registry
from service.schemas import AdaptResult
from service.state import AppState

log = structlog.get_logger("metafollower.service")


def active_model(state: AppState) -> ActiveModel:
    model = state.registry.active
    if model is None:
        raise Problem(503, f"no model is loaded: {state.registry.load_error or 'none registered'}")
    return model


def current_model(state: AppState) -> ActiveModel:
    """The active model after reading which one the database marks active (one small read):
    for the routes that do not read it with the driver's delta (adaptations)."""
    model = active_model(state)
    if state.settings.consistency == "strict":
        version = state.lookup.active_version()
        if version is not None and version != model.version:
            follow_model(state.registry, version, lambda: _artifact_path(state, version), state.db)
            model = active_model(state)
    return model


def follow_model(
    registry: Registry,
    version: str,
    path: Callable[[], str | None],
    db: Database | None = None,
) -> ActiveModel | None:
    """Serve `version` (marked active in the database by any worker or instance); a model
    that cannot be loaded is logged and the current one keeps serving. With `db`, the
    switch's fallback (a fleet re-adaptation under way: service.fleet) is followed too."""
    current = registry.active
    try:
        model = registry.follow(version, path)
    except ArtifactError as e:
        log.error(
            "active artifact refused; keeping the current model", version=version, error=str(e)
        )
        return current
    if model is not current and model is not None:
        log.info("model switched by another worker or instance", version=version)
        if db is not None:
            fleet.sync_fallback(db, registry)
    return model


def _artifact_path(state: AppState, version: str) -> str | None:
    with state.db.reading() as s:
        row = store.artifact_row(s, version=version)
        return row.path if row is not None else None


def driver_weights(
    state: AppState, *, fleet_id: int, driver_id: str
) -> tuple[ActiveModel, DriverWeights]:
    """The weights to serve a driver.

    With `consistency = "strict"` (the default) every call reads, in one statement, the
    version of the active model and the id of the driver's active delta for the served one
    (service.lookup): an artifact switch, a deletion or an activation made through any worker
    or instance is seen by the next request. The cached weights are used only if they came
    from that delta. With "ttl" a cached entry is trusted until the cache TTL.
    """
    model = active_model(state)
    key = (fleet_id, driver_id)
    cached = state.registry.cache.get(key, model.version)
    if state.settings.consistency == "ttl" and cached is not None:
        metrics.CACHE_LOOKUPS.labels(result="hit").inc()
        return cached.model or model, cached
    version, current = state.lookup.current(
        fleet_id=fleet_id, driver_id=driver_id, version=model.version
    )
    if version is not None and version != model.version:
        switched = follow_model(
            state.registry, version, lambda: _artifact_path(state, version), state.db
        )
        if switched is not None and switched.version == version:
            model = switched
            cached = state.registry.cache.get(key, model.version)
            _, current = state.lookup.current(
                fleet_id=fleet_id, driver_id=driver_id, version=model.version
            )
    served = model
    fallback = state.registry.fallback  # a fleet re-adaptation under way: the old deltas
    if fallback is not None and current is None:
        with state.db.engine.connect() as conn:
            current, served_version = fleet.serving_adaptation(
                conn,
                fleet_id=fleet_id,
                driver_id=driver_id,
                version=model.version,
                fallback=fallback.version,
            )
        served = fallback if served_version == fallback.version else model
    if cached is not None and cached.adaptation_id == current:
        metrics.CACHE_LOOKUPS.labels(result="hit").inc()
        return cached.model or model, cached
    metrics.CACHE_LOOKUPS.labels(result="miss").inc()
    data = state.lookup.delta(current) if current is not None else None
    if data is None:
        current, served = None, model  # deleted between the two reads: the population model
    weights = DriverWeights(
        model.version,
        Weights.of(weights_with_delta(served, data)),
        data is not None,
        current,
        served if served is not model else None,
    )
    state.registry.cache.put(key, weights)
    return served, weights


def adapt_driver(
    state: AppState, *, fleet_id: int, driver_id: str, steps: int | None
) -> AdaptResult:
    """Run the inner loop on the driver's stored events and store the delta (guarded);
    `steps` None: the artifact's K."""
    model = current_model(state)
    with state.db.reading() as s:
        driver_pk = store.get_driver_or_404(s, fleet_id=fleet_id, driver_id=driver_id).id
    out = compute_adaptation(
        state, model=model, driver_pk=driver_pk, driver_id=driver_id, steps=steps
    )
    with state.db.writing() as s:
        store_adaptation(s, driver_pk=driver_pk, model=model, out=out)
    state.registry.cache.invalidate((fleet_id, driver_id))
    return adaptation_answer(driver_id, model, out)


def compute_adaptation(
    state: AppState, *, model: ActiveModel, driver_pk: int, driver_id: str, steps: int | None
) -> PackedOutcome:
    """The adaptation's outcome, computed but not stored: a job stores it in the transaction
    that finishes the job (service.jobs), so that a job run twice after a worker's death
    stores it once."""
    with state.db.reading() as s:
        if s.get(store.Driver, driver_pk) is None:
            raise not_found(f"driver {driver_id!r}")
        previous = store.active_adaptation(s, driver_pk=driver_pk, version=model.version)
    try:
        with metrics.ADAPT_SECONDS.time():
            out = state.adapter.run_stored(
                state.db,
                model,
                driver_pk=driver_pk,
                previous=previous.delta if previous is not None else None,
                steps=steps,
            )
    except NotAdaptable as e:
        metrics.ADAPT_FAILURES.inc()
        raise Problem(409, str(e)) from None
    except Exception:
        metrics.ADAPT_FAILURES.inc()
        raise
    if out is None:
        raise Problem(409, f"driver {driver_id!r} has no stored events to adapt on")
    return out


def store_adaptation(
    session: Session, *, driver_pk: int, model: ActiveModel, out: PackedOutcome
) -> None:
    store.add_adaptation(session, driver_pk=driver_pk, version=model.version, outcome=out)
    metrics.ADAPTATIONS.labels(activated=str(out.record.activated).lower()).inc()


def adaptation_answer(driver_id: str, model: ActiveModel, out: PackedOutcome) -> AdaptResult:
    return AdaptResult(driver_id=driver_id, model_version=model.version, **out.record.model_dump())


def register_model(state: AppState, *, path: str) -> dict[str, Any]:
    """Verify an artifact directory fully (weights included) and record it. Only a directory
    inside METAFOLLOWER_ARTIFACT_DIR, unless METAFOLLOWER_ALLOW_ANY_ARTIFACT_PATH is set: the
    admin key alone must not make the service load files from anywhere on the server."""
    root = state.settings.artifact_dir.resolve()
    try:
        target = Path(path).resolve()
    except (OSError, ValueError) as e:
        raise invalid("path", f"not a usable path ({type(e).__name__})") from None
    if not state.settings.allow_any_artifact_path and not target.is_relative_to(root):
        raise invalid(
            "path", "outside the artifact directory (METAFOLLOWER_ARTIFACT_DIR); not registered"
        )
    try:
        loaded = ActiveModel.load(path)
    except ArtifactError as e:
        raise Problem(422, f"artifact refused: {e}") from None
    with state.db.writing() as s:
        row, _ = store.register_artifact(
            s, manifest=loaded.artifact.manifest, path=str(Path(path).resolve())
        )
        return model_out(row)


def activate_model(state: AppState, *, version: str, readapt: bool = False) -> dict[str, Any]:
    """Switch serving to `version`; on any verification failure the old model keeps serving.
    With `readapt`, the previous model's deltas keep serving each driver until a fleet
    re-adaptation has stored the driver's new one (service.fleet)."""
    with state.db.reading() as s:
        row = store.artifact_row(s, version=version)
        if row is None:
            raise Problem(404, f"model version {version!r} is not registered")
        path, expected = row.path, row.weights_sha256
    try:
        loaded = ActiveModel.load(path)
    except ArtifactError as e:
        raise Problem(409, f"not activated, the current model keeps serving: {e}") from None
    if loaded.artifact.manifest.weights_sha256 != expected:
        raise Problem(409, "not activated: the weights on disk differ from the registered ones")
    state.registry.remember(loaded)  # other requests that see the new row find it loaded
    with state.db.writing() as s:
        previous = fleet.fallback_for_switch(s, version) if readapt else None
        store.mark_active(s, version=version, fallback=previous)
    state.registry.activate(loaded, fleet.load_fallback(state.registry, state.db, previous))
    log.info("model activated", version=version)
    with state.db.reading() as s:
        row = store.artifact_row(s, version=version)
        assert row is not None
        return model_out(row)


def model_out(row: store.RegisteredArtifact) -> dict[str, Any]:
    manifest = row.manifest
    return {
        "version": row.version,
        "weights_sha256": row.weights_sha256,
        "created": manifest.get("created"),
        "active": row.active,
        "path": row.path,
        "metrics": manifest.get("metrics", {}),
        "manifest": manifest,
    }


def exported_driver_id(fleet: str, driver_id: str) -> str:
    """A stored driver's id in an exported events file: FLEET/DRIVER. Driver ids hold no "/"
    (`schemas.ID_PATTERN`), so two drivers never share one, whatever their fleets are named."""
    return f"{fleet}/{driver_id}"


def export_events(state: AppState, *, fleet_id: int | None, path: Path) -> int:
    """Write the stored events as a canonical events file (driver ids as FLEET/DRIVER)."""
    events = []
    with state.db.reading() as s:
        for fid, fleet_name, driver_id in store.drivers_with_events(s, fleet_id=fleet_id):
            driver = store.get_driver_or_404(s, fleet_id=fid, driver_id=driver_id)
            for ev in store.load_events(s, driver=driver):
                ev.driver_id = exported_driver_id(fleet_name, driver_id)
                events.append(ev)
    if events:
        write_events(events, path)
    return len(events)


def retrain(
    state: AppState, *, params: dict[str, Any], fleet_id: int | None, job_id: str
) -> dict[str, Any]:
    """Run the trainer's CLI in a separate process on the stored (+ base) events, register
    the artifact and (`activate`) switch to it and start the fleet re-adaptation.

    Run again for the same job (its worker died), every step is idempotent: the artifact
    directory is the job's own (a finished training is not run again), registering a
    version registers it once, the re-adaptation job's id is derived from this job's."""
    out_root = state.settings.artifact_dir.resolve()
    out_root.mkdir(parents=True, exist_ok=True)
    out = out_root / f"retrain-{job_id}"
    resumed = (out / "manifest.json").exists()  # trained by an earlier attempt of the job
    stored = None if resumed else _train_into(state, params=params, fleet_id=fleet_id, out=out)
    manifest = read_manifest(out)
    registered = register_model(state, path=str(out))
    result: dict[str, Any] = {
        "version": manifest.version,
        "path": str(out),
        "stored_events": stored,
        "resumed": resumed,
        "registered": registered["version"],
    }
    if params.get("activate"):
        activate_model(state, version=manifest.version, readapt=True)
        readapt_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"metafollower:readapt:{job_id}"))
        state.jobs.submit(
            kind="readapt",
            fleet_id=None,
            params={"model_version": manifest.version, "after": job_id},
            job_id=readapt_id,
        )
        result["activated"] = True
        result["readapt_job"] = readapt_id
    return json.loads(json.dumps(result, default=str))


def _train_into(state: AppState, *, params: dict[str, Any], fleet_id: int | None, out: Path) -> int:
    """Train in a scratch directory beside `out` (the job's: what a killed attempt left there
    is removed first), then rename: `out` is whole or absent."""
    scratch_root = out.with_name(f".{out.name}.partial")
    shutil.rmtree(scratch_root, ignore_errors=True)
    scratch_root.mkdir(parents=True)
    try:
        return _train_in(state, params=params, fleet_id=fleet_id, out=out, tmp=str(scratch_root))
    finally:
        shutil.rmtree(scratch_root, ignore_errors=True)


def _train_in(
    state: AppState, *, params: dict[str, Any], fleet_id: int | None, out: Path, tmp: str
) -> int:
    events_path = Path(tmp) / "events.csv"
    stored = export_events(state, fleet_id=fleet_id, path=events_path)
    base = params.get("base_events")
    if base:
        combined = read_events(base) + (read_events(events_path) if stored else [])
        write_events(combined, events_path)
    elif not stored:
        raise ValueError("no stored events and no base_events file: nothing to train on")
    scratch = Path(tmp) / "artifact"
    cmd = [
        sys.executable,
        "-m",
        "trainer",
        "train",
        "--events",
        str(events_path),
        "--out",
        str(scratch),
        "--seed",
        str(params.get("seed", 0)),
    ]
    if params.get("quick"):
        cmd.append("--quick")
    for flag in ("meta_iters", "pretrain_iters"):
        if params.get(flag) is not None:
            cmd += [f"--{flag.replace('_', '-')}", str(params[flag])]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, check=False, preexec_fn=_die_with_parent
    )
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        message = f"trainer exited with {proc.returncode}: {tail[0]}"
        if proc.returncode == 2:  # the trainer refused its input: retrying cannot help
            raise ValueError(message)
        raise RuntimeError(message)  # killed, out of memory, …: retried
    scratch.replace(out)
    return stored


def _die_with_parent() -> None:
    """In the trainer's child process (Linux): SIGKILL it when the worker that started it dies,
    instead of leaving it training for a job whose message goes to another worker."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
