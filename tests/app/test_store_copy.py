"""``trackplan store copy SRC DST``: SQLite -> PostgreSQL -> SQLite keeps every row (every
tenant's maps, zone sets and plans, ids, names, times, the plans' retention order) byte for
byte; a
second run copies nothing and changes nothing; a 0.1.0 file is copied after its upgrade; the
command prints no password."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.app.test_plan_store import store_0_1_0
from trackplan.app import plan_store
from trackplan.app.plan_store import PlanStore
from trackplan.app.store import MapStore
from trackplan.app.stores import open_database
from trackplan.app.stores.copy import TABLES, copy_store
from trackplan.planner.maps import OccupancyGrid

REPO = Path(__file__).resolve().parents[2]


def grid(seed: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occupied = rng.random((24, 31)) < 0.3
    return OccupancyGrid(occupied=occupied, resolution=0.05, origin=(0.5, -1.0, 0.1),
                         unknown=(rng.random((24, 31)) < 0.1) & ~occupied)


def zone_set(t: int):
    from trackplan.planner.zones import parse_zone_set

    half = 0.2 + 0.05 * t
    return parse_zone_set({"mapId": f"hall-{t}", "zoneSetId": "v1", "zones": [
        {"zoneId": "spill", "zoneType": "BLOCKED", "vertices": [
            {"x": 0.6, "y": -0.9}, {"x": 0.6 + half, "y": -0.9}, {"x": 0.6 + half, "y": -0.5},
            {"x": 0.6, "y": -0.5}]}]})


def fill(db: str) -> None:
    """Maps, a zone set on one map each, and plans under three tenants ('' is the store
    without API keys)."""
    maps, plans = MapStore(db), PlanStore(db)
    for t, tenant in enumerate(("", "site-a", "site-b")):
        for seed in range(3):
            maps.scoped(tenant).put(grid(seed + t), name=f"{tenant or 'none'}-{seed}")
        maps.scoped(tenant).put_zones(grid(t).content_hash(), zone_set(t))
        for n in range(4):
            plans.scoped(tenant).put(
                f"plan-{n}", map_id=grid(t).content_hash(), request_json=b'{"n": %d}' % n,
                parts={name: b'{"n": %d, "t": %d}' % (n, t) for name in plan_store.PARTS},
                length=n + 0.5, duration=n * 2.25)
    maps.close()
    plans.close()


def rows(db: str) -> dict[str, list[tuple]]:
    """Every row of every copied table, as plain values, in the copy order (plans by seq,
    the retention order), without the destination-assigned seq."""
    database = open_database(db)
    try:
        out = {}
        for table in TABLES:
            order = ", ".join(table.order)
            out[table.name] = [
                tuple(bytes(v) if isinstance(v, memoryview) else v for v in row)
                for row in database.read(
                    f"SELECT {', '.join(table.columns)} FROM {table.name} ORDER BY {order}")]
        return out
    finally:
        database.close()


@pytest.mark.slow
def test_sqlite_to_postgres_to_sqlite_keeps_every_row_and_runs_twice(tmp_path: Path,
                                                                      pg_server) -> None:
    first, url, last = str(tmp_path / "site.db"), pg_server.database(), str(tmp_path / "b.db")
    fill(first)
    original = rows(first)
    assert len(original["maps"]) == 9 and len(original["plans"]) == 12
    assert len(original["zone_sets"]) == 3
    everything = {"maps": 9, "zone_sets": 3, "plans": 12}
    nothing = {"maps": 0, "zone_sets": 0, "plans": 0}

    report = copy_store(first, url)
    assert report.read == report.copied == everything
    assert rows(url) == original
    again = copy_store(first, url)
    assert again.read == everything and again.copied == nothing
    assert rows(url) == original

    assert copy_store(url, last).copied == everything
    assert copy_store(url, last).copied == nothing
    assert rows(last) == original

    # the copies serve what the original served: grids by id, plans byte for byte, per tenant
    for db in (url, last):
        maps, plans = MapStore(db), PlanStore(db)
        try:
            a = maps.scoped("site-a")
            assert {r.name for r in a.list()} == {"site-a-0", "site-a-1", "site-a-2"}
            loaded = a.load(grid(1).content_hash())
            np.testing.assert_array_equal(loaded.occupied, grid(1).occupied)
            np.testing.assert_array_equal(loaded.unknown, grid(1).unknown)
            copied_zones = a.zones(grid(1).content_hash())
            assert copied_zones is not None
            assert copied_zones.content_hash() == zone_set(1).content_hash()
            assert plans.scoped("site-b").response("plan-3") == PlanStore(first).scoped(
                "site-b").response("plan-3")
            # retention order survives: one more plan evicts the oldest, plan-0
            b = plans.scoped("site-b")
            b.put("plan-new", map_id="m", request_json=b"{}", parts={}, length=0, duration=0,
                  retention=4)
            assert "plan-0" not in b and "plan-1" in b and len(b) == 4
        finally:
            maps.close()
            plans.close()


def test_a_partial_copy_is_completed_and_dst_rows_are_kept(tmp_path: Path) -> None:
    """An interrupted copy (DST holding some rows already, one of them differing) is completed
    by running it again; what DST already had under a key is left as it was."""
    src, dst = str(tmp_path / "a.db"), str(tmp_path / "b.db")
    fill(src)
    maps = MapStore(dst)
    kept = maps.scoped("site-a").put(grid(1), name="dst's own name")
    maps.close()
    report = copy_store(src, dst, batch=2)
    assert report.copied == {"maps": 8, "zone_sets": 3, "plans": 12}
    after = MapStore(dst)
    assert after.scoped("site-a").info(kept.map_id).name == "dst's own name"
    assert len(after.scoped("site-a").list()) == 3
    after.close()


def test_a_0_1_0_file_is_copied_after_its_upgrade(tmp_path: Path) -> None:
    old = store_0_1_0(tmp_path / "old.db")
    dst = str(tmp_path / "new.db")
    assert copy_store(str(old), dst).copied == {"maps": 2, "zone_sets": 0, "plans": 0}
    maps = MapStore(dst)
    for record in maps.list():
        assert maps.load(record.map_id).content_hash() == record.map_id
    maps.close()


@pytest.mark.slow
def test_the_command_copies_refuses_a_missing_source_and_prints_no_password(
        tmp_path: Path) -> None:
    src, dst = tmp_path / "a.db", tmp_path / "b.db"
    fill(str(src))

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "trackplan.app.cli", "store", "copy",
                               *args], cwd=REPO, capture_output=True, text=True, timeout=120)

    done = run(str(src), str(dst))
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[1:] == ["maps: 9 copied, 0 already there",
                                            "zone_sets: 3 copied, 0 already there",
                                            "plans: 12 copied, 0 already there"]
    assert run(str(src), str(dst)).stdout.splitlines()[1:] == [
        "maps: 0 copied, 9 already there", "zone_sets: 0 copied, 3 already there",
        "plans: 0 copied, 12 already there"]
    missing = run(str(tmp_path / "absent.db"), str(dst))
    assert missing.returncode == 1 and "no such store file" in missing.stderr
    assert not (tmp_path / "absent.db").exists()
    # an unreachable server: the error names the URL with its password redacted
    with_password = "postgresql://trackplan:s3cr3t-pw@127.0.0.1:9/none"
    failed = run(str(src), with_password)
    assert failed.returncode == 1
    assert "s3cr3t-pw" not in failed.stderr + failed.stdout
