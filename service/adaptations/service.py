"""Adapting a driver (its inner loop on its stored events, stored as a delta) and the weights
that serve it."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session

from metafollower.events import Event
from metafollower.inference import Weights
from metafollower.personalize import NotAdaptable
from service import metrics
from service.adaptations import queries
from service.adaptations.deltas import PackedOutcome, weights_with_delta
from service.drivers.queries import get_driver, resolve
from service.errors import Conflict, Invalid, not_found
from service.events.queries import load_events
from service.jobs import fleet
from service.models.service import active_model, artifact_path, current_model, follow_model
from service.orm import Driver
from service.registry import ActiveModel, DriverWeights
from service.schemas import AdaptResult, JobAccepted
from service.state import AppState


@dataclass(frozen=True)
class Computed:
    """An adaptation computed but not stored yet, and whose it is."""

    driver_pk: int
    driver_id: str
    outcome: PackedOutcome


@dataclass(frozen=True)
class _Inputs:
    driver_pk: int
    driver_id: str
    previous: bytes | None  # the active delta the inner loop starts from (None: the population)
    events: list[Event] | None  # None: the adaptation worker process reads them itself


def check_steps(state: AppState, steps: int | None) -> None:
    """At most METAFOLLOWER_MAX_ADAPT_STEPS inner steps."""
    if steps is not None and steps > state.settings.max_adapt_steps:
        raise Invalid(f"steps: at most {state.settings.max_adapt_steps}")


def adapt_now(state: AppState, *, fleet_id: int, driver_id: str, steps: int | None) -> AdaptResult:
    """Run the inner loop on the driver's stored events and store the delta (guarded);
    `steps` None: the artifact's K. One read session (the driver, its delta, its events),
    then one write session."""
    check_steps(state, steps)
    with state.db.reading() as s:
        driver = resolve(s, fleet_id=fleet_id, driver_id=driver_id)
        model = current_model(state)
        inputs = _inputs(state, s, driver=driver, model=model)
    out = _run(state, model=model, inputs=inputs, steps=steps)
    with state.db.writing() as s:
        store_adaptation(s, driver_pk=inputs.driver_pk, model=model, out=out)
    state.registry.cache.invalidate((fleet_id, driver_id))
    return adaptation_answer(driver_id=driver_id, model=model, out=out)


def queue_adaptation(
    state: AppState, *, fleet_id: int, driver_id: str, steps: int | None
) -> JobAccepted:
    """Queue the adaptation as a job of the driver's fleet (the driver must exist)."""
    check_steps(state, steps)
    with state.db.reading() as s:
        resolve(s, fleet_id=fleet_id, driver_id=driver_id)
    version = current_model(state).version
    job_id = state.jobs.submit(
        kind="adapt",
        fleet_id=fleet_id,
        params={"driver_id": driver_id, "steps": steps, "model_version": version},
    )
    return JobAccepted(job_id=job_id, status="pending")


def compute_adaptation(
    state: AppState,
    *,
    model: ActiveModel,
    fleet_id: int,
    driver_id: str,
    driver_pk: int | None = None,
    steps: int | None,
) -> Computed:
    """The adaptation's outcome, computed but not stored: a job stores it in the transaction
    that finishes the job (service.jobs.runner), so that a job run twice after a worker's
    death stores it once. `driver_pk`: the driver is known already (a fleet job's item)."""
    with state.db.reading() as s:
        driver = (
            s.get(Driver, driver_pk)
            if driver_pk is not None
            else get_driver(s, fleet_id=fleet_id, driver_id=driver_id)
        )
        if driver is None:
            raise not_found(f"driver {driver_id!r}")
        inputs = _inputs(state, s, driver=driver, model=model)
    out = _run(state, model=model, inputs=inputs, steps=steps)
    return Computed(inputs.driver_pk, driver_id, out)


def _inputs(state: AppState, session: Session, *, driver: Driver, model: ActiveModel) -> _Inputs:
    previous = queries.active_adaptation(session, driver_pk=driver.id, version=model.version)
    here = state.adapter.adapts_here(state.db)
    return _Inputs(
        driver.id,
        driver.external_id,
        previous.delta if previous is not None else None,
        load_events(session, driver=driver) if here else None,
    )


def _run(
    state: AppState, *, model: ActiveModel, inputs: _Inputs, steps: int | None
) -> PackedOutcome:
    try:
        with metrics.ADAPT_SECONDS.time():
            out = state.adapter.run_stored(
                state.db,
                model,
                driver_pk=inputs.driver_pk,
                previous=inputs.previous,
                steps=steps,
                events=inputs.events,
            )
    except NotAdaptable as e:
        metrics.ADAPT_FAILURES.inc()
        raise Conflict(str(e)) from None
    except Exception:
        metrics.ADAPT_FAILURES.inc()
        raise
    if out is None:
        raise Conflict(f"driver {inputs.driver_id!r} has no stored events to adapt on")
    return out


def store_adaptation(
    session: Session, *, driver_pk: int, model: ActiveModel, out: PackedOutcome
) -> None:
    """Store the outcome as the driver's adaptation for `model` (in the caller's transaction)."""
    queries.add_adaptation(session, driver_pk=driver_pk, version=model.version, outcome=out)
    metrics.ADAPTATIONS.labels(activated=str(out.record.activated).lower()).inc()


def adaptation_answer(*, driver_id: str, model: ActiveModel, out: PackedOutcome) -> AdaptResult:
    """What the adaptation did, as the API answers it."""
    return AdaptResult(driver_id=driver_id, model_version=model.version, **out.record.model_dump())


def driver_weights(
    state: AppState, *, fleet_id: int, driver_id: str
) -> tuple[ActiveModel, DriverWeights]:
    """The weights to serve a driver.

    With `consistency = "strict"` (the default) every call reads, in one statement, the
    version of the active model and the id of the driver's active delta for the served one
    (service.lookup): an artifact switch, a deletion or an activation made through any worker
    or instance is seen by the next request. The cached weights are used only if they came
    from that delta. With "ttl" a cached entry is trusted until the cache TTL.
    """
    model = active_model(state)
    key = (fleet_id, driver_id)
    cached = state.registry.cache.get(key, model.version)
    if state.settings.consistency == "ttl" and cached is not None:
        metrics.CACHE_LOOKUPS.labels(result="hit").inc()
        return cached.model or model, cached
    version, current = state.lookup.current(
        fleet_id=fleet_id, driver_id=driver_id, version=model.version
    )
    if version is not None and version != model.version:
        switched = follow_model(
            state.registry, version, lambda: artifact_path(state, version), state.db
        )
        if switched is not None and switched.version == version:
            model = switched
            cached = state.registry.cache.get(key, model.version)
            _, current = state.lookup.current(
                fleet_id=fleet_id, driver_id=driver_id, version=model.version
            )
    served = model
    fallback = state.registry.fallback  # a fleet re-adaptation under way: the old deltas
    if fallback is not None and current is None:
        with state.db.engine.connect() as conn:
            current, served_version = fleet.serving_adaptation(
                conn,
                fleet_id=fleet_id,
                driver_id=driver_id,
                version=model.version,
                fallback=fallback.version,
            )
        served = fallback if served_version == fallback.version else model
    if cached is not None and cached.adaptation_id == current:
        metrics.CACHE_LOOKUPS.labels(result="hit").inc()
        return cached.model or model, cached
    metrics.CACHE_LOOKUPS.labels(result="miss").inc()
    data = state.lookup.delta(current) if current is not None else None
    if data is None:
        current, served = None, model  # deleted between the two reads: the population model
    weights = DriverWeights(
        model.version,
        Weights.of(weights_with_delta(served, data)),
        data is not None,
        current,
        served if served is not model else None,
    )
    state.registry.cache.put(key, weights)
    return served, weights
