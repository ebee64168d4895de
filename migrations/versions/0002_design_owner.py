"""designs.owner: who submitted a design (an API key's SHA-256, or the client host)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("designs", sa.Column("owner", sa.String(length=64), nullable=True))
    # Serves both the per-owner listing and the count of a client's unfinished designs.
    op.create_index("ix_designs_owner_status", "designs", ["owner", "status"])


def downgrade() -> None:
    op.drop_index("ix_designs_owner_status", table_name="designs")
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("owner")
