"""Any-angle route: the A* route pulled taut, its corners wrapped on the widest clear circles.

The octile grid route keeps 0/45/90 degree runs and staircases; a spline fitted to it keeps
their curvature spikes, and the speed drops at every grid corner. This stage sits between the
search and the spline fit and gives the fitter a route a person would draw:

1. **Taut string** (:func:`taut_vertices`): each leg of the route (start -> key points -> goal)
   is shortcut by line of sight, the segment between two vertices being kept when the exact
   clearance along it (sampled every quarter cell) stays above the robot radius. The route
   points stay fixed vertices. What is left are straight runs meeting at the corners the
   route really has to turn at, mostly against an obstacle corner.
2. **Corner circles** (:func:`wrap_corners`): a corner that hugs an obstacle corner O (the
   nearest obstacle point lies on the inner side of the turn) is driven on a circle around O;
   any other corner on a fillet circle tangent to both runs. Each circle starts at the radius
   beyond which turning costs no speed (v_max / omega_max: there omega_max * rho >= v_max) and
   is shrunk, corner by corner, wherever the circle or the tangent runs between circles come
   closer than the radius to an obstacle, down to the corner's own clearance (a circle
   through the taut vertex) and never below 1 / kappa_max. The runs between consecutive
   circles are their common tangents in the direction of travel.
3. **Easing** (:func:`eased`): kappa ramps onto and off each circle over EASE * rho of arc
   length (the heading's moving average over that window, a clothoid-like transition), so
   |dkappa/ds| stays near 1 / (EASE rho^2) instead of jumping: the angular acceleration
   dkappa/ds v^2 stays bounded at the circle's own speed, and sampled omega changes
   gradually enough to replay exactly.
4. **Key points** (:func:`rounded`): the route passes each key point on two cubic Hermite
   pieces that leave the runs KEY_POINT_WINDOW * v_max / omega_max before it and rejoin
   them as far after, crossing it exactly on the bisector of the two headings, instead of a
   sharp vertex (a dead end, where the route turns back, is left to the spline stage).
   Circles, easing and roundings are sized together: every failed clearance check shrinks
   the corner (or key point) whose stretch it hit.
5. The eased route is sampled about a cell apart as the sites of the smoothing spline, which
   then makes kappa continuous and runs the exact clearance, curvature and key-point checks
   as before.

If the circles cannot be made clear (a corner wrapped the wrong way in a cluttered spot),
:func:`anyangle_route` returns the grid route unchanged: the fitter handles it as it always
has. The search itself is untouched (A* stays optimal on the grid).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from trackplan.planner.search import Route

Clearance = Callable[[np.ndarray], np.ndarray]
"""(n, 2) world m -> (n,) m: distance to the nearest obstacle (the costmap's clearance_at)."""

VISIBILITY_STEP_CELLS = 0.25
"""Line-of-sight and circle checks sample the clearance this many cells apart."""
SIZING_STEP_CELLS = 0.5
"""The circles are sized on samples this many cells apart (the spline stage then checks the
fitted curve every 1/8 cell, exactly)."""
CORNER_TOUCH_CELLS = 3.0
"""A taut vertex hugs an obstacle when its clearance is within this many cells of the radius."""
EASE = 1.0
"""Curvature ramps onto a circle of radius rho over EASE * rho of arc length (a clothoid-like
transition: the moving average of the heading over that window), so kappa is continuous
and |dkappa/ds| about 1 / (EASE rho^2): alpha = dkappa/ds v^2 stays near omega_max^2 / EASE
at the circle's own speed, and sampled omega changes gradually."""
KEY_POINT_WINDOW = 0.7
"""A key point's rounding starts this many v_max / omega_max before and after it."""
KEY_REACH = 0.8
"""Tangent length of a key point's rounding at the key point, in chords of its Hermite piece.
Passing a V exactly costs two outward lobes of about atan(h sin(phi) / (4 - h cos(phi))) rad
each, h this reach and phi half the V's turn, and each lobe is turned twice: shorter bulges
less (less turning) but turns tighter at the key point."""
RUN_REACH = 1.3
"""Tangent length where the rounding leaves the run, in chords. The curvature at the key point
is sin(phi) (6 - 2 RUN_REACH) / (KEY_REACH^2 chord): the longer run tangent gives back the
radius the short key-point tangent takes. Against 1.0 / 1.0, 0.8 / 1.3 turns 0.18 rad less at
the AWS scenario's V and drives it 0.4 s sooner, for up to 0.5 % more time on the other
scenario files (``python -m bench quality``)."""
STRAIGHT = 1e-6
"""rad: a taut vertex turning less than this is no corner."""
SHRINK = 0.5
"""Each failed check moves a circle's radius this fraction of the way to its smallest."""
MAX_ROUNDS = 60
"""Rounds of check-and-shrink before the grid route is kept instead."""
SITE_EVERY = 4
"""The fitter gets every SITE_EVERY-th check point (a cell apart) and every route point."""


@dataclass(frozen=True)
class Corner:
    """A circle the route turns on. centre (2,) m; radius m (0: a route point, passed
    exactly); turn +1 counter-clockwise (left), -1 clockwise (right)."""

    centre: np.ndarray
    radius: float
    turn: float

    @property
    def signed(self) -> float:
        """m: the radius signed by the turn (left positive), as the tangent formula wants."""
        return self.turn * self.radius


@dataclass(frozen=True)
class Run:
    """A straight run from ``a`` to ``b`` (2,) m, leaving corner ``after``."""

    a: np.ndarray
    b: np.ndarray
    after: int


@dataclass(frozen=True)
class Arc:
    """An arc of corner ``index``: centre (2,) m, radius m, from angle ``start`` (rad, about
    the centre) sweeping ``sweep`` rad (signed: positive counter-clockwise)."""

    index: int
    centre: np.ndarray
    radius: float
    start: float
    sweep: float


def _left(t: np.ndarray) -> np.ndarray:
    return np.array([-t[1], t[0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.hypot(v[0], v[1])), 1e-300)


# Stride of the first, coarse pass of :func:`visible` over a long segment's samples.
_COARSE = 8


def visible(clearance: Clearance, a: np.ndarray, b: np.ndarray, need: float,
            step: float) -> bool:
    """True when the clearance at samples at most ``step`` m apart on segment a-b (world m)
    is at least ``need`` m."""
    n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / step)) + 1)
    f = np.linspace(0.0, 1.0, n)[:, None]
    pts = a + f * (b - a)
    if n > 4 * _COARSE:
        # every _COARSE-th sample first: a blocked segment is usually blocked over several
        # samples, and half the calls (the bisections' misses) end here at a fraction of
        # the cost; the rest are checked in full below
        if not np.all(clearance(pts[::_COARSE]) >= need):
            return False
    return bool(np.all(clearance(pts) >= need))


def _farthest_visible(clearance: Clearance, pts: np.ndarray, i: int, need: float,
                      step: float) -> int:
    """The index of a far vertex of ``pts`` visible from vertex i: galloping then bisection
    (visibility along a grid route is close to monotone, and every kept segment is checked,
    so a rare non-monotone stretch only costs tautness, never clearance)."""
    k = len(pts)
    good, stride = i + 1, 1
    while good + stride < k and visible(clearance, pts[i], pts[good + stride], need, step):
        good += stride
        stride *= 2
    hi = min(good + stride, k)
    if hi == k and visible(clearance, pts[i], pts[k - 1], need, step):
        return k - 1
    lo = good
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if visible(clearance, pts[i], pts[mid], need, step):
            lo = mid
        else:
            hi = mid
    return lo


FREE, ROUTE_POINT, KEPT = 0, 1, 2
"""Vertex kinds: a taut corner; a route point (start, key point, goal), passed exactly; a grid
cell kept as it is (around a dead end, where the spline stage's teardrop logic wants the
grid route's own geometry)."""


def dead_ends(route_xy: np.ndarray, waypoint_index: np.ndarray, reach: float) -> np.ndarray:
    """(n+2,) bool: the route points where the route turns back on itself, the cells
    ``reach`` m of route before and after them (or the leg's end) lying on the same side
    within 30 degrees. Start and goal are never dead ends."""
    out = np.zeros(len(waypoint_index), dtype=bool)
    step = np.hypot(*np.diff(route_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    for j in range(1, len(waypoint_index) - 1):
        w, lo, hi = waypoint_index[j], waypoint_index[j - 1], waypoint_index[j + 1]
        a = int(np.clip(np.searchsorted(s, s[w] - reach), lo, w))
        b = int(np.clip(np.searchsorted(s, s[w] + reach), w, hi))
        if a == w or b == w:
            continue
        back, ahead = _unit(route_xy[a] - route_xy[w]), _unit(route_xy[b] - route_xy[w])
        out[j] = float(back @ ahead) > math.cos(math.radians(30.0))
    return out


def _leg_vertices(pts: np.ndarray, keep_head: int, keep_tail: int, clearance: Clearance,
                  need: float, step: float) -> tuple[list[np.ndarray], list[int]]:
    """One leg's vertices after its first point: its first ``keep_head`` and last
    ``keep_tail`` cells as they are, the rest pulled taut; the last is the leg's end."""
    k = len(pts)
    head, tail = min(keep_head, k - 1), max(k - 1 - keep_tail, 0)
    tail = max(tail, head)
    verts, kinds = [], []
    for i in range(1, head + 1):
        verts.append(pts[i])
        kinds.append(KEPT)
    i = head
    while i < tail:
        sub = pts[i:tail + 1]
        i += _farthest_visible(clearance, sub, 0, need, step)
        verts.append(pts[i])
        kinds.append(KEPT if i >= tail and tail < k - 1 else FREE)
    for i in range(tail + 1, k):
        verts.append(pts[i])
        kinds.append(KEPT)
    kinds[-1] = ROUTE_POINT
    return verts, kinds


def taut_vertices(route_xy: np.ndarray, waypoint_index: np.ndarray, exact: np.ndarray,
                  clearance: Clearance, radius: float, resolution: float,
                  dead_end_reach: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The taut string of the route, leg by leg.

    route_xy (k, 2) m: the grid route's cell centres; waypoint_index (n+2,): the route
    points' indices into it; exact (n+2, 2) m: the route points themselves (they replace
    their cells). Around a dead-end key point (:func:`dead_ends`) the cells within
    ``dead_end_reach`` m of route are kept as they are. Returns (vertices (m, 2) m, kind
    (m,) int8: FREE, ROUTE_POINT or KEPT; nonzero kinds are passed exactly).
    """
    need = radius + 1e-3 * resolution  # the route's own cells may be exactly at the radius
    step = VISIBILITY_STEP_CELLS * resolution
    turns_back = (dead_ends(route_xy, waypoint_index, dead_end_reach) if dead_end_reach > 0
                  else np.zeros(len(waypoint_index), dtype=bool))
    keep = int(math.ceil(dead_end_reach / resolution))
    verts, kinds = [exact[0]], [ROUTE_POINT]
    for leg in range(len(waypoint_index) - 1):
        pts = np.array(route_xy[waypoint_index[leg]:waypoint_index[leg + 1] + 1], dtype=float)
        if len(pts) < 2:
            continue  # a zero-length leg: the route point is already a vertex
        pts[0], pts[-1] = exact[leg], exact[leg + 1]
        v, k = _leg_vertices(pts, keep if turns_back[leg] else 0,
                             keep if turns_back[leg + 1] else 0, clearance, need, step)
        verts += v
        kinds += k
    return _drop_straight(np.array(verts), np.array(kinds, dtype=np.int8))


def _drop_straight(verts: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Without the free vertices where the string does not turn (a run along a wall at
    exactly the radius leaves one per cell): their two segments are one straight run."""
    keep = np.ones(len(verts), dtype=bool)
    last = 0
    for i in range(1, len(verts) - 1):
        if fixed[i]:
            last = i
            continue
        a, b = verts[i] - verts[last], verts[i + 1] - verts[i]
        cross = a[0] * b[1] - a[1] * b[0]
        if abs(cross) <= STRAIGHT * np.hypot(*a) * np.hypot(*b) and a @ b > 0:
            keep[i] = False
        else:
            last = i
    return verts[keep], fixed[keep]


def _turn(ta: np.ndarray, tb: np.ndarray) -> float:
    cross = ta[0] * tb[1] - ta[1] * tb[0]
    return 1.0 if cross > 0 else -1.0


def _hugged_obstacle(clearance: Clearance, v: np.ndarray, ta: np.ndarray, turn: float,
                     radius: float, resolution: float) -> np.ndarray | None:
    """The obstacle point a corner at ``v`` turns around, or None: the nearest obstacle point
    (down the clearance gradient) when it lies on the inner side of the turn and the corner
    nearly touches it."""
    h = 0.5 * resolution
    probe = np.array([v, v + [h, 0], v - [h, 0], v + [0, h], v - [0, h]])
    c = clearance(probe)
    grad = np.array([c[1] - c[2], c[3] - c[4]])
    if c[0] > radius + CORNER_TOUCH_CELLS * resolution or np.hypot(*grad) < 1e-9:
        return None
    obstacle = v - c[0] * _unit(grad)
    side = (ta[0] * (obstacle - v)[1] - ta[1] * (obstacle - v)[0]) * turn
    return obstacle if side > 0 else None


@dataclass
class _CornerPlan:
    """A corner being sized: its circle's radius shrinks from ``radius`` towards ``smallest``;
    ``sharp`` once even the smallest circle fails (the corner is then a plain vertex, which
    the spline fit rounds as it would a grid corner)."""

    vertex: np.ndarray
    turn: float
    smallest: float
    radius: float
    obstacle: np.ndarray | None  # centre of a wrapping circle; None: a fillet
    bisector: np.ndarray  # fillet centres lie along it, radius / cos(half turn) from vertex
    stretch: float
    sharp: bool = False

    @property
    def ease(self) -> float:
        """m: the length over which kappa ramps onto and off this corner's circle."""
        return 0.0 if self.sharp else EASE * self.radius

    def corner(self) -> Corner:
        if self.sharp:
            return Corner(self.vertex, 0.0, self.turn)
        if self.obstacle is not None:
            return Corner(self.obstacle, self.radius, self.turn)
        return Corner(self.vertex + self.bisector * self.radius * self.stretch, self.radius,
                      self.turn)

    def shrink(self, resolution: float) -> bool:
        """One step smaller (or sharp at the end); False when nothing is left to give."""
        if self.sharp:
            return False
        gap = self.radius - self.smallest
        if gap <= 1e-3 * resolution:
            self.sharp = True
        else:
            self.radius = self.smallest + SHRINK * gap
        return True


def _corner_plan(verts: np.ndarray, i: int, clearance: Clearance, radius: float,
                 resolution: float, largest: float, smallest: float) -> _CornerPlan:
    """The circle to size at free vertex i."""
    v = verts[i]
    ta, tb = _unit(v - verts[i - 1]), _unit(verts[i + 1] - v)
    turn = _turn(ta, tb)
    obstacle = _hugged_obstacle(clearance, v, ta, turn, radius, resolution)
    half = 0.5 * math.acos(max(-1.0, min(1.0, float(ta @ tb))))
    low = smallest if obstacle is None else max(float(np.hypot(*(v - obstacle))), smallest)
    return _CornerPlan(vertex=v, turn=turn, smallest=low, radius=max(largest, low),
                       obstacle=obstacle, bisector=_unit(tb - ta),
                       stretch=1.0 / max(math.cos(half), 1e-6))


def _one_per_obstacle(verts: np.ndarray, fixed: np.ndarray, clearance: Clearance,
                      radius: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Without the free vertices that wrap the same obstacle corner as the one before (the
    string turns round a corner in several cell-sized steps; one circle serves them all):
    of such a run the vertex nearest the obstacle stays."""
    keep = np.ones(len(verts), dtype=bool)
    prev: tuple[int, np.ndarray, float] | None = None
    for i in range(1, len(verts) - 1):
        if fixed[i]:
            prev = None
            continue
        ta, tb = _unit(verts[i] - verts[i - 1]), _unit(verts[i + 1] - verts[i])
        turn = _turn(ta, tb)
        obstacle = _hugged_obstacle(clearance, verts[i], ta, turn, radius, resolution)
        if obstacle is None:
            prev = None
            continue
        d = float(np.hypot(*(verts[i] - obstacle)))
        if prev is not None and np.hypot(*(obstacle - prev[1])) <= 1.5 * resolution:
            drop = i if d >= prev[2] else prev[0]
            keep[drop] = False
            if drop == prev[0]:
                prev = (i, obstacle, d)
        else:
            prev = (i, obstacle, d)
    return verts[keep], fixed[keep]


@dataclass
class _PointPlan:
    """A key point being rounded: the route leaves its runs ``window`` m before the point and
    rejoins them ``window`` m after, on a smooth curve through the point (heading there: the
    bisector of the two runs); halved on every failed check, 0 (a plain vertex) below a cell."""

    vertex: np.ndarray
    window: float
    smallest: float

    def corner(self) -> Corner:
        return Corner(self.vertex, 0.0, 1.0)

    def shrink(self, resolution: float) -> bool:
        if self.window <= 0:
            return False
        self.window = SHRINK * self.window if SHRINK * self.window >= self.smallest else 0.0
        return True


Plan = _CornerPlan | _PointPlan


def _corner_plans(verts: np.ndarray, fixed: np.ndarray, clearance: Clearance, radius: float,
                  resolution: float, largest: float, smallest: float) -> list[Plan | None]:
    """Per vertex, the circle to size, or at a key point the rounding to size (None at the
    start and the goal, which are passed exactly as they are)."""
    plans: list[Plan | None] = []
    for i in range(len(verts)):
        if i == 0 or i == len(verts) - 1:
            plans.append(None)
        elif fixed[i] == KEPT:
            plans.append(None)
        elif fixed[i]:
            room = min(np.hypot(*(verts[i] - verts[i - 1])), np.hypot(*(verts[i + 1] - verts[i])))
            plans.append(_PointPlan(verts[i], min(KEY_POINT_WINDOW * largest, 0.45 * float(room)),
                                    resolution))
        else:
            plans.append(_corner_plan(verts, i, clearance, radius, resolution, largest,
                                      smallest))
    return plans


def _tangent(a: Corner, b: Corner) -> tuple[np.ndarray, np.ndarray] | None:
    """The common tangent leaving circle a and reaching circle b in their turn directions:
    its two touching points, or None when the circles leave no such tangent."""
    d_vec = b.centre - a.centre
    d = float(np.hypot(*d_vec))
    k = b.signed - a.signed
    if d < 1e-12 or abs(k) >= d:
        return None
    phi = math.atan2(d_vec[1], d_vec[0]) - math.asin(k / d)
    left = _left(np.array([math.cos(phi), math.sin(phi)]))
    return a.centre - a.signed * left, b.centre - b.signed * left


def wrap_corners(corners: list[Corner]) -> tuple[list[Run | Arc] | None, int]:
    """The runs and arcs through ``corners`` in order; (None, i) when corner i (or the run
    after it) admits no consistent tangent or arc."""
    touches = []
    for i in range(len(corners) - 1):
        pair = _tangent(corners[i], corners[i + 1])
        if pair is None:
            return None, i
        touches.append(pair)
    pieces: list[Run | Arc] = []
    for i, c in enumerate(corners):
        if 0 < i < len(corners) - 1 and c.radius > 0:
            arrive, leave = touches[i - 1][1], touches[i][0]
            a0 = math.atan2(*(arrive - c.centre)[::-1])
            a1 = math.atan2(*(leave - c.centre)[::-1])
            sweep = ((a1 - a0) * c.turn) % (2 * math.pi)
            if sweep > 1.6 * math.pi:  # the circles overlap: the arc would loop around
                return None, i
            pieces.append(Arc(i, c.centre, c.radius, a0, c.turn * sweep))
        if i < len(corners) - 1:
            pieces.append(Run(touches[i][0], touches[i][1], i))
    return pieces, -1


def sample_pieces(pieces: list[Run | Arc], step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points at most ``step`` m apart along the pieces (each piece's end excluded), and for
    each point the corner responsible for it (an arc's own index; a run's two ends are
    encoded as -(after + 1), i.e. the corners ``after`` and ``after + 1``)."""
    out, owner = [], []
    for p in pieces:
        if isinstance(p, Run):
            n = max(1, int(math.ceil(float(np.hypot(*(p.b - p.a))) / step)))
            f = np.linspace(0.0, 1.0, n + 1)[:-1, None]
            out.append(p.a + f * (p.b - p.a))
            owner.append(np.full(n, -(p.after + 1)))
        else:
            n = max(1, int(math.ceil(abs(p.sweep) * p.radius / step)))
            ang = p.start + p.sweep * np.linspace(0.0, 1.0, n + 1)[:-1]
            out.append(p.centre + p.radius * np.column_stack([np.cos(ang), np.sin(ang)]))
            owner.append(np.full(n, p.index))
    return np.concatenate(out), np.concatenate(owner)


@dataclass(frozen=True)
class Samples:
    """The route sampled for checking and fitting.

    xy (k, 2) m: points, the route's end included. owner (k - 1,): for each interval the
    corner responsible (as :func:`sample_pieces`). breaks (b,): indices of the points at
    corners of radius 0 (route points and sharp corners), first and last point included;
    break_corner (b,): the corner index of each.
    """

    xy: np.ndarray
    owner: np.ndarray
    breaks: np.ndarray
    break_corner: np.ndarray


def sample_route(pieces: list[Run | Arc], end: np.ndarray, step: float) -> Samples:
    """:func:`sample_pieces` with the end point and the corners of radius 0 marked."""
    xy, owner = sample_pieces(pieces, step)
    starts = np.concatenate([[0], np.cumsum([_count(p, step) for p in pieces])])
    breaks, corner = [0], [0]
    for k, p in enumerate(pieces):
        if k > 0 and isinstance(p, Run) and isinstance(pieces[k - 1], Run):
            breaks.append(int(starts[k]))
            corner.append(p.after)
    last = pieces[-1]
    breaks.append(len(xy))
    corner.append(last.after + 1 if isinstance(last, Run) else last.index + 1)
    return Samples(np.vstack([xy, end]), owner, np.array(breaks), np.array(corner))


def _count(p: Run | Arc, step: float) -> int:
    """Points :func:`sample_pieces` gives piece ``p``."""
    if isinstance(p, Run):
        return max(1, int(math.ceil(float(np.hypot(*(p.b - p.a))) / step)))
    return max(1, int(math.ceil(abs(p.sweep) * p.radius / step)))


def eased(samples: Samples, eases: dict[int, float]) -> np.ndarray:
    """The sampled route with each corner's curvature ramped in over ``eases[i]`` m.

    Between consecutive breaks, each interval's heading is replaced by its moving average over
    the window of the corner whose zone (its arc widened by half its window each side) holds
    it, the window clipped to the leg; the headings are integrated from the leg's first point
    and the leg's end error spread linearly along it, so breaks stay exactly where they were.
    Returns (k, 2) m, point for point with ``samples.xy``.
    """
    xy, owner = samples.xy, samples.owner
    step = np.diff(xy, axis=0)
    ds = np.hypot(step[:, 0], step[:, 1])
    theta = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    mid = 0.5 * (s[:-1] + s[1:])
    window = np.zeros(len(ds))
    for i, t in eases.items():
        on = np.flatnonzero(owner == i)
        if t <= 0 or on.size == 0:
            continue
        zone = (mid >= s[on[0]] - 0.5 * t) & (mid <= s[on[-1] + 1] + 0.5 * t)
        window[zone] = np.maximum(window[zone], t)
    integral = np.concatenate([[0.0], np.cumsum(theta * ds)])  # of the heading over s
    out = xy.copy()
    for a, b in zip(samples.breaks[:-1], samples.breaks[1:], strict=True):
        if b - a < 2 or not window[a:b].any():
            continue  # nothing to ease on this leg (a straight run, or kept grid cells)
        m = mid[a:b]
        half = np.minimum(0.5 * window[a:b], np.minimum(m - s[a], s[b] - m))
        wide = half > 1e-12
        avg = theta[a:b].copy()
        lo, hi = m[wide] - half[wide], m[wide] + half[wide]
        sl, il = s[a:b + 1], integral[a:b + 1]  # the windows stay inside the leg
        avg[wide] = (np.interp(hi, sl, il) - np.interp(lo, sl, il)) / (hi - lo)
        leg = xy[a] + np.concatenate([[[0.0, 0.0]], np.cumsum(
            ds[a:b, None] * np.column_stack([np.cos(avg), np.sin(avg)]), axis=0)])
        miss = leg[-1] - xy[b]
        out[a:b + 1] = leg - miss * ((s[a:b + 1] - s[a]) / (s[b] - s[a]))[:, None]
    return out


def _hermite(a: np.ndarray, b: np.ndarray, ta: np.ndarray, tb: np.ndarray,
             n: int) -> np.ndarray:
    """n points (n, 2) of the cubic Hermite curve from a to b with end tangents ta, tb (m per
    unit parameter), at equal parameter steps, both ends included."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * a + h10 * ta + h01 * b + h11 * tb


def rounded(xy: np.ndarray, samples: Samples,
            roundings: dict[int, float]) -> tuple[np.ndarray, np.ndarray]:
    """The sampled route with each key point ``k`` in ``roundings`` passed on a smooth curve:
    the samples within ``roundings[k]`` m before and after it (at most halfway to the
    neighbouring route points) are replaced by two cubic Hermite pieces that leave the route
    along its own tangents and cross the key point exactly, on the bisector of the headings.
    A key point where the route turns back (a dead end) is left to the spline stage. Returns
    the points (k, 2) and the intervals' owners with the rounded stretches owned by their key
    point (so a failed clearance check shrinks that rounding).
    """
    out, owner = xy.copy(), samples.owner.copy()
    step = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    breaks = samples.breaks
    for j in range(1, len(breaks) - 1):
        width = roundings.get(int(samples.break_corner[j]), 0.0)
        k, prev, nxt = breaks[j], breaks[j - 1], breaks[j + 1]
        lo = max(s[k] - width, 0.5 * (s[prev] + s[k]))
        hi = min(s[k] + width, 0.5 * (s[k] + s[nxt]))
        ja = int(np.searchsorted(s, lo))
        jb = int(np.searchsorted(s, hi, side="right")) - 1
        if width <= 0 or ja >= k or jb <= k or ja < 1 or jb >= len(xy) - 1:
            continue
        ta, tb = _unit(xy[ja] - xy[ja - 1]), _unit(xy[jb + 1] - xy[jb])
        if np.hypot(*(ta + tb)) < 0.2:  # the route turns back here
            continue
        tk = _unit(ta + tb)
        ca = float(np.hypot(*(xy[k] - xy[ja])))
        cb = float(np.hypot(*(xy[jb] - xy[k])))
        out[ja:k + 1] = _hermite(xy[ja], xy[k], ta * (RUN_REACH * ca), tk * (KEY_REACH * ca),
                                 k - ja + 1)
        out[k:jb + 1] = _hermite(xy[k], xy[jb], tk * (KEY_REACH * cb), tb * (RUN_REACH * cb),
                                 jb - k + 1)
        owner[ja:jb] = samples.break_corner[j]
    return out, owner


def _culprits(owner: np.ndarray) -> set[int]:
    out: set[int] = set()
    for o in np.unique(owner):
        out |= {int(o)} if o >= 0 else {int(-o - 1), int(-o)}
    return out


@dataclass(frozen=True)
class Sizing:
    """Sized corners: pieces (runs and arcs), eases (corner index -> easing length m, see
    :func:`eased`), and the vertices (m, 2) m with their ``fixed`` flags (m,) the corner
    indices refer to (the taut vertices, one per hugged obstacle corner)."""

    pieces: list[Run | Arc]
    eases: dict[int, float]
    roundings: dict[int, float]
    vertices: np.ndarray
    fixed: np.ndarray

    def dense(self, end: np.ndarray, step: float) -> tuple[Samples, np.ndarray, np.ndarray]:
        """The sampled route (``step`` m apart), its eased and rounded points (k, 2) m, and
        the owners of their intervals."""
        samples = sample_route(self.pieces, end, step)
        xy, owner = rounded(eased(samples, self.eases), samples, self.roundings)
        return samples, xy, owner


def size_corners(verts: np.ndarray, fixed: np.ndarray, clearance: Clearance, radius: float,
                 resolution: float, largest: float, smallest: float) -> Sizing | None:
    """Runs and arcs through the taut vertices, every circle as wide as the clearance allows
    (at most ``largest``, at least ``smallest`` m; a corner no circle fits stays a sharp
    vertex), with each corner's easing length; the eased route is what is checked. None when
    even sharp corners are not clear."""
    verts, fixed = _one_per_obstacle(verts, fixed, clearance, radius, resolution)
    plans = _corner_plans(verts, fixed, clearance, radius, resolution, largest, smallest)
    step = SIZING_STEP_CELLS * resolution
    for _ in range(MAX_ROUNDS):
        corners = [Corner(v, 0.0, 1.0) if p is None else p.corner()
                   for v, p in zip(verts, plans, strict=True)]
        pieces, bad = wrap_corners(corners)
        if pieces is None:
            culprits = {bad, bad + 1}
        else:
            sizing = Sizing(
                pieces, {i: p.ease for i, p in enumerate(plans) if isinstance(p, _CornerPlan)},
                {i: p.window for i, p in enumerate(plans) if isinstance(p, _PointPlan)},
                verts, fixed)
            _, xy, owner = sizing.dense(verts[-1], step)
            hit = clearance(xy[:-1]) < radius + 1e-3 * resolution
            if not hit.any():
                return sizing
            culprits = _culprits(owner[hit])
        shrunk = False
        for i in culprits:
            p = plans[i] if 0 <= i < len(plans) else None
            if p is not None and p.shrink(resolution):
                shrunk = True
        if not shrunk:
            return None
    return None


@dataclass(frozen=True)
class AnyAngleRoute:
    """The fitter's sites along the any-angle route.

    xy (k, 2) m: points about a cell apart, start first, goal last. waypoint_index (n+2,):
    the index in ``xy`` of the start, each key point and the goal. vertices (m, 2) m: the
    taut string the circles were fitted into (for plots and tests).
    """

    xy: np.ndarray
    waypoint_index: np.ndarray
    vertices: np.ndarray


def anyangle_route(found: Route, exact: np.ndarray, clearance: Clearance, *, radius: float,
                   resolution: float, largest_turn: float, smallest_turn: float,
                   dead_end_reach: float = 0.0) -> AnyAngleRoute | None:
    """The grid route ``found`` as taut runs and clear circles, sampled about a cell apart.

    exact (n+2, 2) m: start, key points, goal (they stay on the route, exactly).
    largest_turn, smallest_turn: m, the circles' radius range (v_max / omega_max: wider buys
    no speed; 1 / kappa_max). None when no clear sizing exists (the caller keeps the grid
    route).
    """
    exact = np.asarray(exact, dtype=float).reshape(-1, 2)
    verts, fixed = taut_vertices(found.xy, found.waypoint_index, exact, clearance, radius,
                                 resolution, dead_end_reach=dead_end_reach)
    sized = size_corners(verts, fixed, clearance, radius, resolution, largest_turn,
                         smallest_turn)
    if sized is None:
        return None
    samples, dense, _ = sized.dense(exact[-1], VISIBILITY_STEP_CELLS * resolution)
    keep = np.zeros(len(dense), dtype=bool)
    keep[::SITE_EVERY] = True
    keep[samples.breaks] = True  # the route points (and sharp corners) exactly
    index = np.cumsum(keep) - 1
    route_points = samples.breaks[sized.fixed[samples.break_corner] == ROUTE_POINT]
    return AnyAngleRoute(xy=dense[keep], waypoint_index=index[route_points].astype(np.int64),
                         vertices=sized.vertices)
