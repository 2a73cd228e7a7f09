"""Footprints: validation, radii, and the exact and swept collision checks.

The oracle is brute force and independent of the module's row sweep: the polygon's area and
boundary are sampled densely (a grid of points kept by a winding-number test, and points along
every edge), the samples are placed at the pose and mapped to the cells they fall in. A sample
in a blocked cell (or off the map) is a real collision, so every pose the oracle flags must
be flagged by the check; and every point of the polygon is within delta (per axis) of a sample,
delta the sample spacing, so a pose the check flags must be flagged by the oracle once each
sample also claims the cells within delta of it. The check is sandwiched between the two.
"""

import dataclasses
import math
import time
import zlib

import numpy as np
import pytest

from trackplan.planner.errors import InvalidInput
from trackplan.planner.footprint import (
    MAX_VERTICES,
    BlockedGrid,
    Footprint,
    check_poses,
    check_trajectory,
    check_turn,
    colliding_poses,
    make_footprint,
    motion_steps,
    rectangle_footprint,
)
from trackplan.planner.maps import OccupancyGrid

# -- the oracle --------------------------------------------------------------------------


def winding_inside(vertices: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points strictly inside the polygon by the winding number (sum of signed angles)."""
    rel = vertices[None, :, :] - pts[:, None, :]
    ang = np.arctan2(rel[..., 1], rel[..., 0])
    turn = np.diff(np.concatenate([ang, ang[:, :1]], axis=1), axis=1)
    turn = (turn + np.pi) % (2 * np.pi) - np.pi
    return np.abs(turn.sum(axis=1)) > np.pi


def boundary_samples(vertices: np.ndarray, spacing: float) -> np.ndarray:
    """(m, 2) points along every edge at <= spacing, vertices included."""
    pts = []
    k = len(vertices)
    for i in range(k):
        a, b = vertices[i], vertices[(i + 1) % k]
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        f = np.arange(n)[:, None] / n
        pts.append(a + f * (b - a))
    return np.concatenate(pts)


def polygon_samples(vertices: np.ndarray, spacing: float) -> np.ndarray:
    """(m, 2) robot-frame points: the boundary at <= spacing and a grid of the given spacing
    over the bounding box, kept where inside."""
    pts = [boundary_samples(vertices, spacing)]
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    gx = np.arange(lo[0] - spacing / 2, hi[0] + spacing, spacing)
    gy = np.arange(lo[1] - spacing / 2, hi[1] + spacing, spacing)
    grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    pts.append(grid[winding_inside(vertices, grid)])
    return np.concatenate(pts)


def oracle_hits(samples: np.ndarray, pose, occ: np.ndarray, res: float, origin,
                grow: float) -> bool:
    """Whether a sample at ``pose`` lies in (or within ``grow`` cells per axis of) a blocked
    cell or outside the map."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    wx = x + c * samples[:, 0] - s * samples[:, 1]
    wy = y + s * samples[:, 0] + c * samples[:, 1]
    ox, oy, yaw = origin
    cy, sy = math.cos(yaw), math.sin(yaw)
    u = (cy * (wx - ox) + sy * (wy - oy)) / res
    v = (-sy * (wx - ox) + cy * (wy - oy)) / res
    rows, cols = occ.shape
    width = int(math.ceil(2 * grow)) + 1
    u0, v0 = np.floor(u - grow).astype(int), np.floor(v - grow).astype(int)
    u1, v1 = np.floor(u + grow).astype(int), np.floor(v + grow).astype(int)
    for du in range(width):
        for dv in range(width):
            cu, cv = u0 + du, v0 + dv
            use = (cu <= u1) & (cv <= v1)
            outside = (cu < 0) | (cu >= cols) | (cv < 0) | (cv >= rows)
            if np.any(use & outside):
                return True
            inside = use & ~outside
            if np.any(occ[cv[inside], cu[inside]]):
                return True
    return False


def random_map(rng, rows=40, cols=50, density=0.003, yaw=0.0):
    occ = rng.random((rows, cols)) < density
    for _ in range(3):
        r, c = rng.integers(0, rows - 4), rng.integers(0, cols - 6)
        occ[r:r + rng.integers(1, 4), c:c + rng.integers(1, 6)] = True
    origin = (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)), yaw)
    return occ, origin


def star_polygon(rng, k, r_lo, r_hi):
    """A random non-convex polygon, star-shaped about the origin (so simple, origin inside)."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    ang += np.linspace(0, 0.2, k)  # no two angles equal
    r = rng.uniform(r_lo, r_hi, k)
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


FOOTPRINTS = {
    "rectangle": [(0.3, 0.2), (-0.3, 0.2), (-0.3, -0.2), (0.3, -0.2)],
    "offset rectangle": [(0.45, 0.15), (-0.15, 0.15), (-0.15, -0.15), (0.45, -0.15)],
    "L shape": [(0.3, -0.2), (0.3, 0.05), (0.05, 0.05), (0.05, 0.25), (-0.2, 0.25),
                (-0.2, -0.2)],
    "triangle": [(0.35, 0.0), (-0.1, 0.2), (-0.1, -0.2)],
}


def world_to_robot_map(rng, occ, res, origin, n):
    rows, cols = occ.shape
    ox, oy, yaw = origin
    u = rng.uniform(0, cols, n) * res
    v = rng.uniform(0, rows, n) * res
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack([ox + c * u - s * v, oy + s * u + c * v,
                            rng.uniform(-4, 4, n)])


@pytest.mark.parametrize("name", [*FOOTPRINTS, "star", "star yawed map"])
def test_pose_check_is_sandwiched_by_the_oracle(name):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    res = 0.05
    yaw = 0.7 if name == "star yawed map" else 0.0
    occ, origin = random_map(rng, yaw=yaw)
    pts = FOOTPRINTS.get(name)
    fp = make_footprint(pts if pts is not None else star_polygon(rng, 9, 0.1, 0.35))
    delta = res / 16
    samples = polygon_samples(fp.vertices, delta)
    grid = BlockedGrid.build(occ, res, origin)
    poses = world_to_robot_map(rng, occ, res, origin, 150)
    got = colliding_poses(fp, poses, grid)
    strict = np.array([oracle_hits(samples, p, occ, res, origin, 0.0) for p in poses])
    loose = np.array([oracle_hits(samples, p, occ, res, origin, 1.01 * delta / res)
                      for p in poses])
    assert np.all(got[strict]), np.flatnonzero(strict & ~got)
    assert not np.any(got & ~loose), np.flatnonzero(got & ~loose)
    assert 10 < strict.sum() < 140  # the sample exercises both answers
    first = np.flatnonzero(got)
    assert check_poses(fp, poses, grid) == (int(first[0]) if first.size else -1)


@pytest.mark.parametrize("pad_cells", [0.25, 1.6])
def test_padded_cells_are_sandwiched_by_the_oracle(pad_cells):
    rng = np.random.default_rng(7)
    res = 0.05
    occ, origin = random_map(rng, density=0.002)
    fp = make_footprint(FOOTPRINTS["L shape"])
    delta = res / 16
    samples = polygon_samples(fp.vertices, delta)
    grid = BlockedGrid.build(occ, res, origin)
    poses = world_to_robot_map(rng, occ, res, origin, 120)
    got = colliding_poses(fp, poses, grid, pad=pad_cells * res)
    strict = np.array([oracle_hits(samples, p, occ, res, origin, pad_cells) for p in poses])
    loose = np.array([oracle_hits(samples, p, occ, res, origin, pad_cells + 1.01 * delta / res)
                      for p in poses])
    assert np.all(got[strict])
    assert not np.any(got & ~loose)
    # growing the cells only adds collisions
    assert np.all(got[colliding_poses(fp, poses, grid)])


def test_touching_collides_and_a_hair_away_does_not():
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 20] = True  # x in [1.0, 1.05], y in [1.0, 1.05]
    grid = BlockedGrid.build(occ, 0.05, (0.0, 0.0, 0.0))
    fp = rectangle_footprint(0.6, 0.4)
    assert check_poses(fp, [(0.7, 1.02, 0.0)], grid) == 0  # front edge on the cell's side
    assert check_poses(fp, [(0.7 - 1e-9, 1.02, 0.0)], grid) == -1
    assert check_poses(fp, [(1.02, 1.02, 0.0)], grid) == 0  # the cell inside the footprint
    # the map's edge: the outside counts as blocked
    assert check_poses(fp, [(0.3, 1.0, 0.0)], grid) == 0
    assert check_poses(fp, [(0.3 + 1e-9, 1.0, 0.0)], grid) == -1


def test_cell_inside_a_big_footprint_is_found():
    # no edge comes near the blocked cell: only the centre test can see it
    occ = np.zeros((100, 100), dtype=bool)
    occ[30, 30] = True  # x, y in [1.5, 1.55]
    grid = BlockedGrid.build(occ, 0.05, (0.0, 0.0, 0.0))
    fp = rectangle_footprint(2.0, 1.6)
    assert check_poses(fp, [(1.52, 1.52, 0.3)], grid) == 0
    notch = make_footprint([(1, -0.8), (1, 0.8), (-1, 0.8), (-1, 0.1), (-0.3, 0.1),
                            (-0.3, -0.1), (-1, -0.1), (-1, -0.8)])
    # the cell sits in the notch at the back of this C shape: free; shifted into the body: hit
    assert check_poses(notch, [(1.525 + 0.65, 1.525, 0.0)], grid) == -1
    assert check_poses(notch, [(1.525 + 0.65, 1.525 + 0.3, 0.0)], grid) == 0


def test_occupancy_grid_and_unknown_cells():
    grid = OccupancyGrid.from_rows(["........", "...?....", "........", "........"],
                                   resolution=0.5, origin=(0.0, 0.0, 0.0))
    fp = rectangle_footprint(0.4, 0.4)
    pose = [(1.75, 1.25, 0.0)]  # the unknown cell is row 2 (from the bottom), col 3
    assert check_poses(fp, pose, BlockedGrid.from_occupancy(grid)) == 0
    assert check_poses(fp, pose, BlockedGrid.from_occupancy(grid, unknown_is_free=True)) == -1


# -- motion: sampled arcs against the spacing rule ----------------------------------------


def unicycle_poses(pose0, controls, dt):
    """Exact unicycle integration of piecewise-constant (v, omega) over steps of dt."""
    out = [pose0]
    x, y, th = pose0
    for v, w in controls:
        if abs(w) < 1e-12:
            x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
        else:
            x += v / w * (math.sin(th + w * dt) - math.sin(th))
            y -= v / w * (math.cos(th + w * dt) - math.cos(th))
        th += w * dt
        out.append((x, y, th))
    return np.array(out), np.array(controls)


def fine_motion(pose, control, dt, m):
    """Poses at fractions j / m, j = 0..m, of one unicycle step."""
    return unicycle_poses(tuple(pose), [tuple(control)] * m, dt / m)[0]


def random_controls(rng, n):
    """Forward arcs, reverse arcs and turns on the spot, in runs."""
    out = []
    while len(out) < n:
        kind = rng.integers(0, 3)
        run = int(rng.integers(3, 8))
        if kind == 0:
            c = (rng.uniform(0.2, 0.8), rng.uniform(-1.5, 1.5))
        elif kind == 1:
            c = (-rng.uniform(0.2, 0.8), rng.uniform(-1.5, 1.5))
        else:
            c = (0.0, rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0))
        out += [c] * run
    return out[:n]


@pytest.mark.parametrize("seed, tol_cells", [(1, 0.25), (2, 0.25), (3, 0.25), (1, 2.0),
                                             (2, 2.0)])
def test_motion_check_never_misses_and_reports_only_near_the_swept_area(seed, tol_cells):
    rng = np.random.default_rng(seed)
    res, dt = 0.05, 0.1
    occ, origin = random_map(rng, rows=60, cols=70, density=0.004)
    grid = BlockedGrid.build(occ, res, origin)
    fp = make_footprint(FOOTPRINTS["offset rectangle"])
    delta = res / 8
    samples = polygon_samples(fp.vertices, delta)
    tol = tol_cells * res
    for _ in range(6):
        start = world_to_robot_map(rng, occ[20:40, 20:50], res, origin, 1)[0]
        start[:2] += np.array([20, 20]) * res
        poses, controls = unicycle_poses(tuple(start), random_controls(rng, 25), dt)
        got = check_trajectory(fp, poses, grid, tolerance=tol)
        steps = motion_steps(poses, fp.circumscribed_radius, tol)
        strict_first = loose_first = -1
        for i in range(len(controls)):
            fine = fine_motion(poses[i], controls[i], dt, 4 * int(steps[i]))
            if loose_first < 0 and any(
                    oracle_hits(samples, p, occ, res, origin, (tol + 1.01 * delta) / res)
                    for p in fine[::4]):
                loose_first = i
            if any(oracle_hits(samples, p, occ, res, origin, 0.0) for p in fine):
                strict_first = i
                break
        big = len(controls) + 1
        assert (loose_first if loose_first >= 0 else big) <= (got if got >= 0 else big)
        assert (got if got >= 0 else big) <= (strict_first if strict_first >= 0 else big)


def test_spacing_rule():
    fp = rectangle_footprint(1.2, 0.8)
    r = fp.circumscribed_radius
    tol = 0.005
    poses = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0, 0.5], [0.1, 0, 0.5], [0.0, 0, 0.5]])
    steps = motion_steps(poses, r, tol)
    assert steps.tolist() == [10, math.ceil(r * 0.5 / 0.01), 1, 10]
    # along an arc the step counts its length, not its chord
    arc = np.array([[0, 0, 0], [math.sin(1.0), 1 - math.cos(1.0), 1.0]])  # radius 1, 1 rad
    assert motion_steps(arc, r, tol)[0] == math.ceil((1.0 + r) / 0.01)
    with pytest.raises(InvalidInput) as e:
        motion_steps(np.array([[0, 0, 0], [0.1, 0, 2 * math.pi]]), r, tol)
    assert e.value.field == "poses[1]"


def test_turn_in_place_sweeps_the_corners():
    res = 0.02
    occ = np.zeros((200, 200), dtype=bool)
    fp = rectangle_footprint(1.2, 0.8)
    # a blocked cell straight left of the centre, 0.5 m away: clear of the footprint at
    # heading 0 (half width 0.4 m), inside it once the long side points left
    occ[100 + 25, 100] = True
    grid = BlockedGrid.build(occ, res, (-2.0, -2.0, 0.0))
    centre = (0.0 + 0.01, 0.0 - 0.01)
    assert check_poses(fp, [(*centre, 0.0)], grid) == -1
    assert check_turn(fp, *centre, 0.0, math.pi / 2, grid)
    # a cell 0.66 m out along the diagonal between the axes: outside the footprint at both
    # ends of a 0 -> 20 degree turn only if the corner (at 0.72 m) does not sweep it
    occ2 = np.zeros((200, 200), dtype=bool)
    ang = math.radians(60)
    cell = (int((centre[1] + 0.66 * math.sin(ang) + 2.0) / res),
            int((centre[0] + 0.66 * math.cos(ang) + 2.0) / res))
    occ2[cell] = True
    grid2 = BlockedGrid.build(occ2, res, (-2.0, -2.0, 0.0))
    corner = math.atan2(0.4, 0.6)  # 33.7 degrees
    ends = np.array([[*centre, 0.0], [*centre, ang - corner + 0.3]])
    assert check_poses(fp, ends, grid2) == -1  # neither end touches it ...
    assert check_turn(fp, *centre, 0.0, ang - corner + 0.3, grid2)  # ... the sweep does
    assert not check_turn(fp, *centre, 0.0, -1.0, grid2)  # turning the other way is clear
    # turning 360 degrees covers the whole circumscribed disc
    assert check_turn(fp, *centre, 0.0, 2 * math.pi, grid2)


def test_coarse_turn_steps_are_covered_by_the_grown_cells():
    """With a coarse tolerance the turn is tested at a few headings only; a cell the corner
    sweeps between them is still found, because the cells are grown by the tolerance."""
    res = 0.02
    fp = rectangle_footprint(1.2, 0.8)
    tol = 0.1
    ends = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]])
    m = int(motion_steps(ends, fp.circumscribed_radius, tol)[0])
    assert m == math.ceil(fp.circumscribed_radius * math.pi / 2 / (2 * tol))  # 6 steps
    # the corners lie at +-33.7 degrees (and 180 -+) from the heading, so at the steps of 15
    # degrees they sit at 3.7 or 11.3 degrees modulo 15; a cell at 37.5 degrees is between
    # them at every step, and the corner at 33.7 degrees sweeps it on the way to 48.7
    ang = math.radians(37.5)
    occ = np.zeros((200, 200), dtype=bool)
    occ[int((0.71 * math.sin(ang) + 2.0) / res), int((0.71 * math.cos(ang) + 2.0) / res)] = True
    grid = BlockedGrid.build(occ, res, (-2.0, -2.0, 0.0))
    step_poses = np.column_stack([np.zeros((m + 1, 2)), np.linspace(0, math.pi / 2, m + 1)])
    assert not colliding_poses(fp, step_poses, grid).any()  # no step pose touches it
    fine = np.column_stack([np.zeros((2001, 2)), np.linspace(0, math.pi / 2, 2001)])
    assert colliding_poses(fp, fine, grid).any()  # the continuous turn does
    assert check_turn(fp, 0.0, 0.0, 0.0, math.pi / 2, grid, tolerance=tol)


def test_turn_check_against_fine_rotation():
    rng = np.random.default_rng(11)
    res = 0.05
    occ, origin = random_map(rng, density=0.002)
    grid = BlockedGrid.build(occ, res, origin)
    fp = make_footprint(star_polygon(rng, 7, 0.15, 0.4))
    delta = res / 10
    samples = polygon_samples(fp.vertices, delta)
    tol = res / 4
    agree = 0
    for pose in world_to_robot_map(rng, occ, res, origin, 25):
        x, y, th0 = pose
        th1 = th0 + rng.uniform(-2.0, 2.0)
        got = check_turn(fp, x, y, th0, th1, grid, tolerance=tol)
        fine = np.linspace(th0, th1, 400)
        strict = any(oracle_hits(samples, (x, y, t), occ, res, origin, 0.0) for t in fine)
        m = int(motion_steps(np.array([[x, y, th0], [x, y, th1]]), fp.circumscribed_radius,
                             tol)[0])
        loose = any(oracle_hits(samples, (x, y, t), occ, res, origin, (tol + 1.01 * delta) / res)
                    for t in np.linspace(th0, th1, m + 1))
        assert got or not strict
        assert loose or not got
        agree += got == strict
    assert agree >= 20


# -- validation and radii -----------------------------------------------------------------


def test_radii_of_a_rectangle_and_orientation():
    fp = rectangle_footprint(1.2, 0.8)
    assert fp.inscribed_radius == pytest.approx(0.4)
    assert fp.circumscribed_radius == pytest.approx(math.hypot(0.6, 0.4))
    assert fp.area == pytest.approx(0.96)
    cw = make_footprint([(0.6, 0.4), (0.6, -0.4), (-0.6, -0.4), (-0.6, 0.4)])
    assert cw.area > 0  # stored counter-clockwise
    closed = make_footprint([(0.6, 0.4), (-0.6, 0.4), (-0.6, -0.4), (0.6, -0.4), (0.6, 0.4)])
    assert len(closed.vertices) == 4
    off = rectangle_footprint(1.0, 0.6, x_offset=0.3)  # centre of rotation behind the middle
    assert off.inscribed_radius == pytest.approx(0.2)
    assert off.circumscribed_radius == pytest.approx(math.hypot(0.8, 0.3))
    world = off.at(1.0, 2.0, math.pi / 2)
    assert world[0] == pytest.approx([1.0 - 0.3, 2.0 + 0.8])


@pytest.mark.parametrize("seed", range(5))
def test_radii_against_sampling(seed):
    rng = np.random.default_rng(seed)
    fp = make_footprint(star_polygon(rng, 8, 0.2, 1.0))
    on_edges = boundary_samples(fp.vertices, 1e-3)
    dist = np.hypot(on_edges[:, 0], on_edges[:, 1])
    assert fp.inscribed_radius <= dist.min() + 1e-12
    assert fp.inscribed_radius > dist.min() - 1e-3
    ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    disc = 0.999 * fp.inscribed_radius * np.column_stack([np.cos(ang), np.sin(ang)])
    assert winding_inside(fp.vertices, disc).all()
    assert fp.circumscribed_radius == pytest.approx(dist.max(), abs=1e-12)


@pytest.mark.parametrize("points, field, words", [
    ([(1, 0), (0, 1)], "robot.footprint", "at least 3"),
    ("square", "robot.footprint", "list of [x, y]"),
    ([(1, 0), (0, 1), (-1, float("nan"))], "robot.footprint[2]", "finite"),
    ([(1, 0), (0, 1), (-1, float("inf")), (0, -1)], "robot.footprint[2]", "finite"),
    ([(1, 0), (0, 1, 2), (-1, 0)], "robot.footprint[1]", "[x, y] pair"),
    ([(1, 0), ("a", 1), (-1, 0)], "robot.footprint[1]", "[x, y] pair"),
    ([(1, 0), (True, 1), (-1, 0)], "robot.footprint[1]", "[x, y] pair"),
    ([(1, 0), 5, (-1, 0)], "robot.footprint[1]", "[x, y] pair"),
    ([(1, 1), (-1, -1), (1, -1), (-1, 1)], "robot.footprint", "intersects itself"),
    ([(1, 0), (1, 0), (0, 1), (-1, 0)], "robot.footprint[1]", "repeats vertex 0"),
    ([(2, 1), (3, 1), (3, 2), (2, 2)], "robot.footprint", "centre of rotation"),
    ([(0, 0), (1, 0), (1, 1), (0, 1)], "robot.footprint", "centre of rotation"),
    ([(1, 0), (-1, 0), (0, 0)], "robot.footprint", None),
    ([(1, 0), (0, 1), (-1, 0), (2, 0)], "robot.footprint", None),
    ([(1, 0), (0.5, 1), (0.5, -1), (0, 1)], "robot.footprint", "intersects itself"),
])
def test_invalid_footprints_name_the_field(points, field, words):
    with pytest.raises(InvalidInput) as e:
        make_footprint(points)
    assert e.value.field is not None and e.value.field.startswith(field)
    assert e.value.field == field or words is None
    if words:
        assert words in str(e.value)


def test_vertex_limit_and_arrays():
    ang = np.linspace(0, 2 * np.pi, MAX_VERTICES + 1, endpoint=False)
    with pytest.raises(InvalidInput, match="at most"):
        make_footprint(np.column_stack([np.cos(ang), np.sin(ang)]))
    ok = make_footprint(np.column_stack([np.cos(ang[:-1]), np.sin(ang[:-1])]))
    assert isinstance(ok, Footprint) and len(ok.vertices) == MAX_VERTICES
    with pytest.raises(InvalidInput):
        make_footprint(np.zeros((3, 3)))
    assert not ok.vertices.flags.writeable


def test_bad_check_arguments_are_named():
    grid = BlockedGrid.build(np.zeros((10, 10), dtype=bool), 0.1, (0.0, 0.0, 0.0))
    fp = rectangle_footprint(0.2, 0.2)
    with pytest.raises(InvalidInput) as e:
        check_poses(fp, [(0.5, 0.5, 0.0), (0.5, float("nan"), 0.0)], grid)
    assert e.value.field == "poses[1]"
    with pytest.raises(InvalidInput) as e:
        check_poses(fp, np.zeros((3, 2)), grid)
    assert e.value.field == "poses"
    with pytest.raises(InvalidInput) as e:
        check_trajectory(fp, [(0.5, 0.5, 0.0)], grid, tolerance=0.0)
    assert e.value.field == "tolerance"
    with pytest.raises(InvalidInput) as e:
        check_trajectory(fp, [(0.5, 0.5, 0.0), (0.6, 0.5, 1.0)], grid, tolerance=1e-9)
    assert e.value.field == "tolerance"
    # many turns on the spot sweep one turn's disc: answered, not refused
    assert check_turn(fp, 0.5, 0.5, 0.0, 1e6, grid) is False
    assert motion_steps(np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1e6]]), 0.2, 0.01)[0] == \
        math.ceil(0.2 * 2 * math.pi / 0.02)
    with pytest.raises(InvalidInput) as e:
        BlockedGrid.build(np.zeros((10, 10)), 0.1, (0.0, 0.0, 0.0))
    assert e.value.field == "map"
    with pytest.raises(InvalidInput) as e:
        BlockedGrid.build(np.zeros((10, 10), dtype=bool), -0.1, (0.0, 0.0, 0.0))
    assert e.value.field == "map.resolution"
    # a far-away pose is off the map (blocked), and answers at once
    assert check_poses(fp, [(1e300, -1e300, 0.0)], grid) == 0


# -- performance guard on the AWS warehouse ------------------------------------------------


def test_rectangle_on_the_aws_map_is_fast(shared_data):
    """A 1.2 x 0.8 m rectangle at 2000 poses of the AWS warehouse: a guard against a slow
    path (a generous bound on a shared 2-core machine), not a benchmark (bench/footprint.py
    measures it against the circle of its inscribed radius)."""
    grid = OccupancyGrid.from_ros_yaml(shared_data / "rosmaps" / "aws_small_warehouse_002"
                                       / "map.yaml")
    t0 = time.perf_counter()
    blocked = BlockedGrid.from_occupancy(grid)
    build = time.perf_counter() - t0
    fp = rectangle_footprint(1.2, 0.8)
    rng = np.random.default_rng(0)
    free = np.argwhere(~blocked.blocked)
    cells = free[rng.choice(len(free), 2000)]
    xy = grid.cell_to_world(cells)
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, 2000)])
    colliding_poses(fp, poses[:10], blocked)  # compile or load the cache
    t0 = time.perf_counter()
    hits = colliding_poses(fp, poses, blocked)
    check = time.perf_counter() - t0
    assert 0 < hits.sum() < 2000
    assert build < 1.0 and check < 0.5, (build, check)


def test_convex_fast_path_agrees_with_the_general_sweep():
    rng = np.random.default_rng(5)
    res = 0.05
    occ, origin = random_map(rng, density=0.004, yaw=-0.4)
    grid = BlockedGrid.build(occ, res, origin)
    poses = world_to_robot_map(rng, occ, res, origin, 400)
    for pts in (FOOTPRINTS["rectangle"], FOOTPRINTS["triangle"],
                [(0.3, 0.0), (0.2, 0.2), (-0.1, 0.25), (-0.3, 0.0), (-0.1, -0.2), (0.25, -0.15)]):
        fp = make_footprint(pts)
        assert fp.convex
        general = dataclasses.replace(fp, convex=False)
        for pad in (0.0, 0.3 * res):
            fast = colliding_poses(fp, poses, grid, pad=pad)
            slow = colliding_poses(general, poses, grid, pad=pad)
            assert np.array_equal(fast, slow)
            assert 0 < fast.sum() < len(poses)
    assert not make_footprint(FOOTPRINTS["L shape"]).convex
