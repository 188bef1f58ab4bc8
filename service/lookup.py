"""The read every prediction makes: which model is active, and which delta the driver has for
the model this process serves. One SQL statement, prepared once, on a connection kept for it.

Through the ORM session the same two answers took two statements, a BEGIN and a ROLLBACK and
SQLAlchemy's statement building each time: about half of a prediction's time on the event loop
under load (py-spy, 32 mixed clients). Here the statement is compiled once per dialect and run
on the DBAPI connection directly:

- SQLite: a connection of its own per thread (the event loop's, and the worker threads' of the
  batch and rollout routes), in autocommit, so that one SELECT is one read snapshot and the
  pool the writers use can never hold a prediction up;
- any other database: a small pool of its own in AUTOCOMMIT without a ping per checkout (a
  dropped connection is replaced and the read retried once).
"""

from __future__ import annotations

import sqlite3
import threading
from typing import Any

from sqlalchemy import Engine, bindparam, make_url, select
from sqlalchemy.exc import DBAPIError

from service.adaptations.queries import active_delta
from service.db import SQLITE_BUSY_TIMEOUT_MS, Database
from service.drivers.queries import driver_pk
from service.models.queries import active_artifact
from service.orm import Adaptation, RegisteredArtifact


def _statement() -> Any:
    active_version = active_artifact(RegisteredArtifact.version).scalar_subquery()
    driver = driver_pk(bindparam("fleet_id"), bindparam("driver_id"))
    delta_id = active_delta(Adaptation.id, driver=driver, version=bindparam("version"))
    return select(
        active_version.label("active_version"), delta_id.scalar_subquery().label("adaptation_id")
    )


def _version_statement() -> Any:
    return active_artifact(RegisteredArtifact.version)


def _delta_statement() -> Any:
    return select(Adaptation.delta).where(Adaptation.id == bindparam("adaptation_id"))


class Lookup:
    """`current(fleet_id, driver_id, version)` → (the active model version or None, the id of
    the driver's active delta for `version` or None); `active_version()`; `delta(id)` → its
    bytes or None."""

    def __init__(self, db: Database):
        parsed = make_url(db.url)
        self._sqlite_path: str | None = None
        self._engine: Engine | None = None
        if parsed.get_backend_name() != "sqlite":
            self._engine = db.autocommit  # the writers' pool being busy never delays a read
        elif parsed.database not in (None, "", ":memory:"):
            self._sqlite_path = parsed.database
            self._local = threading.local()
        else:
            self._engine = db.engine  # in-memory SQLite: one database per connection
        dialect = db.engine.dialect
        self._current = _compile(_statement(), dialect)
        self._delta = _compile(_delta_statement(), dialect)
        self._version = _compile(_version_statement(), dialect)

    def current(
        self, *, fleet_id: int, driver_id: str, version: str
    ) -> tuple[str | None, int | None]:
        row = self._one(self._current, fleet_id=fleet_id, driver_id=driver_id, version=version)
        assert row is not None  # a SELECT of two scalar subqueries always has one row
        return row[0], row[1]

    def active_version(self) -> str | None:
        row = self._one(self._version)
        return row[0] if row is not None else None

    def delta(self, adaptation_id: int) -> bytes | None:
        row = self._one(self._delta, adaptation_id=adaptation_id)
        return bytes(row[0]) if row is not None else None

    def _one(self, compiled: tuple[str, Any], **values: Any) -> tuple[Any, ...] | None:
        sql, (order, defaults) = compiled
        values = {**defaults, **values}
        params = tuple(values[n] for n in order) if order is not None else values
        if self._sqlite_path is not None:
            # fetchall: the statement runs to its end, so its read snapshot ends with it (a
            # statement left open would keep WAL checkpoints from completing)
            rows = self._sqlite().execute(sql, params).fetchall()
            return rows[0] if rows else None
        assert self._engine is not None
        for attempt in (0, 1):
            try:
                with self._engine.connect() as conn:
                    found = conn.exec_driver_sql(sql, params).fetchall()
                    return tuple(found[0]) if found else None
            except DBAPIError as e:  # a connection the server dropped: once more on a new one
                if attempt or not e.connection_invalidated:
                    raise
        raise AssertionError("unreachable")

    def _sqlite(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            assert self._sqlite_path is not None
            conn = sqlite3.connect(
                self._sqlite_path, timeout=SQLITE_BUSY_TIMEOUT_MS / 1000, isolation_level=None
            )
            self._local.conn = conn
        return conn


def _compile(statement: Any, dialect: Any) -> tuple[str, Any]:
    """The statement's SQL in the dialect's paramstyle, the order of its parameters (a tuple
    for positional styles, None for named ones) and the values it sets itself."""
    compiled = statement.compile(dialect=dialect)
    defaults = dict(compiled.params)  # the statement's own values (its LIMITs)
    order = tuple(compiled.positiontup) if compiled.positional else None
    return str(compiled), (order, defaults)
