"""/v1/drivers/{id}/adapt: personalise a driver (now, or as a job)."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from service.adaptations import service
from service.deps import FleetDep, StateDep
from service.schemas import AdaptIn, AdaptResult, DriverId, JobAccepted

router = APIRouter(prefix="/v1/drivers", tags=["drivers"])


@router.post(
    "/{driver_id}/adapt",
    response_model=AdaptResult | JobAccepted,
    responses={202: {"model": JobAccepted, "description": "queued (wait=false)"}},
)
def adapt(
    driver_id: DriverId,
    state: StateDep,
    fleet: FleetDep,
    response: Response,
    body: AdaptIn | None = None,
) -> AdaptResult | JobAccepted:
    """Personalise: the artifact's inner loop on the stored events, activated only if it helps."""
    body = body or AdaptIn()
    if body.wait:
        return service.adapt_now(state, fleet_id=fleet.id, driver_id=driver_id, steps=body.steps)
    job = service.queue_adaptation(state, fleet_id=fleet.id, driver_id=driver_id, steps=body.steps)
    response.status_code = status.HTTP_202_ACCEPTED
    response.headers["Location"] = f"/v1/jobs/{job.job_id}"
    return job
