"""Registered artifacts in the database (sessions come from callers)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Select, select, update
from sqlalchemy.orm import Session

from metafollower.artifact import Manifest
from service.orm import RegisteredArtifact


def active_artifact(*columns: Any) -> Select[Any]:
    """The one definition of the active model: the newest artifact marked active."""
    return (
        select(*columns)
        .where(RegisteredArtifact.active.is_(True))
        .order_by(RegisteredArtifact.id.desc())
        .limit(1)
    )


def active_artifact_row(session: Session) -> RegisteredArtifact | None:
    return session.scalar(active_artifact(RegisteredArtifact))


def artifact_rows(session: Session) -> list[RegisteredArtifact]:
    return list(session.scalars(select(RegisteredArtifact).order_by(RegisteredArtifact.id)))


def artifact_row(session: Session, *, version: str) -> RegisteredArtifact | None:
    return session.scalar(select(RegisteredArtifact).where(RegisteredArtifact.version == version))


def save_artifact(
    session: Session, *, manifest: Manifest, path: str, row: RegisteredArtifact | None
) -> RegisteredArtifact:
    """Insert the artifact, or bring `row` (its version, registered before) to its current
    path and manifest (an upgraded manifest keeps version and weights)."""
    if row is not None:
        row.path = path
        row.manifest = manifest.to_json()
        return row
    row = RegisteredArtifact(
        version=manifest.version,
        path=path,
        weights_sha256=manifest.weights_sha256,
        manifest=manifest.to_json(),
        active=False,
    )
    session.add(row)
    session.flush()
    return row


def mark_active(session: Session, *, version: str, fallback: str | None = None) -> None:
    """`version` becomes the one active artifact; `fallback`: whose deltas serve meanwhile."""
    session.execute(
        update(RegisteredArtifact).where(RegisteredArtifact.version != version).values(active=False)
    )
    session.execute(
        update(RegisteredArtifact)
        .where(RegisteredArtifact.version == version)
        .values(active=True, fallback_version=fallback if fallback != version else None)
    )


def clear_fallback(session: Session, *, version: str) -> None:
    session.execute(
        update(RegisteredArtifact)
        .where(RegisteredArtifact.version == version)
        .values(fallback_version=None)
    )
