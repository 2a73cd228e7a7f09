"""Robot footprints: a polygon in the robot frame, and its collision checks against a grid.

A footprint is a simple polygon in the robot frame, as nav2 takes it: metres, x forward, y
left, the origin at the centre of rotation (between the drive wheels), which must lie inside
the polygon. :func:`make_footprint` validates it and names the offending input
(``robot.footprint`` or ``robot.footprint[i]``); the result carries its inscribed radius (the
largest disc about the origin inside the polygon, what the search can plan a circle with) and
its circumscribed radius (the smallest disc about the origin that holds it, what bounds how
far any of its points moves when the robot turns).

The checks run against the map's blocked cells (:class:`BlockedGrid`: the occupancy grid's
blocked cells with row 0 at the lowest y, its resolution and origin, and per-row counts so a
run of cells is tested in O(1)). Cells are closed squares and the polygon is closed: touching
counts as a collision. Outside the map counts as blocked (the body must stay on the map it was
given), as in ``planner/costmap.py``. This module depends on the map only through those
arrays; ``planner/maps.py`` and ``planner/costmap.py`` know nothing of footprints.

The exact test of one pose (:func:`check_poses`, :func:`colliding_poses`) sweeps the polygon
row of cells by row of cells: a cell square meets the polygon iff an edge of the polygon, clipped
to the cell's row, reaches into the cell's column range, or the cell's centre lies inside the
polygon (then the square is inside it, since no edge meets it). Both are intervals per row, so
one pose costs O(rows spanned x vertices), not O(cells covered).

Motion between poses (:func:`check_trajectory`, :func:`check_turn`) is checked by a
conservative discretisation with a stated bound. Between consecutive samples the robot is
taken to move as a unicycle with constant (v, omega): along the circular arc through both
positions that turns by their heading difference (a pure rotation when they coincide; the
same model as the replay check, docs/paper.md, note 10). The arc is cut into m steps, each of
arc length l and rotation dtheta with

    l + R * |dtheta| <= 2 * tolerance          (the spacing rule; R = circumscribed radius)

A point p of the footprint moves at most l + |p| |dtheta| over a step, so at every instant
of the step it is within (l + R |dtheta|) / 2 <= tolerance of its place at one of the step's
two ends. Every step end is therefore tested against the cells grown by ``tolerance`` on each
side: the check never misses a collision of the continuous motion, and it reports one only
where a blocked cell comes within ``tolerance`` (per axis) of the area actually swept. The
default tolerance is a quarter cell, so l + R |dtheta| <= resolution / 2: for a 1.2 x 0.8 m
footprint (R = 0.72 m) on 0.02 m cells that is a 0.01 m step straight ahead or 0.014 rad
turning on the spot.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from trackplan.planner.errors import InvalidInput

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid

FIELD = "robot.footprint"
MAX_VERTICES = 256
"""Most vertices a footprint may have (nav2 footprints have a handful)."""

MAX_MOTION_STEPS = 50_000_000
"""Most poses one motion check may test (guards against a tiny tolerance on a long path)."""

DEFAULT_TOLERANCE_CELLS = 0.25
"""The motion checks' default tolerance, in cells (a quarter of the resolution)."""


@dataclass(frozen=True, eq=False)
class Footprint:
    """A validated robot footprint.

    vertices: np.ndarray (k, 2) float64, m, robot frame (x forward, y left, origin at the
        centre of rotation), counter-clockwise, 3 <= k <= MAX_VERTICES, read-only.
    inscribed_radius: m, distance from the origin to the nearest edge: the largest disc about
        the origin inside the polygon.
    circumscribed_radius: m, distance from the origin to the farthest vertex: the smallest
        disc about the origin holding the polygon.
    convex: whether the polygon is convex (the checks then take a faster path).
    """

    vertices: np.ndarray
    inscribed_radius: float
    circumscribed_radius: float
    convex: bool

    @property
    def area(self) -> float:
        """m^2, the polygon's area."""
        return 0.5 * _signed_area(self.vertices)

    def at(self, x: float, y: float, theta: float) -> np.ndarray:
        """The vertices (k, 2), m, in the world at pose (x m, y m, theta rad)."""
        c, s = math.cos(theta), math.sin(theta)
        px, py = self.vertices[:, 0], self.vertices[:, 1]
        return np.column_stack((x + c * px - s * py, y + s * px + c * py))


def make_footprint(points: object, *, field: str = FIELD) -> Footprint:
    """Validate a footprint polygon and return it as a :class:`Footprint`.

    points: a sequence of k (x, y) pairs, m, robot frame, either orientation; a last vertex
    equal to the first (a closed ring) is dropped. Raises InvalidInput naming ``field`` (or
    ``field[i]`` for one vertex) when it is not a list of finite pairs, has fewer than 3 or
    more than MAX_VERTICES vertices, repeats a vertex, is degenerate (zero area) or
    self-intersecting, or does not hold the origin (the centre of rotation) strictly inside.
    """
    verts = _vertex_array(points, field)
    if len(verts) > 3 and np.array_equal(verts[0], verts[-1]):
        verts = verts[:-1]
    k = len(verts)
    if k < 3:
        raise InvalidInput(f"{field} needs at least 3 vertices, got {k}", field=field)
    if k > MAX_VERTICES:
        raise InvalidInput(f"{field} has {k} vertices, at most {MAX_VERTICES} are allowed",
                           field=field)
    _check_simple(verts, field)
    if _signed_area(verts) < 0:
        verts = verts[::-1].copy()
    inscribed = _origin_clearance(verts)
    if not _contains_origin(verts) or inscribed <= 0.0:
        raise InvalidInput(
            f"{field} must hold the robot's centre of rotation (the origin of the robot frame) "
            "strictly inside the polygon",
            field=field,
        )
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    verts.setflags(write=False)
    circum = float(np.hypot(verts[:, 0], verts[:, 1]).max())
    turns = _cross(verts, np.roll(verts, 1, axis=0), np.roll(verts, -1, axis=0))
    # counter-clockwise: (prev - v) x (next - v) <= 0 at every vertex of a convex polygon
    convex = bool(np.all(turns <= 0))
    return Footprint(vertices=verts, inscribed_radius=inscribed, circumscribed_radius=circum,
                     convex=convex)


def rectangle_footprint(length: float, width: float, *, x_offset: float = 0.0) -> Footprint:
    """A length x width rectangle (m) along x, centred at (x_offset, 0) in the robot frame."""
    hl, hw = 0.5 * float(length), 0.5 * float(width)
    pts = [(x_offset + hl, hw), (x_offset - hl, hw), (x_offset - hl, -hw), (x_offset + hl, -hw)]
    return make_footprint(pts)


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _vertex_array(points: object, field: str) -> np.ndarray:
    """points -> (k, 2) float64, naming the first malformed or non-finite vertex."""
    if isinstance(points, np.ndarray):
        arr = points
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.dtype.kind not in "fiu":
            raise InvalidInput(f"{field} must be a list of [x, y] vertices (m), got an array "
                               f"of shape {arr.shape}", field=field)
        items = list(arr.astype(np.float64))
    elif isinstance(points, list | tuple):
        items = list(points)
    else:
        raise InvalidInput(f"{field} must be a list of [x, y] vertices (m), got "
                           f"{type(points).__name__}", field=field)
    out = np.empty((len(items), 2))
    for i, p in enumerate(items):
        pair = list(p) if isinstance(p, list | tuple | np.ndarray) else None
        if pair is None or len(pair) != 2 or not all(_is_number(c) for c in pair):
            raise InvalidInput(f"{field}[{i}] must be an [x, y] pair of numbers (m), got {p!r}",
                               field=f"{field}[{i}]")
        if not all(math.isfinite(c) for c in pair):
            raise InvalidInput(f"{field}[{i}] must be finite, got {p!r}", field=f"{field}[{i}]")
        out[i] = pair
    return out


def _signed_area(v: np.ndarray) -> float:
    """Twice the signed area (shoelace), > 0 for counter-clockwise."""
    x, y = v[:, 0], v[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of (a - o) x (b - o), broadcast over leading axes."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) \
        - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _check_simple(v: np.ndarray, field: str) -> None:
    """Raise unless the closed polygon v (k, 2) is simple: no repeated vertex, no edge folding
    back on its neighbour, no two non-adjacent edges touching, non-zero area."""
    k = len(v)
    nxt = np.roll(v, -1, axis=0)
    same = np.flatnonzero(np.all(v == nxt, axis=1))
    if same.size:
        i = int(same[0])
        raise InvalidInput(f"{field}[{(i + 1) % k}] repeats vertex {i}",
                           field=f"{field}[{(i + 1) % k}]")
    prev = np.roll(v, 1, axis=0)
    # a vertex whose two edges are collinear and point back over each other is a spike
    spike = (_cross(v, prev, nxt) == 0) & (np.sum((prev - v) * (nxt - v), axis=1) > 0)
    if spike.any():
        i = int(np.flatnonzero(spike)[0])
        raise InvalidInput(f"{field}[{i}]: the edges at this vertex fold back over each other "
                           "(the polygon intersects itself)", field=f"{field}[{i}]")
    a, b = v[:, None, :], nxt[:, None, :]
    c, d = v[None, :, :], nxt[None, :, :]
    idx = np.arange(k)
    apart = np.abs(idx[:, None] - idx[None, :])
    non_adjacent = (apart > 1) & (apart < k - 1)
    hit = non_adjacent & _segments_touch(a, b, c, d)
    if hit.any():
        i, j = (int(t) for t in np.argwhere(hit)[0])
        raise InvalidInput(
            f"{field} intersects itself: edge {i} (vertex {i} to {(i + 1) % k}) meets edge {j} "
            f"(vertex {j} to {(j + 1) % k})",
            field=field,
        )
    scale = float(np.abs(v).max()) ** 2
    if abs(_signed_area(v)) <= 1e-12 * scale:
        raise InvalidInput(f"{field} has zero area (its vertices are collinear)", field=field)


def _segments_touch(a, b, c, d) -> np.ndarray:
    """Whether closed segments ab and cd share a point (broadcast)."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    proper = (np.sign(d1) * np.sign(d2) < 0) & (np.sign(d3) * np.sign(d4) < 0)

    def on(p, q, r, cross):
        # r collinear with pq and inside its bounding box
        lo, hi = np.minimum(p, q), np.maximum(p, q)
        inside = np.all((r >= lo) & (r <= hi), axis=-1)
        return (cross == 0) & inside

    return proper | on(c, d, a, d1) | on(c, d, b, d2) | on(a, b, c, d3) | on(a, b, d, d4)


def _origin_clearance(v: np.ndarray) -> float:
    """Distance from the origin to the polygon's boundary, m."""
    a, b = v, np.roll(v, -1, axis=0)
    ab = b - a
    t = np.clip(-np.sum(a * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return float(np.hypot(closest[:, 0], closest[:, 1]).min())


def _contains_origin(v: np.ndarray) -> bool:
    """Even-odd test of the origin against the polygon (a ray along +x)."""
    a, b = v, np.roll(v, -1, axis=0)
    crosses = (a[:, 1] > 0) != (b[:, 1] > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] - a[:, 1] * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (x_at > 0)) % 2)


@dataclass(frozen=True, eq=False)
class BlockedGrid:
    """The blocked cells the footprint checks run against.

    blocked: np.ndarray bool (rows, cols), row 0 at the lowest y (docs/architecture.md, Map).
    resolution: m per cell. origin: (x m, y m, yaw rad) of the lower-left corner of [0, 0].
    row_counts: np.ndarray int32 (rows, cols + 1), blocked cells in [r, :c] (row prefix
        sums), so whether cells c0..c1 of row r hold a blocked one is one subtraction.
    Build with :meth:`build` or :meth:`from_occupancy` once per map and reuse it across
    checks (a few ms for the 2.3 M cells of the AWS warehouse).
    """

    blocked: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    row_counts: np.ndarray

    @classmethod
    def build(cls, blocked: np.ndarray, resolution: float,
              origin: tuple[float, float, float]) -> BlockedGrid:
        """From a bool (rows, cols) array, its resolution (m) and origin (x, y, yaw)."""
        arr = np.asarray(blocked)
        if arr.ndim != 2 or arr.dtype != np.bool_ or 0 in arr.shape:
            raise InvalidInput(f"blocked must be a non-empty 2-D bool array, got shape "
                               f"{arr.shape} of {arr.dtype}", field="map")
        if not (_is_number(resolution) and math.isfinite(resolution) and resolution > 0):
            raise InvalidInput(f"resolution must be finite and > 0, got {resolution!r}",
                               field="map.resolution")
        org = tuple(origin)
        if len(org) != 3 or not all(_is_number(o) and math.isfinite(o) for o in org):
            raise InvalidInput(f"origin must be 3 finite numbers (x, y, yaw), got {origin!r}",
                               field="map.origin")
        counts = np.empty((arr.shape[0], arr.shape[1] + 1), dtype=np.int32)
        _row_prefix(np.ascontiguousarray(arr), counts)
        counts.setflags(write=False)
        return cls(blocked=arr, resolution=float(resolution),
                   origin=(float(org[0]), float(org[1]), float(org[2])), row_counts=counts)

    @classmethod
    def from_occupancy(cls, grid: OccupancyGrid, *, unknown_is_free: bool = False) -> BlockedGrid:
        """From a :class:`~trackplan.planner.maps.OccupancyGrid` (unknown cells blocked unless
        ``unknown_is_free``, as the search treats them)."""
        return cls.build(grid.blocked(unknown_is_free=unknown_is_free), grid.resolution,
                         grid.origin)


@njit(cache=True)
def _row_prefix(blocked, counts):
    """counts[r, c] = blocked cells in blocked[r, :c] (numpy's cumsum over a bool axis is
    several times slower)."""
    for r in range(blocked.shape[0]):
        total = 0
        counts[r, 0] = 0
        for c in range(blocked.shape[1]):
            total += blocked[r, c]
            counts[r, c + 1] = total


def _pose_array(poses: object, name: str = "poses") -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr.reshape(1, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInput(f"{name} must have shape (n, 3) (x m, y m, theta rad), got "
                           f"{arr.shape}", field=name)
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise InvalidInput(f"{name}[{i}] is not finite: {arr[i].tolist()}", field=f"{name}[{i}]")
    return np.ascontiguousarray(arr)


def colliding_poses(footprint: Footprint, poses: object, grid: BlockedGrid, *,
                    pad: float = 0.0) -> np.ndarray:
    """Which poses collide: (n,) bool, every pose tested (no early exit).

    poses: (n, 3) x m, y m, theta rad (world). pad: m >= 0, grow every cell by this much on
    each side (0: the exact test). See :func:`check_poses`.
    """
    arr = _pose_array(poses)
    out = np.zeros(len(arr), dtype=np.bool_)
    verts, convex, params, counts = _kernel_args(footprint, grid, pad)
    _poses_kernel(verts, convex, params, counts, arr, out, False)
    return out


def check_poses(footprint: Footprint, poses: object, grid: BlockedGrid, *,
                pad: float = 0.0) -> int:
    """Index of the first pose whose footprint meets a blocked cell (or leaves the map), or -1.

    poses: (n, 3) x m, y m, theta rad (world). Exact up to float rounding: the polygon and the
    cells are closed sets (touching collides). pad: m >= 0, grow every cell by this much on
    each side first (the motion checks use it; 0 for the exact test).
    """
    arr = _pose_array(poses)
    out = np.zeros(len(arr), dtype=np.bool_)
    verts, convex, params, counts = _kernel_args(footprint, grid, pad)
    return int(_poses_kernel(verts, convex, params, counts, arr, out, True))


def motion_steps(poses: object, circumscribed_radius: float, tolerance: float) -> np.ndarray:
    """The spacing rule: how many steps each interval between consecutive poses is cut into.

    poses: (n, 3); circumscribed_radius R and tolerance in m. Returns (n - 1,) int64, the
    smallest m_i >= 1 with (L_i + R |dtheta_i|) / m_i <= 2 tolerance, L_i the length of the
    interval's arc and dtheta_i its heading change (see the module docstring).
    """
    arr = _pose_array(poses)
    length, turn = _interval_arcs(arr)
    need = (length + circumscribed_radius * np.abs(turn)) / (2.0 * tolerance)
    return np.maximum(1, np.ceil(need)).astype(np.int64)


def _interval_arcs(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length (m) and heading change (rad) of each interval's arc, each (n - 1,)."""
    d = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
    turn = np.diff(poses[:, 2])
    # turning on the spot by more than a full turn sweeps no more than one full turn
    turn = np.where(d == 0, np.clip(turn, -2 * math.pi, 2 * math.pi), turn)
    moving_full_turn = (d > 0) & (np.abs(turn) >= 2 * math.pi * (1 - 1e-9))
    if moving_full_turn.any():
        i = int(np.flatnonzero(moving_full_turn)[0])
        raise InvalidInput(
            f"poses {i} and {i + 1} are {d[i]:.3g} m apart and {turn[i]:.3g} rad apart in "
            "heading: a full turn or more between samples while moving has no single arc",
            field=f"poses[{i + 1}]",
        )
    # chord = L sinc(turn / 2) for an arc turning by `turn`
    return d / np.sinc(turn / (2 * math.pi)), turn


def check_trajectory(footprint: Footprint, poses: object, grid: BlockedGrid, *,
                     tolerance: float | None = None) -> int:
    """The first interval whose motion may collide, or -1: a whole trajectory, turns included.

    poses: (n, 3) x m, y m, theta rad (unwrapped) of consecutive samples, e.g. a
    Trajectory's (x, y, theta), turns in place and reverse legs included. Between samples the
    robot follows the arc of the module docstring, tested every step of the spacing rule with
    the cells grown by ``tolerance`` (m, default a quarter cell). Returns i when the motion
    from pose i to pose i + 1 (both included) may meet a blocked cell; for n = 1, 0 when the
    one pose does. Never misses a collision of that motion; may report one only where a
    blocked cell comes within ``tolerance`` of the swept area.
    """
    arr = _pose_array(poses)
    tol = _tolerance(tolerance, grid)
    steps = motion_steps(arr, footprint.circumscribed_radius, tol)
    if int(steps.sum()) > MAX_MOTION_STEPS:
        raise InvalidInput(
            f"checking this motion at tolerance {tol:g} m needs {int(steps.sum())} poses, more "
            f"than {MAX_MOTION_STEPS}; use a larger tolerance", field="tolerance")
    if len(arr) == 1:
        return check_poses(footprint, arr, grid, pad=tol)
    verts, convex, params, counts = _kernel_args(footprint, grid, tol)
    return int(_motion_kernel(verts, convex, params, counts, arr, steps))


def check_turn(footprint: Footprint, x: float, y: float, theta0: float, theta1: float,
               grid: BlockedGrid, *, tolerance: float | None = None) -> bool:
    """Whether the area the footprint sweeps turning on the spot at (x, y) from heading
    theta0 to theta1 (rad, unwrapped: 0 to 3 pi is one and a half turns, which sweeps the same
    disc as one) may meet a blocked cell. Conservative as :func:`check_trajectory` (steps of
    R |dtheta| <= 2 tolerance)."""
    poses = np.array([[x, y, theta0], [x, y, theta1]], dtype=np.float64)
    return check_trajectory(footprint, poses, grid, tolerance=tolerance) >= 0


def _tolerance(tolerance: float | None, grid: BlockedGrid) -> float:
    if tolerance is None:
        return DEFAULT_TOLERANCE_CELLS * grid.resolution
    if not (_is_number(tolerance) and math.isfinite(tolerance) and tolerance > 0):
        raise InvalidInput(f"tolerance must be finite and > 0 m, got {tolerance!r}",
                           field="tolerance")
    return float(tolerance)


def _kernel_args(footprint: Footprint, grid: BlockedGrid,
                 pad: float) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
    """(vertices, convex, params, row_counts) for the kernels; params = (origin x, origin y,
    yaw, 1 / resolution, pad in cells, scratch rows)."""
    if not (_is_number(pad) and math.isfinite(pad) and pad >= 0):
        raise InvalidInput(f"pad must be finite and >= 0 m, got {pad!r}", field="pad")
    ox, oy, yaw = grid.origin
    pad_cells = float(pad) / grid.resolution
    # rows one pose can span: the polygon's height (<= 2 R) grown by the pad, plus the
    # partial rows at both ends
    rows = math.ceil(2.0 * footprint.circumscribed_radius / grid.resolution + 2 * pad_cells) + 4
    params = np.array([ox, oy, yaw, 1.0 / grid.resolution, pad_cells, float(rows)])
    return footprint.vertices, footprint.convex, params, grid.row_counts


@njit(cache=True)
def _run_blocked(counts, r, c_lo, c_hi):
    """Whether cells c_lo..c_hi of row r hold a blocked cell; outside the map is blocked."""
    if c_lo > c_hi:
        return False
    rows = counts.shape[0]
    cols = counts.shape[1] - 1
    if r < 0 or r >= rows or c_lo < 0 or c_hi >= cols:
        return True
    return counts[r, c_hi + 1] - counts[r, c_lo] > 0


@njit(cache=True)
def _convex_hits(u, v, r0, r1, pad, counts, lo, hi):
    """A convex polygon (u, v in cell units) against rows r0..r1 grown by pad: its part in a
    row's band is convex, so its x-extent there is one interval, the hull of its edges'
    clipped extents; every cell meeting that interval meets the polygon."""
    k = u.size
    nr = r1 - r0 + 1
    for i in range(nr):
        lo[i] = math.inf
        hi[i] = -math.inf
    for j in range(k):
        j2 = j + 1 if j + 1 < k else 0
        ax, ay, bx, by = u[j], v[j], u[j2], v[j2]
        ya, yb = min(ay, by), max(ay, by)
        slope = 0.0 if ay == by else (bx - ax) / (by - ay)
        # rows whose band [r - pad, r + 1 + pad] meets [ya, yb]
        for r in range(max(r0, math.ceil(ya - pad) - 1), min(r1, math.floor(yb + pad)) + 1):
            y0 = max(ya, r - pad)
            y1 = min(yb, r + 1.0 + pad)
            if y0 > y1:
                continue
            if ay == by:
                xa, xb = ax, bx
            else:
                xa = ax + (y0 - ay) * slope
                xb = ax + (y1 - ay) * slope
            i = r - r0
            lo[i] = min(lo[i], xa, xb)
            hi[i] = max(hi[i], xa, xb)
    for i in range(nr):
        if lo[i] <= hi[i]:
            # closed squares [c, c + 1] meeting [lo - pad, hi + pad]
            if _run_blocked(counts, r0 + i, math.ceil(lo[i] - pad) - 1,
                            math.floor(hi[i] + pad)):
                return True
    return False


@njit(cache=True)
def _row_hits(u, v, r, pad, counts, xs):
    """Any simple polygon (u, v in cell units) against row r grown by pad: an edge clipped
    to the row's band reaches a cell's column range, or a cell centre of the row lies inside
    the polygon (even-odd crossings of the row's centre line; then no edge meets the cell,
    so the whole cell is inside)."""
    k = u.size
    ylo = r - pad
    yhi = r + 1.0 + pad
    for j in range(k):
        j2 = j + 1 if j + 1 < k else 0
        ay, by = v[j], v[j2]
        if max(ay, by) < ylo or min(ay, by) > yhi:
            continue
        ax, bx = u[j], u[j2]
        if ay == by:
            xa, xb = ax, bx
        else:
            t0 = (ylo - ay) / (by - ay)
            t1 = (yhi - ay) / (by - ay)
            ta = max(0.0, min(t0, t1))
            tb = min(1.0, max(t0, t1))
            xa = ax + ta * (bx - ax)
            xb = ax + tb * (bx - ax)
        lo = min(xa, xb) - pad
        hi = max(xa, xb) + pad
        # closed squares [c, c + 1] meeting [lo, hi]: c from ceil(lo) - 1 to floor(hi)
        if _run_blocked(counts, r, math.ceil(lo) - 1, math.floor(hi)):
            return True
    ym = r + 0.5
    n = 0
    for j in range(k):
        j2 = j + 1 if j + 1 < k else 0
        ay, by = v[j], v[j2]
        if (ay > ym) != (by > ym):
            x = u[j] + (ym - ay) * (u[j2] - u[j]) / (by - ay)
            i = n
            while i > 0 and xs[i - 1] > x:  # insertion sort: k is small
                xs[i] = xs[i - 1]
                i -= 1
            xs[i] = x
            n += 1
    for i in range(0, n - 1, 2):
        # centres c + 1/2 inside [xs[i], xs[i + 1]]
        if _run_blocked(counts, r, math.ceil(xs[i] - 0.5), math.floor(xs[i + 1] - 0.5)):
            return True
    return False


@njit(cache=True)
def _pose_hits(verts, convex, params, counts, x, y, theta, work):
    """Whether the footprint (verts (k, 2), m) at pose (x, y, theta) meets a blocked cell
    grown by params[4] cells. work: scratch (5, >= max(k, scratch rows))."""
    ox, oy, yaw, inv_res, pad = params[0], params[1], params[2], params[3], params[4]
    u, v, xs, lo, hi = work[0], work[1], work[2], work[3], work[4]
    k = verts.shape[0]
    cy, sy = math.cos(yaw), math.sin(yaw)
    cu = (cy * (x - ox) + sy * (y - oy)) * inv_res
    cv = (-sy * (x - ox) + cy * (y - oy)) * inv_res
    c, s = math.cos(theta - yaw) * inv_res, math.sin(theta - yaw) * inv_res
    umin = vmin = math.inf
    umax = vmax = -math.inf
    for j in range(k):
        u[j] = cu + c * verts[j, 0] - s * verts[j, 1]
        v[j] = cv + s * verts[j, 0] + c * verts[j, 1]
        umin, umax = min(umin, u[j]), max(umax, u[j])
        vmin, vmax = min(vmin, v[j]), max(vmax, v[j])
    rows = counts.shape[0]
    cols = counts.shape[1] - 1
    # a vertex on or beyond the map's edge touches the blocked outside (and bounds the loop)
    if umin - pad <= 0.0 or vmin - pad <= 0.0 or umax + pad >= cols or vmax + pad >= rows:
        return True
    r0 = math.ceil(vmin - pad) - 1
    r1 = math.floor(vmax + pad)
    if convex:
        return _convex_hits(u[:k], v[:k], r0, r1, pad, counts, lo, hi)
    for r in range(r0, r1 + 1):
        if _row_hits(u[:k], v[:k], r, pad, counts, xs):
            return True
    return False


@njit(cache=True)
def _scratch(verts, params):
    return np.empty((5, max(verts.shape[0], int(params[5]))))


@njit(cache=True)
def _poses_kernel(verts, convex, params, counts, poses, out, first_only):
    """Fill out[i] for each pose; with first_only stop at the first hit. Returns the first
    hit's index or -1."""
    work = _scratch(verts, params)
    first = -1
    for i in range(poses.shape[0]):
        hit = _pose_hits(verts, convex, params, counts, poses[i, 0], poses[i, 1], poses[i, 2],
                         work)
        out[i] = hit
        if hit and first < 0:
            first = i
            if first_only:
                break
    return first


@njit(cache=True)
def _motion_kernel(verts, convex, params, counts, poses, steps):
    """The first interval i whose step poses (pose i, the m_i - 1 inner steps, pose i + 1)
    meet a blocked cell grown by the pad, or -1. The inner poses lie on the interval's arc."""
    work = _scratch(verts, params)
    if _pose_hits(verts, convex, params, counts, poses[0, 0], poses[0, 1], poses[0, 2], work):
        return 0
    for i in range(poses.shape[0] - 1):
        x0, y0, t0 = poses[i, 0], poses[i, 1], poses[i, 2]
        dx, dy = poses[i + 1, 0] - x0, poses[i + 1, 1] - y0
        turn = poses[i + 1, 2] - t0
        if dx == 0.0 and dy == 0.0:
            # on the spot, more than a full turn sweeps what one full turn does
            turn = max(-2.0 * math.pi, min(2.0 * math.pi, turn))
        m = steps[i]
        # the arc through both positions turning by `turn`: its chord to fraction f has length
        # |d| sin(f turn / 2) / sin(turn / 2) and direction chord - turn / 2 + f turn / 2
        half = 0.5 * turn
        chord_dir = math.atan2(dy, dx)
        d = math.hypot(dx, dy)
        for j in range(1, m + 1):
            if j == m:
                x, y, th = poses[i + 1, 0], poses[i + 1, 1], poses[i + 1, 2]
            else:
                f = j / m
                if abs(half) < 1e-9:
                    ratio = f
                else:
                    ratio = math.sin(f * half) / math.sin(half)
                ang = chord_dir - half + f * half
                x = x0 + d * ratio * math.cos(ang)
                y = y0 + d * ratio * math.sin(ang)
                th = t0 + f * turn
            if _pose_hits(verts, convex, params, counts, x, y, th, work):
                return i
    return -1
