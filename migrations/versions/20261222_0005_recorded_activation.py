"""recorded activation: when a calibration was made active, and the note that went with it

Activating a calibration rated poor needs a reason, which is kept here; a usable one keeps
the warning it was activated with.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-22 00:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("calibration_sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("activated_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("activation_note", sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("calibration_sessions", schema=None) as batch_op:
        batch_op.drop_column("activation_note")
        batch_op.drop_column("activated_at")
