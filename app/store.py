"""The map store: content-addressed occupancy grids in an SQLite file or a PostgreSQL database
(``TRACKPLAN_DB``; the two backends of :mod:`trackplan.app.stores`, one schema).

A map's id is :meth:`OccupancyGrid.content_hash` (grid, resolution and origin), so storing the
same map twice gives the same id and the second ``put`` changes nothing. The arrays are kept
as ``zlib(np.packbits(mask))`` blobs (a site map of 25 M cells is a few hundred kB).

Durability and sharing:

- The database runs in WAL mode with ``synchronous=FULL``: a ``put`` returns only after its
  transaction is in the WAL and fsync'ed, so an acknowledged map survives kill -9 of the
  process and a power cut (NORMAL would survive kill -9 too, since the WAL pages sit in the OS
  cache, but maps are written rarely and FULL costs one extra fsync per write).
- Several processes (the service's workers, replicas on one host behind nginx) open the same
  file; WAL lets readers proceed during a write, and ``busy_timeout`` makes writers wait for
  each other instead of failing with "database is locked". WAL needs a local file system
  (not NFS).
- Each thread gets its own connection (sqlite3 connections are not shared across threads).
- On PostgreSQL every map write commits with ``synchronous_commit = on`` (the WAL flushed
  before the commit returns), concurrent uploads of the same map insert one row
  (``ON CONFLICT DO NOTHING`` on the key), the quota check takes an advisory lock, and each
  process draws its connections from a pool of ``TRACKPLAN_DB_POOL_SIZE``.

Tenants: with API keys (:mod:`trackplan.app.tenants`) each row belongs to a tenant, the key is
``(tenant, map_id)``, and :meth:`MapStore.scoped` gives a tenant's view: the same map under two
tenants is two rows with the same id. A map held only by another tenant answers
:class:`~trackplan.app.errors.Forbidden` instead of not-found. The quota counts every tenant's
maps (it bounds the database).

Quota: with ``max_bytes`` set, a ``put`` of a NEW map whose blobs would take the stored blobs
(``occupied`` + ``unknown``, the bulk of the file) past it raises
:class:`~trackplan.app.errors.StoreFull`; the check and the insert are one ``BEGIN IMMEDIATE``
transaction, so concurrent writers (threads or processes) cannot both squeeze in, and storing
a map that is already there is never refused.

Listing is paged (:meth:`MapStore.page`): newest first, by the key ``(created_at, map_id)``,
so a page boundary is stable while maps are added or deleted.

Caches (per process, LRU bounded by entries and by the bytes of their arrays): decoded grids
by map_id, and inflated costmaps by (map_id, radius, inflation_radius, cost_scaling,
unknown_is_free). The service's workers use them (``TRACKPLAN_MAP_CACHE[_BYTES]``,
``TRACKPLAN_COSTMAP_CACHE[_BYTES]``); the service process opens its store without caches, as
it reads metadata only. ``load`` still checks the row exists on every call, so a map deleted
by another process is reported missing at once; its content cannot change, because the id is
its content hash.
"""

from __future__ import annotations

import copy
import json
import sqlite3
import zlib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from trackplan.app.caches import LRU
from trackplan.app.errors import Forbidden, MapNotFound, StoreFull
from trackplan.app.migrations import migrate
from trackplan.app.stores.database import SqliteDatabase, newest_first_page, open_database

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.costmap import Costmap
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import PlanOptions, RobotLimits
    from trackplan.planner.zones import ZoneSet

_INFO_COLUMNS = (
    "map_id, name, rows, cols, resolution, origin_x, origin_y, origin_yaw, "
    "occupied_cells, unknown_cells, created_at"
)


@dataclass(frozen=True)
class MapRecord:
    """Metadata of a stored map.

    rows, cols: grid shape (row 0 = lowest y). resolution: m per cell. origin: (x m, y m,
    yaw rad) of the lower-left corner of cell [0, 0]. occupied_cells, unknown_cells: counts.
    created_at: ISO 8601 UTC time of the first store.
    """

    map_id: str
    name: str | None
    rows: int
    cols: int
    resolution: float
    origin: tuple[float, float, float]
    occupied_cells: int
    unknown_cells: int
    created_at: str

    @property
    def cells(self) -> int:
        return self.rows * self.cols

    @property
    def width(self) -> float:
        """Extent along the map's x axis, m."""
        return self.cols * self.resolution

    @property
    def height(self) -> float:
        """Extent along the map's y axis, m."""
        return self.rows * self.resolution


def pack_mask(mask: np.ndarray) -> bytes:
    """A boolean (rows, cols) array as zlib-compressed packed bits (row-major)."""
    return zlib.compress(np.packbits(np.ascontiguousarray(mask, dtype=bool), axis=None), 6)


def unpack_mask(blob: bytes, rows: int, cols: int) -> np.ndarray:
    """Inverse of :func:`pack_mask`: a bool array of shape (rows, cols)."""
    bits = np.frombuffer(zlib.decompress(blob), dtype=np.uint8)
    return np.unpackbits(bits, count=rows * cols).astype(bool).reshape(rows, cols)


def _record(row: tuple) -> MapRecord:
    map_id, name, rows, cols, res, ox, oy, oyaw, occ, unk, created = row
    return MapRecord(
        map_id=map_id,
        name=name,
        rows=int(rows),
        cols=int(cols),
        resolution=float(res),
        origin=(float(ox), float(oy), float(oyaw)),
        occupied_cells=int(occ),
        unknown_cells=int(unk),
        created_at=created,
    )


class MapStore:
    """Maps in the database ``db`` names: an SQLite file (created with its directory if
    missing) or a ``postgresql://`` URL (:mod:`trackplan.app.stores`).

    ``max_bytes`` (None: no quota) bounds the stored map data (see the module docstring).
    ``map_cache`` and ``costmap_cache`` bound the per-process LRUs (entries);
    ``map_cache_bytes`` and ``costmap_cache_bytes`` (None: no byte bound) bound them by the
    bytes of their arrays as well. ``pool_size``: PostgreSQL connections of this process.

    Every method acts in one tenant's scope, ``tenant`` (``''`` without API keys);
    :meth:`scoped` gives the same store in another tenant's.
    """

    def __init__(self, db: str | Path, *, map_cache: int = 16, costmap_cache: int = 16,
                 map_cache_bytes: int | None = None,
                 costmap_cache_bytes: int | None = None,
                 max_bytes: int | None = None, pool_size: int = 4) -> None:
        self.db = open_database(db, durable=True, pool_size=pool_size)
        self.location = self.db.location
        self.path = Path(db) if self.db.dialect == "sqlite" else None
        self.pool_size = pool_size
        self.max_bytes = max_bytes
        self.tenant = ""
        self._grids = LRU(map_cache, max_bytes=map_cache_bytes)
        self._costmaps = LRU(costmap_cache, max_bytes=costmap_cache_bytes)
        # The schema is versioned; an older store is upgraded in place (app/migrations).
        migrate(self.db)

    def scoped(self, tenant: str) -> MapStore:
        """This store in ``tenant``'s scope (the same connections and caches: a grid's cache
        key is its content hash, the same under every tenant)."""
        if tenant == self.tenant:
            return self
        other = copy.copy(self)
        other.tenant = tenant
        return other

    @property
    def grid_cache(self) -> LRU:
        """The decoded grids kept by map_id (this process's)."""
        return self._grids

    @property
    def costmap_cache(self) -> LRU:
        """The inflated costmaps kept by (map_id, robot radius and band settings)."""
        return self._costmaps

    # -- connections -------------------------------------------------------------------------
    def connection(self) -> sqlite3.Connection:
        """This thread's connection to the store's SQLite file (WAL mode,
        ``synchronous=FULL``), for maintenance statements such as ``PRAGMA integrity_check``;
        a PostgreSQL store has none (TypeError)."""
        if not isinstance(self.db, SqliteDatabase):
            raise TypeError("a PostgreSQL store has no SQLite connection")
        return self.db.connection()

    def close(self) -> None:
        """Close every connection this store opened (any thread's)."""
        self.db.close()

    # -- writes ------------------------------------------------------------------------------
    def put(self, grid: OccupancyGrid, name: str | None = None) -> MapRecord:
        """Store ``grid`` and return its record; an already stored map is returned unchanged
        (its first name and creation time are kept)."""
        map_id = grid.content_hash()
        occupied = np.asarray(grid.occupied, dtype=bool)
        unknown = _unknown_mask(grid)
        rows, cols = occupied.shape
        ox, oy, oyaw = (float(v) for v in grid.origin)
        created = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        occupied_blob, unknown_blob = pack_mask(occupied), pack_mask(unknown)
        with self.db.write(lock=self.max_bytes is not None) as tx:
            if self.max_bytes is not None and tx.execute(
                    "SELECT 1 FROM maps WHERE tenant = ? AND map_id = ?",
                    (self.tenant, map_id)).fetchone() is None:
                size = len(occupied_blob) + len(unknown_blob)
                used = self._used_bytes(tx)
                if used + size > self.max_bytes:
                    raise StoreFull(self.max_bytes, used, size)
            tx.execute(
                "INSERT INTO maps (tenant, map_id, name, rows, cols, resolution, origin_x, "
                "origin_y, origin_yaw, occupied, unknown, occupied_cells, unknown_cells, "
                "created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT (tenant, map_id) DO NOTHING",
                (
                    self.tenant, map_id, name, rows, cols, float(grid.resolution), ox, oy, oyaw,
                    occupied_blob, unknown_blob, int(occupied.sum()),
                    int(unknown.sum()), created,
                ),
            )
            row = tx.execute(
                f"SELECT {_INFO_COLUMNS} FROM maps WHERE tenant = ? AND map_id = ?",
                (self.tenant, map_id)).fetchone()
        self._grids.put(map_id, grid)
        return _record(row)

    @staticmethod
    def _used_bytes(tx) -> int:
        row = tx.execute(
            "SELECT COALESCE(SUM(length(occupied) + length(unknown)), 0) FROM maps").fetchone()
        return int(row[0])

    def used_bytes(self) -> int:
        """Bytes of map data stored, every tenant's (what ``max_bytes`` bounds)."""
        row = self.db.read_one(
            "SELECT COALESCE(SUM(length(occupied) + length(unknown)), 0) FROM maps")
        return int(row[0]) if row else 0

    def delete(self, map_id: str) -> bool:
        """Remove a map and its zone set (one transaction); True if the map existed.
        Raises :class:`~trackplan.app.errors.Forbidden` when only another tenant has it."""
        with self.db.write() as tx:
            deleted = tx.execute("DELETE FROM maps WHERE tenant = ? AND map_id = ?",
                                 (self.tenant, map_id)).rowcount > 0
            tx.execute("DELETE FROM zone_sets WHERE tenant = ? AND map_id = ?",
                       (self.tenant, map_id))
        if not deleted:
            self._check_owner(map_id)
            return False
        if not self._held_by_any(map_id):
            self._grids.drop(lambda key: key == map_id)
            self._costmaps.drop(lambda key: key[0] == map_id)
        return True

    # -- reads -------------------------------------------------------------------------------
    def _held_by_any(self, map_id: str) -> bool:
        return self.db.read_one("SELECT 1 FROM maps WHERE map_id = ?", (map_id,)) is not None

    def _check_owner(self, map_id: str, field: str = "map_id") -> None:
        """Raise Forbidden when ``map_id`` is stored under another tenant only."""
        if self._held_by_any(map_id):
            raise Forbidden("map", map_id, field=field)

    def _missing(self, map_id: str, field: str = "map_id") -> MapNotFound:
        self._check_owner(map_id, field)
        return _not_found(map_id)

    def info(self, map_id: str) -> MapRecord:
        """The record of ``map_id``; raises :class:`trackplan.app.errors.MapNotFound`
        (:class:`~trackplan.app.errors.Forbidden` when another tenant owns it)."""
        row = self.db.read_one(
            f"SELECT {_INFO_COLUMNS} FROM maps WHERE tenant = ? AND map_id = ?",
            (self.tenant, map_id))
        if row is None:
            raise self._missing(map_id)
        return _record(row)

    def list(self) -> list[MapRecord]:
        """Every stored map's record, newest first."""
        rows = self.db.read(
            f"SELECT {_INFO_COLUMNS} FROM maps WHERE tenant = ? "
            "ORDER BY created_at DESC, map_id", (self.tenant,))
        return [_record(row) for row in rows]

    def page(self, limit: int, after: tuple[str, str] | None = None
             ) -> tuple[list[MapRecord], tuple[str, str] | None]:
        """Up to ``limit`` records, newest first, starting after the key ``after``
        (``(created_at, map_id)`` of the last record of the previous page; None: from the
        newest); returns them and the key to continue from, None after the last page."""
        rows, more = newest_first_page(self.db, "maps", _INFO_COLUMNS, "map_id", self.tenant,
                                       limit, after)
        records = [_record(row) for row in rows]
        last = records[-1] if records and more else None
        return records, ((last.created_at, last.map_id) if last else None)

    def __contains__(self, map_id: object) -> bool:
        if not isinstance(map_id, str):
            return False
        return self.db.read_one("SELECT 1 FROM maps WHERE tenant = ? AND map_id = ?",
                                (self.tenant, map_id)) is not None

    def load(self, map_id: str) -> OccupancyGrid:
        """The grid of ``map_id``; raises :class:`trackplan.app.errors.MapNotFound`
        (:class:`~trackplan.app.errors.Forbidden` when another tenant owns it)."""
        if map_id not in self:  # load serves plans: the field is the request's map.map_id
            raise self._missing(map_id, "map.map_id")
        cached = self._grids.get(map_id)
        if cached is not None:
            return cached
        row = self.db.read_one(
            "SELECT rows, cols, resolution, origin_x, origin_y, origin_yaw, occupied, unknown "
            "FROM maps WHERE tenant = ? AND map_id = ?", (self.tenant, map_id))
        if row is None:  # deleted between the two statements
            raise _not_found(map_id)
        rows, cols, res, ox, oy, oyaw, occ_blob, unk_blob = row
        grid = _grid_from_arrays(
            unpack_mask(occ_blob, rows, cols),
            unpack_mask(unk_blob, rows, cols),
            float(res),
            (float(ox), float(oy), float(oyaw)),
        )
        self._grids.put(map_id, grid)
        return grid

    def costmap(self, map_id: str, robot: RobotLimits, options: PlanOptions,
                zone_set: ZoneSet | None = None) -> Costmap:
        """The inflated costmap of a stored map for this robot, these band settings and this
        zone set, cached per (map_id, :func:`planner.pipeline.costmap_key`, which holds the
        zone set's content hash).

        Raises :class:`trackplan.app.errors.MapNotFound`.
        """
        from trackplan.planner.pipeline import build_costmap, costmap_key

        grid = self.load(map_id)
        key = (map_id, *costmap_key(robot, options, zone_set))
        cached = self._costmaps.get(key)
        if cached is None:
            cached = build_costmap(grid, robot, options, zone_set)
            self._costmaps.put(key, cached)
        return cached

    # -- zone sets (one per map; planner/zones.py validates them) ------------------------------
    def put_zones(self, map_id: str, zone_set: ZoneSet) -> None:
        """Store (or replace) the zone set of the stored map ``map_id``; raises
        :class:`trackplan.app.errors.MapNotFound` (Forbidden: another tenant's map)."""
        data = zlib.compress(json.dumps(zone_set.data, separators=(",", ":"),
                                        ensure_ascii=False).encode(), 6)
        now = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        with self.db.write() as tx:
            if tx.execute("SELECT 1 FROM maps WHERE tenant = ? AND map_id = ?",
                          (self.tenant, map_id)).fetchone() is None:
                raise self._missing(map_id)
            tx.execute("INSERT INTO zone_sets (tenant, map_id, zones_hash, data, updated_at) "
                       "VALUES (?, ?, ?, ?, ?) ON CONFLICT (tenant, map_id) DO UPDATE SET "
                       "zones_hash = excluded.zones_hash, data = excluded.data, "
                       "updated_at = excluded.updated_at",
                       (self.tenant, map_id, zone_set.content_hash(), data, now))

    def zones_data(self, map_id: str) -> dict | None:
        """The zone set JSON data of ``map_id`` as stored, or None without one; raises
        :class:`trackplan.app.errors.MapNotFound` for an unknown map (Forbidden: another
        tenant's)."""
        if map_id not in self:
            raise self._missing(map_id)
        row = self.db.read_one("SELECT data FROM zone_sets WHERE tenant = ? AND map_id = ?",
                               (self.tenant, map_id))
        return None if row is None else json.loads(zlib.decompress(row[0]))

    def zones(self, map_id: str) -> ZoneSet | None:
        """The parsed zone set of ``map_id`` (None without one); raises MapNotFound."""
        from trackplan.planner.zones import parse_zone_set

        data = self.zones_data(map_id)
        return None if data is None else parse_zone_set(data, prefix="zones.")

    def delete_zones(self, map_id: str) -> bool:
        """Remove the zone set of ``map_id``; True if it had one; raises MapNotFound
        (Forbidden: another tenant's map)."""
        if map_id not in self:
            raise self._missing(map_id)
        with self.db.write() as tx:
            return tx.execute("DELETE FROM zone_sets WHERE tenant = ? AND map_id = ?",
                              (self.tenant, map_id)).rowcount > 0


def _unknown_mask(grid: OccupancyGrid) -> np.ndarray:
    unknown = getattr(grid, "unknown", None)
    occupied = np.asarray(grid.occupied, dtype=bool)
    if unknown is None:
        return np.zeros_like(occupied)
    return np.asarray(unknown, dtype=bool)


def _grid_from_arrays(
    occupied: np.ndarray, unknown: np.ndarray, resolution: float,
    origin: tuple[float, float, float],
) -> OccupancyGrid:
    from trackplan.planner.maps import OccupancyGrid

    return OccupancyGrid(occupied=occupied, unknown=unknown, resolution=resolution, origin=origin)


def _not_found(map_id: str) -> MapNotFound:
    return MapNotFound(map_id)
