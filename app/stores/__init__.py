"""The store's two backends behind one interface: SQLite (a file, the default) and PostgreSQL.

``TRACKPLAN_DB`` names the database: a file path (SQLite, :class:`.database.SqliteDatabase`)
or a ``postgresql://`` / ``postgres://`` URL (:class:`.database.PostgresDatabase`, psycopg 3
with a psycopg_pool connection pool of ``TRACKPLAN_DB_POOL_SIZE`` connections per process).

The resources (maps in :mod:`trackplan.app.store`, plans in :mod:`trackplan.app.plan_store`)
are written once, in SQL both engines read (``?`` placeholders, ``ON CONFLICT``), against a
:class:`.database.Database`: its ``read`` and ``read_one`` for queries, ``write`` for a
transaction that commits before it returns. The schema is the same in both engines and
versioned by :mod:`trackplan.app.migrations`. :mod:`.copy` copies one store into another
(``trackplan store copy SRC DST``).
"""

from __future__ import annotations

from trackplan.app.stores.database import (
    Database,
    PostgresDatabase,
    SqliteDatabase,
    is_postgres_url,
    open_database,
)

__all__ = ["Database", "PostgresDatabase", "SqliteDatabase", "is_postgres_url",
           "open_database"]
