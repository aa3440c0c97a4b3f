"""calibration checks: drift checks of a calibration against a few views taken later;
guided capture's detections of the target in a session's views; a session's fit options
and further targets, and which target each view shows

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-22 05:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from app.db.models import UTCDateTime

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "calibration_checks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=False),
        sa.Column("created_at", UTCDateTime(timezone=True), nullable=False),
        sa.Column("verdict", sa.String(length=16), nullable=False),
        sa.Column("drift_px", sa.Float(), nullable=False),
        sa.Column("alarm_px", sa.Float(), nullable=False),
        sa.Column("rule", sa.Text(), nullable=False),
        sa.Column("result", sa.JSON(), nullable=False),
        sa.Column("images", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration_sessions.id"],
            name=op.f("fk_calibration_checks_calibration_id_calibration_sessions"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibration_checks")),
    )
    with op.batch_alter_table("calibration_checks", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_calibration_checks_calibration_id"), ["calibration_id"], unique=False
        )
    with op.batch_alter_table("calibration_views", schema=None) as batch_op:
        batch_op.add_column(sa.Column("points", sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column("not_found", sa.Text(), nullable=True))
        batch_op.add_column(
            sa.Column("target_index", sa.Integer(), nullable=False, server_default=sa.text("0"))
        )
    with op.batch_alter_table("calibration_sessions", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("options", sa.JSON(), nullable=False, server_default=sa.text("'{}'"))
        )
        batch_op.add_column(
            sa.Column("extra_targets", sa.JSON(), nullable=False, server_default=sa.text("'[]'"))
        )


def downgrade() -> None:
    with op.batch_alter_table("calibration_sessions", schema=None) as batch_op:
        batch_op.drop_column("extra_targets")
        batch_op.drop_column("options")
    with op.batch_alter_table("calibration_views", schema=None) as batch_op:
        batch_op.drop_column("target_index")
        batch_op.drop_column("not_found")
        batch_op.drop_column("points")
    op.drop_table("calibration_checks")
