"""The service's rooms: routes ask for typed dependencies instead of importing main, the
bounded LRU keeps both of its bounds, and a problem type is found along the class's MRO."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from trackplan.app.caches import LRU, nbytes
from trackplan.app.errors import (
    PROBLEM_TYPES,
    MapNotFound,
    NotReady,
    Overloaded,
    ServiceError,
    problem_for,
    problem_headers,
)
from trackplan.app.workers import WorkerCrashed
from trackplan.planner import errors as pe

ROUTES = Path(__file__).resolve().parents[2] / "app" / "routes"


@pytest.mark.parametrize("path", sorted(ROUTES.glob("*.py")), ids=lambda p: p.name)
def test_routes_do_not_import_main(path: Path) -> None:
    tree = ast.parse(path.read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names}
    assert "trackplan.app.main" not in imported
    assert "request.app.state" not in path.read_text()


def test_lru_bounds_entries_and_evicts_the_least_recently_used() -> None:
    cache = LRU(2)
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.get("a") == 1  # "a" is now the most recent
    cache.put("c", 3)
    assert (cache.get("a"), cache.get("b"), cache.get("c")) == (1, None, 3)
    assert len(cache) == 2


def test_lru_bounds_bytes_as_well_as_entries() -> None:
    kib = np.zeros(1024, dtype=np.uint8)
    cache = LRU(10, max_bytes=3 * 1024)
    for key in "abcd":
        cache.put(key, kib.copy())
    assert len(cache) == 3 and cache.get("a") is None  # the bytes bound evicted "a"
    assert cache.currsize == 3 * 1024
    cache.put("huge", np.zeros(4 * 1024, dtype=np.uint8))  # larger than the bound: not kept
    assert cache.get("huge") is None and len(cache) == 3
    counted = LRU(2, max_bytes=10**9)
    for key in "abc":
        counted.put(key, kib)
    assert len(counted) == 2 and counted.get("a") is None  # the entry bound still holds


def test_lru_of_zero_keeps_nothing_and_drop_forgets_by_key() -> None:
    off = LRU(0)
    off.put("a", 1)
    assert off.get("a") is None and len(off) == 0
    cache = LRU(4)
    for key in [("m1", 0.1), ("m1", 0.2), ("m2", 0.1)]:
        cache.put(key, key)
    cache.drop(lambda key: key[0] == "m1")
    assert len(cache) == 1 and cache.get(("m2", 0.1)) == ("m2", 0.1)
    assert nbytes(np.zeros((3, 4))) == 96 and nbytes(object()) == 1


def test_a_new_library_subclass_inherits_its_parents_problem_type() -> None:
    class OddMapError(pe.MapError):
        pass

    status, body = problem_for(OddMapError("map: odd", field="map.rows"))
    assert status == 422 and body["type"].endswith("/map-invalid")
    assert body["field"] == "map.rows"


def test_service_errors_carry_their_slug_status_and_headers() -> None:
    for cls, args in ((MapNotFound, ("abc",)), (Overloaded, (2.5,)), (NotReady, (1,)),
                      (WorkerCrashed, (3,))):
        exc = cls(*args)
        assert isinstance(exc, ServiceError)
        status, body = problem_for(exc)
        assert status == exc.status == PROBLEM_TYPES[exc.slug][0] == body["status"]
        assert body["type"].endswith("/" + exc.slug)
    assert problem_headers(Overloaded(2.5)) == {"Retry-After": "3"}
    assert problem_for(WorkerCrashed(retry_after=4, message="died twice"))[1]["retry_after"] == 4
