"""The store's schema version and its upgrade steps, for both backends (SQLite, PostgreSQL).

Each step takes a database from version ``n - 1`` to ``n`` and its DDL is frozen here as it
was released (a later change is a new step, never an edit of an old one), so a store written
by any earlier trackplan opens and is upgraded in place. Both engines have the same versions
and, at each version, the same tables, columns and keys; :data:`STEPS` holds SQLite's DDL and
:data:`PG_STEPS` PostgreSQL's (``BYTEA`` for ``BLOB``, an identity column for
``AUTOINCREMENT``, ``ALTER TABLE`` where SQLite rebuilds a table). A small numbered-SQL
runner rather than Alembic: the schema is four tables, the steps must also run on the SQLite
files 0.1.0 wrote (versioned by ``PRAGMA user_version``), and nothing else would use an ORM.

=======  ==================  ===================================================================
version  written by          what it holds
=======  ==================  ===================================================================
0        (an empty store)    nothing
1        trackplan 0.1.0     ``maps``: content-addressed occupancy grids (:mod:`.store`)
2        trackplan 0.2 dev   ``plans``: stored plans with their requests (:mod:`.plan_store`)
3        trackplan 0.2 dev   ``zone_sets``: one VDA 5050 zone set per stored map (:mod:`.store`)
4        this version        a ``tenant`` column in all three (keys ``(tenant, map_id)`` and
                             ``(tenant, plan_id)``; ``''`` without API keys)
=======  ==================  ===================================================================

The version is SQLite's ``PRAGMA user_version``, PostgreSQL's one-row ``trackplan_schema``
table. :func:`migrate` runs the missing steps in one write transaction and reads the version
inside it (SQLite ``BEGIN IMMEDIATE``; PostgreSQL under an advisory lock), so two processes
opening an old store at once upgrade it once. A store of a newer version than this code knows
is refused (:class:`StoreVersionError`) rather than written to.
"""

from __future__ import annotations

import sqlite3
from typing import Any

_MAPS_V1 = """
CREATE TABLE IF NOT EXISTS maps (
    map_id      TEXT PRIMARY KEY,
    name        TEXT,
    rows        INTEGER NOT NULL,
    cols        INTEGER NOT NULL,
    resolution  REAL NOT NULL,
    origin_x    REAL NOT NULL,
    origin_y    REAL NOT NULL,
    origin_yaw  REAL NOT NULL,
    occupied    BLOB NOT NULL,
    unknown     BLOB NOT NULL,
    occupied_cells INTEGER NOT NULL,
    unknown_cells  INTEGER NOT NULL,
    created_at  TEXT NOT NULL
)
"""

# seq: insertion order (retention evicts the smallest first); the JSON parts are zlib blobs
# of the response's top-level fields, so a GET with ?include= reads only what it returns.
_PLANS_V2 = (
    """
    CREATE TABLE IF NOT EXISTS plans (
        seq          INTEGER PRIMARY KEY AUTOINCREMENT,
        plan_id      TEXT NOT NULL UNIQUE,
        map_id       TEXT NOT NULL,
        planner_version TEXT NOT NULL,
        zones_hash   TEXT NOT NULL,
        request      BLOB NOT NULL,
        trajectory   BLOB NOT NULL,
        path         BLOB NOT NULL,
        key_points   BLOB NOT NULL,
        report       BLOB NOT NULL,
        length       REAL NOT NULL,
        duration     REAL NOT NULL,
        created_at   TEXT NOT NULL
    )
    """,
    "CREATE INDEX IF NOT EXISTS plans_by_created ON plans (created_at DESC, plan_id)",
)

# One zone set per map (PUT replaces it); data is the zoneSet JSON as given (zlib), zones_hash
# its content hash (planner/zones.py). No foreign key: MapStore.delete removes both rows in
# one transaction.
_ZONE_SETS_V3 = (
    """
    CREATE TABLE IF NOT EXISTS zone_sets (
        map_id       TEXT PRIMARY KEY,
        zones_hash   TEXT NOT NULL,
        data         BLOB NOT NULL,
        updated_at   TEXT NOT NULL
    )
    """,
)

# The tenant column: SQLite cannot change a primary key, so the tables are rebuilt with their
# rows (seq kept, so the plans' retention order is too).
_TENANTS_V4 = (
    """
    CREATE TABLE maps_v4 (
        tenant      TEXT NOT NULL DEFAULT '',
        map_id      TEXT NOT NULL,
        name        TEXT,
        rows        INTEGER NOT NULL,
        cols        INTEGER NOT NULL,
        resolution  REAL NOT NULL,
        origin_x    REAL NOT NULL,
        origin_y    REAL NOT NULL,
        origin_yaw  REAL NOT NULL,
        occupied    BLOB NOT NULL,
        unknown     BLOB NOT NULL,
        occupied_cells INTEGER NOT NULL,
        unknown_cells  INTEGER NOT NULL,
        created_at  TEXT NOT NULL,
        PRIMARY KEY (tenant, map_id)
    )
    """,
    "INSERT INTO maps_v4 (tenant, map_id, name, rows, cols, resolution, origin_x, origin_y, "
    "origin_yaw, occupied, unknown, occupied_cells, unknown_cells, created_at) SELECT '', "
    "map_id, name, rows, cols, resolution, origin_x, origin_y, origin_yaw, occupied, unknown, "
    "occupied_cells, unknown_cells, created_at FROM maps",
    "DROP TABLE maps",
    "ALTER TABLE maps_v4 RENAME TO maps",
    "CREATE INDEX maps_by_created ON maps (tenant, created_at DESC, map_id)",
    "CREATE INDEX maps_by_id ON maps (map_id)",
    """
    CREATE TABLE plans_v4 (
        seq          INTEGER PRIMARY KEY AUTOINCREMENT,
        tenant       TEXT NOT NULL DEFAULT '',
        plan_id      TEXT NOT NULL,
        map_id       TEXT NOT NULL,
        planner_version TEXT NOT NULL,
        zones_hash   TEXT NOT NULL,
        request      BLOB NOT NULL,
        trajectory   BLOB NOT NULL,
        path         BLOB NOT NULL,
        key_points   BLOB NOT NULL,
        report       BLOB NOT NULL,
        length       REAL NOT NULL,
        duration     REAL NOT NULL,
        created_at   TEXT NOT NULL,
        UNIQUE (tenant, plan_id)
    )
    """,
    "INSERT INTO plans_v4 (seq, tenant, plan_id, map_id, planner_version, zones_hash, request, "
    "trajectory, path, key_points, report, length, duration, created_at) SELECT seq, '', "
    "plan_id, map_id, planner_version, zones_hash, request, trajectory, path, key_points, "
    "report, length, duration, created_at FROM plans",
    "DROP TABLE plans",
    "ALTER TABLE plans_v4 RENAME TO plans",
    "CREATE INDEX plans_by_created ON plans (tenant, created_at DESC, plan_id)",
    "CREATE INDEX plans_by_id ON plans (plan_id)",
    """
    CREATE TABLE zone_sets_v4 (
        tenant       TEXT NOT NULL DEFAULT '',
        map_id       TEXT NOT NULL,
        zones_hash   TEXT NOT NULL,
        data         BLOB NOT NULL,
        updated_at   TEXT NOT NULL,
        PRIMARY KEY (tenant, map_id)
    )
    """,
    "INSERT INTO zone_sets_v4 (tenant, map_id, zones_hash, data, updated_at) SELECT '', "
    "map_id, zones_hash, data, updated_at FROM zone_sets",
    "DROP TABLE zone_sets",
    "ALTER TABLE zone_sets_v4 RENAME TO zone_sets",
)

#: version -> the statements that take an SQLite file from the version before to it.
STEPS: dict[int, tuple[str, ...]] = {
    1: (_MAPS_V1,),
    2: _PLANS_V2,
    3: _ZONE_SETS_V3,
    4: _TENANTS_V4,
}

# -- PostgreSQL: the same versions ------------------------------------------------------------
_PG_MAPS_V1 = """
CREATE TABLE maps (
    map_id      TEXT PRIMARY KEY,
    name        TEXT,
    rows        BIGINT NOT NULL,
    cols        BIGINT NOT NULL,
    resolution  DOUBLE PRECISION NOT NULL,
    origin_x    DOUBLE PRECISION NOT NULL,
    origin_y    DOUBLE PRECISION NOT NULL,
    origin_yaw  DOUBLE PRECISION NOT NULL,
    occupied    BYTEA NOT NULL,
    unknown     BYTEA NOT NULL,
    occupied_cells BIGINT NOT NULL,
    unknown_cells  BIGINT NOT NULL,
    created_at  TEXT NOT NULL
)
"""
_PG_PLANS_V2 = (
    """
    CREATE TABLE plans (
        seq          BIGINT GENERATED BY DEFAULT AS IDENTITY PRIMARY KEY,
        plan_id      TEXT NOT NULL UNIQUE,
        map_id       TEXT NOT NULL,
        planner_version TEXT NOT NULL,
        zones_hash   TEXT NOT NULL,
        request      BYTEA NOT NULL,
        trajectory   BYTEA NOT NULL,
        path         BYTEA NOT NULL,
        key_points   BYTEA NOT NULL,
        report       BYTEA NOT NULL,
        length       DOUBLE PRECISION NOT NULL,
        duration     DOUBLE PRECISION NOT NULL,
        created_at   TEXT NOT NULL
    )
    """,
    "CREATE INDEX plans_by_created ON plans (created_at DESC, plan_id)",
)
_PG_ZONE_SETS_V3 = (
    """
    CREATE TABLE zone_sets (
        map_id       TEXT PRIMARY KEY,
        zones_hash   TEXT NOT NULL,
        data         BYTEA NOT NULL,
        updated_at   TEXT NOT NULL
    )
    """,
)
_PG_TENANTS_V4 = (
    "ALTER TABLE maps ADD COLUMN tenant TEXT NOT NULL DEFAULT ''",
    "ALTER TABLE maps DROP CONSTRAINT maps_pkey",
    "ALTER TABLE maps ADD PRIMARY KEY (tenant, map_id)",
    "CREATE INDEX maps_by_created ON maps (tenant, created_at DESC, map_id)",
    "CREATE INDEX maps_by_id ON maps (map_id)",
    "ALTER TABLE plans ADD COLUMN tenant TEXT NOT NULL DEFAULT ''",
    "ALTER TABLE plans DROP CONSTRAINT plans_plan_id_key",
    "ALTER TABLE plans ADD CONSTRAINT plans_tenant_plan_id_key UNIQUE (tenant, plan_id)",
    "DROP INDEX plans_by_created",
    "CREATE INDEX plans_by_created ON plans (tenant, created_at DESC, plan_id)",
    "CREATE INDEX plans_by_id ON plans (plan_id)",
    "ALTER TABLE zone_sets ADD COLUMN tenant TEXT NOT NULL DEFAULT ''",
    "ALTER TABLE zone_sets DROP CONSTRAINT zone_sets_pkey",
    "ALTER TABLE zone_sets ADD PRIMARY KEY (tenant, map_id)",
)
#: version -> the statements that take a PostgreSQL database from the version before to it.
PG_STEPS: dict[int, tuple[str, ...]] = {
    1: (_PG_MAPS_V1,),
    2: _PG_PLANS_V2,
    3: _PG_ZONE_SETS_V3,
    4: _PG_TENANTS_V4,
}
assert set(PG_STEPS) == set(STEPS), "both backends have the same schema versions"

#: The version this code writes.
SCHEMA_VERSION = max(STEPS)


class StoreVersionError(RuntimeError):
    """The store was written by a newer trackplan (its schema version is unknown)."""


def _is_sqlite(db: Any) -> bool:
    return isinstance(db, sqlite3.Connection) or getattr(db, "dialect", "") == "sqlite"


def _sqlite_version(tx: Any) -> int:
    return int(tx.execute("PRAGMA user_version").fetchone()[0])


def _pg_version(tx: Any) -> int:
    row = tx.execute("SELECT version FROM trackplan_schema").fetchone()
    return 0 if row is None else int(row[0])


def version(db: Any) -> int:
    """The store's schema version; ``db`` is an SQLite connection or a
    :class:`~trackplan.app.stores.Database`."""
    if isinstance(db, sqlite3.Connection):
        return _sqlite_version(db)
    if db.dialect == "sqlite":
        return _sqlite_version(db.connection())
    if db.read_one("SELECT to_regclass('trackplan_schema')")[0] is None:
        return 0
    row = db.read_one("SELECT version FROM trackplan_schema")
    return 0 if row is None else int(row[0])


def migrate(db: Any) -> tuple[int, int]:
    """Upgrade the store behind ``db`` (an SQLite connection in autocommit mode,
    ``isolation_level=None``, or a :class:`~trackplan.app.stores.Database`) to
    :data:`SCHEMA_VERSION`; returns ``(version before, version after)``."""
    if version(db) == SCHEMA_VERSION:
        return SCHEMA_VERSION, SCHEMA_VERSION
    if isinstance(db, sqlite3.Connection):
        db.execute("BEGIN IMMEDIATE")
        try:
            before = _run(db, _sqlite_version(db), STEPS)
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        return before, SCHEMA_VERSION
    with db.write(lock=True) as tx:
        if _is_sqlite(db):
            before = _run(tx, _sqlite_version(tx), STEPS)
            tx.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        else:
            tx.execute("CREATE TABLE IF NOT EXISTS trackplan_schema (version INTEGER NOT NULL)")
            current = _pg_version(tx)
            before = _run(tx, current, PG_STEPS)
            if tx.execute("UPDATE trackplan_schema SET version = ?",
                          (SCHEMA_VERSION,)).rowcount == 0:
                tx.execute("INSERT INTO trackplan_schema (version) VALUES (?)",
                           (SCHEMA_VERSION,))
    return before, SCHEMA_VERSION


def _run(tx: Any, before: int, steps: dict[int, tuple[str, ...]]) -> int:
    """Run the steps after ``before`` (read under the write lock); returns ``before``."""
    if before > SCHEMA_VERSION:
        raise StoreVersionError(
            f"the store has schema version {before}, newer than this trackplan's "
            f"{SCHEMA_VERSION}: open it with the trackplan that wrote it")
    for step in range(before + 1, SCHEMA_VERSION + 1):
        for statement in steps[step]:
            tx.execute(statement)
    return before
