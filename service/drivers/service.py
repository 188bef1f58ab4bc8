"""Drivers: create, read, delete."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from service.adaptations.queries import active_adaptation
from service.drivers import queries
from service.drivers.queries import resolve
from service.events.queries import event_count
from service.orm import Driver
from service.schemas import AdaptationOut, DriverOut
from service.state import AppState


def driver_out(state: AppState, session: Session, driver: Driver) -> DriverOut:
    """The driver as the API shows it, with its active delta for the served model."""
    model = state.registry.active
    row = active_adaptation(session, driver_pk=driver.id, version=model.version) if model else None
    return DriverOut(
        driver_id=driver.external_id,
        metadata=driver.meta,
        event_count=event_count(session, driver_pk=driver.id),
        adaptation=AdaptationOut.model_validate(row) if row else None,
        created=driver.created,
    )


def put_driver(
    state: AppState, *, fleet_id: int, driver_id: str, metadata: dict[str, Any] | None
) -> tuple[DriverOut, bool]:
    """Create the driver or replace its metadata; (the driver, whether it was created)."""
    with state.db.writing() as s:
        driver, created = queries.upsert_driver(
            s, fleet_id=fleet_id, driver_id=driver_id, metadata=metadata
        )
        return driver_out(state, s, driver), created


def get_driver(state: AppState, *, fleet_id: int, driver_id: str) -> DriverOut:
    """The driver, its event count and its active delta."""
    with state.db.reading() as s:
        return driver_out(state, s, resolve(s, fleet_id=fleet_id, driver_id=driver_id))


def delete_driver(state: AppState, *, fleet_id: int, driver_id: str) -> None:
    """Remove the driver with its events and deltas."""
    with state.db.writing() as s:
        s.delete(resolve(s, fleet_id=fleet_id, driver_id=driver_id))
    state.registry.cache.invalidate((fleet_id, driver_id))
