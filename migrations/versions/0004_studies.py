"""studies: a trilemma study's request; designs.study_id and study_change link its candidates

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "studies",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("problem", sa.JSON(), nullable=False),
        sa.Column("changes", sa.JSON(), nullable=False),
        sa.Column("objective", sa.String(length=16), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("request_hash", sa.String(length=64), nullable=False),
        sa.Column("idempotency_key", sa.String(length=255), nullable=True),
        sa.Column("owner", sa.String(length=64), nullable=True),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),  # naive UTC, as in 0001
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("idempotency_key"),
    )
    op.create_index("ix_studies_owner", "studies", ["owner"])
    with op.batch_alter_table("designs") as batch:
        batch.add_column(sa.Column("study_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("study_change", sa.JSON(), nullable=True))
        batch.create_foreign_key("fk_designs_study_id", "studies", ["study_id"], ["id"], ondelete="CASCADE")
        batch.create_index("ix_designs_study_id", ["study_id"])


def downgrade() -> None:
    with op.batch_alter_table("designs") as batch:
        batch.drop_index("ix_designs_study_id")
        batch.drop_constraint("fk_designs_study_id", type_="foreignkey")
        batch.drop_column("study_change")
        batch.drop_column("study_id")
    op.drop_index("ix_studies_owner", table_name="studies")
    op.drop_table("studies")
