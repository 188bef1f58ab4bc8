"""Admin: register and activate artifacts, retrain, re-adapt, list jobs (admin key)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from service.deps import AdminDep, StateDep
from service.jobs import service as jobs
from service.models import service as models
from service.schemas import (
    ActivateIn,
    ActivationOut,
    JobAccepted,
    JobOut,
    ModelOut,
    RegisterModelIn,
    RetrainIn,
)

router = APIRouter(prefix="/v1/admin", tags=["admin"])


@router.post("/models", response_model=ModelOut, status_code=201)
def register(
    body: RegisterModelIn, state: StateDep, _admin: AdminDep, response: Response
) -> ModelOut:
    """Register an artifact directory by path (fully verified first)."""
    out = models.register_model(state, path=body.path)
    if out.active:
        response.status_code = status.HTTP_200_OK
    return out


@router.post("/models/{version}/activate", response_model=ActivationOut)
def activate(
    version: str, state: StateDep, _admin: AdminDep, body: ActivateIn | None = None
) -> ActivationOut:
    """Serve this version from now on; deltas of other versions stop being used."""
    readapt = body is not None and body.readapt
    active = models.activate_model(state, version=version, readapt=readapt)
    job = jobs.submit_readapt(state, version=version) if readapt else None
    return ActivationOut(active=active, readapt_job=job)


@router.post("/readapt", response_model=JobAccepted, status_code=202)
def readapt(state: StateDep, _admin: AdminDep) -> JobAccepted:
    """Re-adapt every driver with stored events for the active model (fleet job: progress at
    /v1/admin/jobs/{id})."""
    return jobs.submit_readapt(state)


@router.post("/retrain", response_model=JobAccepted, status_code=202)
def retrain(body: RetrainIn, state: StateDep, _admin: AdminDep, response: Response) -> JobAccepted:
    """Train a new artifact on the stored events (plus a base file) in a trainer process."""
    job = jobs.submit_retrain(state, body=body)
    response.headers["Location"] = f"/v1/admin/jobs/{job.job_id}"
    return job


@router.get("/jobs", response_model=list[JobOut])
def list_jobs(
    state: StateDep, _admin: AdminDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[JobOut]:
    """The newest jobs of every fleet."""
    return jobs.list_jobs(state, limit=limit)


@router.get("/jobs/{job_id}", response_model=JobOut)
def get_job(job_id: str, state: StateDep, _admin: AdminDep) -> JobOut:
    return jobs.get_job(state, job_id=job_id)
