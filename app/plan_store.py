"""Plans as resources: every successful plan stored with its request, content-addressed.

A plan's id (:func:`plan_key`) is the sha256 of

- the canonical request (:func:`canonical_request`: the validated request with its defaults
  filled in, ``options.include`` removed, as sorted-key JSON), so the same problem posed
  twice, however its JSON was spelled, has one id, and ``include`` never changes it;
- the content hash of the map's zone set (:data:`NO_ZONES` while maps carry none; the key
  already has the slot, so zones join it without changing how the rest is hashed);
- the planner version (``trackplan.__version__``): another version may plan differently.

The CLI computes the same id and stores nothing.

Storage: the ``plans`` table of the map store's database (SQLite or PostgreSQL, schema
version 3, :mod:`trackplan.app.migrations`). Each top-level response field
(``trajectory``, ``path``, ``key_points``, ``report``) is its own zlib-compressed JSON blob,
so ``GET`` with
``?include=`` decompresses only what it returns, and :func:`assemble` joins them into exactly
the bytes ``POST /v1/plans`` answered. The request is kept as planned (its inline map too:
``GET /v1/plans/{plan_id}/request`` gives it back, and posting it again gives the same
plan_id). A plan on an inline map also stores that map in the map store (content-addressed:
no duplicate), and every plan records its ``map_id``; deleting the map leaves its plans
readable, since a plan holds everything it answers.

Durability: plans are reproducible (the request is stored with them), so their writes run on
connections with ``synchronous=NORMAL`` (durable across a crash of the process, maybe not
across a power cut); maps keep ``FULL``. Posting a stored plan's request again replaces its
response (the latest run's, e.g. its stage times) and keeps its place in the retention order.

Retention: at most ``retention`` plans (``TRACKPLAN_PLAN_RETENTION``) per tenant; each
``put`` evicts the tenant's oldest (first stored) past it in the same transaction.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import sqlite3
import threading
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trackplan import __version__
from trackplan.app.errors import Forbidden, PlanNotFound, StoreFull
from trackplan.app.migrations import migrate
from trackplan.app.stores.database import (
    SqliteDatabase,
    is_postgres_url,
    newest_first_page,
    open_database,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.app.schemas import PlanRequest, PlanResponse
    from trackplan.app.store import MapStore
    from trackplan.planner.problem import Plan, Problem

log = logging.getLogger("trackplan.plans")

#: The zone-set hash of a map without zones (every map, until zone sets exist).
NO_ZONES = "zones:none"
#: Default of ``TRACKPLAN_PLAN_RETENTION``.
DEFAULT_RETENTION = 10_000
#: The response's top-level fields, in the order they are answered (after ``plan_id``).
PARTS = ("trajectory", "path", "key_points", "report")
_KEY_PREFIX = b"trackplan-plan-v1\0"


# -- the content address ----------------------------------------------------------------------
def canonical_request(request: PlanRequest) -> dict[str, Any]:
    """The request as planned: the validated model as JSON data (defaults filled in, numbers
    as the model holds them) without ``options.include`` (and without ``zones`` when it has
    none)."""
    data = request.model_dump(mode="json")
    options = data.get("options")
    if isinstance(options, dict):
        options.pop("include", None)
    if data.get("zones", 0) is None:
        # a request without zones keeps the id it had before requests could carry them
        del data["zones"]
    return data


def canonical_json(data: Any) -> bytes:
    """Sorted-key, compact, UTF-8 JSON: one spelling per value."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False).encode()


def plan_key(request: PlanRequest | dict[str, Any], *, zones_hash: str = NO_ZONES,
             version: str = __version__) -> str:
    """The plan_id of ``request`` (a model, or its :func:`canonical_request` data) on a map
    whose zone set hashes to ``zones_hash``, planned by trackplan ``version``: a sha256 hex
    digest."""
    data = request if isinstance(request, dict) else canonical_request(request)
    h = hashlib.sha256(_KEY_PREFIX)
    h.update(canonical_json({"request": data, "zones": zones_hash, "planner": version}))
    return h.hexdigest()


def map_id_of(request: PlanRequest, problem: Problem) -> str:
    """The map a plan refers to: the stored map's id, or an inline map's content hash (the id
    it is stored under)."""
    map_id = getattr(request.map, "map_id", None)
    return map_id if isinstance(map_id, str) else problem.grid.content_hash()


# -- the response's parts ---------------------------------------------------------------------
def response_parts(response: PlanResponse) -> dict[str, bytes]:
    """The JSON of each top-level field of ``response``, exactly as it appears inside the
    response's own JSON."""
    parts = {}
    for name in PARTS:
        if getattr(response, name) is None:
            continue
        whole = response.model_dump_json(include={name}).encode()
        prefix = b'{"' + name.encode() + b'":'
        assert whole.startswith(prefix) and whole.endswith(b"}"), name
        parts[name] = whole[len(prefix):-1]
    return parts


def assemble(plan_id: str, parts: dict[str, bytes], include: Iterable[str] | None = None
             ) -> bytes:
    """The PlanResponse JSON of ``parts`` with the fields ``include`` names (None: all), in
    the model's order; the same bytes as the model's own ``model_dump_json``."""
    wanted = set(PARTS if include is None else include)
    out = [b'{"plan_id":', json.dumps(plan_id).encode()]
    for name in PARTS:
        if name in wanted and name in parts:
            out += [b',"', name.encode(), b'":', parts[name]]
    out.append(b"}")
    return b"".join(out)


# -- the store --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanRecord:
    """A stored plan's summary (length m, duration s, created_at ISO 8601 UTC)."""

    plan_id: str
    map_id: str
    planner_version: str
    length: float
    duration: float
    created_at: str


_INFO = "plan_id, map_id, planner_version, length, duration, created_at"


def _record(row: tuple) -> PlanRecord:
    plan_id, map_id, version, length, duration, created = row
    return PlanRecord(plan_id=plan_id, map_id=map_id, planner_version=version,
                      length=float(length), duration=float(duration), created_at=created)


# zlib level 1: a plan's samples compress 8 times faster than at level 6 (about 3 ms against
# 22 for a 1300-sample plan, on the request's path) and only about 10 % larger
PACK_LEVEL = 1


def _pack(data: bytes) -> bytes:
    return zlib.compress(data, PACK_LEVEL)


class PlanStore:
    """Plans in the database ``db`` names (the map store's: an SQLite file or a PostgreSQL
    URL; the schema is upgraded on open). Writes are not ``durable`` in the sense of
    :mod:`trackplan.app.stores.database` (SQLite ``synchronous=NORMAL``, PostgreSQL
    ``synchronous_commit = off``): plans are reproducible from their stored request.

    Every method acts in one tenant's scope, ``tenant`` (``''`` without API keys);
    :meth:`scoped` gives the same store in another tenant's. Retention is per tenant.
    """

    def __init__(self, db: str | Path, *, pool_size: int = 4) -> None:
        self.db = open_database(db, durable=False, pool_size=pool_size)
        self.location = self.db.location
        self.path = Path(db) if self.db.dialect == "sqlite" else None
        self.tenant = ""
        migrate(self.db)

    def scoped(self, tenant: str) -> PlanStore:
        """This store in ``tenant``'s scope (the same connections)."""
        if tenant == self.tenant:
            return self
        other = copy.copy(self)
        other.tenant = tenant
        return other

    def connection(self) -> sqlite3.Connection:
        """This thread's connection to the SQLite file (TypeError on PostgreSQL)."""
        if not isinstance(self.db, SqliteDatabase):
            raise TypeError("a PostgreSQL store has no SQLite connection")
        return self.db.connection()

    def close(self) -> None:
        """Close every connection this store opened (any thread's)."""
        self.db.close()

    # writes
    def put(self, plan_id: str, *, map_id: str, request_json: bytes, parts: dict[str, bytes],
            length: float, duration: float, retention: int = DEFAULT_RETENTION,
            zones_hash: str = NO_ZONES, planner_version: str = __version__) -> None:
        """Store a plan (or replace the response of the one stored under ``plan_id``) and
        evict the tenant's oldest past ``retention``, in one transaction."""
        if retention < 1:
            raise ValueError("retention must be at least 1")
        created = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        blobs = [_pack(parts.get(name, b"null")) for name in PARTS]
        with self.db.write() as tx:
            tx.execute(
                "INSERT INTO plans (tenant, plan_id, map_id, planner_version, zones_hash, "
                "request, trajectory, path, key_points, report, length, duration, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT (tenant, plan_id) DO UPDATE SET trajectory = excluded.trajectory, "
                "path = excluded.path, key_points = excluded.key_points, "
                "report = excluded.report, length = excluded.length, "
                "duration = excluded.duration",
                (self.tenant, plan_id, map_id, planner_version, zones_hash,
                 _pack(request_json), *blobs, float(length), float(duration), created))
            tx.execute(
                "DELETE FROM plans WHERE tenant = ? AND seq <= (SELECT seq FROM plans "
                "WHERE tenant = ? ORDER BY seq DESC LIMIT 1 OFFSET ?)",
                (self.tenant, self.tenant, retention))

    def delete(self, plan_id: str) -> bool:
        """Remove a plan; True if it existed (Forbidden when only another tenant has it)."""
        with self.db.write() as tx:
            deleted = tx.execute("DELETE FROM plans WHERE tenant = ? AND plan_id = ?",
                                 (self.tenant, plan_id)).rowcount > 0
        if not deleted:
            self._check_owner(plan_id)
        return deleted

    # reads
    def _check_owner(self, plan_id: str) -> None:
        if self.db.read_one("SELECT 1 FROM plans WHERE plan_id = ?", (plan_id,)) is not None:
            raise Forbidden("plan", plan_id)

    def _missing(self, plan_id: str) -> PlanNotFound:
        self._check_owner(plan_id)
        return PlanNotFound(plan_id)

    def _row(self, columns: str, plan_id: str) -> tuple:
        row = self.db.read_one(f"SELECT {columns} FROM plans WHERE tenant = ? AND plan_id = ?",
                               (self.tenant, plan_id))
        if row is None:
            raise self._missing(plan_id)
        return row

    def response(self, plan_id: str, include: Iterable[str] | None = None) -> bytes:
        """The stored PlanResponse JSON with the fields ``include`` names (None: all); raises
        :class:`~trackplan.app.errors.PlanNotFound`."""
        names = [n for n in PARTS if include is None or n in set(include)]
        row = self._row(", ".join(["plan_id", *names]), plan_id)
        parts = {name: zlib.decompress(blob) for name, blob in zip(names, row[1:], strict=True)}
        return assemble(plan_id, parts, names)

    def response_data(self, plan_id: str) -> dict[str, Any]:
        """The stored PlanResponse as JSON data."""
        return json.loads(self.response(plan_id))

    def request(self, plan_id: str) -> bytes:
        """The request as planned (canonical JSON); raises PlanNotFound."""
        return zlib.decompress(self._row("request", plan_id)[0])

    def info(self, plan_id: str) -> PlanRecord:
        """The summary of ``plan_id``; raises PlanNotFound."""
        return _record(self._row(_INFO, plan_id))

    def page(self, limit: int, after: tuple[str, str] | None = None
             ) -> tuple[list[PlanRecord], tuple[str, str] | None]:
        """Up to ``limit`` summaries, newest first, after the key ``(created_at, plan_id)``
        of the previous page's last (None: from the newest); and the key to continue from
        (None after the last page). The same paging as the map store's."""
        rows, more = newest_first_page(self.db, "plans", _INFO, "plan_id", self.tenant, limit,
                                       after)
        records = [_record(r) for r in rows]
        last = records[-1] if records and more else None
        return records, ((last.created_at, last.plan_id) if last else None)

    def __len__(self) -> int:
        row = self.db.read_one("SELECT COUNT(*) FROM plans WHERE tenant = ?", (self.tenant,))
        return int(row[0]) if row else 0

    def __contains__(self, plan_id: object) -> bool:
        if not isinstance(plan_id, str):
            return False
        return self.db.read_one("SELECT 1 FROM plans WHERE tenant = ? AND plan_id = ?",
                                (self.tenant, plan_id)) is not None


# -- the worker's part ------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanJob:
    """What ``POST /v1/plans`` sends a worker: the validated request and the retention."""

    request: PlanRequest
    retention: int = DEFAULT_RETENTION


_PROCESS_STORES: dict[str, PlanStore] = {}
_PROCESS_LOCK = threading.Lock()


def process_store(db: str | Path, *, pool_size: int = 4) -> PlanStore:
    """This process's PlanStore on ``db`` (a file or a PostgreSQL URL; one per database,
    opened on first use)."""
    key = str(db) if is_postgres_url(str(db)) else str(Path(db))
    with _PROCESS_LOCK:
        store = _PROCESS_STORES.get(key)
        if store is None:
            store = _PROCESS_STORES[key] = PlanStore(key, pool_size=pool_size)
        return store


def plans_beside(maps: MapStore) -> PlanStore:
    """The plan store in the database of ``maps``, in the same tenant's scope."""
    return process_store(maps.location, pool_size=maps.pool_size).scoped(maps.tenant)


def store_plan(job: PlanJob, problem: Problem, plan: Plan, maps: MapStore) -> bytes:
    """Store a successful plan (and its inline map) in the file of ``maps``; returns the
    response JSON the client asked for (``options.include``)."""
    from trackplan.app import schemas
    from trackplan.planner.zones import zones_hash

    request = job.request
    canonical = canonical_request(request)
    # the zone set the plan honoured (a stored map's, or the request's own) is in its id
    zhash = zones_hash(problem.zones)
    plan_id = plan_key(canonical, zones_hash=zhash)
    map_id = map_id_of(request, problem)
    if getattr(request.map, "map_id", None) is None and map_id not in maps:
        name = getattr(request.map, "name", None)
        try:
            maps.put(problem.grid, name)
        except StoreFull as exc:
            # The plan holds everything it answers; it refers to the map by id as it would
            # to a deleted one.
            log.warning("inline map %s not stored: %s", map_id, exc)
    response = schemas.plan_response(plan, plan_id=plan_id)
    parts = response_parts(response)
    plans_beside(maps).put(
        plan_id, map_id=map_id, request_json=canonical_json(canonical), parts=parts,
        length=float(plan.report.length), duration=float(plan.report.duration),
        retention=job.retention, zones_hash=zhash)
    return assemble(plan_id, parts, request.options.include)


# -- exports (run in a worker: CPU-bound and under the request deadline) ----------------------
@dataclass(frozen=True)
class ExportJob:
    """An export of a stored plan: ``kind`` ("vda5050", "path" or "csv") and its options
    (keyword arguments of the service's export function; ``timestamp`` / ``stamp`` the time
    of the export)."""

    kind: str
    plan_id: str
    options: dict[str, Any]


def _zone_map_id(request: dict, map_id: str, maps: MapStore) -> str | None:
    """The site's name for the plan's map: the ``mapId`` of the request's own zone set, else
    of the zone set stored for its map now, in the plan's tenant (None: neither)."""
    zones = request.get("zones")
    if isinstance(zones, dict) and isinstance(zones.get("mapId"), str) and zones["mapId"]:
        return zones["mapId"]
    # the zone_sets table is in the same database (app/store.py writes it)
    row = maps.db.read_one("SELECT data FROM zone_sets WHERE tenant = ? AND map_id = ?",
                           (maps.tenant, map_id))
    value = json.loads(zlib.decompress(row[0])).get("mapId") if row else None
    return value if isinstance(value, str) and value else None


def run_export(job: ExportJob, maps: MapStore) -> tuple[bytes, str]:
    """The export's bytes and media type, from the plan stored beside ``maps`` (its database,
    its tenant); raises :class:`~trackplan.app.errors.PlanNotFound`."""
    from trackplan.app import service

    store = plans_beside(maps)
    record = store.info(job.plan_id)
    response = store.response_data(job.plan_id)
    if job.kind == "csv":
        return service.trajectory_csv(response).encode(), "text/csv; header=present"
    if job.kind == "path":
        data = service.nav_path(response, **job.options)
    elif job.kind == "vda5050":
        request = json.loads(store.request(job.plan_id))
        options = dict(job.options)
        options["map_id"] = (options.get("map_id") or _zone_map_id(request, record.map_id, maps)
                             or record.map_id)
        options["order_id"] = options.get("order_id") or job.plan_id
        data = service.vda5050_order(request, response, **options)
    else:  # pragma: no cover - the routes name only the kinds above
        raise ValueError(f"unknown export {job.kind!r}")
    return json.dumps(data, separators=(",", ":")).encode(), "application/json"
