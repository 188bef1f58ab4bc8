"""/v1/drivers/{id}: create, read, delete a driver."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from service.deps import FleetDep, StateDep
from service.drivers import service
from service.schemas import DriverId, DriverIn, DriverOut

router = APIRouter(prefix="/v1/drivers", tags=["drivers"])


@router.put(
    "/{driver_id}",
    response_model=DriverOut,
    status_code=200,
    responses={201: {"model": DriverOut, "description": "created"}},
)
def put_driver(
    driver_id: DriverId,
    state: StateDep,
    fleet: FleetDep,
    response: Response,
    body: DriverIn | None = None,
) -> DriverOut:
    """Create the driver (201) or update its metadata (200)."""
    out, created = service.put_driver(
        state, fleet_id=fleet.id, driver_id=driver_id, metadata=body.metadata if body else None
    )
    if created:
        response.status_code = status.HTTP_201_CREATED
    return out


@router.get("/{driver_id}", response_model=DriverOut)
def get_driver(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> DriverOut:
    return service.get_driver(state, fleet_id=fleet.id, driver_id=driver_id)


@router.delete("/{driver_id}", status_code=204)
def delete_driver(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> Response:
    """Remove the driver with its events and deltas."""
    service.delete_driver(state, fleet_id=fleet.id, driver_id=driver_id)
    return Response(status_code=204)
