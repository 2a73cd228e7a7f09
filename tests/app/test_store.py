"""The map store on both backends (``store_db``: an SQLite file, a database on a real
PostgreSQL server): content addressing, round trips, sharing between processes, durability
across kill -9, concurrent uploads of one map, atomic deletes, the schema from empty, tenant
scopes, and the bounded caches."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trackplan.app.errors import MapNotFound
from trackplan.app.store import MapStore, pack_mask, unpack_mask
from trackplan.planner.maps import OccupancyGrid

REPO = Path(__file__).resolve().parents[2]


def random_grid(seed: int, rows: int = 37, cols: int = 53, resolution: float = 0.05,
                origin=(1.5, -2.0, 0.25)) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occupied = rng.random((rows, cols)) < 0.3
    unknown = (rng.random((rows, cols)) < 0.1) & ~occupied
    return OccupancyGrid(occupied=occupied, resolution=resolution, origin=origin, unknown=unknown)


def assert_same_grid(a: OccupancyGrid, b: OccupancyGrid) -> None:
    np.testing.assert_array_equal(a.occupied, b.occupied)
    np.testing.assert_array_equal(a.unknown, b.unknown)
    assert a.resolution == b.resolution
    assert tuple(a.origin) == tuple(b.origin)


@pytest.fixture()
def store(store_db: str):
    s = MapStore(store_db, pool_size=8)
    yield s
    s.close()


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(1, 40), cols=st.integers(1, 40), seed=st.integers(0, 2**32 - 1))
def test_pack_unpack_round_trip(rows: int, cols: int, seed: int) -> None:
    mask = np.random.default_rng(seed).random((rows, cols)) < 0.5
    back = unpack_mask(pack_mask(mask), rows, cols)
    assert back.dtype == bool and back.shape == (rows, cols)
    np.testing.assert_array_equal(back, mask)


def test_put_load_round_trip_keeps_every_array_and_number(store: MapStore) -> None:
    grid = random_grid(1)
    record = store.put(grid, name="site-a")
    assert record.map_id == grid.content_hash()
    assert (record.rows, record.cols) == grid.occupied.shape
    assert record.resolution == 0.05 and record.origin == (1.5, -2.0, 0.25)
    assert record.occupied_cells == int(grid.occupied.sum())
    assert record.unknown_cells == int(grid.unknown.sum())
    assert record.name == "site-a"
    fresh = MapStore(store.location)  # no cache: decoded from the blobs
    try:
        loaded = fresh.load(record.map_id)
        assert_same_grid(loaded, grid)
        assert loaded.content_hash() == record.map_id
    finally:
        fresh.close()


def test_same_map_twice_gives_the_same_id_and_one_row(store: MapStore) -> None:
    first = store.put(random_grid(2), name="first")
    again = store.put(random_grid(2), name="second name is not applied")
    assert again.map_id == first.map_id
    assert again.name == "first" and again.created_at == first.created_at
    assert [r.map_id for r in store.list()] == [first.map_id]


def test_origin_or_resolution_change_the_id(store: MapStore) -> None:
    base = store.put(random_grid(3)).map_id
    moved = store.put(random_grid(3, origin=(1.5, -2.0, 0.5))).map_id
    finer = store.put(random_grid(3, resolution=0.025)).map_id
    assert len({base, moved, finer}) == 3
    assert len(store.list()) == 3


def test_list_is_newest_first(store: MapStore) -> None:
    ids = []
    for seed in range(3):
        ids.append(store.put(random_grid(10 + seed)).map_id)
        time.sleep(0.002)  # created_at has millisecond resolution
    assert [r.map_id for r in store.list()] == ids[::-1]


def test_unknown_ids_raise_map_not_found_naming_the_id(store: MapStore) -> None:
    for call in (store.load, store.info):
        with pytest.raises(MapNotFound) as info:
            call("deadbeef")
        assert "deadbeef" in str(info.value) and info.value.map_id == "deadbeef"
    assert store.delete("deadbeef") is False
    assert "deadbeef" not in store


def test_delete_is_seen_by_another_store_with_a_warm_cache(store_db: str) -> None:
    a, b = MapStore(store_db), MapStore(store_db)
    try:
        map_id = a.put(random_grid(4)).map_id
        assert_same_grid(b.load(map_id), random_grid(4))  # b caches the grid now
        assert a.delete(map_id) is True
        with pytest.raises(MapNotFound):
            b.load(map_id)
    finally:
        a.close()
        b.close()


def test_maps_survive_reopening(tmp_path: Path, store_db: str) -> None:
    path = store_db if "://" in store_db else tmp_path / "nested" / "dir" / "m.db"
    s = MapStore(path)
    ids = [s.put(random_grid(seed)).map_id for seed in range(3)]
    s.close()
    again = MapStore(path)
    try:
        assert sorted(r.map_id for r in again.list()) == sorted(ids)
        for seed, map_id in enumerate(ids):
            assert_same_grid(again.load(map_id), random_grid(seed))
    finally:
        again.close()


def test_wal_mode_and_full_synchronous(tmp_path: Path) -> None:
    store = MapStore(tmp_path / "m.db")
    conn = store.connection()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


def test_grid_cache_is_bounded(store_db: str) -> None:
    s = MapStore(store_db, map_cache=2)
    try:
        ids = [s.put(random_grid(seed)).map_id for seed in range(5)]
        for map_id in ids:
            s.load(map_id)
        assert len(s.grid_cache) == 2
    finally:
        s.close()


def test_costmap_cache_matches_direct_inflation_and_is_keyed_by_radius(store: MapStore) -> None:
    from trackplan.planner.costmap import inflate
    from trackplan.planner.problem import PlanOptions, RobotLimits

    opts = PlanOptions()
    grid = random_grid(5)
    map_id = store.put(grid).map_id
    first = store.costmap(map_id, RobotLimits(radius=0.1), opts)
    assert store.costmap(map_id, RobotLimits(radius=0.1), opts) is first
    direct = inflate(grid.blocked(), grid.resolution, 0.1, origin=grid.origin)
    np.testing.assert_array_equal(first.lethal, direct.lethal)
    np.testing.assert_allclose(first.cost, direct.cost, rtol=0, atol=0)
    wider = store.costmap(map_id, RobotLimits(radius=0.2), opts)
    assert wider is not first
    assert wider.lethal.sum() >= first.lethal.sum()
    store.delete(map_id)
    with pytest.raises(MapNotFound):
        store.costmap(map_id, RobotLimits(radius=0.1), opts)


def test_threads_writing_at_once_all_land(store: MapStore) -> None:
    errors: list[BaseException] = []

    def write(seed: int) -> None:
        try:
            store.put(random_grid(100 + seed, rows=8, cols=8))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not errors
    assert len(store.list()) == 8


WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    sys.path.insert(0, {repo!r})
    from trackplan.app.store import MapStore
    from trackplan.planner.maps import OccupancyGrid
    store = MapStore(sys.argv[1])
    first = int(sys.argv[2])
    for seed in range(first, first + 100000):
        rng = np.random.default_rng(seed)
        occupied = rng.random((64, 64)) < 0.3
        grid = OccupancyGrid(occupied=occupied, resolution=0.05, origin=(0.0, 0.0, 0.0))
        record = store.put(grid)
        # Acknowledge only after put() returned: from here on the map must survive.
        print(seed, record.map_id, flush=True)
    """
)


def _ack_grid(seed: int) -> OccupancyGrid:
    occupied = np.random.default_rng(seed).random((64, 64)) < 0.3
    return OccupancyGrid(occupied=occupied, resolution=0.05, origin=(0.0, 0.0, 0.0))


def test_kill_9_during_writes_loses_nothing_acknowledged(tmp_path: Path, store_db: str) -> None:
    """Two writer processes share the store; both are killed with SIGKILL mid-loop. Every id a
    writer printed (after put returned) must load with its exact content."""
    db = store_db
    script = tmp_path / "writer.py"
    script.write_text(WRITER.format(repo=str(REPO)))
    procs = [
        subprocess.Popen([sys.executable, str(script), str(db), str(first)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for first in (0, 1_000_000)
    ]
    acked: list[tuple[int, str]] = []
    lock = threading.Lock()

    def read(proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            seed, map_id = line.split()
            with lock:
                acked.append((int(seed), map_id))

    readers = [threading.Thread(target=read, args=(p,), daemon=True) for p in procs]
    for r in readers:
        r.start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with lock:
            if len(acked) >= 40 and all(
                any(seed >= first for seed, _ in acked) for first in (0, 1_000_000)
            ):
                break
        assert all(p.poll() is None for p in procs), procs[0].stderr.read()
        time.sleep(0.05)
    for p in procs:
        os.kill(p.pid, signal.SIGKILL)
    for p in procs:
        p.wait(timeout=10)
        assert p.returncode == -signal.SIGKILL
    for r in readers:
        r.join(timeout=10)
    assert len(acked) >= 40, "the writers did not get going"
    store = MapStore(db)
    try:
        for seed, map_id in acked:
            grid = store.load(map_id)
            assert_same_grid(grid, _ack_grid(seed))
        if store.db.dialect == "sqlite":
            assert store.connection().execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        store.close()


def test_concurrent_uploads_of_one_map_give_one_row(store: MapStore) -> None:
    """Eight threads (each on its own connection) store the same map at the same moment: one
    id for all, one row, its first name."""
    grid = random_grid(200, rows=30, cols=30)
    barrier = threading.Barrier(8)
    records, errors = [], []

    def upload(i: int) -> None:
        try:
            barrier.wait(timeout=30)
            records.append(store.put(grid, name=f"upload-{i}"))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=upload, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors
    assert {r.map_id for r in records} == {grid.content_hash()}
    assert len({(r.name, r.created_at) for r in records}) == 1  # every answer is the one row
    rows = store.db.read("SELECT name FROM maps WHERE map_id = ?", (grid.content_hash(),))
    assert len(rows) == 1 and rows[0][0] == records[0].name


def test_concurrent_deletes_remove_once(store: MapStore) -> None:
    """Deleting is one transaction: of eight simultaneous deletes exactly one reports it, and
    afterwards no part of the map is left."""
    map_id = store.put(random_grid(201)).map_id
    barrier = threading.Barrier(8)
    results: list[bool] = []

    def delete() -> None:
        barrier.wait(timeout=30)
        results.append(store.delete(map_id))

    threads = [threading.Thread(target=delete) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(results) == [False] * 7 + [True]
    assert store.db.read("SELECT COUNT(*) FROM maps")[0][0] == 0
    with pytest.raises(MapNotFound):
        store.load(map_id)


def test_a_failed_write_leaves_nothing(store: MapStore) -> None:
    """A transaction that fails half way is rolled back as a whole."""
    map_id = store.put(random_grid(202)).map_id
    with pytest.raises(RuntimeError), store.db.write() as tx:
        tx.execute("DELETE FROM maps WHERE map_id = ?", (map_id,))
        raise RuntimeError("between the statements")
    assert store.info(map_id).map_id == map_id


def test_the_schema_from_empty(store_db: str) -> None:
    """An empty database is at version 0; opening a store creates every table at the current
    version, once, even when several processes' stores open it at the same moment."""
    from trackplan.app import migrations
    from trackplan.app.stores import open_database

    db = open_database(store_db)
    assert migrations.version(db) == 0
    barrier = threading.Barrier(4)
    errors: list[BaseException] = []

    def open_store() -> None:
        try:
            barrier.wait(timeout=30)
            MapStore(store_db).close()
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=open_store) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors
    assert migrations.version(db) == migrations.SCHEMA_VERSION
    assert migrations.migrate(db) == (migrations.SCHEMA_VERSION, migrations.SCHEMA_VERSION)
    for table in ("maps", "plans"):
        assert db.read(f"SELECT COUNT(*) FROM {table}")[0][0] == 0
    db.close()


def test_tenants_are_separate_scopes(store: MapStore) -> None:
    """The same map under two tenants is two rows with the same id; each lists and deletes its
    own; another tenant's map is Forbidden, an unknown one MapNotFound."""
    from trackplan.app.errors import Forbidden

    a, b = store.scoped("site-a"), store.scoped("site-b")
    grid = random_grid(203)
    ra = a.put(grid, name="a's")
    assert [r.map_id for r in a.list()] == [ra.map_id] and b.list() == [] == store.list()
    for call in (b.info, b.load, b.delete):
        with pytest.raises(Forbidden):
            call(ra.map_id)
    assert ra.map_id not in b
    rb = b.put(grid, name="b's")
    assert rb.map_id == ra.map_id and rb.name == "b's"
    assert store.db.read("SELECT COUNT(*) FROM maps")[0][0] == 2
    assert a.delete(ra.map_id) is True
    assert_same_grid(b.load(rb.map_id), grid)  # b's copy is untouched
    with pytest.raises(MapNotFound):
        a.info("0" * 64)


def test_postgres_map_writes_commit_synchronously(pg_server) -> None:
    """The test server's default is ``synchronous_commit = off``; the map store's write
    transactions run with it on (the commit waits for the WAL flush), the plan store's off."""
    from trackplan.app.plan_store import PlanStore

    url = pg_server.database()
    maps, plans = MapStore(url), PlanStore(url)
    try:
        assert maps.db.read_one("SHOW synchronous_commit")[0] == "off"
        with maps.db.write() as tx:
            assert tx.execute("SHOW synchronous_commit").fetchone()[0] == "on"
        with plans.db.write() as tx:
            assert tx.execute("SHOW synchronous_commit").fetchone()[0] == "off"
    finally:
        maps.close()
        plans.close()


def test_an_unreachable_postgres_is_unavailable_and_the_password_is_not_shown(
        monkeypatch) -> None:
    from trackplan.app.errors import NotReady
    from trackplan.app.stores import database

    monkeypatch.setattr(database, "PG_CONNECT_TIMEOUT", 1.0)
    with socket_port() as port:
        with pytest.raises(NotReady) as info:
            MapStore(f"postgresql://trackplan:hunter2secret@127.0.0.1:{port}/x")
    assert "hunter2secret" not in str(info.value) and "***" in str(info.value)


def socket_port():
    """A context giving a loopback port nothing listens on."""
    import contextlib
    import socket

    @contextlib.contextmanager
    def port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            yield s.getsockname()[1]

    return port()


def test_costmaps_are_not_stored(store: MapStore) -> None:
    """Costmaps live in each process's cache only: building one writes nothing, and the
    database holds the maps, zone sets and plans tables (and PostgreSQL's schema version)
    alone."""
    from trackplan.planner.problem import PlanOptions, RobotLimits

    map_id = store.put(random_grid(6)).map_id
    before = store.db.read("SELECT tenant, map_id, name, created_at FROM maps")
    store.costmap(map_id, RobotLimits(radius=0.1), PlanOptions())
    assert len(store.costmap_cache) == 1
    assert store.db.read("SELECT tenant, map_id, name, created_at FROM maps") == before
    if store.db.dialect == "sqlite":
        tables = {r[0] for r in store.db.read(
            "SELECT name FROM sqlite_master WHERE type = 'table'")} - {"sqlite_sequence"}
    else:
        tables = {r[0] for r in store.db.read(
            "SELECT tablename FROM pg_tables WHERE schemaname = current_schema()")}
        tables -= {"trackplan_schema"}
    assert tables == {"maps", "zone_sets", "plans"}


def test_zone_sets_on_both_backends(store: MapStore) -> None:
    """A zone set is one more resource of a map: put replaces, get answers it as stored,
    delete removes it, deleting the map removes it in the same transaction, and it is kept per
    tenant like its map."""
    from trackplan.app.errors import Forbidden
    from trackplan.planner.zones import parse_zone_set

    def zones(zone_set_id: str):
        return parse_zone_set({"mapId": "hall", "zoneSetId": zone_set_id, "zones": [
            {"zoneId": "spill", "zoneType": "BLOCKED", "vertices": [
                {"x": 1.6, "y": -1.9}, {"x": 2.0, "y": -1.9}, {"x": 2.0, "y": -1.5}]}]})

    map_id = store.put(random_grid(7)).map_id
    assert store.zones_data(map_id) is None and store.delete_zones(map_id) is False
    store.put_zones(map_id, zones("v1"))
    store.put_zones(map_id, zones("v2"))
    assert store.zones_data(map_id)["zoneSetId"] == "v2"
    assert store.zones(map_id).content_hash() == zones("v2").content_hash()
    other = store.scoped("site-b")
    for call in (other.zones_data, other.delete_zones):
        with pytest.raises(Forbidden):
            call(map_id)
    with pytest.raises(Forbidden):
        other.put_zones(map_id, zones("theirs"))
    assert store.delete_zones(map_id) is True and store.zones_data(map_id) is None
    store.put_zones(map_id, zones("v3"))
    assert store.delete(map_id) is True
    assert store.db.read("SELECT COUNT(*) FROM zone_sets")[0][0] == 0
    with pytest.raises(MapNotFound):
        store.zones_data(map_id)
