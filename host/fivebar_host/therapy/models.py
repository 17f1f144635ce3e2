"""The therapy database's tables (SQLAlchemy 2.x ORM): patients, programs, sessions.

Units are in the column names (``_mm``, ``_deg``, ``_s``, ``_n``); times are timezone-aware UTC.
The schema is versioned by the Alembic revisions in ``migrations/versions``; these classes are
the current (head) revision, and ``tests/test_therapy_db.py`` checks that a database migrated
from empty has exactly these tables and columns.
"""

from __future__ import annotations

import datetime as _dt
from typing import Any

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.types import TypeDecorator
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = ["Base", "Patient", "Program", "TherapySession", "SESSION_STATUSES", "utcnow"]

#: Lifecycle of a session row: ``running`` is written before the motion starts; the run ends it as
#: ``completed`` (every block ran), ``faulted`` (the device latched a fault) or ``interrupted``
#: (Ctrl-C, a lost link, or a killed host found later with its process gone).
SESSION_STATUSES = ("running", "completed", "faulted", "interrupted")


def utcnow() -> _dt.datetime:
    """The current time, UTC, timezone-aware."""
    return _dt.datetime.now(_dt.timezone.utc)


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC time on every backend (SQLite stores it without the zone: read back
    as UTC)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: Any) -> Any:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(_dt.timezone.utc)
        return value

    def process_result_value(self, value: Any, dialect: Any) -> Any:
        if value is not None:
            value = value.replace(tzinfo=_dt.timezone.utc) if value.tzinfo is None \
                else value.astimezone(_dt.timezone.utc)
        return value


class Base(DeclarativeBase):
    """Declarative base of the therapy tables."""

    type_annotation_map = {dict[str, Any]: JSON}


class Patient(Base):
    """A patient under a pseudonym: which finger is trained, its measured phalanges and its
    range of motion (flexion positive, degrees; ``*_ext_deg`` the extended, ``*_flex_deg`` the
    flexed limit of the metacarpophalangeal (MCP) and proximal interphalangeal (PIP) joints),
    and the finger's stiffness against the device (``finger_k_n_per_mm``, N/mm; None: not
    measured, the plant's default is used)."""

    __tablename__ = "patients"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    pseudonym: Mapped[str] = mapped_column(String(64), unique=True, nullable=False)
    hand: Mapped[str] = mapped_column(String(8), nullable=False)
    finger: Mapped[str] = mapped_column(String(16), nullable=False)
    proximal_mm: Mapped[float] = mapped_column(Float, nullable=False)
    middle_mm: Mapped[float] = mapped_column(Float, nullable=False)
    distal_mm: Mapped[float] = mapped_column(Float, nullable=False)
    mcp_ext_deg: Mapped[float] = mapped_column(Float, nullable=False)
    mcp_flex_deg: Mapped[float] = mapped_column(Float, nullable=False)
    pip_ext_deg: Mapped[float] = mapped_column(Float, nullable=False)
    pip_flex_deg: Mapped[float] = mapped_column(Float, nullable=False)
    notes: Mapped[str] = mapped_column(Text, nullable=False, default="")
    created_at: Mapped[_dt.datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)
    finger_k_n_per_mm: Mapped[float | None] = mapped_column(Float, nullable=True)

    sessions: Mapped[list["TherapySession"]] = relationship(
        back_populates="patient", cascade="all, delete-orphan", passive_deletes=True,
        order_by="TherapySession.started_at")

    def to_dict(self) -> dict[str, Any]:
        """The row as JSON-ready values (times ISO 8601)."""
        return {"pseudonym": self.pseudonym, "hand": self.hand, "finger": self.finger,
                "phalanx_mm": [self.proximal_mm, self.middle_mm, self.distal_mm],
                "rom_deg": {"mcp": [self.mcp_ext_deg, self.mcp_flex_deg],
                            "pip": [self.pip_ext_deg, self.pip_flex_deg]},
                "finger_k_n_per_mm": self.finger_k_n_per_mm,
                "notes": self.notes, "created_at": self.created_at.isoformat()}


class Program(Base):
    """A therapy program: its name and the TOML text it was added from (parsed by
    :func:`fivebar_host.therapy.programs.parse_program`)."""

    __tablename__ = "programs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True, nullable=False)
    description: Mapped[str] = mapped_column(Text, nullable=False, default="")
    toml_text: Mapped[str] = mapped_column(Text, nullable=False)
    sha256: Mapped[str] = mapped_column(String(64), nullable=False)
    created_at: Mapped[_dt.datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "sha256": self.sha256,
                "created_at": self.created_at.isoformat(), "toml": self.toml_text}


class TherapySession(Base):
    """One session of a patient on a device running a program.

    ``amplitude_scale`` is the progression factor applied to every block's amplitude in this
    session; the summary metrics are the session's own (over every running tick of every block):
    achieved MCP/PIP range of motion (deg), path tracking RMS (mm), effort (RMS duty, fraction of
    the supply, the larger joint), fingertip force (mean of the estimate, N; None without an
    estimator) and the RMS error of the IMU's end-effector angle zeta against theory (deg).
    """

    __tablename__ = "sessions"
    __table_args__ = (Index("ix_sessions_patient_started", "patient_id", "started_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), nullable=False)
    program_id: Mapped[int] = mapped_column(ForeignKey("programs.id", ondelete="RESTRICT"), nullable=False)
    started_at: Mapped[_dt.datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)
    finished_at: Mapped[_dt.datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    status: Mapped[str] = mapped_column(String(16), nullable=False, default="running")
    device: Mapped[dict[str, Any]] = mapped_column(JSON, nullable=False, default=dict)
    device_id: Mapped[str] = mapped_column(String(128), nullable=False, default="")
    log_path: Mapped[str] = mapped_column(Text, nullable=False)
    log_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    recovered_log_path: Mapped[str | None] = mapped_column(Text, nullable=True)
    amplitude_scale: Mapped[float] = mapped_column(Float, nullable=False, default=1.0)
    owner_host: Mapped[str] = mapped_column(String(255), nullable=False, default="")
    owner_pid: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    error: Mapped[str] = mapped_column(Text, nullable=False, default="")
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, nullable=False, default=dict)
    rom_mcp_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    rom_pip_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    tracking_rms_mm: Mapped[float | None] = mapped_column(Float, nullable=True)
    effort_rms_duty: Mapped[float | None] = mapped_column(Float, nullable=True)
    force_mean_n: Mapped[float | None] = mapped_column(Float, nullable=True)
    zeta_rms_deg: Mapped[float | None] = mapped_column(Float, nullable=True)

    # joined: a session read in one transaction still names its patient and program after it
    patient: Mapped[Patient] = relationship(back_populates="sessions", lazy="joined")
    program: Mapped[Program] = relationship(lazy="joined")

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "patient": self.patient.pseudonym if self.patient else None,
                "program": self.program.name if self.program else None,
                "started_at": self.started_at.isoformat(),
                "finished_at": self.finished_at.isoformat() if self.finished_at else None,
                "status": self.status, "device": self.device, "device_id": self.device_id,
                "log_path": self.log_path, "log_sha256": self.log_sha256,
                "recovered_log_path": self.recovered_log_path,
                "amplitude_scale": self.amplitude_scale, "error": self.error,
                "rom_mcp_deg": self.rom_mcp_deg, "rom_pip_deg": self.rom_pip_deg,
                "tracking_rms_mm": self.tracking_rms_mm, "effort_rms_duty": self.effort_rms_duty,
                "force_mean_n": self.force_mean_n, "zeta_rms_deg": self.zeta_rms_deg,
                "metrics": self.metrics}
