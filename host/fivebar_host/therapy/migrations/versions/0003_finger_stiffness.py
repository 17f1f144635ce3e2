"""Patients get the finger's measured stiffness against the device (N/mm, optional: a patient
without it is sized and simulated with the plant's default finger).

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("patients") as b:
        b.add_column(sa.Column("finger_k_n_per_mm", sa.Float, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("patients") as b:
        b.drop_column("finger_k_n_per_mm")
