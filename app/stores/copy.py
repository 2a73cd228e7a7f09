"""``trackplan store copy SRC DST``: copy a store's maps, zone sets and plans into another.

SRC and DST are ``TRACKPLAN_DB`` values: SQLite files or PostgreSQL URLs, in any combination
(a site's file into PostgreSQL, PostgreSQL back into a file for a backup). Both are upgraded to
the current schema first (as the service would on opening them); an SQLite SRC that does not
exist is refused rather than created.

Rows are copied as they are, keys and all: every tenant's, ids (content hashes) and
``created_at`` preserved, plans in their retention order (the destination numbers them
anew, in the same order). Each batch is one transaction on DST with ``ON CONFLICT DO
NOTHING`` on the row's key, so running the copy again, or after an interruption, changes
nothing that is already there and copies only what is missing: the copy is idempotent. A row
already in DST under the same key is left as DST has it. The map quota and the plan retention
of DST are not applied (a copy is an operator's act; the next upload or plan applies them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from trackplan.app.migrations import migrate
from trackplan.app.stores.database import Database, is_postgres_url, open_database

#: Rows per transaction.
BATCH = 200


@dataclass(frozen=True)
class Table:
    """A copied table: its columns (all but the destination-assigned ones), the key columns
    of ``ON CONFLICT``, and the order to read it in (a unique column list, for paging)."""

    name: str
    columns: tuple[str, ...]
    key: tuple[str, ...]
    order: tuple[str, ...]


#: What a store holds, in copy order (maps before the plans that refer to them).
TABLES: tuple[Table, ...] = (
    Table("maps", ("tenant", "map_id", "name", "rows", "cols", "resolution", "origin_x",
                   "origin_y", "origin_yaw", "occupied", "unknown", "occupied_cells",
                   "unknown_cells", "created_at"),
          key=("tenant", "map_id"), order=("tenant", "map_id")),
    Table("zone_sets", ("tenant", "map_id", "zones_hash", "data", "updated_at"),
          key=("tenant", "map_id"), order=("tenant", "map_id")),
    Table("plans", ("tenant", "plan_id", "map_id", "planner_version", "zones_hash", "request",
                    "trajectory", "path", "key_points", "report", "length", "duration",
                    "created_at"),
          key=("tenant", "plan_id"), order=("seq",)),
)


@dataclass
class CopyReport:
    """Per table: rows read from SRC, and of them the rows inserted into DST."""

    read: dict[str, int] = field(default_factory=dict)
    copied: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        return [f"{name}: {self.copied[name]} copied, {self.read[name] - self.copied[name]} "
                "already there" for name in self.read]


def open_store_database(db: str, *, must_exist: bool) -> Database:
    """The database ``db`` names, upgraded to the current schema."""
    if must_exist and not is_postgres_url(db) and not Path(db).is_file():
        raise FileNotFoundError(f"{db}: no such store file")
    database = open_database(db)
    migrate(database)
    return database


def copy_store(src: str, dst: str, *, batch: int = BATCH) -> CopyReport:
    """Copy every table of :data:`TABLES` from ``src`` into ``dst`` (see the module
    docstring); returns what was read and copied."""
    source = open_store_database(src, must_exist=True)
    try:
        target = open_store_database(dst, must_exist=False)
        try:
            report = CopyReport()
            for table in TABLES:
                report.read[table.name], report.copied[table.name] = _copy_table(
                    table, source, target, batch)
            return report
        finally:
            target.close()
    finally:
        source.close()


def _copy_table(table: Table, source: Database, target: Database, batch: int
                ) -> tuple[int, int]:
    columns = ", ".join(table.columns)
    order = ", ".join(table.order)
    reads = [*table.columns, *(c for c in table.order if c not in table.columns)]
    select = f"SELECT {', '.join(reads)} FROM {table.name}"
    marks = ", ".join("?" for _ in table.columns)
    insert = (f"INSERT INTO {table.name} ({columns}) VALUES ({marks}) "
              f"ON CONFLICT ({', '.join(table.key)}) DO NOTHING")
    after: tuple | None = None
    read = copied = 0
    while True:
        if after is None:
            rows = source.read(f"{select} ORDER BY {order} LIMIT ?", (batch,))
        else:
            rows = source.read(f"{select} WHERE ({order}) > ({', '.join('?' for _ in after)}) "
                               f"ORDER BY {order} LIMIT ?", (*after, batch))
        if not rows:
            return read, copied
        with target.write() as tx:
            for row in rows:
                copied += tx.execute(insert, tuple(row[:len(table.columns)])).rowcount
        read += len(rows)
        positions = [reads.index(c) for c in table.order]
        after = tuple(rows[-1][i] for i in positions)
