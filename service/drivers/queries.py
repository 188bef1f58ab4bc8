"""Fleets and drivers in the database (sessions come from callers)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from service.errors import not_found
from service.orm import Driver, Fleet, StoredEvent


def ensure_fleets(session: Session, names: list[str]) -> dict[str, int]:
    """Fleet name → id, creating the missing ones."""
    existing = {f.name: f.id for f in session.scalars(select(Fleet).where(Fleet.name.in_(names)))}
    for name in names:
        if name not in existing:
            fleet = Fleet(name=name)
            session.add(fleet)
            session.flush()
            existing[name] = fleet.id
    return existing


def get_driver(session: Session, *, fleet_id: int, driver_id: str) -> Driver | None:
    """The driver by its fleet and external id (the drivers' unique key)."""
    return session.scalar(
        select(Driver).where(Driver.fleet_id == fleet_id, Driver.external_id == driver_id)
    )


def resolve(session: Session, *, fleet_id: int, driver_id: str) -> Driver:
    """The one lookup of a driver in a request: the fleet's driver, or NotFound (also for
    another fleet's driver: no leak)."""
    driver = get_driver(session, fleet_id=fleet_id, driver_id=driver_id)
    if driver is None:
        raise not_found(f"driver {driver_id!r}")
    return driver


def driver_pk(fleet_id: Any, driver_id: Any) -> Any:
    """The driver's pk as a scalar subquery (values or bind parameters)."""
    return (
        select(Driver.id)
        .where(Driver.fleet_id == fleet_id, Driver.external_id == driver_id)
        .scalar_subquery()
    )


def upsert_driver(
    session: Session, *, fleet_id: int, driver_id: str, metadata: dict[str, Any] | None
) -> tuple[Driver, bool]:
    """The driver (its metadata replaced when given) and whether it was created."""
    driver = get_driver(session, fleet_id=fleet_id, driver_id=driver_id)
    if driver is not None:
        if metadata is not None:
            driver.meta = metadata
        return driver, False
    driver = Driver(fleet_id=fleet_id, external_id=driver_id, meta=metadata or {})
    session.add(driver)
    session.flush()
    return driver, True


def _has_events() -> ColumnElement[bool]:
    return select(StoredEvent.id).where(StoredEvent.driver_pk == Driver.id).exists()


def drivers_with_events(
    session: Session, *, fleet_id: int | None = None
) -> list[tuple[int, str, str]]:
    """(fleet id, fleet name, driver id) of every driver that has stored events."""
    query = (
        select(Driver.fleet_id, Fleet.name, Driver.external_id)
        .join(Fleet, Fleet.id == Driver.fleet_id)
        .where(_has_events())
        .order_by(Driver.id)
    )
    if fleet_id is not None:
        query = query.where(Driver.fleet_id == fleet_id)
    return [(f, n, d) for f, n, d in session.execute(query)]


def driver_pks_with_events(session: Session, *, fleet_id: int | None = None) -> list[int]:
    """The pks of the drivers that have stored events, oldest first."""
    query = select(Driver.id).where(_has_events()).order_by(Driver.id)
    if fleet_id is not None:
        query = query.where(Driver.fleet_id == fleet_id)
    return list(session.scalars(query))
