"""The therapy database: where it is, opening it, migrations, transactions, the integrity check.

* **Where.**  ``open_database(None)`` uses ``$FIVEBAR_DB`` if set, else one SQLite file in the
  user's data directory (``platformdirs.user_data_dir("fivebar-host")/therapy.sqlite``).  A
  value with ``://`` is an SQLAlchemy URL (``postgresql+psycopg://user@/db?host=/run/postgresql``
  for a clinic's server); anything else is a SQLite file path.
* **SQLite** runs in WAL mode (readers never block the writer), ``synchronous=FULL`` (a committed
  row survives a power cut), foreign keys on, and a busy timeout (:data:`BUSY_TIMEOUT_S`): a
  writer waits for another instead of failing.  Write transactions start with ``BEGIN IMMEDIATE``
  so two writers serialize at the start of a transaction instead of deadlocking on a read lock
  upgrade half way (which SQLite answers with an immediate ``SQLITE_BUSY``, busy timeout or not).
* **PostgreSQL** uses the same code through psycopg 3; its own MVCC gives the isolation, and
  ``lock_timeout`` stands in for the busy timeout.
* **Migrations** are Alembic revisions (``migrations/versions``); :meth:`Database.upgrade` runs
  them in one transaction, under ``BEGIN IMMEDIATE`` (SQLite) or an advisory lock (PostgreSQL),
  so two processes opening a fresh database at once migrate it once.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from sqlalchemy import create_engine, event, inspect, text
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, IntegrityError
from sqlalchemy.exc import DatabaseError as SADatabaseError
from sqlalchemy.orm import Session, sessionmaker

from ..errors import FivebarError, InputError

__all__ = ["BUSY_TIMEOUT_S", "DB_ENV", "Database", "DatabaseError", "default_url", "resolve_url",
           "open_database", "HEAD"]

#: How long a writer waits for another writer's transaction before giving up, s.
BUSY_TIMEOUT_S = 30.0
#: Environment variable naming the database (URL or SQLite path).
DB_ENV = "FIVEBAR_DB"
#: The schema revision this code writes (the newest file in migrations/versions).
HEAD = "0003"
_MIGRATIONS = Path(__file__).resolve().parent / "migrations"
_PG_MIGRATION_LOCK = 0x5F1BA7   # any constant: the advisory lock id of "migrating the schema"


class DatabaseError(FivebarError):
    """The database cannot be opened, is locked for too long, or fails its integrity check."""


def default_url() -> str:
    """The SQLite URL of the default database file in the user's data directory."""
    from platformdirs import user_data_dir

    return "sqlite:///" + str(Path(user_data_dir("fivebar-host", appauthor=False)) / "therapy.sqlite")


def resolve_url(db: str | os.PathLike[str] | None = None) -> str:
    """The SQLAlchemy URL of ``db`` (a URL or a SQLite path), else ``$FIVEBAR_DB``, else the default."""
    value = str(db) if db is not None else os.environ.get(DB_ENV, "")
    if not value:
        return default_url()
    if "://" in value:
        return value
    return "sqlite:///" + str(Path(value).expanduser().resolve())


def _sqlite_on_connect(dbapi_conn: Any, _record: Any) -> None:
    # the driver's own implicit BEGIN off: the "begin" hook below issues BEGIN [IMMEDIATE]
    dbapi_conn.isolation_level = None
    cur = dbapi_conn.cursor()
    cur.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
    mode = cur.execute("PRAGMA journal_mode = WAL").fetchone()
    cur.execute("PRAGMA synchronous = FULL")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()
    if mode and str(mode[0]).lower() not in ("wal", "memory"):
        raise DatabaseError(f"SQLite refused WAL mode (journal_mode {mode[0]})")


def _sqlite_on_begin(conn: Any) -> None:
    immediate = conn.get_execution_options().get("fivebar_write", False)
    conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


class Database:
    """An open therapy database: an engine, read and write transactions, migrations."""

    def __init__(self, url: str) -> None:
        try:
            u = make_url(url)
        except (ArgumentError, ValueError):
            raise InputError(f"not a database URL: {url!r}") from None
        self.url = url
        self.backend = u.get_backend_name()
        kw: dict[str, Any] = {}
        if self.backend == "sqlite":
            if u.database and u.database != ":memory:":
                try:
                    Path(u.database).parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise InputError(f"cannot create the database directory of {u.database}: "
                                     f"{exc.strerror or exc}") from None
            kw["connect_args"] = {"timeout": BUSY_TIMEOUT_S}
        elif self.backend == "postgresql":
            kw["connect_args"] = {"options": f"-c lock_timeout={int(BUSY_TIMEOUT_S * 1000)}"}
            kw["pool_pre_ping"] = True
        else:
            raise InputError(f"database {u.render_as_string(hide_password=True)!r}: unsupported "
                             "backend (sqlite or postgresql+psycopg)")
        try:
            self.engine: Engine = create_engine(url, **kw)
        except (ArgumentError, ModuleNotFoundError, ImportError) as exc:
            raise InputError(f"database {url!r}: {exc}") from None
        if self.backend == "sqlite":
            event.listen(self.engine, "connect", _sqlite_on_connect)
            event.listen(self.engine, "begin", _sqlite_on_begin)
        self._write_engine = self.engine.execution_options(fivebar_write=True)
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(self._write_engine, expire_on_commit=False)

    @property
    def display_url(self) -> str:
        """The URL without a password."""
        return make_url(self.url).render_as_string(hide_password=True)

    # -- transactions ---------------------------------------------------------------------
    @contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction (an ORM session): committed at the end, rolled back on error."""
        with self._guard(), self._write.begin() as s:
            yield s

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A read transaction (an ORM session), closed at the end (nothing is committed; the
        objects read stay usable, detached)."""
        with self._guard(), self._read() as s:
            yield s

    @contextmanager
    def _guard(self) -> Iterator[None]:
        try:
            yield
        except IntegrityError:
            raise       # a constraint: the caller says which (a taken pseudonym, ...)
        except SADatabaseError as exc:   # locked too long, unreachable, not a database, ...
            raise DatabaseError(f"database {self.display_url}: {_one_line(exc)}") from None

    # -- schema ---------------------------------------------------------------------------
    def _alembic_config(self) -> Any:
        from alembic.config import Config

        cfg = Config()
        cfg.set_main_option("script_location", str(_MIGRATIONS))
        return cfg

    def revision(self) -> str | None:
        """The schema revision of the database (None: empty, no schema yet)."""
        # Alembic's own table, read directly: opening a database that is up to date then costs
        # no Alembic import (a third of a command's start-up)
        with self._guard(), self.engine.connect() as conn:
            if not inspect(conn).has_table("alembic_version"):
                return None
            rows = conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all()
            conn.rollback()
        if len(rows) > 1:
            raise DatabaseError(f"database {self.display_url}: several schema heads {sorted(rows)}")
        return rows[0] if rows else None

    def upgrade(self, target: str = "head") -> str | None:
        """Migrate the schema to ``target`` (default the newest) in one transaction; returns
        the revision reached."""
        from alembic import command

        cfg = self._alembic_config()
        with self._guard(), self._write_engine.begin() as conn:
            if self.backend == "postgresql":
                conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_MIGRATION_LOCK})
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, target)
        return self.revision()

    def downgrade(self, target: str) -> str | None:
        """Migrate the schema back to ``target`` (``"base"`` = empty); returns the revision reached."""
        from alembic import command

        cfg = self._alembic_config()
        with self._guard(), self._write_engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.downgrade(cfg, target)
        return self.revision()

    def tables(self) -> dict[str, list[str]]:
        """Every table's column names (the schema as the database has it)."""
        with self.engine.connect() as conn:
            insp = inspect(conn)
            return {t: sorted(c["name"] for c in insp.get_columns(t)) for t in insp.get_table_names()}

    # -- integrity ------------------------------------------------------------------------
    def integrity_check(self) -> dict[str, Any]:
        """The backend's own consistency check and the foreign keys.

        SQLite: ``PRAGMA integrity_check`` (pages, indexes, constraints) and
        ``PRAGMA foreign_key_check``.  PostgreSQL: ``amcheck``'s ``bt_index_check`` of every
        B-tree index of the schema (the extension is created if the role may) and a query for
        sessions whose patient or program is gone.  ``ok`` is True when every check passed."""
        out: dict[str, Any] = {"backend": self.backend, "url": self.display_url}
        with self._guard(), self.engine.connect() as conn:
            if self.backend == "sqlite":
                rows = [r[0] for r in conn.exec_driver_sql("PRAGMA integrity_check").fetchall()]
                fks = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                out["integrity_check"] = rows
                out["foreign_key_violations"] = len(fks)
                out["ok"] = rows == ["ok"] and not fks
            else:
                try:
                    conn.execute(text("CREATE EXTENSION IF NOT EXISTS amcheck"))
                    conn.commit()
                except DBAPIError as exc:
                    conn.rollback()
                    raise DatabaseError(f"database {self.display_url}: amcheck unavailable: "
                                        f"{_one_line(exc)}") from None
                idx = conn.execute(text(
                    "SELECT c.relname FROM pg_index i JOIN pg_class c ON c.oid = i.indexrelid "
                    "JOIN pg_am a ON a.oid = c.relam JOIN pg_namespace n ON n.oid = c.relnamespace "
                    "WHERE a.amname = 'btree' AND n.nspname = current_schema()")).scalars().all()
                bad = []
                for name in idx:
                    try:
                        conn.execute(text("SELECT bt_index_check(CAST(:n AS regclass), true)"), {"n": name})
                    except DBAPIError as exc:
                        conn.rollback()
                        bad.append(f"{name}: {_one_line(exc)}")
                orphans = 0
                if "sessions" in inspect(conn).get_table_names():
                    orphans = conn.execute(text(
                        "SELECT count(*) FROM sessions s LEFT JOIN patients p ON p.id = s.patient_id "
                        "LEFT JOIN programs g ON g.id = s.program_id WHERE p.id IS NULL OR g.id IS NULL"
                    )).scalar_one()
                conn.rollback()
                out["indexes_checked"] = len(idx)
                out["index_errors"] = bad
                out["foreign_key_violations"] = int(orphans)
                out["ok"] = not bad and not orphans
        return out

    def close(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()

    def __enter__(self) -> "Database":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _one_line(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None) or exc
    return " ".join(str(orig).split()) or type(orig).__name__


def open_database(db: str | os.PathLike[str] | None = None, *, upgrade: bool = True) -> Database:
    """Open the therapy database ``db`` (URL or SQLite path; None: ``$FIVEBAR_DB`` or the
    default file) and, with ``upgrade``, migrate its schema to the newest revision.

    Raises :class:`DatabaseError` (one line) if it cannot be reached, and if ``upgrade`` is
    False and the schema is not the newest."""
    database = Database(resolve_url(db))
    try:
        if upgrade:
            if database.revision() != HEAD:
                database.upgrade()
        else:
            rev = database.revision()
            if rev != HEAD:
                raise DatabaseError(f"database {database.display_url} is at schema revision "
                                    f"{rev or 'none (empty)'}, this version needs {HEAD}: "
                                    "open it with upgrade (fivebar-host db upgrade)")
    except SADatabaseError as exc:
        database.close()
        raise DatabaseError(f"database {database.display_url}: {_one_line(exc)}") from None
    except BaseException:
        database.close()
        raise
    return database
