"""Prediction and rollout for a driver (its delta, or the population model)."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends

from metafollower import inference
from metafollower.simulate import MAX_ACCEL, MAX_DECEL
from service import bodies
from service.adaptations.service import driver_weights
from service.deps import FleetDep, StateDep
from service.schemas import (
    BatchPredictIn,
    BatchPredictOut,
    DriverId,
    History,
    IDMParamsOut,
    IDMSeriesOut,
    PredictOut,
    RolloutIn,
    RolloutOut,
)
from service.validation import check_histories, check_rollout

router = APIRouter(prefix="/v1/drivers", tags=["serving"])


def physical(
    accel: np.ndarray, idm: np.ndarray | None, bounds: dict[str, tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray | None]:
    """What the service answers: the acceleration within the simulator's limits (a rollout
    from the same state is clamped there too) and the IDM parameters within their bounds.

    The network's raw one-step acceleration is unbounded: IDM's interaction term grows as
    (s*/s)², so a gap of centimetres at speed gives hundreds of thousands of m/s².
    """
    accel = np.clip(np.nan_to_num(accel, nan=-MAX_DECEL), -MAX_DECEL, MAX_ACCEL)
    if idm is None:
        return accel, None
    lo, hi = (np.array(x) for x in zip(*bounds.values(), strict=True))
    return accel, np.clip(idm, lo, hi)


def _predict(
    state: StateDep, fleet_id: int, driver_id: str, histories: list[History]
) -> list[PredictOut]:
    model, weights = driver_weights(state, fleet_id=fleet_id, driver_id=driver_id)
    check_histories(histories, model, state.settings)
    accel, idm = inference.predict(
        model.model,
        weights.weights,
        [inference.History(h.spacing, h.follower_speed, h.leader_speed) for h in histories],
        dt=model.dt,
    )
    names = model.model.config.param_names
    accel, idm = physical(accel, idm, model.model.config.bounds)
    return [
        PredictOut(
            acceleration=float(accel[i]),
            idm_params=IDMParamsOut(**dict(zip(names, map(float, idm[i]), strict=True)))
            if idm is not None
            else None,
            personalized=weights.personalized,
            model_version=model.version,
        )
        for i in range(len(histories))
    ]


@router.post("/{driver_id}/predict", response_model=PredictOut)
async def predict(
    driver_id: DriverId, body: History, state: StateDep, fleet: FleetDep
) -> PredictOut:
    """The driver's acceleration now, from its recent history (newest last).

    Runs on the event loop: one history costs about a millisecond (at most 150 steps), less
    than handing it to a worker thread and back. Each call reads the driver's active delta id
    (one index-only query, METAFOLLOWER_CONSISTENCY=strict); a changed id, one more query.
    """
    return _predict(state, fleet.id, driver_id, [body])[0]


@router.post(
    "/{driver_id}/predict/batch",
    response_model=BatchPredictOut,
    openapi_extra=bodies.declare(BatchPredictIn),
)
def predict_batch(
    driver_id: DriverId,
    body: Annotated[BatchPredictIn, Depends(bodies.parsed(BatchPredictIn))],
    state: StateDep,
    fleet: FleetDep,
) -> BatchPredictOut:
    """Several histories of one driver at once."""
    return BatchPredictOut(predictions=_predict(state, fleet.id, driver_id, body.histories))


@router.post(
    "/{driver_id}/rollout", response_model=RolloutOut, openapi_extra=bodies.declare(RolloutIn)
)
def rollout(
    driver_id: DriverId,
    body: Annotated[RolloutIn, Depends(bodies.parsed(RolloutIn))],
    state: StateDep,
    fleet: FleetDep,
) -> RolloutOut:
    """Simulate the driver behind a leader speed profile (closed loop, as in training)."""
    model, weights = driver_weights(state, fleet_id=fleet.id, driver_id=driver_id)
    check_rollout(body, model, state.settings)
    warmup = body.warmup
    result, start = inference.rollout(
        model.model,
        weights.weights,
        leader_speed=body.leader_speed,
        dt=model.dt,
        initial_spacing=body.initial_spacing,
        initial_speed=body.initial_follower_speed,
        warmup=inference.History(warmup.spacing, warmup.follower_speed, warmup.leader_speed)
        if warmup
        else None,
    )
    n = len(body.leader_speed)
    accel, params = physical(
        result.follower_accel[0, start : start + n],
        result.params[0, start : start + n] if result.params is not None else None,
        model.model.config.bounds,
    )
    step = int(result.collision_step[0])
    return RolloutOut(
        spacing=_floats(result.spacing[0, start : start + n]),
        follower_speed=_floats(result.follower_speed[0, start : start + n]),
        follower_accel=_floats(accel),
        idm_params=IDMSeriesOut(
            **{k: _floats(params[:, j]) for j, k in enumerate(model.model.config.param_names)}
        )
        if params is not None
        else None,
        collision=bool(result.collided[0]),
        collision_step=step - start if step >= 0 else None,
        personalized=weights.personalized,
        model_version=model.version,
    )


def _floats(a: np.ndarray) -> list[float]:
    return np.asarray(a, dtype=np.float64).round(6).tolist()
