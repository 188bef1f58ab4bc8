"""Job rows in the database (sessions come from callers)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.orm import Job


def get_job(session: Session, *, job_id: str) -> Job | None:
    return session.get(Job, job_id)


def newest_jobs(session: Session, *, limit: int) -> list[Job]:
    """The newest jobs of every fleet."""
    return list(session.scalars(select(Job).order_by(Job.created.desc()).limit(limit)))
