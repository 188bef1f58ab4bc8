"""/v1/models: the registered artifacts and the active one."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import FleetDep, StateDep
from service.models import service
from service.schemas import ModelOut

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get("", response_model=list[ModelOut])
def list_models(state: StateDep, _fleet: FleetDep) -> list[ModelOut]:
    """Every registered artifact, oldest first."""
    return service.list_models(state)


@router.get("/active", response_model=ModelOut)
def active(state: StateDep, _fleet: FleetDep) -> ModelOut:
    """The artifact that serves now."""
    return service.active_model_out(state)
