"""Driving style: the 75-mode distribution of a driver's stored events."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from metafollower.style import StyleProfile, style_profile
from metafollower.style_plot import profile_png
from service.deps import FleetDep, StateDep
from service.drivers.queries import resolve
from service.errors import Conflict
from service.events.queries import event_stamp, load_events
from service.schemas import DriverId
from service.state import AppState

router = APIRouter(prefix="/v1/drivers", tags=["style"])


def driver_profile(state: AppState, *, fleet_id: int, driver_id: str) -> StyleProfile:
    """The driver's profile under the paper's thresholds, recomputed when its events change."""
    with state.db.reading() as s:
        driver = resolve(s, fleet_id=fleet_id, driver_id=driver_id)
        stamp = event_stamp(s, driver_pk=driver.id)
        if stamp[0] == 0:
            raise Conflict(f"driver {driver_id!r} has no stored events: no style to show yet")
        profile = state.style_cache.get((fleet_id, driver_id), stamp)
        if profile is None:
            profile = style_profile(load_events(s, driver=driver), driver_id=driver_id)
            state.style_cache.put((fleet_id, driver_id), stamp, profile)
    return profile


@router.get("/{driver_id}/style")
def get_style(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> dict[str, Any]:
    """Mode probabilities per spacing level, dominant modes and the thresholds used."""
    return driver_profile(state, fleet_id=fleet.id, driver_id=driver_id).to_dict()


@router.get(
    "/{driver_id}/style.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def get_style_png(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> Response:
    """The three heat maps (close, normal, long gap) as a PNG."""
    profile = driver_profile(state, fleet_id=fleet.id, driver_id=driver_id)
    return Response(profile_png(profile), media_type="image/png")
