"""Adaptations (a driver's deltas) in the database (sessions come from callers)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Connection, Select, select
from sqlalchemy.orm import Session

from service.adaptations.deltas import PackedOutcome
from service.drivers.queries import driver_pk
from service.orm import Adaptation


def active_delta(*columns: Any, driver: Any, version: Any) -> Select[Any]:
    """The one definition of a driver's active delta for a model version: its newest activated
    adaptation (ix_adaptations_lookup). `driver`: its pk, or an expression of it."""
    return (
        select(*columns)
        .where(
            Adaptation.driver_pk == driver,
            Adaptation.artifact_version == version,
            Adaptation.activated.is_(True),
        )
        .order_by(Adaptation.id.desc())
        .limit(1)
    )


def active_adaptation(session: Session, *, driver_pk: int, version: str) -> Adaptation | None:
    """The driver's active delta (its row) for this model version."""
    return session.scalar(active_delta(Adaptation, driver=driver_pk, version=version))


def active_adaptation_id(
    session: Session | Connection, *, fleet_id: int, driver_id: str, version: str
) -> int | None:
    """The id of the driver's active delta for `version` (None: the population model)."""
    query = active_delta(Adaptation.id, driver=driver_pk(fleet_id, driver_id), version=version)
    return session.scalar(query)


def delta_bytes(session: Session | Connection, *, adaptation_id: int) -> bytes | None:
    return session.scalar(select(Adaptation.delta).where(Adaptation.id == adaptation_id))


def add_adaptation(
    session: Session, *, driver_pk: int, version: str, outcome: PackedOutcome
) -> Adaptation:
    """Store an adaptation: its record, its delta, for the model version it adapted."""
    row = Adaptation(
        driver_pk=driver_pk,
        artifact_version=version,
        delta=outcome.delta,
        delta_sha256=outcome.delta_sha256,
        **outcome.record.model_dump(),
    )
    session.add(row)
    return row
