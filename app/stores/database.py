"""A database the stores write to: an SQLite file or a PostgreSQL server, one small interface.

- ``read(sql, params)`` and ``read_one(sql, params)``: a query outside any write transaction.
- ``write(lock=...)``: a context manager giving a transaction (``tx.execute(sql, params)``
  returns a cursor with ``fetchone``, ``fetchall`` and ``rowcount``); it commits when the
  block ends, so a caller answers only after its write is committed, and rolls back on an
  exception.

SQL is written once with ``?`` placeholders; the PostgreSQL side turns them into psycopg's
``%s`` (no statement of the stores contains a literal ``?`` or ``%``).

Durability: ``durable=True`` (the map store) is SQLite ``synchronous=FULL`` and PostgreSQL
``synchronous_commit = on`` (set on each transaction, whatever the server's default): the
commit returns once the WAL is flushed, so an acknowledged write survives kill -9 of either
process and a power cut. ``durable=False`` (the plan store: plans are reproducible from their
stored request) is SQLite ``NORMAL`` and PostgreSQL ``synchronous_commit = off``: a commit
survives kill -9 of trackplan (the server has it), maybe not a crash of the database host.

Write serialisation: an SQLite write transaction is ``BEGIN IMMEDIATE`` (one writer at a time
per file). On PostgreSQL rows conflict on their keys (``ON CONFLICT``); ``lock=True`` also
takes a transaction-level advisory lock, for a check-then-insert that must be atomic across
processes and hosts (the map quota, schema upgrades).

A PostgreSQL server that cannot be reached answers :class:`StoreUnavailable` (503
``unavailable`` with Retry-After) instead of an internal error.
"""

from __future__ import annotations

import contextlib
import functools
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from trackplan.app.errors import NotReady

BUSY_TIMEOUT_MS = 30_000
#: s to wait for a pooled PostgreSQL connection before answering 503.
PG_CONNECT_TIMEOUT = 10.0
#: The advisory lock key of ``write(lock=True)`` on PostgreSQL ("trackpla" as an int64).
PG_LOCK_KEY = 0x747261636B706C61
_PG_SCHEMES = ("postgresql://", "postgres://")


def is_postgres_url(db: str) -> bool:
    """Whether a ``TRACKPLAN_DB`` value names a PostgreSQL server (else: an SQLite file)."""
    return db.strip().lower().startswith(_PG_SCHEMES)


class StoreUnavailable(NotReady):
    """The database server cannot be reached (503 ``unavailable``, retry later)."""


class Cursor(Protocol):  # pragma: no cover - typing only
    rowcount: int

    def fetchone(self) -> Any: ...

    def fetchall(self) -> list[Any]: ...


class Transaction(Protocol):  # pragma: no cover - typing only
    def execute(self, sql: str, params: Sequence[Any] = ()) -> Cursor: ...


class Database(Protocol):  # pragma: no cover - typing only
    """What the stores use of a database (see the module docstring)."""

    dialect: str  # "sqlite" or "postgresql"
    location: str  # the TRACKPLAN_DB value it was opened from

    def read(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]: ...

    def read_one(self, sql: str, params: Sequence[Any] = ()) -> tuple | None: ...

    def write(self, *, lock: bool = False) -> contextlib.AbstractContextManager[Transaction]: ...

    def close(self) -> None: ...


def newest_first_page(db: Database, table: str, columns: str, id_column: str, tenant: str,
                      limit: int, after: tuple[str, str] | None) -> tuple[list[tuple], bool]:
    """Up to ``limit`` rows (``columns``) of ``table`` for ``tenant``, newest first by
    (created_at DESC, ``id_column``), after the key ``after`` = (created_at, id) of the
    previous page's last row (None: from the newest); and whether more rows follow. Keyset
    paging, the same for maps and plans. ``table``, ``columns`` and ``id_column`` are the
    stores' own constants, never client input."""
    if after is None:
        rows = db.read(f"SELECT {columns} FROM {table} WHERE tenant = ? "
                       f"ORDER BY created_at DESC, {id_column} LIMIT ?", (tenant, limit + 1))
    else:
        created, key = after
        rows = db.read(
            f"SELECT {columns} FROM {table} WHERE tenant = ? AND (created_at < ? OR "
            f"(created_at = ? AND {id_column} > ?)) ORDER BY created_at DESC, {id_column} "
            "LIMIT ?", (tenant, created, created, key, limit + 1))
    return rows[:limit], len(rows) > limit


def open_database(db: str | Path, *, durable: bool = True, pool_size: int = 4) -> Database:
    """The database ``db`` names (a path or a PostgreSQL URL)."""
    text = str(db)
    if is_postgres_url(text):
        return PostgresDatabase(text, durable=durable, pool_size=pool_size)
    return SqliteDatabase(text, durable=durable)


# -- SQLite -----------------------------------------------------------------------------------
class SqliteDatabase:
    """An SQLite file (created with its directory if missing; ``:memory:`` for a scratch one):
    one connection per thread, WAL mode, ``busy_timeout`` so writers wait for each other."""

    dialect = "sqlite"

    def __init__(self, path: str | Path, *, durable: bool = True) -> None:
        self.path = Path(path)
        self.location = str(path)
        self.synchronous = "FULL" if durable else "NORMAL"
        if str(self.path) != ":memory:":
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._connections: list[sqlite3.Connection] = []
        self._lock = threading.Lock()

    def connection(self) -> sqlite3.Connection:
        """This thread's connection (opened on first use)."""
        conn = getattr(self._local, "conn", None)
        if conn is None:
            # isolation_level=None: transactions are explicit (BEGIN IMMEDIATE for writes).
            conn = sqlite3.connect(str(self.path), timeout=BUSY_TIMEOUT_MS / 1000,
                                   isolation_level=None, check_same_thread=False)
            conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
            mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal" and str(self.path) != ":memory:":
                raise OSError(f"cannot put the store {self.path} in WAL mode (got {mode!r})")
            conn.execute(f"PRAGMA synchronous = {self.synchronous}")
            self._local.conn = conn
            with self._lock:
                self._connections.append(conn)
        return conn

    def read(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        return self.connection().execute(sql, tuple(params)).fetchall()

    def read_one(self, sql: str, params: Sequence[Any] = ()) -> tuple | None:
        return self.connection().execute(sql, tuple(params)).fetchone()

    @contextlib.contextmanager
    def write(self, *, lock: bool = False) -> Iterator[sqlite3.Connection]:
        conn = self.connection()
        conn.execute("BEGIN IMMEDIATE")  # the file's write lock, whatever ``lock`` says
        try:
            yield conn
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    def close(self) -> None:
        """Close every connection this database opened (any thread's)."""
        with self._lock:
            for conn in self._connections:
                with contextlib.suppress(sqlite3.Error):
                    conn.close()
            self._connections.clear()
        self._local = threading.local()


# -- PostgreSQL -------------------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _pg_sql(sql: str) -> str:
    return sql.replace("?", "%s")


class _PgTransaction:
    def __init__(self, conn: Any) -> None:
        self._conn = conn

    def execute(self, sql: str, params: Sequence[Any] = ()) -> Any:
        return self._conn.execute(_pg_sql(sql), tuple(params))


class PostgresDatabase:
    """A PostgreSQL database at ``url`` through a psycopg_pool connection pool of at most
    ``pool_size`` connections (one is opened at once, the rest on demand)."""

    dialect = "postgresql"

    def __init__(self, url: str, *, durable: bool = True, pool_size: int = 4) -> None:
        import psycopg
        from psycopg_pool import ConnectionPool

        from trackplan.app.service import redact_url

        self.location = url
        self.redacted = redact_url(url)
        self.synchronous_commit = "on" if durable else "off"
        self._errors: tuple[type[BaseException], ...] = (
            psycopg.OperationalError, psycopg.errors.AdminShutdown)
        self._pool = ConnectionPool(
            url, min_size=1, max_size=max(1, pool_size), timeout=PG_CONNECT_TIMEOUT,
            kwargs={"autocommit": True}, open=False, name="trackplan")
        try:
            self._pool.open(wait=True, timeout=PG_CONNECT_TIMEOUT)
        except Exception as exc:
            self._pool.close()
            raise StoreUnavailable(message=f"cannot connect to the database {self.redacted}: "
                                           f"{type(exc).__name__}") from None
        from psycopg_pool import PoolTimeout

        self._errors = (*self._errors, PoolTimeout)

    @contextlib.contextmanager
    def _connection(self) -> Iterator[Any]:
        try:
            with self._pool.connection() as conn:
                yield conn
        except self._errors as exc:
            raise StoreUnavailable(
                message=f"the database {self.redacted} is unreachable: "
                        f"{type(exc).__name__}") from None

    def read(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        with self._connection() as conn:
            return conn.execute(_pg_sql(sql), tuple(params)).fetchall()

    def read_one(self, sql: str, params: Sequence[Any] = ()) -> tuple | None:
        with self._connection() as conn:
            return conn.execute(_pg_sql(sql), tuple(params)).fetchone()

    @contextlib.contextmanager
    def write(self, *, lock: bool = False) -> Iterator[_PgTransaction]:
        with self._connection() as conn, conn.transaction():
            conn.execute(f"SET LOCAL synchronous_commit = {self.synchronous_commit}")
            if lock:
                conn.execute("SELECT pg_advisory_xact_lock(%s)", (PG_LOCK_KEY,))
            yield _PgTransaction(conn)

    def close(self) -> None:
        self._pool.close()
