"""pipeline contract v2: image groups and timestamps, not-measured reasons, vector results

A job's input carries a generic group index (a station, a frame of a sequence) and the time
it was taken; a feature that was not measured keeps its reason in its own column (it was in
details); a result with several components keeps its covariance in vector_results.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-21 19:30:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

features = sa.table(
    "feature_results",
    sa.column("id", sa.Integer),
    sa.column("details", sa.JSON),
    sa.column("not_measured", sa.Text),
)


def upgrade() -> None:
    with op.batch_alter_table("job_inputs", schema=None) as batch_op:
        batch_op.alter_column("station", new_column_name="group_index")
        batch_op.add_column(sa.Column("timestamp_s", sa.Double(), nullable=True))
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.add_column(sa.Column("not_measured", sa.Text(), nullable=True))
    # every feature stored without a value, with a tolerance or without, had its reason in
    # details; the key is looked up here, the same on SQLite and PostgreSQL
    conn = op.get_bind()
    rows = conn.execute(
        sa.select(features.c.id, features.c.details).where(sa.text("measured IS NULL"))
    ).all()
    for row_id, details in rows:
        details = dict(details or {})
        reason = details.pop("not_measured", "not measured")
        conn.execute(
            features.update()
            .where(features.c.id == row_id)
            .values(not_measured=str(reason), details=details)
        )
    op.create_table(
        "vector_results",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("frame", sa.String(length=32), nullable=False),
        sa.Column("components", sa.JSON(), nullable=False),
        sa.Column("units", sa.JSON(), nullable=False),
        sa.Column("values", sa.JSON(), nullable=False),
        sa.Column("covariance", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(
            ["job_id"],
            ["jobs.id"],
            name=op.f("fk_vector_results_job_id_jobs"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_vector_results")),
    )
    with op.batch_alter_table("vector_results", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_vector_results_job_id"), ["job_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("vector_results", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_vector_results_job_id"))
    op.drop_table("vector_results")
    conn = op.get_bind()
    rows = conn.execute(
        sa.select(features.c.id, features.c.details, features.c.not_measured).where(
            sa.text("not_measured IS NOT NULL")
        )
    ).all()
    for row_id, details, reason in rows:  # the reason back where the old code reads it
        conn.execute(
            features.update()
            .where(features.c.id == row_id)
            .values(details={**(details or {}), "not_measured": reason})
        )
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.drop_column("not_measured")
    with op.batch_alter_table("job_inputs", schema=None) as batch_op:
        batch_op.drop_column("timestamp_s")
        batch_op.alter_column("group_index", new_column_name="station")
