"""features can be not measured

A feature the pipeline could not measure (a hole only a failed station saw) is stored with
no value, failed, and its reason in details.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 11:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.alter_column("measured", existing_type=sa.Double(), nullable=True)


def downgrade() -> None:
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.alter_column("measured", existing_type=sa.Double(), nullable=False)
