"""webhook endpoints choose whether design.finished is sent for the designs of studies

Revision ID: 0008
Revises: 0007
Create Date: 2027-01-06
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # The endpoints registered before received every study design's design.finished: they keep receiving them.
    # New endpoints take the model's default (False), so the column keeps no server default.
    with op.batch_alter_table("webhook_endpoints") as batch:
        batch.add_column(sa.Column("study_designs", sa.Boolean(), nullable=False, server_default=sa.true()))
    with op.batch_alter_table("webhook_endpoints") as batch:
        batch.alter_column("study_designs", server_default=None)


def downgrade() -> None:
    with op.batch_alter_table("webhook_endpoints") as batch:
        batch.drop_column("study_designs")
