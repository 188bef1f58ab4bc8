"""Artifact manifests."""

from __future__ import annotations

from fastapi import APIRouter

from service import actions, store
from service.deps import FleetDep, StateDep
from service.problems import Problem
from service.schemas import ModelOut

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get("", response_model=list[ModelOut])
def list_models(state: StateDep, _fleet: FleetDep) -> list[dict]:
    """Every registered artifact, oldest first."""
    with state.db.reading() as s:
        return [actions.model_out(row) for row in store.artifact_rows(s)]


@router.get("/active", response_model=ModelOut)
def active(state: StateDep, _fleet: FleetDep) -> dict:
    """The artifact that serves now."""
    model = actions.active_model(state)
    with state.db.reading() as s:
        row = store.artifact_row(s, version=model.version)
        if row is None:
            raise Problem(503, "the loaded model is not registered")
        return actions.model_out(row)
