"""The registered artifacts and the one that serves: registering, activating, following."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import structlog
from sqlalchemy.orm import Session

from metafollower.artifact import ArtifactError, Manifest
from service.db import Database
from service.errors import Conflict, Invalid, NotFound, Unavailable
from service.jobs import fleet
from service.models import queries
from service.orm import RegisteredArtifact
from service.registry import ActiveModel, Registry
from service.schemas import ModelOut
from service.state import AppState

log = structlog.get_logger("metafollower.service")


def active_model(state: AppState) -> ActiveModel:
    """The model this process serves now (Unavailable when none is loaded)."""
    model = state.registry.active
    if model is None:
        raise Unavailable(f"no model is loaded: {state.registry.load_error or 'none registered'}")
    return model


def current_model(state: AppState) -> ActiveModel:
    """The active model after reading which one the database marks active (one small read):
    for the routes that do not read it with the driver's delta (adaptations)."""
    model = active_model(state)
    if state.settings.consistency == "strict":
        version = state.lookup.active_version()
        if version is not None and version != model.version:
            follow_model(state.registry, version, lambda: artifact_path(state, version), state.db)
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
    switch's fallback (a fleet re-adaptation under way: service.jobs.fleet) is followed too."""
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


def artifact_path(state: AppState, version: str) -> str | None:
    """Where the registered `version` lives (None: not registered)."""
    with state.db.reading() as s:
        row = queries.artifact_row(s, version=version)
        return row.path if row is not None else None


def model_out(row: RegisteredArtifact) -> ModelOut:
    """The artifact as the API shows it (created and metrics from its manifest)."""
    manifest = row.manifest
    return ModelOut(
        version=row.version,
        weights_sha256=row.weights_sha256,
        created=manifest.get("created"),
        active=row.active,
        path=row.path,
        metrics=manifest.get("metrics", {}),
        manifest=manifest,
    )


def list_models(state: AppState) -> list[ModelOut]:
    """Every registered artifact, oldest first."""
    with state.db.reading() as s:
        return [model_out(row) for row in queries.artifact_rows(s)]


def active_model_out(state: AppState) -> ModelOut:
    """The registered artifact that serves now."""
    model = active_model(state)
    with state.db.reading() as s:
        row = queries.artifact_row(s, version=model.version)
        if row is None:
            raise Unavailable("the loaded model is not registered")
        return model_out(row)


def register_model(state: AppState, *, path: str) -> ModelOut:
    """Verify an artifact directory fully (weights included) and record it. Only a directory
    inside METAFOLLOWER_ARTIFACT_DIR, unless METAFOLLOWER_ALLOW_ANY_ARTIFACT_PATH is set: the
    admin key alone must not make the service load files from anywhere on the server."""
    root = state.settings.artifact_dir.resolve()
    try:
        target = Path(path).resolve()
    except (OSError, ValueError) as e:
        raise Invalid(f"not a usable path ({type(e).__name__})", field="path") from None
    if not state.settings.allow_any_artifact_path and not target.is_relative_to(root):
        raise Invalid(
            "outside the artifact directory (METAFOLLOWER_ARTIFACT_DIR); not registered",
            field="path",
        )
    try:
        loaded = ActiveModel.load(path)
    except ArtifactError as e:
        raise Invalid(f"artifact refused: {e}") from None
    with state.db.writing() as s:
        return model_out(record_artifact(s, manifest=loaded.artifact.manifest, path=str(target)))


def record_artifact(session: Session, *, manifest: Manifest, path: str) -> RegisteredArtifact:
    """Insert the artifact, or update the one registered with its version to its current path
    and manifest; Conflict when that version is registered with other weights."""
    row = queries.artifact_row(session, version=manifest.version)
    if row is not None and row.weights_sha256 != manifest.weights_sha256:
        raise Conflict(f"version {row.version!r} is registered with other weights")
    return queries.save_artifact(session, manifest=manifest, path=path, row=row)


def activate_model(state: AppState, *, version: str, readapt: bool = False) -> ModelOut:
    """Switch serving to `version`; on any verification failure the old model keeps serving.
    With `readapt`, the previous model's deltas keep serving each driver until a fleet
    re-adaptation has stored the driver's new one (service.jobs.fleet)."""
    with state.db.reading() as s:
        row = queries.artifact_row(s, version=version)
        if row is None:
            raise NotFound(f"model version {version!r} is not registered")
        path, expected = row.path, row.weights_sha256
    try:
        loaded = ActiveModel.load(path)
    except ArtifactError as e:
        raise Conflict(f"not activated, the current model keeps serving: {e}") from None
    if loaded.artifact.manifest.weights_sha256 != expected:
        raise Conflict("not activated: the weights on disk differ from the registered ones")
    state.registry.remember(loaded)  # other requests that see the new row find it loaded
    with state.db.writing() as s:
        previous = fleet.fallback_for_switch(s, version) if readapt else None
        queries.mark_active(s, version=version, fallback=previous)
    state.registry.activate(loaded, fleet.load_fallback(state.registry, state.db, previous))
    log.info("model activated", version=version)
    with state.db.reading() as s:
        row = queries.artifact_row(s, version=version)
        assert row is not None
        return model_out(row)
