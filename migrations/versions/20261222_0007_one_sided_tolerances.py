"""one-sided tolerances (a recipe feature's limit may be null: none on that side); a job's
conformance decision from its features'; each result's tolerance-to-uncertainty ratio

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-22 08:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# A finished job's decision from its features', in the order measurement.tolerance.job_decision
# takes them.
_BACKFILL = """
UPDATE jobs SET decision = CASE
  WHEN EXISTS (SELECT 1 FROM feature_results f WHERE f.job_id = jobs.id
               AND f.decision = 'does_not_conform') THEN 'does_not_conform'
  WHEN EXISTS (SELECT 1 FROM feature_results f WHERE f.job_id = jobs.id
               AND f.decision = 'not_measured') THEN 'incomplete'
  WHEN EXISTS (SELECT 1 FROM feature_results f WHERE f.job_id = jobs.id
               AND f.decision = 'not_proven') THEN 'not_proven'
  WHEN EXISTS (SELECT 1 FROM feature_results f WHERE f.job_id = jobs.id
               AND f.decision = 'conforms') THEN 'conforms'
END
"""


def upgrade() -> None:
    with op.batch_alter_table("recipe_features", schema=None) as batch_op:
        batch_op.alter_column("lower_tol", existing_type=sa.Double(), nullable=True)
        batch_op.alter_column("upper_tol", existing_type=sa.Double(), nullable=True)
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("decision", sa.String(length=20), nullable=True))
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.add_column(sa.Column("uncertainty_ratio", sa.Double(), nullable=True))
    op.execute(_BACKFILL)


def downgrade() -> None:
    with op.batch_alter_table("feature_results", schema=None) as batch_op:
        batch_op.drop_column("uncertainty_ratio")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_column("decision")
    # no limit, for the former two-sided columns: a limit no value reaches (a form or position
    # error's former lower limit of 0 was its natural bound, which -1e300 keeps)
    op.execute("UPDATE recipe_features SET lower_tol = -1e300 WHERE lower_tol IS NULL")
    op.execute("UPDATE recipe_features SET upper_tol = 1e300 WHERE upper_tol IS NULL")
    with op.batch_alter_table("recipe_features", schema=None) as batch_op:
        batch_op.alter_column("upper_tol", existing_type=sa.Double(), nullable=False)
        batch_op.alter_column("lower_tol", existing_type=sa.Double(), nullable=False)
