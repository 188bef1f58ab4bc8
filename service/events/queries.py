"""A driver's stored events: their storage form and their statements."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from metafollower.events import Event, smoothed_accel
from service.orm import Driver, StoredEvent


@dataclass
class PreparedEvent:
    """A validated event ready to store: float32 series [4, n] and a content hash."""

    event_id: str
    dt: float
    series: np.ndarray  # spacing, follower_speed, leader_speed, follower_accel
    accel_derived: bool
    content_sha256: str


def prepare_event(
    *,
    event_id: str,
    dt: float,
    spacing: list[float],
    follower_speed: list[float],
    leader_speed: list[float],
    follower_accel: list[float] | None,
) -> PreparedEvent:
    """The event's storage form (an acceleration derived from the speeds when none is given)."""
    h = hashlib.sha256(f"{dt!r}|".encode())
    for values in (spacing, follower_speed, leader_speed):
        h.update(np.asarray(values, dtype=np.float64).tobytes())
    h.update(
        b"|accel|"
        + (
            np.asarray(follower_accel, dtype=np.float64).tobytes()
            if follower_accel is not None
            else b"-"
        )
    )
    speed = np.asarray(follower_speed, dtype=np.float64)
    accel = (
        np.asarray(follower_accel, dtype=np.float64)
        if follower_accel is not None
        else smoothed_accel(speed, dt)
    )
    series = np.stack([np.asarray(spacing), speed, np.asarray(leader_speed), accel]).astype("<f4")
    return PreparedEvent(event_id, dt, series, follower_accel is None, h.hexdigest())


def event_count(session: Session, *, driver_pk: int) -> int:
    return (
        session.scalar(
            select(func.count()).select_from(StoredEvent).where(StoredEvent.driver_pk == driver_pk)
        )
        or 0
    )


def event_stamp(session: Session, *, driver_pk: int) -> tuple[int, int]:
    """(count, newest id) of the driver's events: changes whenever they do (events are only
    added, or deleted with the driver)."""
    count, last = session.execute(
        select(func.count(StoredEvent.id), func.coalesce(func.max(StoredEvent.id), 0)).where(
            StoredEvent.driver_pk == driver_pk
        )
    ).one()
    return int(count), int(last)


def stored_hashes(session: Session, *, driver_pk: int, event_ids: list[str]) -> dict[str, str]:
    """Event id → content hash of those of `event_ids` the driver has stored."""
    rows = session.execute(
        select(StoredEvent.event_id, StoredEvent.content_sha256).where(
            StoredEvent.driver_pk == driver_pk, StoredEvent.event_id.in_(event_ids)
        )
    )
    return {row.event_id: row.content_sha256 for row in rows}


def insert_events(session: Session, *, driver_pk: int, events: Iterable[PreparedEvent]) -> None:
    for ev in events:
        session.add(
            StoredEvent(
                driver_pk=driver_pk,
                event_id=ev.event_id,
                dt=ev.dt,
                n_samples=ev.series.shape[1],
                data=ev.series.tobytes(),
                accel_derived=ev.accel_derived,
                content_sha256=ev.content_sha256,
            )
        )
    session.flush()


def list_events(session: Session, *, driver_pk: int, limit: int, offset: int) -> list[StoredEvent]:
    query = (
        select(StoredEvent)
        .where(StoredEvent.driver_pk == driver_pk)
        .order_by(StoredEvent.id)
        .limit(limit)
        .offset(offset)
    )
    return list(session.scalars(query))


def load_events(session: Session, *, driver: Driver) -> list[Event]:
    """The driver's events in arrival order, as core events."""
    rows = session.scalars(
        select(StoredEvent).where(StoredEvent.driver_pk == driver.id).order_by(StoredEvent.id)
    )
    return [as_event(row, driver.external_id) for row in rows]


def as_event(row: StoredEvent, driver_id: str) -> Event:
    series = np.frombuffer(row.data, dtype="<f4").reshape(4, row.n_samples).astype(np.float64)
    return Event(
        driver_id,
        row.event_id,
        row.dt,
        series[0],
        series[1],
        series[2],
        series[3],
        accel_derived=row.accel_derived,
    )
