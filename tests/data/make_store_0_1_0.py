"""Writes a map store file as trackplan 0.1.0 wrote it (:func:`write_store`; run
``python tests/data/make_store_0_1_0.py PATH`` to look at one).

The migration tests write one into their temporary folder and open it with the current store,
which must upgrade it in place (app/migrations.py); no database file is committed.
Everything here is 0.1.0's, frozen: the ``maps`` table's DDL, ``PRAGMA user_version = 1``,
the masks as ``zlib(np.packbits(mask), 6)`` and the content hash ("trackplan-grid-v1" header, packed
occupied and unknown bits). Nothing here imports trackplan, so the fixture does not follow
later changes of the code. It is written in WAL mode as 0.1.0 wrote it, then checkpointed
and put back into rollback-journal mode so that it is one self-contained file (the store
switches it to WAL again on open). Two maps: the 3 x 10 map of docs/api.md's PlanRequest (name
"api") and a 4 x 6 map with unknown cells and an origin (no name).
"""

from __future__ import annotations

import hashlib
import sqlite3
import zlib
from pathlib import Path

import numpy as np

SCHEMA_0_1_0 = """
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


def grid(rows_top_first: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """occupied, unknown masks with row 0 = the LOWEST row (0.1.0's convention)."""
    rows = list(reversed(rows_top_first))
    occupied = np.array([[c in "@#OT" for c in r] for r in rows], dtype=bool)
    unknown = np.array([[c == "?" for c in r] for r in rows], dtype=bool)
    return occupied, unknown


def content_hash(occupied, unknown, resolution, origin) -> str:
    h = hashlib.sha256()
    rows, cols = occupied.shape
    header = "trackplan-grid-v1|{}x{}|{}|{}|{}|{}".format(
        rows, cols, *(float(v + 0.0).hex() for v in (resolution, *origin)))
    h.update(header.encode())
    h.update(np.packbits(np.ascontiguousarray(occupied), axis=None).tobytes())
    h.update(b"|unknown|")
    h.update(np.packbits(np.ascontiguousarray(unknown), axis=None).tobytes())
    return h.hexdigest()


def pack(mask: np.ndarray) -> bytes:
    return zlib.compress(np.packbits(np.ascontiguousarray(mask, dtype=bool), axis=None), 6)


MAPS = [
    ("api", ["..........", "...@@.....", ".........."], 0.05, (0.0, 0.0, 0.0),
     "2026-12-13T14:00:00.000Z"),
    (None, ["..??..", ".@@...", "......", "?....."], 0.1, (-1.0, -0.5, 0.0),
     "2026-12-13T14:00:01.000Z"),
]


def write_store(target: Path) -> Path:
    """Write the 0.1.0 store file at ``target`` (replacing one there); returns ``target``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    for suffix in ("", "-wal", "-shm"):
        Path(str(target) + suffix).unlink(missing_ok=True)
    conn = sqlite3.connect(str(target), isolation_level=None)
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("PRAGMA synchronous = FULL")
    conn.execute(SCHEMA_0_1_0)
    conn.execute("PRAGMA user_version = 1")
    for name, rows, resolution, origin, created in MAPS:
        occupied, unknown = grid(rows)
        conn.execute(
            "INSERT INTO maps (map_id, name, rows, cols, resolution, origin_x, origin_y, "
            "origin_yaw, occupied, unknown, occupied_cells, unknown_cells, created_at) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (content_hash(occupied, unknown, resolution, origin), name, *occupied.shape,
             resolution, *origin, pack(occupied), pack(unknown), int(occupied.sum()),
             int(unknown.sum()), created))
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.execute("PRAGMA journal_mode = DELETE")  # one self-contained file
    conn.close()
    return target


if __name__ == "__main__":
    import sys

    written = write_store(Path(sys.argv[1] if len(sys.argv) > 1 else "trackplan-0.1.0.db"))
    print(f"wrote {written} ({written.stat().st_size} bytes)")
