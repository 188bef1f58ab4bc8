"""SQLAlchemy 2 ORM tables. The schema itself is created only by the Alembic migrations.

`StoredEvent` and `RegisteredArtifact` are rows; a car-following event is
`metafollower.events.Event`, a loaded artifact `metafollower.artifact.Artifact`."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC on the way out, also on SQLite (which stores no zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        return value.astimezone(UTC) if value is not None and value.tzinfo else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, datetime: UTCDateTime}


class Fleet(Base):
    __tablename__ = "fleets"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    created: Mapped[datetime] = mapped_column(default=utcnow)


class Driver(Base):
    __tablename__ = "drivers"
    __table_args__ = (UniqueConstraint("fleet_id", "external_id", name="uq_driver_fleet_external"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    fleet_id: Mapped[int] = mapped_column(ForeignKey("fleets.id", ondelete="CASCADE"))
    external_id: Mapped[str] = mapped_column(String(128))
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created: Mapped[datetime] = mapped_column(default=utcnow)
    updated: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    events: Mapped[list[StoredEvent]] = relationship(
        back_populates="driver", cascade="all, delete-orphan", passive_deletes=True
    )
    adaptations: Mapped[list[Adaptation]] = relationship(
        back_populates="driver", cascade="all, delete-orphan", passive_deletes=True
    )


class StoredEvent(Base):
    """One car-following event; the four series as one float32 array [4, n] in `data`."""

    __tablename__ = "events"
    __table_args__ = (
        UniqueConstraint("driver_pk", "event_id", name="uq_event_driver_event"),
        Index("ix_events_driver_order", "driver_pk", "id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    driver_pk: Mapped[int] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"))
    event_id: Mapped[str] = mapped_column(String(128))
    dt: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    accel_derived: Mapped[bool] = mapped_column(Boolean, default=False)
    content_sha256: Mapped[str] = mapped_column(String(64))
    created: Mapped[datetime] = mapped_column(default=utcnow)

    driver: Mapped[Driver] = relationship(back_populates="events")


class RegisteredArtifact(Base):
    """An artifact the service may serve (its manifest as registered)."""

    __tablename__ = "artifacts"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    version: Mapped[str] = mapped_column(String(128), unique=True)
    path: Mapped[str] = mapped_column(Text)
    weights_sha256: Mapped[str] = mapped_column(String(64))
    manifest: Mapped[dict[str, Any]] = mapped_column()
    active: Mapped[bool] = mapped_column(Boolean, default=False)
    registered: Mapped[datetime] = mapped_column(default=utcnow)
    # while a fleet re-adaptation runs after a switch to this version: the version whose
    # deltas still serve the drivers not re-adapted yet (service.jobs.fleet)
    fallback_version: Mapped[str | None] = mapped_column(String(128), nullable=True)


class Adaptation(Base):
    """A driver's parameter delta (adapted − meta-init) for one artifact version."""

    __tablename__ = "adaptations"
    __table_args__ = (
        Index("ix_adaptations_lookup", "driver_pk", "artifact_version", "activated", "id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    driver_pk: Mapped[int] = mapped_column(ForeignKey("drivers.id", ondelete="CASCADE"))
    artifact_version: Mapped[str] = mapped_column(String(128))
    delta: Mapped[bytes] = mapped_column(LargeBinary)  # safetensors
    delta_sha256: Mapped[str] = mapped_column(String(64))
    steps: Mapped[int] = mapped_column(Integer)
    events_used: Mapped[int] = mapped_column(Integer)
    validation_events: Mapped[int] = mapped_column(Integer)
    support_loss_before: Mapped[float] = mapped_column(Float)
    support_loss_after: Mapped[float] = mapped_column(Float)
    validation_before: Mapped[float | None] = mapped_column(Float, nullable=True)
    validation_after: Mapped[float | None] = mapped_column(Float, nullable=True)
    activated: Mapped[bool] = mapped_column(Boolean)
    reason: Mapped[str] = mapped_column(Text, default="")
    duration_s: Mapped[float] = mapped_column(Float)
    created: Mapped[datetime] = mapped_column(default=utcnow)

    driver: Mapped[Driver] = relationship(back_populates="adaptations")


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_fleet_created", "fleet_id", "created"),
        Index("ix_jobs_status", "status"),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    status: Mapped[str] = mapped_column(String(16), default="pending")
    fleet_id: Mapped[int | None] = mapped_column(
        ForeignKey("fleets.id", ondelete="CASCADE"), nullable=True
    )
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created: Mapped[datetime] = mapped_column(default=utcnow)
    started: Mapped[datetime | None] = mapped_column(nullable=True)
    finished: Mapped[datetime | None] = mapped_column(nullable=True)
    # service.jobs: how many times a worker claimed it (the fencing token of the latest claim),
    # what the running attempt reported, when its worker last said it was alive, and who
    attempts: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    progress: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    heartbeat: Mapped[datetime | None] = mapped_column(nullable=True)
    worker: Mapped[str | None] = mapped_column(String(128), nullable=True)


class JobItem(Base):
    """One driver of a fleet job (re-adaptation): done once, whichever worker gets there."""

    __tablename__ = "job_items"

    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    driver_pk: Mapped[int] = mapped_column(
        ForeignKey("drivers.id", ondelete="CASCADE"), primary_key=True
    )
    status: Mapped[str] = mapped_column(String(16))  # pending | activated | kept | failed
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created: Mapped[datetime] = mapped_column(default=utcnow)


class RateBucket(Base):
    """A token bucket of one API key and one limit (METAFOLLOWER_RATE_LIMIT_STORAGE=database):
    `tokens` left at `updated` (Unix seconds); it refills at the limit's rate up to its size."""

    __tablename__ = "rate_buckets"

    bucket: Mapped[str] = mapped_column(String(96), primary_key=True)
    tokens: Mapped[float] = mapped_column(Float)
    updated: Mapped[float] = mapped_column(Float)
