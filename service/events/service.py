"""Storing, listing and exporting a driver's events."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from metafollower.events import resample, write_events
from service.drivers.queries import drivers_with_events, resolve
from service.errors import Conflict
from service.events import queries
from service.events.queries import PreparedEvent
from service.models.service import active_model
from service.orm import Driver
from service.schemas import EventIn, EventList, EventsAccepted, EventSummary
from service.state import AppState
from service.validation import check_derived_accel, check_events


def add_events(
    session: Session, *, driver: Driver, events: list[PreparedEvent]
) -> tuple[list[str], int]:
    """Store the new events; (their ids, how many were duplicates). The same id with the same
    content is a duplicate, with other content a Conflict."""
    ids = [e.event_id for e in events]
    stored = queries.stored_hashes(session, driver_pk=driver.id, event_ids=ids)
    fresh: dict[str, PreparedEvent] = {}
    duplicates = 0
    for i, ev in enumerate(events):
        known = stored.get(ev.event_id) or (
            fresh[ev.event_id].content_sha256 if ev.event_id in fresh else None
        )
        if known is None:
            fresh[ev.event_id] = ev
        elif known == ev.content_sha256:
            duplicates += 1
        else:
            raise Conflict(
                f"events[{i}].event_id: {ev.event_id!r} is already stored with other content"
            )
    queries.insert_events(session, driver_pk=driver.id, events=fresh.values())
    return ids, duplicates


def store_events(
    state: AppState, *, fleet_id: int, driver_id: str, events: list[EventIn]
) -> EventsAccepted:
    """Check the events against the served model, then store them all or none."""
    check_events(events, active_model(state), state.settings)
    prepared = [
        queries.prepare_event(
            event_id=e.event_id,
            dt=e.dt,
            spacing=e.spacing,
            follower_speed=e.follower_speed,
            leader_speed=e.leader_speed,
            follower_accel=e.follower_accel,
        )
        for e in events
    ]
    check_derived_accel(prepared)
    try:
        with state.db.writing() as s:
            driver = resolve(s, fleet_id=fleet_id, driver_id=driver_id)
            ids, duplicates = add_events(s, driver=driver, events=prepared)
    except IntegrityError:  # a concurrent request stored one of these ids first
        raise Conflict("an event_id of this request was stored concurrently; retry") from None
    return EventsAccepted(accepted=len(ids) - duplicates, duplicates=duplicates, event_ids=ids)


def list_events(
    state: AppState, *, fleet_id: int, driver_id: str, limit: int, offset: int
) -> EventList:
    """A page of the driver's events in arrival order, and their total."""
    with state.db.reading() as s:
        driver = resolve(s, fleet_id=fleet_id, driver_id=driver_id)
        rows = queries.list_events(s, driver_pk=driver.id, limit=limit, offset=offset)
        return EventList(
            driver_id=driver_id,
            total=queries.event_count(s, driver_pk=driver.id),
            events=[EventSummary.model_validate(r) for r in rows],
        )


def exported_driver_id(fleet: str, driver_id: str) -> str:
    """A stored driver's id in an exported events file: FLEET/DRIVER. Driver ids hold no "/"
    (`schemas.ID_PATTERN`), so two drivers never share one, whatever their fleets are named."""
    return f"{fleet}/{driver_id}"


def export_events(state: AppState, *, fleet_id: int | None, path: Path) -> int:
    """Write the stored events as a canonical events file (driver ids as FLEET/DRIVER), all at
    the served model's dt (a file has one)."""
    dt = active_model(state).dt
    events = []
    with state.db.reading() as s:
        for fid, fleet_name, driver_id in drivers_with_events(s, fleet_id=fleet_id):
            driver = resolve(s, fleet_id=fid, driver_id=driver_id)
            for ev in queries.load_events(s, driver=driver):
                ev.driver_id = exported_driver_id(fleet_name, driver_id)
                events.append(resample(ev, dt))
    if events:
        write_events(events, path)
    return len(events)
