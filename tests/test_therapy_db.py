"""The therapy database on SQLite and on a real PostgreSQL server: location, pragmas,
migrations (from empty and from the previous schema), the session row's lifecycle, concurrent
writers, the integrity check, bad URLs."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from sqlalchemy import text

from fivebar_host.errors import FivebarError, InputError
from fivebar_host.therapy.db import HEAD, DatabaseError, open_database, resolve_url
from fivebar_host.therapy.models import Base
from fivebar_host.therapy.patients import PatientInput, add_patient, list_patients
from fivebar_host.therapy.programs import add_program
from fivebar_host.therapy.sessions import (complete_session, get_session, list_sessions,
                                           reconcile_interrupted, start_session)

HOST = Path(__file__).resolve().parents[1] / "host"
PROGRAM = "name = 'p1'\n[[block]]\namplitude = 0.4\ncycle_s = 6.0\nrepetitions = 2\n"
P001 = PatientInput("P001", "right", "middle", (50.5, 32.3, 20.5), (0.0, 20.0), (0.0, 95.0))


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """An empty database on each backend."""
    if request.param == "sqlite":
        return str(tmp_path / "t.sqlite")
    srv = request.getfixturevalue("pg_server")
    return srv.create_database("t_" + os.urandom(6).hex())


def test_default_file_is_in_the_user_data_dir(monkeypatch, tmp_path):
    monkeypatch.delenv("FIVEBAR_DB", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    # platformdirs on Linux: $XDG_DATA_HOME/<app name>
    expected = tmp_path / "xdg" / "fivebar-host" / "therapy.sqlite"
    assert resolve_url(None) == f"sqlite:///{expected}"
    with open_database() as db:
        assert db.revision() == HEAD
    assert expected.is_file()
    monkeypatch.setenv("FIVEBAR_DB", str(tmp_path / "env.sqlite"))
    assert resolve_url(None) == f"sqlite:///{tmp_path / 'env.sqlite'}"
    assert resolve_url("postgresql+psycopg://u@/d") == "postgresql+psycopg://u@/d"


def test_sqlite_runs_in_wal_mode_with_a_busy_timeout(tmp_path):
    with open_database(tmp_path / "t.sqlite") as db, db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000     # BUSY_TIMEOUT_S in ms
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2          # FULL


def _model_schema() -> dict[str, list[str]]:
    return {t.name: sorted(c.name for c in t.columns) for t in Base.metadata.sorted_tables}


def test_migration_from_empty_gives_the_models_schema(db_url):
    with open_database(db_url) as db:
        assert db.revision() == HEAD
        tables = db.tables()
        assert tables.pop("alembic_version") == ["version_num"]
        assert tables == _model_schema()
        assert db.integrity_check()["ok"]
        # and back: down to empty, up again
        assert db.downgrade("base") is None
        assert set(db.tables()) <= {"alembic_version"}
        assert db.upgrade() == HEAD


def test_migration_from_the_previous_schema_keeps_and_fills_the_data(db_url):
    from fivebar_host.therapy.db import Database

    db = Database(resolve_url(db_url))
    try:
        assert db.upgrade("0001") == "0001"
        assert "device_id" not in db.tables()["sessions"]
        with db.engine.begin() as conn:   # rows as the first schema's code wrote them
            conn.execute(text(
                "INSERT INTO patients (pseudonym, hand, finger, proximal_mm, middle_mm, distal_mm, "
                "mcp_ext_deg, mcp_flex_deg, pip_ext_deg, pip_flex_deg, notes, created_at) VALUES "
                "('OLD1', 'left', 'index', 45, 26, 18, 0, 30, 5, 90, 'from v1', '2026-01-05 10:00:00')"))
            conn.execute(text("INSERT INTO programs (name, description, toml_text, sha256, created_at) "
                              "VALUES ('p1', '', :t, 'x', '2026-01-05 10:00:00')"), {"t": PROGRAM})
            conn.execute(text(
                "INSERT INTO sessions (patient_id, program_id, started_at, finished_at, status, device, "
                "log_path, log_sha256, metrics) VALUES (1, 1, '2026-01-06 09:00:00', '2026-01-06 09:20:00', "
                "'completed', :dev, '/logs/a.mcap', 'abc', :m)"),
                {"dev": json.dumps({"port": "/dev/ttyACM0", "board": "UNO"}),
                 "m": json.dumps({"rom_pip_deg": 40.5, "tracking_rms_mm": 0.3, "effort_rms_duty": 0.2,
                                  "amplitude_scale": 1.1, "zeta_rms_deg": "n/a"})})
        assert db.upgrade() == HEAD
    finally:
        db.close()
    with open_database(db_url) as db:
        (s,) = list_sessions(db, "OLD1")
        assert (s.status, s.log_path, s.log_sha256) == ("completed", "/logs/a.mcap", "abc")
        # the migration copies the metrics out of the first schema's JSON document
        assert (s.rom_pip_deg, s.tracking_rms_mm, s.effort_rms_duty) == (40.5, 0.3, 0.2)
        assert s.rom_mcp_deg is None and s.zeta_rms_deg is None      # absent / not a number
        assert s.amplitude_scale == 1.1 and s.device_id == "/dev/ttyACM0"
        assert (s.owner_pid, s.error) == (0, "")
        assert s.started_at.isoformat() == "2026-01-06T09:00:00+00:00"
        assert [p.notes for p in list_patients(db)] == ["from v1"]


def test_migration_from_0002_adds_the_optional_finger_stiffness(db_url):
    """0002 -> 0003: a patient written by the 0002 schema keeps its row with no stiffness (None:
    the plant's default is used); a new patient stores its own; down to 0002 drops the column and
    keeps the rows."""
    from fivebar_host.therapy.db import Database

    db = Database(resolve_url(db_url))
    try:
        assert db.upgrade("0002") == "0002"
        assert "finger_k_n_per_mm" not in db.tables()["patients"]
        with db.engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO patients (pseudonym, hand, finger, proximal_mm, middle_mm, distal_mm, "
                "mcp_ext_deg, mcp_flex_deg, pip_ext_deg, pip_flex_deg, notes, created_at) VALUES "
                "('OLD2', 'left', 'index', 45, 26, 18, 0, 30, 5, 90, 'from v2', '2026-01-05 10:00:00')"))
        assert db.upgrade() == HEAD == "0003"
        assert "finger_k_n_per_mm" in db.tables()["patients"]
    finally:
        db.close()
    with open_database(db_url) as db:
        import dataclasses

        add_patient(db, dataclasses.replace(P001, finger_k_n_per_mm=0.02))
        assert {p.pseudonym: p.finger_k_n_per_mm for p in list_patients(db)} == {"OLD2": None, "P001": 0.02}
        assert db.downgrade("0002") == "0002"
        assert "finger_k_n_per_mm" not in db.tables()["patients"]
        with db.engine.connect() as conn:
            names = conn.execute(text("SELECT pseudonym FROM patients ORDER BY pseudonym")).scalars().all()
        assert names == ["OLD2", "P001"]


def test_an_old_schema_is_refused_without_upgrade(tmp_path):
    from fivebar_host.therapy.db import Database

    with Database(resolve_url(tmp_path / "t.sqlite")) as db:
        db.upgrade("0001")
    with pytest.raises(DatabaseError, match=rf"schema revision 0001, this version needs {HEAD}"):
        open_database(tmp_path / "t.sqlite", upgrade=False)


def test_session_row_lifecycle(db_url, tmp_path):
    with open_database(db_url) as db:
        add_patient(db, P001)
        add_program(db, "p1.toml", text=PROGRAM)
        row = start_session(db, "P001", "p1", log_path=tmp_path / "s.mcap", device={"port": "x"},
                            device_id="SIM@x")
        # committed before anything else happens: another connection sees it running
        with open_database(db_url) as other:
            seen = get_session(other, row.id)
            assert (seen.status, seen.owner_pid, seen.device_id) == ("running", os.getpid(), "SIM@x")
        (tmp_path / "s.mcap").write_bytes(b"log")
        done = complete_session(db, row.id, metrics={"rom_pip_deg": 30.0, "tracking_rms_mm": float("nan")})
        assert done.status == "completed" and done.finished_at >= done.started_at
        assert done.log_sha256 == hashlib.sha256(b"log").hexdigest()   # the file's, at completion
        assert done.rom_pip_deg == 30.0 and done.tracking_rms_mm is None    # NaN is stored as unknown
        with pytest.raises(InputError, match="not 'running'"):
            complete_session(db, row.id, status="running")
        # a row whose process is gone (a pid that exited) becomes interrupted when read
        dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True, check=True)
        r2 = start_session(db, "P001", "p1", log_path=tmp_path / "s2.mcap")
        with db.write() as s:
            from fivebar_host.therapy.models import TherapySession

            s.get(TherapySession, r2.id).owner_pid = int(dead.stdout)
        assert reconcile_interrupted(db) == [r2.id]
        assert get_session(db, r2.id).status == "interrupted"
        assert "ended without completing" in get_session(db, r2.id).error


WRITER = textwrap.dedent("""
    import sys
    from fivebar_host.therapy.db import open_database
    from fivebar_host.therapy.patients import PatientInput, add_patient
    from fivebar_host.therapy.sessions import complete_session, start_session
    url, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    db = open_database(url)
    for i in range(n):
        add_patient(db, PatientInput(f"{tag}{i}", "left", "ring", (40, 25, 17), (0, 20), (0, 90)))
        s = start_session(db, f"{tag}{i}", "p1", log_path=f"/nonexistent/{tag}{i}.mcap")
        complete_session(db, s.id, metrics={"rom_pip_deg": float(i)})
    print("done")
""")


@pytest.mark.slow
def test_concurrent_writers_never_corrupt(db_url):
    """Three processes write 10 patients and sessions each, at the same time."""
    with open_database(db_url) as db:
        add_program(db, "p1.toml", text=PROGRAM)
    env = {**os.environ, "PYTHONPATH": str(HOST)}
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, db_url, tag, "10"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for tag in "ABC"]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0 and out.strip() == "done", err[-2000:]
    with open_database(db_url) as db:
        names = [p.pseudonym for p in list_patients(db)]
        assert sorted(names) == sorted(f"{t}{i}" for t in "ABC" for i in range(10))
        rows = list_sessions(db)
        assert len(rows) == 30 and all(r.status == "completed" for r in rows)
        assert sorted(r.rom_pip_deg for r in rows) == sorted(float(i) for _ in "ABC" for i in range(10))
        assert db.integrity_check()["ok"]


def test_sqlite_integrity_check_sees_a_damaged_file(tmp_path):
    path = tmp_path / "t.sqlite"
    with open_database(path) as db:
        with db.write() as s:   # one transaction: ~50 pages of rows
            from fivebar_host.therapy.models import Patient

            s.add_all(Patient(pseudonym=f"X{i}", hand="left", finger="ring", proximal_mm=40, middle_mm=25,
                              distal_mm=17, mcp_ext_deg=0, mcp_flex_deg=20, pip_ext_deg=0, pip_flex_deg=90,
                              notes="n" * 800) for i in range(200))
        with db.engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    data = bytearray(path.read_bytes())
    page = 4096
    for start in range(2 * page, len(data), page):   # scribble over the cells of every page but the first
        data[start + 100:start + 1500] = b"\x5a" * 1400
    path.write_bytes(bytes(data))
    with open_database(path, upgrade=False) as db:
        try:
            res = db.integrity_check()
        except DatabaseError as exc:      # SQLite may refuse the page outright
            assert "malformed" in str(exc)
        else:
            assert res["ok"] is False and res["integrity_check"] != ["ok"]


def test_bad_database_urls_are_one_line(tmp_path):
    with pytest.raises(InputError, match="unsupported backend"):
        open_database("mysql://u@h/d")
    with pytest.raises(InputError, match="not a database URL"):
        open_database("://nothing")
    with pytest.raises(InputError, match="sqlite\\+nope"):
        open_database("sqlite+nope://x")
    with pytest.raises(DatabaseError) as ei:
        open_database(f"postgresql+psycopg://nobody@/nodb?host={tmp_path / 'no-such-socket-dir'}")
    assert "\n" not in str(ei.value) and isinstance(ei.value, FivebarError)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="cannot create the database directory"):
        open_database(blocker / "sub" / "t.sqlite")
    not_db = tmp_path / "junk.sqlite"
    not_db.write_bytes(b"this is not a database" * 100)
    with pytest.raises(DatabaseError, match="not a database"):
        open_database(not_db)
