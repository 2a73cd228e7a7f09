"""The map store's paging and quota, in process (the live-server versions are in
test_hardening_edge.py): pages follow ``(created_at, map_id)`` so ties in the millisecond
timestamp neither repeat nor drop a map, and the quota refuses only new maps. Both backends
(``store_db``: SQLite, PostgreSQL)."""

from __future__ import annotations

import numpy as np
import pytest

from trackplan.app.errors import StoreFull
from trackplan.app.store import MapStore
from trackplan.planner.maps import OccupancyGrid


def grid(seed: int, size: int = 40) -> OccupancyGrid:
    return OccupancyGrid(np.random.default_rng(seed).random((size, size)) < 0.5, 0.1)


def test_pages_cover_the_list_once_even_with_equal_timestamps(store_db) -> None:
    store = MapStore(store_db)
    ids = [store.put(grid(i)).map_id for i in range(7)]
    # Equal creation times: the order falls back to map_id.
    with store.db.write() as tx:
        tx.execute("UPDATE maps SET created_at = '2026-01-01T00:00:00.000Z' "
                   "WHERE map_id IN (?, ?, ?)", ids[1:4])
    whole = [r.map_id for r in store.list()]
    for limit in (1, 2, 3, 7, 100):
        seen, after = [], None
        for _ in range(20):
            records, after = store.page(limit, after)
            assert len(records) <= limit
            seen += [r.map_id for r in records]
            if after is None:
                break
        assert seen == whole, limit
    store.close()


def test_the_quota_refuses_new_maps_only(tmp_path, store_db) -> None:
    probe = MapStore(tmp_path / "probe.db")
    probe.put(grid(0))
    one = probe.used_bytes()
    probe.close()
    store = MapStore(store_db, max_bytes=int(2.5 * one))
    first = store.put(grid(0))
    store.put(grid(1))
    with pytest.raises(StoreFull) as info:
        store.put(grid(2))
    assert info.value.limit == int(2.5 * one) and info.value.size > 0
    assert store.used_bytes() <= store.max_bytes
    assert store.put(grid(0)).map_id == first.map_id  # already there: never refused
    assert store.delete(first.map_id)
    store.put(grid(2))
    assert len(store.list()) == 2
    store.close()
