"""The problem document stored whole; the result's start, certificate and performance; each history row's program

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

designs = sa.table("designs", sa.column("id", sa.Integer), sa.column("problem", sa.JSON), sa.column("options", sa.JSON))


def upgrade() -> None:
    connection = op.get_bind()
    for row in connection.execute(sa.select(designs.c.id, designs.c.problem, designs.c.options)).all():
        whole = {**row.problem, "options": row.options or {}}
        connection.execute(sa.update(designs).where(designs.c.id == row.id).values(problem=whole))
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("options")
        batch.add_column(sa.Column("start", sa.String(length=32), nullable=True))
        batch.add_column(sa.Column("certificate", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("performance", sa.JSON(), nullable=True))
    # Rows recorded before this revision were all Algorithm 1's own: the start or a CCL step.
    with op.batch_alter_table("design_iterations") as batch:
        batch.add_column(sa.Column("program", sa.String(length=32), nullable=False, server_default="ccl"))


def downgrade() -> None:
    with op.batch_alter_table("design_iterations") as batch:
        batch.drop_column("program")
    with op.batch_alter_table("designs") as batch:
        batch.drop_column("performance")
        batch.drop_column("certificate")
        batch.drop_column("start")
        batch.add_column(sa.Column("options", sa.JSON(), nullable=True))
    connection = op.get_bind()
    for row in connection.execute(sa.select(designs.c.id, designs.c.problem)).all():
        problem = dict(row.problem)
        options = problem.pop("options", {})
        connection.execute(sa.update(designs).where(designs.c.id == row.id).values(problem=problem, options=options))
