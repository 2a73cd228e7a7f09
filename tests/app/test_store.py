"""The SQLite map store: content addressing, round trips, sharing between processes, durability
across kill -9, and the bounded caches."""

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
def store(tmp_path: Path):
    s = MapStore(tmp_path / "maps.db")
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
    fresh = MapStore(store.path)  # no cache: decoded from the blobs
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


def test_delete_is_seen_by_another_store_with_a_warm_cache(tmp_path: Path) -> None:
    a, b = MapStore(tmp_path / "m.db"), MapStore(tmp_path / "m.db")
    try:
        map_id = a.put(random_grid(4)).map_id
        assert_same_grid(b.load(map_id), random_grid(4))  # b caches the grid now
        assert a.delete(map_id) is True
        with pytest.raises(MapNotFound):
            b.load(map_id)
    finally:
        a.close()
        b.close()


def test_maps_survive_reopening(tmp_path: Path) -> None:
    path = tmp_path / "nested" / "dir" / "m.db"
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


def test_wal_mode_and_full_synchronous(store: MapStore) -> None:
    conn = store.connection()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


def test_grid_cache_is_bounded(tmp_path: Path) -> None:
    s = MapStore(tmp_path / "m.db", map_cache=2)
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


def test_kill_9_during_writes_loses_nothing_acknowledged(tmp_path: Path) -> None:
    """Two writer processes share the file; both are killed with SIGKILL mid-loop. Every id a
    writer printed (after put returned) must load with its exact content."""
    db = tmp_path / "crash.db"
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
        assert store.connection().execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        store.close()
