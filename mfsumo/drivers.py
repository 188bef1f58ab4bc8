"""Which model drives which SUMO vehicle, and the weights for it.

`--driver FLEET/DRIVER=VEHICLE` maps a driver to a vehicle id (an fnmatch pattern: `ring.*`
maps every ring vehicle); `population=VEHICLE` maps the population model. In-process the
weights are the artifact plus the driver's active delta from the service database (the
service's own query and delta format); over HTTP the service resolves them.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

from metafollower.artifact import Artifact
from metafollower.events import Event
from metafollower.inference import Weights
from metafollower.personalize import Adapter, start_of

POPULATION = "population"


@dataclass(frozen=True)
class DriverMap:
    fleet: str | None  # None for the population model
    driver: str  # driver id, or POPULATION
    vehicles: str  # fnmatch pattern of SUMO vehicle ids

    @property
    def key(self) -> str:
        return POPULATION if self.fleet is None else f"{self.fleet}/{self.driver}"

    @classmethod
    def parse(cls, text: str) -> DriverMap:
        who, sep, vehicles = text.partition("=")
        if not sep or not who or not vehicles:
            raise ValueError(
                f"--driver {text!r}: expected FLEET/DRIVER=VEHICLE or population=VEHICLE"
            )
        if who == POPULATION:
            return cls(None, POPULATION, vehicles)
        fleet, sep, driver = who.partition("/")
        if not sep or not fleet or not driver:
            raise ValueError(f"--driver {text!r}: the driver is FLEET/DRIVER (e.g. default/dana)")
        return cls(fleet, driver, vehicles)


def match(maps: list[DriverMap], vehicle: str) -> DriverMap | None:
    """The first map whose pattern matches the vehicle id."""
    for m in maps:
        if fnmatch.fnmatchcase(vehicle, m.vehicles):
            return m
    return None


def population_weights(artifact: Artifact) -> Weights:
    return Weights.of(start_of(artifact.model))


def adapted_weights(artifact: Artifact, events: list[Event]) -> tuple[Weights | None, str]:
    """A driver adapted on `events` with the artifact's inner loop and the service's guard;
    None when the guard kept the population model (the reason says why)."""
    out = Adapter.of(artifact).personalize(events)
    return (Weights.of(out.params) if out.activated else None), out.reason


def weights_from_db(artifact: Artifact, db_url: str, maps: list[DriverMap]) -> dict[str, Weights]:
    """Each map's weights: the driver's active delta for this artifact, applied (the service's
    own query); a driver without one, or `population`, gets the meta-initialisation."""
    from service.adaptations.deltas import weights_with_delta
    from service.adaptations.queries import active_adaptation_id, delta_bytes
    from service.db import Database
    from service.drivers.queries import get_driver
    from service.orm import Fleet
    from service.registry import ActiveModel

    active = ActiveModel.of(artifact)
    population = Weights.of(active.meta_init)
    out: dict[str, Weights] = {}
    db = Database(db_url)
    try:
        with db.reading() as s:
            for m in maps:
                if m.fleet is None:
                    out[m.key] = population
                    continue
                fleet_id = s.query(Fleet.id).filter(Fleet.name == m.fleet).scalar()
                if fleet_id is None:
                    raise ValueError(f"fleet {m.fleet!r} is not in {db_url}")
                if get_driver(s, fleet_id=fleet_id, driver_id=m.driver) is None:
                    raise ValueError(f"driver {m.key!r} is not in {db_url}")
                adaptation_id = active_adaptation_id(
                    s, fleet_id=fleet_id, driver_id=m.driver, version=artifact.version
                )
                data = (
                    delta_bytes(s, adaptation_id=adaptation_id)
                    if adaptation_id is not None
                    else None
                )
                if data is None:
                    print(
                        f"note: {m.key}: no active delta for {artifact.version}: population model"
                    )
                out[m.key] = Weights.of(weights_with_delta(active, data))
    finally:
        db.dispose()
    return out
