"""Initial schema: fleets, drivers, events, artifacts, adaptations, jobs.

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "fleets",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(64), nullable=False, unique=True),
        sa.Column("created", TZ, nullable=False),
    )
    op.create_table(
        "drivers",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "fleet_id", sa.Integer, sa.ForeignKey("fleets.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("external_id", sa.String(128), nullable=False),
        sa.Column("meta", sa.JSON, nullable=False),
        sa.Column("created", TZ, nullable=False),
        sa.Column("updated", TZ, nullable=False),
        sa.UniqueConstraint("fleet_id", "external_id", name="uq_driver_fleet_external"),
    )
    op.create_table(
        "events",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "driver_pk", sa.Integer, sa.ForeignKey("drivers.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("event_id", sa.String(128), nullable=False),
        sa.Column("dt", sa.Float, nullable=False),
        sa.Column("n_samples", sa.Integer, nullable=False),
        sa.Column("data", sa.LargeBinary, nullable=False),
        sa.Column("accel_derived", sa.Boolean, nullable=False),
        sa.Column("content_sha256", sa.String(64), nullable=False),
        sa.Column("created", TZ, nullable=False),
        sa.UniqueConstraint("driver_pk", "event_id", name="uq_event_driver_event"),
    )
    op.create_index("ix_events_driver_order", "events", ["driver_pk", "id"])
    op.create_table(
        "artifacts",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("version", sa.String(128), nullable=False, unique=True),
        sa.Column("path", sa.Text, nullable=False),
        sa.Column("weights_sha256", sa.String(64), nullable=False),
        sa.Column("manifest", sa.JSON, nullable=False),
        sa.Column("active", sa.Boolean, nullable=False),
        sa.Column("registered", TZ, nullable=False),
    )
    op.create_table(
        "adaptations",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "driver_pk", sa.Integer, sa.ForeignKey("drivers.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("artifact_version", sa.String(128), nullable=False),
        sa.Column("delta", sa.LargeBinary, nullable=False),
        sa.Column("delta_sha256", sa.String(64), nullable=False),
        sa.Column("steps", sa.Integer, nullable=False),
        sa.Column("events_used", sa.Integer, nullable=False),
        sa.Column("validation_events", sa.Integer, nullable=False),
        sa.Column("support_loss_before", sa.Float, nullable=False),
        sa.Column("support_loss_after", sa.Float, nullable=False),
        sa.Column("validation_before", sa.Float, nullable=True),
        sa.Column("validation_after", sa.Float, nullable=True),
        sa.Column("activated", sa.Boolean, nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("created", TZ, nullable=False),
    )
    op.create_index(
        "ix_adaptations_lookup", "adaptations", ["driver_pk", "artifact_version", "activated", "id"]
    )
    op.create_table(
        "jobs",
        sa.Column("id", sa.String(36), primary_key=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column(
            "fleet_id", sa.Integer, sa.ForeignKey("fleets.id", ondelete="CASCADE"), nullable=True
        ),
        sa.Column("params", sa.JSON, nullable=False),
        sa.Column("result", sa.JSON, nullable=True),
        sa.Column("error", sa.Text, nullable=True),
        sa.Column("created", TZ, nullable=False),
        sa.Column("started", TZ, nullable=True),
        sa.Column("finished", TZ, nullable=True),
    )
    op.create_index("ix_jobs_fleet_created", "jobs", ["fleet_id", "created"])


def downgrade() -> None:
    op.drop_index("ix_jobs_fleet_created", table_name="jobs")
    op.drop_table("jobs")
    op.drop_index("ix_adaptations_lookup", table_name="adaptations")
    op.drop_table("adaptations")
    op.drop_table("artifacts")
    op.drop_index("ix_events_driver_order", table_name="events")
    op.drop_table("events")
    op.drop_table("drivers")
    op.drop_table("fleets")
