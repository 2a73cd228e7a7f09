"""A* against the MovingAI optimal lengths, a scipy Dijkstra oracle, and every error path."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph
from hypothesis import given, settings
from hypothesis import strategies as st

from trackplan.planner.errors import (
    DeadlineExceeded,
    GoalBlocked,
    InvalidInput,
    NoPath,
    StartBlocked,
)
from trackplan.planner.search import BYTES_PER_CELL, SearchResult, astar

SQRT2 = math.sqrt(2.0)

# 8 moves (dr, dc); a diagonal needs both orthogonal cells it passes free.
MOVES = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]


# --------------------------------------------------------------------------- oracles


def assert_legal(occ: np.ndarray, res: SearchResult, start, goal) -> None:
    """The path starts and ends where asked, stays on free cells, moves one 8-connected
    step at a time without cutting corners, and its length is the sum of its steps."""
    cells = res.cells
    assert cells.dtype == np.int64 and cells.ndim == 2 and cells.shape[1] == 2
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    h, w = occ.shape
    assert (cells[:, 0] >= 0).all() and (cells[:, 0] < h).all()
    assert (cells[:, 1] >= 0).all() and (cells[:, 1] < w).all()
    assert not occ[cells[:, 0], cells[:, 1]].any(), "path enters a blocked cell"
    steps = np.diff(cells, axis=0)
    assert (np.abs(steps).max(axis=1, initial=1) == 1).all(), "a step is not 8-connected"
    diagonal = (steps[:, 0] != 0) & (steps[:, 1] != 0)
    a = cells[:-1][diagonal]
    d = steps[diagonal]
    assert not occ[a[:, 0] + d[:, 0], a[:, 1]].any(), "diagonal cuts a corner"
    assert not occ[a[:, 0], a[:, 1] + d[:, 1]].any(), "diagonal cuts a corner"
    expected = (len(steps) - diagonal.sum()) + SQRT2 * diagonal.sum()
    assert res.length == pytest.approx(expected, rel=1e-12, abs=1e-12)


def dijkstra_oracle(occ: np.ndarray, start, cost: np.ndarray | None = None) -> np.ndarray:
    """Distances (rows, cols) from ``start`` by scipy's Dijkstra over the same move rules;
    step weight ``length * (1 + (cost[a] + cost[b]) / 2)``."""
    h, w = occ.shape
    idx = np.arange(h * w).reshape(h, w)
    c = np.zeros((h, w)) if cost is None else cost
    src, dst, wt = [], [], []
    for dr, dc in MOVES:
        r0, r1 = max(0, -dr), min(h, h - dr)
        c0, c1 = max(0, -dc), min(w, w - dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        ok = ~occ[a] & ~occ[b]
        if dr and dc:
            ok &= ~occ[r0 + dr:r1 + dr, c0:c1] & ~occ[r0:r1, c0 + dc:c1 + dc]
        step = SQRT2 if (dr and dc) else 1.0
        src.append(idx[a][ok])
        dst.append(idx[b][ok])
        wt.append(step * (1.0 + 0.5 * (c[a][ok] + c[b][ok])))
    graph = scipy.sparse.csr_matrix(
        (np.concatenate(wt), (np.concatenate(src), np.concatenate(dst))), shape=(h * w, h * w))
    dist = scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=start[0] * w + start[1])
    return dist.reshape(h, w)


def path_cost(cells: np.ndarray, cost: np.ndarray) -> float:
    steps = np.diff(cells, axis=0)
    step_len = np.where((steps != 0).all(axis=1), SQRT2, 1.0)
    ca = cost[cells[:-1, 0], cells[:-1, 1]]
    cb = cost[cells[1:, 0], cells[1:, 1]]
    return float((step_len * (1.0 + 0.5 * (ca + cb))).sum())


# --------------------------------------------------------------------------- MovingAI


def read_movingai(path: Path) -> np.ndarray:
    """Blocked mask with row 0 = the file's BOTTOM row (row = height - 1 - y)."""
    lines = path.read_text().splitlines()
    height = int(lines[1].split()[1])
    width = int(lines[2].split()[1])
    assert lines[3].strip() == "map"
    rows = [line.rstrip("\n") for line in lines[4:4 + height]]
    assert len(rows) == height and all(len(r) == width for r in rows)
    top_first = np.array([[ch not in ".GS" for ch in r] for r in rows], dtype=bool)
    return top_first[::-1].copy()


def read_scenarios(path: Path) -> list[tuple[tuple[int, int], tuple[int, int], float]]:
    rows = []
    for line in path.read_text().splitlines()[1:]:
        f = line.split("\t")
        if len(f) < 9:
            continue
        rows.append(((int(f[4]), int(f[5])), (int(f[6]), int(f[7])), float(f[8])))
    return rows


def movingai_maps() -> list[str]:
    from tests.conftest import SHARED_DATA

    folder = SHARED_DATA / "movingai"
    return sorted(p.stem for p in folder.glob("*.map")) if folder.is_dir() else ["absent"]


@pytest.mark.parametrize("name", movingai_maps())
def test_movingai_optimal_lengths(shared_data: Path, name: str) -> None:
    folder = shared_data / "movingai"
    if not (folder / f"{name}.map").is_file():
        pytest.skip(f"{folder} has no maps")
    occ = read_movingai(folder / f"{name}.map")
    scen = read_scenarios(folder / f"{name}-random-1.scen")
    assert scen, "empty scenario file"
    longest = max(range(len(scen)), key=lambda i: scen[i][2])
    sample = sorted(set(range(0, len(scen), 25)) | {longest})
    height = occ.shape[0]
    for i in sample:
        (sx, sy), (gx, gy), optimum = scen[i]
        start, goal = (height - 1 - sy, sx), (height - 1 - gy, gx)
        res = astar(occ, start, goal)
        assert res.length == pytest.approx(optimum, abs=1e-6), f"{name} row {i}"
        assert res.cost == res.length
        assert_legal(occ, res, start, goal)


def test_movingai_optimal_lengths_on_the_projects_map(project_data: Path) -> None:
    """Every row of tests/data's scenario: lengths stored from scipy's Dijkstra (generate.py)."""
    folder = project_data / "movingai"
    occ = read_movingai(folder / "tiny-32-24.map")
    scen = read_scenarios(folder / "tiny-32-24-random-1.scen")
    assert len(scen) == 40
    height = occ.shape[0]
    detours = 0
    for i, ((sx, sy), (gx, gy), optimum) in enumerate(scen):
        start, goal = (height - 1 - sy, sx), (height - 1 - gy, gx)
        res = astar(occ, start, goal)
        assert res.length == pytest.approx(optimum, abs=1e-6), f"row {i}"
        assert_legal(occ, res, start, goal)
        octile = max(abs(sx - gx), abs(sy - gy)) + (math.sqrt(2) - 1) * min(
            abs(sx - gx), abs(sy - gy))
        detours += optimum > octile + 1e-9
    assert detours >= 10  # the map's obstacles matter: most rows are not straight lines


def test_projects_movingai_lengths_match_a_fresh_oracle(project_data: Path) -> None:
    """The stored optimum is what scipy's Dijkstra gives today (the data file is not stale)."""
    folder = project_data / "movingai"
    occ = read_movingai(folder / "tiny-32-24.map")
    height = occ.shape[0]
    for (sx, sy), (gx, gy), optimum in read_scenarios(folder / "tiny-32-24-random-1.scen")[::8]:
        dist = dijkstra_oracle(occ, (height - 1 - sy, sx))
        assert dist[height - 1 - gy, gx] == pytest.approx(optimum, abs=1e-6)


# --------------------------------------------------------------------------- oracle


@st.composite
def maps_with_ends(draw, with_cost: bool = False):
    h = draw(st.integers(1, 14))
    w = draw(st.integers(1, 14))
    density = draw(st.sampled_from([0.0, 0.1, 0.25, 0.4]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    occ = rng.random((h, w)) < density
    free = np.argwhere(~occ)
    if len(free) == 0:
        occ[0, 0] = False
        free = np.argwhere(~occ)
    start = tuple(int(v) for v in free[draw(st.integers(0, len(free) - 1))])
    goal = tuple(int(v) for v in free[draw(st.integers(0, len(free) - 1))])
    cost = rng.random((h, w)) * draw(st.sampled_from([0.5, 3.0, 50.0])) if with_cost else None
    return occ, start, goal, cost


@settings(max_examples=150, deadline=None)
@given(maps_with_ends())
def test_lengths_match_dijkstra(case) -> None:
    occ, start, goal, _ = case
    dist = dijkstra_oracle(occ, start)
    if np.isinf(dist[goal]):
        with pytest.raises(NoPath):
            astar(occ, start, goal)
        return
    res = astar(occ, start, goal)
    assert res.length == pytest.approx(dist[goal], rel=1e-12, abs=1e-12)
    assert res.cost == res.length
    assert_legal(occ, res, start, goal)


@settings(max_examples=150, deadline=None)
@given(maps_with_ends(with_cost=True))
def test_weighted_cost_matches_dijkstra(case) -> None:
    occ, start, goal, cost = case
    dist = dijkstra_oracle(occ, start, cost)
    if np.isinf(dist[goal]):
        with pytest.raises(NoPath):
            astar(occ, start, goal, cost=cost)
        return
    res = astar(occ, start, goal, cost=cost)
    assert res.cost == pytest.approx(dist[goal], rel=1e-9, abs=1e-12)
    assert res.cost == pytest.approx(path_cost(res.cells, cost), rel=1e-9, abs=1e-12)
    assert_legal(occ, res, start, goal)
    # float32 costs take the same path through the compiled kernel.
    res32 = astar(occ, start, goal, cost=cost.astype(np.float32))
    assert res32.cost == pytest.approx(path_cost(res32.cells, cost.astype(np.float32)), rel=1e-5)


# --------------------------------------------------------------------------- behaviour


def test_empty_grid_ties_go_toward_the_goal() -> None:
    # On an empty grid every cell of the optimal parallelogram has the same f; preferring
    # the larger g walks straight down it, expanding exactly the path's cells.
    occ = np.zeros((60, 90), dtype=bool)
    for goal in [(0, 89), (20, 89), (59, 89), (59, 0), (37, 41)]:
        res = astar(occ, (0, 0), goal)
        dr, dc = abs(goal[0]), abs(goal[1])
        assert res.length == pytest.approx(abs(dr - dc) + SQRT2 * min(dr, dc), rel=1e-12)
        assert res.expansions == len(res.cells) - 1


def test_wall_with_one_gap_has_the_known_detour() -> None:
    # A wall in column 5 with a gap in row 9 only. The gap's corners cannot be cut, so the
    # path is (0,0) -> (9,4): 5 + 4 sqrt2, two straight steps through (9,5) to (9,6), and
    # (9,6) -> (0,10): 5 + 4 sqrt2.
    occ = np.zeros((10, 11), dtype=bool)
    occ[:9, 5] = True
    res = astar(occ, (0, 0), (0, 10))
    assert res.length == pytest.approx(12 + 8 * SQRT2, rel=1e-12)
    assert_legal(occ, res, (0, 0), (0, 10))
    assert [9, 5] in res.cells.tolist()


def test_start_equals_goal() -> None:
    occ = np.zeros((3, 3), dtype=bool)
    res = astar(occ, (1, 1), (1, 1))
    assert res.cells.tolist() == [[1, 1]]
    assert res.length == 0.0 and res.cost == 0.0 and res.expansions == 0
    assert astar(occ, (1, 1), (1, 1), max_expansions=0).length == 0.0


def test_deterministic() -> None:
    rng = np.random.default_rng(7)
    occ = rng.random((80, 80)) < 0.3
    occ[0, 0] = False
    dist = dijkstra_oracle(occ, (0, 0))
    goal = tuple(int(v) for v in np.unravel_index(np.argmax(np.where(np.isinf(dist), -1, dist)),
                                                   dist.shape))
    a = astar(occ, (0, 0), goal)
    b = astar(occ.copy(), (0, 0), goal)
    assert a.length == pytest.approx(dist[goal], rel=1e-12) and a.length > 20
    assert np.array_equal(a.cells, b.cells) and a.expansions == b.expansions


def test_accepts_non_bool_and_non_contiguous_arrays() -> None:
    occ = np.zeros((20, 30), dtype=np.uint8)
    occ[5:15, 10] = 1
    a = astar(occ, (10, 0), (10, 29))
    b = astar(np.asfortranarray(occ.astype(bool)), (10, 0), (10, 29))
    c = astar(occ.T.copy().T, (10, 0), (10, 29))
    assert a.length == b.length == c.length
    assert_legal(occ.astype(bool), a, (10, 0), (10, 29))


def test_max_expansions_boundary() -> None:
    occ = np.zeros((30, 30), dtype=bool)
    occ[3:27, 15] = True
    full = astar(occ, (15, 0), (15, 29))
    assert astar(occ, (15, 0), (15, 29), max_expansions=full.expansions).length == full.length
    with pytest.raises(DeadlineExceeded, match="max_expansions = 10") as err:
        astar(occ, (15, 0), (15, 29), max_expansions=10)
    assert err.value.field == "max_expansions"
    with pytest.raises(DeadlineExceeded):
        astar(occ, (15, 0), (15, 29), max_expansions=full.expansions - 1)


def test_memory_per_cell_within_budget() -> None:
    # Measured, not declared: numpy reports its allocations to tracemalloc.
    occ = np.zeros((400, 500), dtype=bool)
    occ[50:350, 250] = True
    astar(occ, (200, 0), (200, 499))  # compile / load outside the measurement
    tracemalloc.start()
    try:
        astar(occ, (200, 0), (200, 499))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert BYTES_PER_CELL <= 32
    assert peak / occ.size <= 32
    assert peak / occ.size >= BYTES_PER_CELL  # the accounting covers what is allocated


@pytest.mark.parametrize("seed", range(6))
def test_larger_random_maps_match_dijkstra(seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = rng.integers(40, 90, 2)
    occ = rng.random((h, w)) < rng.choice([0.2, 0.3, 0.4])
    cost = rng.random((h, w)) * 2.0 if seed % 2 else None
    occ[0, 0] = False
    dist = dijkstra_oracle(occ, (0, 0), cost)
    reachable = np.argwhere(np.isfinite(dist))
    for goal in reachable[rng.choice(len(reachable), size=min(15, len(reachable)))]:
        goal = tuple(int(v) for v in goal)
        res = astar(occ, (0, 0), goal, cost=cost)
        assert res.cost == pytest.approx(dist[goal], rel=1e-9, abs=1e-12)
        assert_legal(occ, res, (0, 0), goal)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("start", "goal", "kind", "text"),
    [
        ((-1, 0), (4, 4), StartBlocked, "start (row, col) = (-1, 0) is outside the 5x6 array"),
        ((0, 6), (4, 4), StartBlocked, "start (row, col) = (0, 6) is outside"),
        ((2, 2), (4, 4), StartBlocked, "start (row, col) = (2, 2) is on a blocked cell"),
        ((0, 0), (5, 0), GoalBlocked, "goal (row, col) = (5, 0) is outside the 5x6 array"),
        ((0, 0), (2, 3), GoalBlocked, "goal (row, col) = (2, 3) is on a blocked cell"),
    ],
)
def test_blocked_endpoints_name_the_cell(start, goal, kind, text) -> None:
    occ = np.zeros((5, 6), dtype=bool)
    occ[2, 1:5] = True
    with pytest.raises(kind) as err:
        astar(occ, start, goal)
    assert text in str(err.value)
    assert err.value.field == ("start" if kind is StartBlocked else "goal")
    cell = start if kind is StartBlocked else goal
    free = np.argwhere(~occ)
    expected = np.sqrt(((free - np.asarray(cell)) ** 2).sum(axis=1)).min()
    assert err.value.nearest_free == pytest.approx(expected)
    assert f"{expected:.2f} cells away" in str(err.value)
    assert (err.value.x, err.value.y) == (cell[1], cell[0])


def test_all_blocked_has_no_nearest_free() -> None:
    with pytest.raises(StartBlocked) as err:
        astar(np.ones((3, 3), dtype=bool), (0, 0), (2, 2))
    assert err.value.nearest_free is None and "nearest" not in str(err.value)


def test_unreachable_goal_raises_no_path() -> None:
    occ = np.zeros((7, 7), dtype=bool)
    occ[2:5, 2:5] = True
    occ[3, 3] = False  # a free cell walled in
    with pytest.raises(NoPath, match=r"no path from \(row, col\) = \(0, 0\) to \(3, 3\)"):
        astar(occ, (0, 0), (3, 3))
    # Diagonal gaps do not connect: a corner-only opening is closed.
    occ = np.zeros((4, 4), dtype=bool)
    occ[0, 1] = occ[1, 0] = True
    with pytest.raises(NoPath):
        astar(occ, (0, 0), (3, 3))


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        (dict(occupied=np.zeros(5, dtype=bool)), "occupied must be a non-empty 2-D array"),
        (dict(occupied=np.zeros((0, 3), dtype=bool)), "occupied must be a non-empty 2-D array"),
        (dict(start=(0.5, 1)), "start must be a (row, col) pair of ints"),
        (dict(goal=(1, 2, 3)), "goal must be a (row, col) pair of ints"),
        (dict(cost=np.zeros((3, 3))), "cost has shape (3, 3), the grid (4, 4)"),
        (dict(cost=np.full((4, 4), -1.0)), "cost must be finite and >= 0"),
        (dict(cost=np.full((4, 4), np.nan)), "cost must be finite and >= 0"),
        (dict(max_expansions=-1), "max_expansions must be an int >= 0"),
        (dict(max_expansions=2.5), "max_expansions must be an int >= 0"),
    ],
)
def test_invalid_arguments_name_the_input(kwargs, text) -> None:
    args = dict(occupied=np.zeros((4, 4), dtype=bool), start=(0, 0), goal=(3, 3))
    args.update(kwargs)
    occupied = args.pop("occupied")
    start = args.pop("start")
    goal = args.pop("goal")
    with pytest.raises(InvalidInput) as err:
        astar(occupied, start, goal, **args)
    assert text in str(err.value)


def test_segment_memo_searches_each_segment_once_with_the_same_answer() -> None:
    from trackplan.planner import search

    rng = np.random.default_rng(3)
    occ = rng.random((60, 60)) < 0.15
    occ[0, 0] = occ[59, 59] = occ[0, 59] = False
    calls = []
    memo = search.SegmentMemo()
    real = search.astar
    try:
        search.astar = lambda *a, **k: calls.append(a[1:3]) or real(*a, **k)
        first = memo.astar(occ, (0, 0), (59, 59))
        again = memo.astar(occ, (0, 0), (59, 59))
        other = memo.astar(occ, (0, 0), (0, 59))
        # another array, even with the same cells, is another search
        memo.astar(occ.copy(), (0, 0), (59, 59))
    finally:
        search.astar = real
    assert calls == [((0, 0), (59, 59)), ((0, 0), (0, 59)), ((0, 0), (59, 59))]
    assert again is first
    fresh = astar(occ, (0, 0), (59, 59))
    assert first.length == fresh.length and np.array_equal(first.cells, fresh.cells)
    assert other.length == astar(occ, (0, 0), (0, 59)).length
    # a budget below what the kept search needed fails as the search itself would
    with pytest.raises(DeadlineExceeded):
        memo.astar(occ, (0, 0), (59, 59), max_expansions=first.expansions - 1)
    assert memo.astar(occ, (0, 0), (59, 59), max_expansions=first.expansions) is first
