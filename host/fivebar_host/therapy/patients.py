"""Patients: add, list, show, export, delete (every row and every file of the patient).

A patient is known by a pseudonym only (no name, no birth date): the clinic keeps the key.
Measured values: the proximal, middle and distal phalanx lengths (mm) of the trained finger and
the range of motion of its MCP and PIP joints (degrees of flexion: the extended and the flexed
limit; the DIP joint follows the PIP joint in the finger model).
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import selectinload

from ..errors import InputError
from .db import Database
from .models import Patient, TherapySession
from .owner import file_sha256, reconcile_interrupted
from .programs import NAME_RE

__all__ = ["HANDS", "FINGERS", "PatientInput", "validate_patient", "add_patient", "list_patients",
           "get_patient", "export_patient", "delete_patient", "patient_files"]

HANDS = ("left", "right")
#: Fingers with three phalanges (the finger model's chain); the thumb has two.
FINGERS = ("index", "middle", "ring", "little")
PSEUDONYM_HELP = "1-64 letters, digits, '.', '_' or '-', starting with a letter or digit"
#: Plausible adult phalanx lengths, mm (a typo such as 250 or 0.3 is refused).
PHALANX_RANGE_MM = (5.0, 80.0)
#: Flexion limits the model accepts, deg (hyperextension negative).
MCP_RANGE_DEG = (-45.0, 110.0)
PIP_RANGE_DEG = (-30.0, 130.0)
#: The smallest range of motion of a joint, deg (a smaller one leaves nothing to exercise).
MIN_ROM_DEG = 2.0
#: Accepted finger stiffness, N/mm: 0 (a relaxed finger) up to 10 (200 times the plant's default
#: of 0.05: beyond any finger; the sizing refuses what a motor cannot drive).
FINGER_K_RANGE_N_PER_MM = (0.0, 10.0)


@dataclass(frozen=True)
class PatientInput:
    """What ``patient add`` takes (see the module docstring for the units)."""

    pseudonym: str
    hand: str
    finger: str
    phalanx_mm: tuple[float, float, float]
    mcp_deg: tuple[float, float]       # (extended limit, flexed limit)
    pip_deg: tuple[float, float]
    notes: str = ""
    #: the finger's stiffness against the device, N/mm (None: not measured, the plant's default)
    finger_k_n_per_mm: float | None = None


def _finite(what: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def validate_patient(p: PatientInput) -> PatientInput:
    """``p`` checked (InputError, one line, on the first bad value) and normalized."""
    if not isinstance(p.pseudonym, str) or not NAME_RE.match(p.pseudonym):
        raise InputError(f"pseudonym must be {PSEUDONYM_HELP}, got {p.pseudonym!r}")
    hand = str(p.hand).lower()
    if hand not in HANDS:
        raise InputError(f"hand must be one of {', '.join(HANDS)}, got {p.hand!r}")
    finger = str(p.finger).lower()
    if finger not in FINGERS:
        raise InputError(f"finger must be one of {', '.join(FINGERS)} (three phalanges), got {p.finger!r}")
    if len(p.phalanx_mm) != 3:
        raise InputError(f"phalanx lengths: give 3 (proximal, middle, distal) mm, got {len(p.phalanx_mm)}")
    lo, hi = PHALANX_RANGE_MM
    ph = []
    for label, v in zip(("proximal", "middle", "distal"), p.phalanx_mm):
        x = _finite(f"{label} phalanx length", v)
        if not lo <= x <= hi:
            raise InputError(f"{label} phalanx length must be in [{lo:g}, {hi:g}] mm, got {x:g}")
        ph.append(x)
    roms = []
    for joint, pair, (jlo, jhi) in (("MCP", p.mcp_deg, MCP_RANGE_DEG), ("PIP", p.pip_deg, PIP_RANGE_DEG)):
        if len(pair) != 2:
            raise InputError(f"{joint} range of motion: give 2 values (extended, flexed) deg")
        ext, flex = (_finite(f"{joint} {k} limit", v) for k, v in zip(("extended", "flexed"), pair))
        for k, v in (("extended", ext), ("flexed", flex)):
            if not jlo <= v <= jhi:
                raise InputError(f"{joint} {k} limit must be in [{jlo:g}, {jhi:g}] deg of flexion, got {v:g}")
        if flex - ext < MIN_ROM_DEG:
            raise InputError(f"{joint} range of motion: the flexed limit ({flex:g} deg) must exceed the "
                             f"extended one ({ext:g} deg) by at least {MIN_ROM_DEG:g} deg")
        roms.append((ext, flex))
    if not isinstance(p.notes, str):
        raise InputError("notes must be text")
    k = None
    if p.finger_k_n_per_mm is not None:
        k = _finite("finger stiffness", p.finger_k_n_per_mm)
        klo, khi = FINGER_K_RANGE_N_PER_MM
        if not klo <= k <= khi:
            raise InputError(f"finger stiffness must be in [{klo:g}, {khi:g}] N/mm, got {k:g}")
    return PatientInput(p.pseudonym, hand, finger, (ph[0], ph[1], ph[2]), roms[0], roms[1], p.notes, k)


def add_patient(db: Database, p: PatientInput) -> Patient:
    """Validate and insert a patient; InputError if the pseudonym is taken."""
    v = validate_patient(p)
    row = Patient(pseudonym=v.pseudonym, hand=v.hand, finger=v.finger, proximal_mm=v.phalanx_mm[0],
                  middle_mm=v.phalanx_mm[1], distal_mm=v.phalanx_mm[2], mcp_ext_deg=v.mcp_deg[0],
                  mcp_flex_deg=v.mcp_deg[1], pip_ext_deg=v.pip_deg[0], pip_flex_deg=v.pip_deg[1],
                  notes=v.notes, finger_k_n_per_mm=v.finger_k_n_per_mm)
    try:
        with db.write() as s:
            if s.scalars(select(Patient.id).where(Patient.pseudonym == v.pseudonym)).first() is not None:
                raise InputError(f"patient {v.pseudonym!r} already exists")
            s.add(row)
            s.flush()
    except IntegrityError:   # another writer added the same pseudonym in between
        raise InputError(f"patient {v.pseudonym!r} already exists") from None
    return row


def list_patients(db: Database) -> list[Patient]:
    """Every patient, by pseudonym."""
    with db.read() as s:
        return list(s.scalars(select(Patient).order_by(Patient.pseudonym)))


def get_patient(db: Database, pseudonym: str, *, with_sessions: bool = False) -> Patient:
    """The patient ``pseudonym`` (with its sessions and their programs loaded if asked)."""
    with db.read() as s:
        q = select(Patient).where(Patient.pseudonym == pseudonym)
        if with_sessions:
            q = q.options(selectinload(Patient.sessions).selectinload(TherapySession.program))
        row = s.scalars(q).one_or_none()
    if row is None:
        raise InputError(f"no patient {pseudonym!r} (fivebar-host patient list)")
    return row


def patient_files(patient: Patient) -> list[Path]:
    """Every file the database names for the patient: session logs and recovered logs."""
    out: list[Path] = []
    for sess in patient.sessions:
        for p in (sess.log_path, sess.recovered_log_path):
            if p:
                out.append(Path(p))
    return out


def export_patient(db: Database, pseudonym: str, out_dir: str | Path) -> dict[str, Any]:
    """Write every row and every file of the patient to ``out_dir``: ``patient.json`` (the
    patient, its sessions, the programs they ran) and ``logs/`` (copies of every log, checked
    against the stored sha256).  Returns the manifest (also in patient.json)."""
    reconcile_interrupted(db)
    patient = get_patient(db, pseudonym, with_sessions=True)
    out = Path(out_dir)
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create export directory {out}: {exc.strerror or exc}") from None
    files = []
    missing = []
    for sess in patient.sessions:
        for kind, p in (("log", sess.log_path), ("recovered_log", sess.recovered_log_path)):
            if not p:
                continue
            src = Path(p)
            if not src.is_file():
                missing.append(str(src))
                continue
            dst = out / "logs" / f"session-{sess.id}-{src.name}"
            shutil.copyfile(src, dst)
            digest = file_sha256(dst)
            if kind == "log" and sess.log_sha256 and digest != sess.log_sha256:
                raise InputError(f"session {sess.id}: log {src} does not match its stored sha256 "
                                 f"({digest[:12]} != {sess.log_sha256[:12]})")
            files.append({"session": sess.id, "kind": kind, "source": str(src),
                          "file": str(dst.relative_to(out)), "sha256": digest})
    programs = {s.program.name: s.program.to_dict() for s in patient.sessions}
    manifest = {"format": "fivebar-patient-export", "version": 1, "patient": patient.to_dict(),
                "sessions": [s.to_dict() for s in patient.sessions],
                "programs": sorted(programs.values(), key=lambda d: d["name"]),
                "files": files, "missing_files": missing}
    (out / "patient.json").write_text(json.dumps(manifest, indent=1, allow_nan=False) + "\n")
    return {**manifest, "out_dir": str(out)}


def delete_patient(db: Database, pseudonym: str) -> dict[str, Any]:
    """Delete the patient's rows (the patient and every session) and every file the rows name.

    One write transaction: the rows go first (inside it), then the files; if a file cannot be
    removed the transaction is rolled back and nothing is deleted from the database.  Running
    sessions refuse the deletion.  Returns what was removed."""
    reconcile_interrupted(db)
    removed: list[str] = []
    with db.write() as s:
        patient = s.scalars(select(Patient).where(Patient.pseudonym == pseudonym)
                            .options(selectinload(Patient.sessions))).one_or_none()
        if patient is None:
            raise InputError(f"no patient {pseudonym!r} (fivebar-host patient list)")
        running = [x.id for x in patient.sessions if x.status == "running"]
        if running:
            raise InputError(f"patient {pseudonym!r} has a running session ({running[0]}): stop it first")
        files = patient_files(patient)
        n_sessions = len(patient.sessions)
        s.delete(patient)
        s.flush()
        dirs = set()
        for f in files:
            try:
                f.unlink()
                removed.append(str(f))
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise InputError(f"cannot delete {f}: {exc.strerror or exc}; nothing deleted") from None
            dirs.add(f.parent)
        for d in dirs:
            try:
                d.rmdir()     # the patient's log directory, if now empty
            except OSError:
                pass
    return {"pseudonym": pseudonym, "sessions": n_sessions, "files_removed": removed}
