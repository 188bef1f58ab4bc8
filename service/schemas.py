"""Request and response bodies. Static limits live here; limits that depend on the artifact
or the settings (dt, window, caps) are checked in `service.validation`."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import Path
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from metafollower.events import MAX_SPEED
from metafollower.personalize import AdaptationRecord

MAX_ACCEL_STORED = 30.0  # m/s², given or derived from the speeds; beyond it a unit error


def _positive_in_float32(value: float) -> float:
    """Series are stored as float32: a spacing that rounds to 0 there is not > 0."""
    if not np.float32(value) > 0:
        raise ValueError("must be > 0 in float32 (the stored precision); this rounds to 0")
    return value


# strict: a JSON boolean is not a number (JSON integers still are).
Spacing = Annotated[
    float,
    Field(gt=0.0, le=1000.0, allow_inf_nan=False, strict=True, description="gap, m"),
    AfterValidator(_positive_in_float32),
]
Speed = Annotated[
    float, Field(ge=0.0, le=MAX_SPEED, allow_inf_nan=False, strict=True, description="m/s")
]
Accel = Annotated[
    float,
    Field(
        ge=-MAX_ACCEL_STORED,
        le=MAX_ACCEL_STORED,
        allow_inf_nan=False,
        strict=True,
        description="m/s²",
    ),
]


def _sample_interval(rule: str) -> Any:
    """A dt field: a sample interval in (0, 1] s, with what the service does with it."""
    return Field(
        gt=0.0, le=1.0, allow_inf_nan=False, strict=True, description=f"sample interval, s; {rule}"
    )


_MODEL_DT = "the active model's dt (GET /v1/models/active: manifest.model.dt)"
Dt = Annotated[float, _sample_interval(f"must equal {_MODEL_DT}, else 422")]
# A stored event keeps its own rate: adapting resamples it to the model's dt.
EventDt = Annotated[
    float, _sample_interval(f"stored as given, resampled to {_MODEL_DT} where they differ")
]
# Printable, no whitespace, no control characters (C0, DEL, C1), usable in a URL path.
ID_PATTERN = r"^[^\x00-\x20\x7f-\x9f\s/?#]+$"
ExternalId = Annotated[str, Field(min_length=1, max_length=128, pattern=ID_PATTERN)]
DriverId = Annotated[
    str,
    Path(min_length=1, max_length=128, pattern=ID_PATTERN, description="the fleet's own driver id"),
]
HARD_SAMPLE_CAP = 1_000_000  # the schema's own bound; the configured caps are lower


class ProblemError(BaseModel):
    loc: str = Field(description="the field, dotted with indices: events[0].spacing[3]")
    msg: str


class Problem(BaseModel):
    """An error (RFC 9457 problem details), served as application/problem+json."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[ProblemError] | None = Field(default=None, description="on 422: each field")


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _equal_lengths(obj: BaseModel, fields: tuple[str, ...]) -> None:
    lengths = {f: len(getattr(obj, f)) for f in fields if getattr(obj, f) is not None}
    first = next(iter(lengths.values()))
    for name, n in lengths.items():
        if n != first:
            raise ValueError(
                f"{name} has {n} samples, {fields[0]} has {first}: arrays must be of equal length"
            )


class History(_Body):
    """Observed states, oldest first (newest last)."""

    dt: Dt
    spacing: list[Spacing] = Field(min_length=1, max_length=HARD_SAMPLE_CAP)
    follower_speed: list[Speed] = Field(min_length=1, max_length=HARD_SAMPLE_CAP)
    leader_speed: list[Speed] = Field(min_length=1, max_length=HARD_SAMPLE_CAP)

    @model_validator(mode="after")
    def _lengths(self) -> History:
        _equal_lengths(self, ("spacing", "follower_speed", "leader_speed"))
        return self


class EventIn(History):
    dt: EventDt
    event_id: ExternalId
    follower_accel: list[Accel] | None = Field(default=None, max_length=HARD_SAMPLE_CAP)

    @model_validator(mode="after")
    def _accel_length(self) -> EventIn:
        _equal_lengths(self, ("spacing", "follower_accel"))
        return self


class EventsIn(_Body):
    events: list[EventIn] = Field(min_length=1)


class EventsAccepted(BaseModel):
    accepted: int
    duplicates: int
    event_ids: list[str]


class EventSummary(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from its StoredEvent row

    event_id: str
    samples: int = Field(validation_alias="n_samples")
    dt: float
    accel_derived: bool
    created: datetime


class EventList(BaseModel):
    driver_id: str
    total: int
    events: list[EventSummary]


class DriverIn(_Body):
    metadata: dict[str, Any] = Field(default_factory=dict)


class AdaptationOut(AdaptationRecord):
    """The driver's active adaptation, read from its stored row."""

    model_config = ConfigDict(frozen=True, from_attributes=True)

    model_version: str = Field(validation_alias="artifact_version")
    created: datetime


class DriverOut(BaseModel):
    driver_id: str
    metadata: dict[str, Any]
    event_count: int
    adaptation: AdaptationOut | None = Field(description="the active delta for the active model")
    created: datetime


class AdaptIn(_Body):
    steps: int | None = Field(
        default=None,
        ge=0,
        description="inner steps; default: the artifact's K; at most "
        "METAFOLLOWER_MAX_ADAPT_STEPS (50 by default), else 422",
    )
    wait: bool = True


class AdaptResult(AdaptationRecord):
    """What the adaptation just run did."""

    driver_id: str
    model_version: str


# retrying: failed transiently, back on the queue after a back-off; dead: still failing after
# the last retry (its message is in the dead-letter queue); failed: refused by its own input
JobStatus = Literal["pending", "running", "retrying", "succeeded", "failed", "dead"]


class JobOut(BaseModel):
    job_id: str
    kind: str
    status: JobStatus
    created: datetime
    started: datetime | None
    finished: datetime | None
    params: dict[str, Any]
    result: dict[str, Any] | None
    error: str | None
    attempts: int = Field(
        default=0, description="times a worker took the job (retries, redeliveries)"
    )
    progress: dict[str, Any] | None = Field(
        default=None,
        description="fleet re-adaptation: total, done, failed, remaining, drivers_per_s",
    )


class JobAccepted(BaseModel):
    job_id: str
    status: JobStatus


class IDMParamsOut(BaseModel):
    v0: float = Field(description="desired speed, m/s (the driver's: constant in time)")
    T: float = Field(description="desired time headway, s (the driver's: constant in time)")
    s0: float = Field(description="minimum gap, m (the driver's: constant in time)")
    a: float = Field(description="maximum acceleration, m/s²")
    b: float = Field(description="comfortable deceleration, m/s²")
    k_dv: float | None = Field(
        default=None,
        description="relative-speed gain, 1/s: −k_dv·Δv·min(1, (s0 + vT)/s) is added to IDM's "
        "acceleration (None for models without it)",
    )


class PredictOut(BaseModel):
    # the acceleration the car applies next: with a lag (model.lag), from the history's last
    # speed change towards the law's, as a rollout's first step
    acceleration: float
    idm_params: IDMParamsOut | None
    personalized: bool
    model_version: str


class BatchPredictIn(_Body):
    histories: list[History] = Field(min_length=1)


class BatchPredictOut(BaseModel):
    predictions: list[PredictOut]


class RolloutIn(_Body):
    """A closed-loop rollout behind `leader_speed`. Its start is either initial_spacing +
    initial_follower_speed (held for the network's window) or an observed warmup history
    ending at the first step, not both (422 otherwise); warmup.dt must equal dt, and dt the
    active model's; at most METAFOLLOWER_MAX_ROLLOUT_STEPS leader samples. With a model that
    has a handover (its manifest's model.handover, s), the first step takes the history's last
    speed change as its acceleration (zero from a held initial state) and relaxes to the
    model's own; with a lag (model.lag, s, or the driver's own: a head parameter "lag" in
    model.bounds) every step's acceleration follows the model's through a first-order lag
    from that same start."""

    dt: Dt
    leader_speed: list[Speed] = Field(min_length=2, max_length=HARD_SAMPLE_CAP)
    initial_spacing: Spacing | None = None
    initial_follower_speed: Speed | None = None
    warmup: History | None = Field(
        default=None,
        description="observed history ending at the rollout's first step; its last speed "
        "change is the first step's acceleration under the model's handover",
    )

    @model_validator(mode="after")
    def _one_start(self) -> RolloutIn:
        pair = (self.initial_spacing is not None, self.initial_follower_speed is not None)
        if self.warmup is not None and any(pair):
            raise ValueError(
                "give either warmup or initial_spacing + initial_follower_speed, not both"
            )
        if self.warmup is None and not all(pair):
            raise ValueError("give initial_spacing and initial_follower_speed, or a warmup history")
        if self.warmup is not None and self.warmup.dt != self.dt:
            raise ValueError(f"warmup.dt {self.warmup.dt} differs from dt {self.dt}")
        return self


class IDMSeriesOut(BaseModel):
    v0: list[float]
    T: list[float]
    s0: list[float]
    a: list[float]
    b: list[float]
    k_dv: list[float] | None = None


class RolloutOut(BaseModel):
    spacing: list[float]
    follower_speed: list[float]
    follower_accel: list[float]
    idm_params: IDMSeriesOut | None
    collision: bool
    collision_step: int | None
    personalized: bool
    model_version: str


class ModelOut(BaseModel):
    version: str
    weights_sha256: str
    created: str | None
    active: bool
    path: str
    metrics: dict[str, Any]
    manifest: dict[str, Any]


class RegisterModelIn(_Body):
    path: str = Field(
        min_length=1,
        max_length=4096,
        pattern=r"^[^\x00-\x1f\x7f]+$",  # a NUL made the path check raise (a 500)
        description="artifact directory on the server, inside METAFOLLOWER_ARTIFACT_DIR",
    )


class ActivateIn(_Body):
    readapt: bool = Field(default=False, description="start a job re-adapting every driver")


class RetrainIn(_Body):
    base_events: str | None = Field(default=None, description="canonical events file on the server")
    fleet: str | None = Field(default=None, description="only this fleet's stored events")
    activate: bool = False
    quick: bool = False
    seed: int = 0
    meta_iters: int | None = Field(default=None, ge=0, le=100_000)
    pretrain_iters: int | None = Field(default=None, ge=0, le=100_000)
    lag: float | None = Field(
        default=None, ge=0.0, le=5.0, description="MetaFollower's acceleration lag, s (0: off)"
    )
    learned_lag: bool | None = Field(
        default=None, description="each driver's own lag, adapted with v0, T, s0 (not with lag)"
    )
    speed_weight: float | None = Field(
        default=None,
        ge=0.0,
        le=1000.0,
        description="the inner loss adds this × the speed MSE (m²/s²) to the spacing MSE (0)",
    )
    standstill_start: bool | None = Field(
        default=None,
        description="start each standing driver from its support's standstill gap as s0",
    )


class ActivationOut(BaseModel):
    active: ModelOut
    readapt_job: JobAccepted | None = None
