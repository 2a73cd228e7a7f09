"""planner.costmap: exact square distances, the lethal band, clearance_at and the cost band
against brute-force and scipy oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import distance_transform_edt

from trackplan.planner.costmap import DEFAULT_BAND, Costmap, inflate, inflate_grid
from trackplan.planner.errors import InvalidInput, MapError
from trackplan.planner.maps import OccupancyGrid


def squares(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) of every blocked cell, plus the ring just outside the map (outside counts
    as blocked)."""
    rows, cols = blocked.shape
    padded = np.ones((rows + 2, cols + 2), bool)
    padded[1:-1, 1:-1] = blocked
    qr, qc = np.nonzero(padded)
    return qr - 1, qc - 1


def brute_point_distance(blocked: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Oracle: min over all blocked squares [qc, qc+1] x [qr, qr+1] of the Euclidean distance
    from (u, v) (grid cell units), by enumeration."""
    qr, qc = squares(blocked)
    u, v = uv[:, :1], uv[:, 1:]
    gu = np.maximum(np.maximum(qc - u, u - (qc + 1)), 0.0)
    gv = np.maximum(np.maximum(qr - v, v - (qr + 1)), 0.0)
    return np.sqrt(gu**2 + gv**2).min(axis=1)


def brute_centre_distance(blocked: np.ndarray) -> np.ndarray:
    rows, cols = blocked.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    uv = np.column_stack([cc.ravel() + 0.5, rr.ravel() + 0.5])
    return brute_point_distance(blocked, uv).reshape(rows, cols)


def to_world(uv: np.ndarray, res: float, origin) -> np.ndarray:
    ox, oy, yaw = origin
    x, y = uv[:, 0] * res, uv[:, 1] * res
    return np.column_stack(
        [ox + math.cos(yaw) * x - math.sin(yaw) * y, oy + math.sin(yaw) * x + math.cos(yaw) * y]
    )


@st.composite
def sparse_maps(draw):
    rows, cols = draw(st.integers(1, 20)), draw(st.integers(1, 20))
    density = draw(st.sampled_from([0.0, 0.02, 0.1, 0.3, 0.7]))
    seed = draw(st.integers(0, 2**32 - 1))
    return np.random.default_rng(seed).random((rows, cols)) < density


@settings(max_examples=80, deadline=None)
@given(blocked=sparse_maps(), res=st.sampled_from([1.0, 0.05, 0.3]))
def test_distance_matches_brute_force(blocked, res):
    cm = inflate(blocked, res, 0.0)
    assert cm.distance.dtype == np.float32 and cm.distance.shape == blocked.shape
    np.testing.assert_allclose(
        cm.distance, brute_centre_distance(blocked) * res, rtol=1e-6, atol=1e-7
    )
    assert np.all(cm.distance[blocked] == 0)


def test_distance_matches_scipy_edt_on_a_half_cell_lattice():
    """A second, scipy-based oracle: on the lattice of cell corners and centres (spacing 1/2
    cell) the nearest point of a closed square with corners on the lattice is a lattice point,
    so the EDT of the lattice gives exact centre-to-square distances."""
    rng = np.random.default_rng(7)
    blocked = rng.random((70, 90)) < 0.04
    rows, cols = blocked.shape
    padded = np.ones((rows + 2, cols + 2), bool)
    padded[1:-1, 1:-1] = blocked
    lattice = np.zeros((2 * (rows + 2) + 1, 2 * (cols + 2) + 1), bool)
    for dr in range(3):
        for dc in range(3):
            lattice[dr : dr + 2 * (rows + 2) : 2, dc : dc + 2 * (cols + 2) : 2] |= padded
    edt = distance_transform_edt(~lattice) / 2.0  # in cells
    centres = edt[3 : 2 * rows + 3 : 2, 3 : 2 * cols + 3 : 2]
    cm = inflate(blocked, 0.1, 0.0)
    np.testing.assert_allclose(cm.distance, centres * 0.1, rtol=1e-6, atol=1e-7)


@settings(max_examples=80, deadline=None)
@given(
    blocked=sparse_maps(),
    radius_cells=st.floats(0.0, 6.0),
    res=st.sampled_from([1.0, 0.05]),
)
def test_lethal_band_matches_brute_force(blocked, radius_cells, res):
    exact = brute_centre_distance(blocked)
    # Stay clear of exact ties (distance == radius), which float rounding may decide either way.
    if np.any(np.abs(exact - radius_cells) < 1e-9):
        radius_cells += 1e-6
    radius = radius_cells * res
    cm = inflate(blocked, res, radius)
    np.testing.assert_array_equal(cm.lethal, blocked | (exact < radius_cells))
    assert cm.lethal.dtype == bool


@settings(max_examples=60, deadline=None)
@given(
    blocked=sparse_maps(),
    origin=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi)),
    res=st.sampled_from([1.0, 0.05, 0.25]),
    seed=st.integers(0, 2**32 - 1),
)
def test_clearance_at_matches_brute_force(blocked, origin, res, seed):
    rows, cols = blocked.shape
    rng = np.random.default_rng(seed)
    # Points inside the map and a margin around it.
    uv = np.column_stack([rng.uniform(-1, cols + 1, 300), rng.uniform(-1, rows + 1, 300)])
    xy = to_world(uv, res, origin)
    cm = inflate(blocked, res, 0.0, origin=origin)
    got = cm.clearance_at(xy)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < cols) & (uv[:, 1] >= 0) & (uv[:, 1] < rows)
    expect = np.where(inside, brute_point_distance(blocked, uv), 0.0) * res
    # Rounding of the world -> grid transform of coordinates up to ~100 m.
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-9 * max(1.0, 100 / res) * res)


@settings(max_examples=40, deadline=None)
@given(blocked=sparse_maps(), cap_cells=st.floats(0.0, 12.0), seed=st.integers(0, 2**32 - 1))
def test_capped_clearance_is_the_brute_force_distance_below_the_cap(blocked, cap_cells, seed):
    # With a cap the answer is min(distance, cap): the brute-force distance wherever that is
    # below the cap, the cap elsewhere (outside the map 0, as without one).
    rows, cols = blocked.shape
    res = 0.05
    rng = np.random.default_rng(seed)
    uv = np.column_stack([rng.uniform(-1, cols + 1, 300), rng.uniform(-1, rows + 1, 300)])
    cm = inflate(blocked, res, 0.0)
    got = cm.clearance_at(to_world(uv, res, (0.0, 0.0, 0.0)), cap=cap_cells * res)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < cols) & (uv[:, 1] >= 0) & (uv[:, 1] < rows)
    exact = np.where(inside, brute_point_distance(blocked, uv), 0.0) * res
    np.testing.assert_allclose(got, np.minimum(exact, cap_cells * res), rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(blocked=sparse_maps(), radius_cells=st.floats(0.0, 5.0), yaw=st.floats(-math.pi, math.pi))
def test_lethal_iff_centre_clearance_below_radius(blocked, radius_cells, yaw):
    exact = brute_centre_distance(blocked)
    if np.any(np.abs(exact - radius_cells) < 1e-6):
        radius_cells += 1e-4
    res, origin = 0.05, (3.0, -2.0, yaw)
    cm = inflate(blocked, res, radius_cells * res, origin=origin)
    grid = OccupancyGrid(blocked, res, origin)
    rr, cc = np.mgrid[0 : blocked.shape[0], 0 : blocked.shape[1]]
    centres = grid.cell_to_world(np.column_stack([rr.ravel(), cc.ravel()]))
    clearance = cm.clearance_at(centres).reshape(blocked.shape)
    np.testing.assert_allclose(clearance, cm.distance, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(cm.lethal, blocked | (clearance < cm.radius))
    # The robot disc at a non-lethal centre touches no blocked square: sample its rim.
    free = np.argwhere(~cm.lethal)[:20]
    if len(free) and cm.radius > 0:
        ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        rim = np.column_stack([np.cos(ang), np.sin(ang)]) * cm.radius * (1 - 1e-9)
        for r, c in free:
            ctr = grid.cell_to_world([[r, c]])[0]
            assert np.all(cm.clearance_at(ctr + rim) > 0)


def test_outside_and_blocked_points_have_zero_clearance():
    blocked = np.zeros((5, 6), bool)
    blocked[2, 3] = True
    cm = inflate(blocked, 0.5, 0.0, origin=(1.0, 1.0, 0.0))
    pts = np.array([[0.9, 2.0], [4.1, 2.0], [2.0, 0.99], [2.0, 3.51], [1.0 + 3.7 * 0.5, 2.3]])
    np.testing.assert_array_equal(cm.clearance_at(pts), [0, 0, 0, 0, 0])
    assert cm.clearance_at(np.zeros((0, 2))).shape == (0,)
    # A single (2,) point works too; centre of the empty 3x3 map is 1 cell from the edge.
    empty = inflate(np.zeros((3, 3), bool), 0.2, 0.0)
    np.testing.assert_allclose(empty.clearance_at([0.3, 0.3]), [0.3], atol=1e-12)
    np.testing.assert_allclose(empty.distance[1, 1], 0.3, rtol=1e-6)


def test_radius_zero_is_blocked_exactly():
    rng = np.random.default_rng(3)
    blocked = rng.random((40, 30)) < 0.2
    cm = inflate(blocked, 0.05, 0.0)
    np.testing.assert_array_equal(cm.lethal, blocked)
    assert cm.radius == 0.0


def test_cost_band_law_and_monotone_decay():
    rng = np.random.default_rng(5)
    blocked = rng.random((100, 120)) < 0.004
    res, radius, band, k = 0.05, 0.1, 0.35, 4.0
    cm = inflate(blocked, res, radius, inflation_radius=band, cost_scaling=k)
    d = brute_centre_distance(blocked) * res
    in_band = ~cm.lethal & (d <= band)
    assert in_band.any() and (~cm.lethal & ~in_band).any()
    np.testing.assert_allclose(cm.cost[in_band], np.exp(-k * (d[in_band] - radius)), rtol=1e-5)
    assert np.all(cm.cost[in_band] > 0) and np.all(cm.cost <= 1)
    assert np.all(cm.cost[cm.lethal] == 0)
    assert np.all(cm.cost[~cm.lethal & (d > band + 1e-6)] == 0)
    assert cm.cost.dtype == np.float32
    # Monotone: sorted by distance, the cost of the non-lethal cells never increases.
    order = np.argsort(cm.distance[~cm.lethal], kind="stable")
    costs = cm.cost[~cm.lethal][order]
    assert np.all(np.diff(costs) <= 0)


def test_default_band_and_no_band():
    blocked = np.zeros((41, 41), bool)
    blocked[20, 20] = True
    cm = inflate(blocked, 0.1, 0.1)
    assert cm.inflation_radius == pytest.approx(0.1 + DEFAULT_BAND)
    far = cm.distance > 0.1 + DEFAULT_BAND + 1e-6
    assert far.any() and np.all(cm.cost[far] == 0)
    near = ~far & ~cm.lethal
    assert near.any() and np.all(cm.cost[near] > 0)
    none = inflate(blocked, 0.1, 0.1, inflation_radius=0.1)
    assert np.all(none.cost[none.distance > 0.1 + 1e-6] == 0)


def test_nearest_free_matches_brute_force():
    rng = np.random.default_rng(11)
    blocked = rng.random((50, 40)) < 0.25
    blocked[10:30, 5:35] = True  # a big block so some cells are deep inside
    cm = inflate(blocked, 0.05, 0.1)
    free = np.argwhere(~cm.lethal)
    for cell in [(20, 20), (0, 0), (49, 39), (15, 6), (-5, 20), (60, 45)]:
        (r, c), dist = cm.nearest_free(cell)
        assert not cm.lethal[r, c]
        d = np.hypot(free[:, 0] - cell[0], free[:, 1] - cell[1]).min() * 0.05
        assert dist == pytest.approx(d, rel=1e-12)
        assert math.hypot(r - cell[0], c - cell[1]) * 0.05 == pytest.approx(dist, rel=1e-12)
    (r, c), dist = cm.nearest_free(tuple(free[0]))
    assert (r, c) == tuple(free[0]) and dist == 0.0


def test_nearest_free_when_all_lethal_names_radius():
    cm = inflate(np.zeros((4, 4), bool), 0.1, 0.25)  # the map edge inflates everything
    assert cm.lethal.all()
    with pytest.raises(MapError, match=r"no free cell.*0\.25 m"):
        cm.nearest_free((1, 1))


def test_edge_counts_as_blocked():
    cm = inflate(np.zeros((10, 10), bool), 1.0, 1.2)
    # Centres 0.5 cell from the edge, 1.5 cells from it... only the outer ring is lethal.
    expect = np.ones((10, 10), bool)
    expect[1:-1, 1:-1] = False
    np.testing.assert_array_equal(cm.lethal, expect)


def test_costmap_without_tables_computes_them():
    rng = np.random.default_rng(2)
    blocked = rng.random((15, 12)) < 0.2
    full = inflate(blocked, 0.1, 0.0)
    bare = Costmap(
        lethal=full.lethal,
        cost=full.cost,
        distance=full.distance,
        resolution=0.1,
        origin=(0.0, 0.0, 0.0),
        radius=0.0,
    )
    pts = rng.uniform(0, 1.2, (200, 2))
    np.testing.assert_array_equal(bare.clearance_at(pts), full.clearance_at(pts))


def test_inflate_grid_on_the_projects_ros_map(project_data):
    grid = OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / "corridor.yaml")
    cm = inflate_grid(grid, 0.1)
    assert cm.shape == grid.shape and cm.origin == grid.origin
    ((r, c),) = grid.world_to_cell([[1.025, 0.025]])  # the splitting wall
    assert cm.lethal[r, c]
    ((r, c),) = grid.world_to_cell([[0.375, 0.025]])  # open floor
    assert not grid.blocked()[r, c]
    d = brute_point_distance(grid.blocked(), np.array([[c + 0.5, r + 0.5]]))[0] * 0.05
    assert d > 0.3
    assert not cm.lethal[r, c]
    assert cm.distance[r, c] == pytest.approx(d, rel=1e-6)
    assert np.all(cm.lethal[grid.blocked()])  # blocked implies lethal


def test_inflate_grid_and_ros_map(shared_data):
    grid = OccupancyGrid.from_ros_yaml(shared_data / "rosmaps/nav2_depot/depot.yaml")
    cm = inflate_grid(grid, 0.3)
    assert cm.shape == grid.shape and cm.origin == grid.origin
    ((r, c),) = grid.world_to_cell([[20.625, 6.175]])  # a wall pixel
    assert cm.lethal[r, c]
    # Open floor (image pixel (149, 156) is 254); its clearance against every blocked square.
    ((r, c),) = grid.world_to_cell([[7.825, 7.875]])
    assert not grid.blocked()[r, c]
    d = brute_point_distance(grid.blocked(), np.array([[c + 0.5, r + 0.5]]))[0] * 0.05
    assert d > 1.0
    assert not cm.lethal[r, c]
    assert cm.distance[r, c] == pytest.approx(d, rel=1e-6)
    assert cm.col_nearest.dtype == np.int32
    assert np.all(cm.lethal[grid.blocked()])  # blocked implies lethal


def test_unknown_is_free_flag():
    grid = OccupancyGrid.from_rows(["..?..", "....."], 1.0)
    assert inflate_grid(grid, 0.0).lethal[1, 2]
    assert not inflate_grid(grid, 0.0, unknown_is_free=True).lethal[1, 2]


@pytest.mark.parametrize(
    "kwargs, exc, needle, field",
    [
        (dict(radius=-0.1), InvalidInput, "radius", "robot.radius"),
        (dict(radius=float("nan")), InvalidInput, "radius", "robot.radius"),
        (
            dict(radius=0.3, inflation_radius=0.2),
            InvalidInput,
            "inflation_radius 0.2",
            "options.inflation_radius",
        ),
        (dict(cost_scaling=0.0), InvalidInput, "cost_scaling", "options.cost_scaling"),
        (dict(cost_scaling=-1.0), InvalidInput, "cost_scaling", "options.cost_scaling"),
        (dict(resolution=0.0), MapError, "resolution", "resolution"),
        (dict(blocked=np.zeros((3, 3))), MapError, "bool", "map"),
        (dict(blocked=np.zeros(3, bool)), MapError, "2-D", "map"),
        (dict(origin=(0.0, 0.0)), MapError, "origin", "origin"),
    ],
)
def test_inflate_errors_named(kwargs, exc, needle, field):
    args = dict(blocked=np.zeros((3, 3), bool), resolution=0.1, radius=0.0)
    args.update(kwargs)
    blocked, res, radius = args.pop("blocked"), args.pop("resolution"), args.pop("radius")
    with pytest.raises(exc) as info:
        inflate(blocked, res, radius, **args)
    assert needle in str(info.value)
    assert info.value.field == field


def test_clearance_at_rejects_bad_points():
    cm = inflate(np.zeros((2, 2), bool), 1.0, 0.0)
    with pytest.raises(InvalidInput, match="non-finite"):
        cm.clearance_at([[np.inf, 0.0]])
    with pytest.raises(InvalidInput, match="shape"):
        cm.clearance_at(np.zeros((2, 3)))
