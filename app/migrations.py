"""The store file's schema version and its upgrade steps.

The version is SQLite's ``PRAGMA user_version``. Each step takes a file from version ``n - 1``
to ``n`` and its DDL is frozen here as it was released (a later change is a new step, never an
edit of an old one), so a file written by any earlier trackplan opens and is upgraded in
place:

=======  ==================  ===================================================================
version  written by          what it holds
=======  ==================  ===================================================================
0        (an empty file)     nothing
1        trackplan 0.1.0     ``maps``: content-addressed occupancy grids (:mod:`.store`)
2        trackplan 0.2 dev   ``plans``: stored plans with their requests (:mod:`.plan_store`)
3        this version        ``zone_sets``: one VDA 5050 zone set per stored map (:mod:`.store`)
=======  ==================  ===================================================================

:func:`migrate` runs the missing steps in one ``BEGIN IMMEDIATE`` transaction and reads the
version inside it, so two processes opening an old file at once upgrade it once. A file of a
newer version than this code knows is refused (:class:`StoreVersionError`) rather than
written to.
"""

from __future__ import annotations

import sqlite3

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

#: version -> the statements that take a file from the version before to it.
STEPS: dict[int, tuple[str, ...]] = {
    1: (_MAPS_V1,),
    2: _PLANS_V2,
    3: _ZONE_SETS_V3,
}
#: The version this code writes.
SCHEMA_VERSION = max(STEPS)


class StoreVersionError(RuntimeError):
    """The store file was written by a newer trackplan (its schema version is unknown)."""


def version(conn: sqlite3.Connection) -> int:
    """The file's schema version (``PRAGMA user_version``)."""
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def migrate(conn: sqlite3.Connection) -> tuple[int, int]:
    """Upgrade the file behind ``conn`` (autocommit mode, ``isolation_level=None``) to
    :data:`SCHEMA_VERSION`; returns ``(version before, version after)``."""
    if version(conn) == SCHEMA_VERSION:
        return SCHEMA_VERSION, SCHEMA_VERSION
    conn.execute("BEGIN IMMEDIATE")
    try:
        before = version(conn)  # again, under the write lock
        if before > SCHEMA_VERSION:
            raise StoreVersionError(
                f"the store file has schema version {before}, newer than this trackplan's "
                f"{SCHEMA_VERSION}: open it with the trackplan that wrote it")
        for step in range(before + 1, SCHEMA_VERSION + 1):
            for statement in STEPS[step]:
                conn.execute(statement)
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return before, SCHEMA_VERSION
