"""/v1/jobs/{id}: a background job of the caller's fleet (adaptations with wait=false)."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import FleetDep, StateDep
from service.jobs import service
from service.schemas import JobOut

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])


@router.get("/{job_id}", response_model=JobOut)
def get_job(job_id: str, state: StateDep, fleet: FleetDep) -> JobOut:
    """A job of the caller's fleet."""
    return service.get_fleet_job(state, job_id=job_id, fleet_id=fleet.id)
