"""Fleet re-adaptation: which delta serves a driver while a fallback version exists."""

from __future__ import annotations

from service.adaptations.queries import active_adaptation_id
from service.db import Database, upgrade
from service.drivers.queries import ensure_fleets
from service.jobs import fleet
from service.orm import Adaptation, Driver


def _delta(session, driver_pk: int, version: str, activated: bool) -> int:
    row = Adaptation(
        driver_pk=driver_pk,
        artifact_version=version,
        delta=b"x",
        delta_sha256="0" * 64,
        steps=1,
        events_used=1,
        validation_events=1,
        support_loss_before=1.0,
        support_loss_after=1.0,
        activated=activated,
        reason="test",
        duration_s=0.0,
    )
    session.add(row)
    session.flush()
    return row.id


def test_the_new_versions_rows_decide_else_the_fallbacks_active_delta(db_url: str) -> None:
    upgrade(db_url)
    db = Database(db_url)
    with db.writing() as s:
        fid = ensure_fleets(s, ["f"])["f"]
        pks = {}
        for name in ("none", "old", "old-refused", "refused-new", "new", "new-then-refused"):
            d = Driver(fleet_id=fid, external_id=name, meta={})
            s.add(d)
            s.flush()
            pks[name] = d.id
        old_id = _delta(s, pks["old"], "v1", True)
        _delta(s, pks["old-refused"], "v1", False)
        _delta(s, pks["refused-new"], "v1", True)
        _delta(s, pks["refused-new"], "v2", False)
        _delta(s, pks["new"], "v1", True)
        new_id = _delta(s, pks["new"], "v2", True)
        kept_id = _delta(s, pks["new-then-refused"], "v2", True)
        _delta(s, pks["new-then-refused"], "v2", False)
        _delta(s, pks["new-then-refused"], "v0", True)  # neither version: never served
    expected = {
        "none": (None, "v2"),  # the new population model
        "old": (old_id, "v1"),  # not re-adapted yet: the old delta, with the old artifact
        "old-refused": (None, "v2"),
        "refused-new": (None, "v2"),  # re-adapted, the guard kept the new population model
        "new": (new_id, "v2"),
        "new-then-refused": (kept_id, "v2"),  # its newest activated delta of the new version
        "ghost": (None, "v2"),  # no such driver
    }
    with db.engine.connect() as conn:
        for name, want in expected.items():
            got = fleet.serving_adaptation(
                conn, fleet_id=fid, driver_id=name, version="v2", fallback="v1"
            )
            assert got == want, name
        # without a fallback the plain lookup agrees on the new version's deltas
        assert active_adaptation_id(conn, fleet_id=fid, driver_id="new", version="v2") == (new_id)
    db.dispose()
