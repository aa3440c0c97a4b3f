"""a job's inputs can be files besides images (a robot's pose log), named by their kind;
calibrated sphere artefacts (their CMM-measured spheres)

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-22 10:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from app.db.models import UTCDateTime

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("job_inputs", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("kind", sa.String(length=32), nullable=False, server_default="image")
        )
    op.create_table(
        "artefacts",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("spheres", sa.JSON(), nullable=False),
        sa.Column("created_at", UTCDateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_artefacts")),
        sa.UniqueConstraint("name", name=op.f("uq_artefacts_name")),
    )


def downgrade() -> None:
    op.drop_table("artefacts")
    # The older code reads every input as an image with a camera role: a file keeps its row
    # (and its blob) with its kind as its role, so the job still lists it and a re-run is
    # refused as an unknown camera instead of losing the file.
    op.execute(sa.text("UPDATE job_inputs SET camera_role = kind WHERE kind <> 'image'"))
    with op.batch_alter_table("job_inputs", schema=None) as batch_op:
        batch_op.drop_column("kind")
