"""/v1/drivers/{id}/events: store and list a driver's events."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query

from service import bodies
from service.deps import FleetDep, StateDep
from service.events import service
from service.schemas import DriverId, EventList, EventsAccepted, EventsIn

router = APIRouter(prefix="/v1/drivers", tags=["drivers"])
MAX_LIMIT = 10_000
MAX_OFFSET = 1_000_000_000  # far beyond any driver's events; keeps the SQL integer in range


@router.post(
    "/{driver_id}/events",
    response_model=EventsAccepted,
    status_code=201,
    openapi_extra=bodies.declare(EventsIn),
)
def post_events(
    driver_id: DriverId,
    body: Annotated[EventsIn, Depends(bodies.parsed(EventsIn))],
    state: StateDep,
    fleet: FleetDep,
) -> EventsAccepted:
    """Store events (all or none); an event_id seen before with the same content is a duplicate."""
    return service.store_events(state, fleet_id=fleet.id, driver_id=driver_id, events=body.events)


@router.get("/{driver_id}/events", response_model=EventList)
def get_events(
    driver_id: DriverId,
    state: StateDep,
    fleet: FleetDep,
    limit: Annotated[int, Query(ge=1, le=MAX_LIMIT)] = 1000,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> EventList:
    """The driver's events in arrival order (ids, lengths, time stored)."""
    return service.list_events(
        state, fleet_id=fleet.id, driver_id=driver_id, limit=limit, offset=offset
    )
