"""A driver's profile (standard manoeuvres, population vs personal) and its SUMO vehicle type."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from metafollower.inference import Weights
from metafollower.profile import DriverProfile, ModelProfile, driver_profile, model_profile
from metafollower.profile_plot import profile_png
from metafollower.vtype import IDMFit, NotFittable, VTypeSpec, fit_idm, vtype_id, vtype_xml
from service.adaptations.deltas import weights_with_delta
from service.adaptations.queries import active_adaptation
from service.deps import FleetDep, StateDep
from service.drivers.queries import resolve
from service.errors import Conflict
from service.events.queries import event_count, load_events
from service.models.service import active_model
from service.registry import ActiveModel
from service.schemas import DriverId
from service.state import AppState

router = APIRouter(prefix="/v1/drivers", tags=["profile"])


class _Cache:
    """Small LRU of computed profiles and fits; keys include the model version, the active
    delta's digest and the driver's event stamp, so a stale entry is never looked up."""

    def __init__(self, size: int = 128):
        self.size = size
        self._items: OrderedDict[tuple, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple) -> Any:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
            return None

    def put(self, key: tuple, value: Any) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


_profiles = _Cache()
_population: dict[str, ModelProfile] = {}  # model version → population side
_population_lock = threading.Lock()


def _population_profile(model: ActiveModel) -> ModelProfile:
    with _population_lock:
        found = _population.get(model.version)
    if found is None:
        found = model_profile(model.model, Weights.of(model.meta_init))
        with _population_lock:
            _population.clear()  # one active model at a time
            _population[model.version] = found
    return found


def compute_profile(
    state: AppState, *, fleet_id: int, driver_id: str
) -> tuple[DriverProfile, tuple]:
    """The driver's profile and its cache key (NotFound for a driver that does not exist)."""
    model = active_model(state)
    with state.db.reading() as s:
        driver = resolve(s, fleet_id=fleet_id, driver_id=driver_id)
        row = active_adaptation(s, driver_pk=driver.id, version=model.version)
        count = event_count(s, driver_pk=driver.id)
        key = (fleet_id, driver_id, model.version, row.delta_sha256 if row else None, count)
        cached = _profiles.get(("profile", *key))
        if cached is not None:
            return cached, key
        events = load_events(s, driver=driver)
        delta = row.delta if row is not None else None
    personal = Weights.of(weights_with_delta(model, delta)) if delta is not None else None
    profile = driver_profile(
        model.model,
        Weights.of(model.meta_init),
        personal,
        events,
        driver_id=driver_id,
        model_version=model.version,
        population_profile=_population_profile(model),
    )
    _profiles.put(("profile", *key), profile)
    return profile, key


@router.get("/{driver_id}/profile")
def get_profile(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> dict[str, Any]:
    """Standard manoeuvres driven by the population and the personalised model, and the
    driver's observed counterparts from its stored events."""
    return compute_profile(state, fleet_id=fleet.id, driver_id=driver_id)[0].to_dict()


@router.get(
    "/{driver_id}/profile.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def get_profile_png(driver_id: DriverId, state: StateDep, fleet: FleetDep) -> Response:
    """The profile as one figure: settled time gap, braking, string stability, traces, table."""
    profile, _ = compute_profile(state, fleet_id=fleet.id, driver_id=driver_id)
    return Response(profile_png(profile), media_type="image/png")


@router.get(
    "/{driver_id}/sumo-vtype",
    response_class=Response,
    responses={200: {"content": {"application/xml": {}}}},
)
def get_sumo_vtype(
    driver_id: DriverId,
    state: StateDep,
    fleet: FleetDep,
    length: Annotated[float, Query(ge=1.0, le=30.0, description="vehicle length, m")] = 5.0,
) -> Response:
    """A SUMO `vType` (carFollowModel="IDM") fitted to the driver's profile; the fit error is
    in an XML comment. `length` is the vehicle length in m (not part of the profile)."""
    profile, key = compute_profile(state, fleet_id=fleet.id, driver_id=driver_id)
    fit: IDMFit | None = _profiles.get(("fit", *key))
    if fit is None:
        try:
            fit = fit_idm(profile.effective)
        except NotFittable as e:  # every manoeuvre collided: nothing an IDM could match
            raise Conflict(f"no vType for {driver_id!r}: {e}") from None
        _profiles.put(("fit", *key), fit)
    xml = vtype_xml(
        [
            VTypeSpec(
                driver_id,
                f"{fleet.name}/{driver_id}",
                fit,
                profile.model_version,
                profile.personal is not None,
            )
        ],
        length=length,
        dt=profile.dt,
    )
    headers = {"Content-Disposition": f'attachment; filename="{vtype_id(driver_id)}.add.xml"'}
    return Response(xml, media_type="application/xml", headers=headers)
