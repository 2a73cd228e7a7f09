"""Legs: the route split at its rest points, the turns on the spot between the legs, and the
one trajectory joined from the pieces (docs/api.md, "Legs, turns and stops").

A rest point is a key point with a heading (``theta``), ``stop`` / ``dwell`` or an
``approach``, and, when turning on the spot is allowed, a key point where the route turns
back (a dead end) when stopping and turning there is faster than the loop. The robot comes to
rest at every rest point, so each leg is timed on its own from rest to rest by the timing
stage (the first leg from the start speed, the last to the end speed). Between legs, and at
the start and the goal where a heading differs from the leg's tangent, the robot turns on the
spot: v = 0, a rest-to-rest rotation under the turn-rate and angular-acceleration limits
(:class:`Turn`, bang-coast-bang), ending exactly at the heading asked for.

A reverse leg is the same geometry and speed profile driven backwards: v < 0, the heading
the tangent + pi, kappa the negated path curvature (so omega = kappa v is the tangent's turn
rate), ``s`` the distance travelled. :func:`choose_reverse` picks the direction of the legs
that may go either way ("any") by the least total turning time; the driving time is the same
both ways.

Everything here is a pure function of arrays and frozen records; ``planner/pipeline.py``
runs the stages per leg and hands the pieces to :func:`join`.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from trackplan.planner.errors import (
    DirectionConflict,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    PointBlocked,
    StartBlocked,
)
from trackplan.planner.problem import Direction, Problem, RobotLimits
from trackplan.planner.spline.path import SmoothPath
from trackplan.planner.spline.sites import spur
from trackplan.planner.trajectory import (
    FORWARD,
    REVERSE,
    STOP,
    TURN,
    Trajectory,
    arc_positions,
    sample_times,
)

__all__ = [
    "HEADING_TOL",
    "DrivePiece",
    "Leg",
    "RestPiece",
    "Turn",
    "TURN",
    "choose_reverse",
    "dead_ends",
    "join",
    "leg_direction",
    "renumber",
    "renumbered_error",
    "split",
    "turn_rate_limit",
    "turn_time",
    "wrap",
]

#: rad: a heading closer than this to the leg's tangent is not turned to.
HEADING_TOL = 1e-4
# Samples closer than this (s) to a piece boundary or a turn's kink are replaced by it.
_MERGE_DT = 1e-9


def wrap(angle: float) -> float:
    """The angle (rad) wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Leg:
    """One leg of the route: from ``start_key`` (a key point's index; None: the start) to
    ``end_key`` (None: the goal), passing the key points ``inner`` (indices, in order) on the
    way. ``departure`` and ``approach`` are what its ends ask for (None: not said)."""

    index: int
    start_key: int | None
    end_key: int | None
    inner: tuple[int, ...]
    departure: Direction | None
    approach: Direction | None


def split(problem: Problem, extra: Sequence[int] = ()) -> list[Leg]:
    """The legs of ``problem``: split at every key point that rests (``Point.rests``) and at
    the key points ``extra`` (indices: the dead ends served by stopping and turning)."""
    rest = sorted({i for i, p in enumerate(problem.key_points) if p.rests} | set(extra))
    legs: list[Leg] = []
    ends: list[int | None] = [None, *rest, None]
    for j, (a, b) in enumerate(itertools.pairwise(ends)):
        lo = -1 if a is None else a
        hi = len(problem.key_points) if b is None else b
        approach = problem.goal.direction if b is None else problem.key_points[b].approach
        legs.append(Leg(index=j, start_key=a, end_key=b, inner=tuple(range(lo + 1, hi)),
                        departure=problem.start.direction if j == 0 else None,
                        approach=approach))
    return legs


def _end_name(leg: Leg) -> str:
    return "goal.approach" if leg.end_key is None else f"key_points[{leg.end_key}].approach"


def leg_direction(leg: Leg) -> Direction:
    """The direction leg must be driven in: what its ends say ("forward" when neither does);
    DirectionConflict when its departure and approach ask for opposite ones."""
    said = [d for d in (leg.departure, leg.approach) if d is not None]
    fixed = {d for d in said if d != "any"}
    if len(fixed) > 1:
        where = ("the goal" if leg.end_key is None else f"key_points[{leg.end_key}]")
        raise DirectionConflict(
            f"leg {leg.index} (start -> {where}) leaves with start.departure "
            f"{leg.departure!r} but arrives with {_end_name(leg)} {leg.approach!r}: one leg is "
            "driven in one direction; add a key point between them where the robot changes "
            f"direction (with approach {leg.departure!r}, then the leg after it arrives "
            f"{leg.approach!r})", leg=leg.index, field=_end_name(leg))
    if fixed:
        return fixed.pop()  # type: ignore[return-value]
    return "any" if said else "forward"


def turn_rate_limit(robot: RobotLimits) -> float:
    """The largest turn rate (rad/s) on the spot: omega_max, and with the wheel fields the
    wheel limit at v = 0, wheel_speed_max wheel_radius / (track_width / 2)."""
    limit = robot.omega_max
    if robot.wheel_speed_max is not None:
        assert robot.wheel_radius is not None and robot.track_width is not None
        limit = min(limit, robot.wheel_speed_max * robot.wheel_radius
                    / (0.5 * robot.track_width))
    return limit


@dataclass(frozen=True)
class Turn:
    """A rest-to-rest turn on the spot by ``angle`` rad (signed, left positive) under
    |omega| <= omega_max (rad/s) and |d omega / dt| <= alpha_max (rad/s^2): full angular
    acceleration for ``ramp`` s, a coast at ``peak`` rad/s when the turn is long enough to
    reach omega_max, full deceleration; the time-optimal such turn (bang-coast-bang)."""

    angle: float
    omega_max: float
    alpha_max: float

    @property
    def peak(self) -> float:
        """rad/s, the largest |omega|: omega_max, or sqrt(|angle| alpha_max) if lower."""
        return min(self.omega_max, math.sqrt(abs(self.angle) * self.alpha_max))

    @property
    def ramp(self) -> float:
        """s, the time of each of the acceleration and deceleration phases."""
        return self.peak / self.alpha_max

    @property
    def duration(self) -> float:
        """s: 2 ramp + the coast (|angle| - peak ramp) / peak."""
        if self.angle == 0:
            return 0.0
        return 2.0 * self.ramp + (abs(self.angle) - self.peak * self.ramp) / self.peak

    @property
    def kinks(self) -> np.ndarray:
        """The local times (s) where omega(t) changes slope: the ends of the ramps."""
        return np.array([self.ramp, self.duration - self.ramp])

    def at(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(turned so far rad, omega rad/s) at local times tau (s, clipped to the turn)."""
        T, r, w, a = self.duration, self.ramp, self.peak, self.alpha_max
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, T)
        left = T - tau
        turned = np.where(tau < r, 0.5 * a * tau**2,
                          np.where(left < r, abs(self.angle) - 0.5 * a * left**2,
                                   0.5 * w * r + w * (tau - r)))
        omega = np.minimum(np.minimum(a * tau, a * left), w)
        sign = math.copysign(1.0, self.angle)
        return sign * turned, sign * omega


def turn_time(angle: float, omega_max: float, alpha_max: float) -> float:
    """s, the duration of the rest-to-rest turn by ``angle`` rad (0 below HEADING_TOL)."""
    if abs(angle) < HEADING_TOL:
        return 0.0
    return Turn(angle, omega_max, alpha_max).duration


def choose_reverse(tangents: Sequence[tuple[float, float]], allowed: Sequence[Direction],
                   headings: Sequence[float | None],
                   cost: Callable[[float], float]) -> list[bool]:
    """Which legs to drive in reverse: the choice with the least total turning time.

    tangents: per leg the path's tangent (rad) at its start and its end; allowed: per leg
    "forward", "reverse" or "any"; headings: the heading the robot must have at each joint
    (len(legs) + 1: the start, the rest points, the goal; None: free); cost: the time (s) of a
    turn by an angle (rad). The robot's heading on a leg is the tangent, + pi in reverse; at
    a joint it turns from the heading it arrives with to the joint's heading (if any), then
    to the next leg's. A dynamic programme over the legs, two states each.
    """
    def options(d: Direction) -> tuple[bool, ...]:
        return {"forward": (False,), "reverse": (True,), "any": (False, True)}[d]

    def heading(j: int, rev: bool, end: int) -> float:
        return tangents[j][end] + (math.pi if rev else 0.0)

    def joint(h_in: float | None, want: float | None, h_out: float | None) -> float:
        total = 0.0
        if want is not None:
            if h_in is not None:
                total += cost(wrap(want - h_in))
            h_in = want
        if h_in is not None and h_out is not None:
            total += cost(wrap(h_out - h_in))
        return total

    best: dict[bool, tuple[float, list[bool]]] = {}
    for rev in options(allowed[0]):
        best[rev] = (joint(None, headings[0], heading(0, rev, 0)), [rev])
    for j in range(1, len(tangents)):
        nxt: dict[bool, tuple[float, list[bool]]] = {}
        for rev in options(allowed[j]):
            nxt[rev] = min(
                ((c + joint(heading(j - 1, prev, 1), headings[j], heading(j, rev, 0)),
                  [*seq, rev]) for prev, (c, seq) in best.items()), key=lambda x: x[0])
        best = nxt
    last = len(tangents) - 1
    return min(((c + joint(heading(last, rev, 1), headings[-1], None), seq)
                for rev, (c, seq) in best.items()), key=lambda x: x[0])[1]


# --------------------------------------------------------------------------- joining


@dataclass(frozen=True, eq=False)
class DrivePiece:
    """A leg driven along ``path`` (its SmoothPath) with the node
    arc lengths ``s_nodes`` (m), times ``t_nodes`` (s), speeds ``v_nodes`` (m/s) and segment
    accelerations ``a_seg`` (m/s^2) of its speed profile; ``reverse`` drives it backwards.
    ``theta_shift`` (rad, a multiple of 2 pi) keeps the heading continuous, ``s0`` (m) is the
    distance travelled before it."""

    path: SmoothPath
    s_nodes: np.ndarray
    t_nodes: np.ndarray
    v_nodes: np.ndarray
    a_seg: np.ndarray
    reverse: bool
    theta_shift: float
    s0: float

    @property
    def duration(self) -> float:
        """s."""
        return float(self.t_nodes[-1])

    @property
    def motion(self) -> int:
        """The motion code of its samples."""
        return REVERSE if self.reverse else FORWARD

    @property
    def kinks(self) -> np.ndarray:
        """No extra sample times."""
        return np.zeros(0)

    def sample(self, tau: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, y, theta, v, omega, kappa, s) at local times tau (s), each (n,)."""
        s, v = arc_positions(self.t_nodes, self.s_nodes, self.v_nodes, self.a_seg, tau)
        end = tau >= self.duration
        s[end] = self.path.length
        v[end] = self.v_nodes[-1]
        x, y, tangent, kappa = self.path.evaluate(s)
        sign = -1.0 if self.reverse else 1.0
        theta = tangent + (math.pi if self.reverse else 0.0) + self.theta_shift
        kappa = sign * kappa
        v = sign * v
        return x, y, theta, v, kappa * v, kappa, self.s0 + s


@dataclass(frozen=True)
class RestPiece:
    """The robot at rest at (x, y) m, distance travelled s0 m, heading theta0 rad: turning on
    the spot by ``turn`` (a :class:`Turn`), or standing still for ``hold`` s (turn None)."""

    x: float
    y: float
    theta0: float
    s0: float
    turn: Turn | None = None
    hold: float = 0.0

    @property
    def duration(self) -> float:
        """s."""
        return self.turn.duration if self.turn is not None else self.hold

    @property
    def motion(self) -> int:
        """The motion code of its samples."""
        return TURN if self.turn is not None else STOP

    @property
    def kinks(self) -> np.ndarray:
        """The turn's kinks (local s), where samples are added."""
        return self.turn.kinks if self.turn is not None else np.zeros(0)

    def sample(self, tau: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, y, theta, v, omega, kappa, s) at local times tau (s), each (n,)."""
        n = tau.size
        if self.turn is not None:
            turned, omega = self.turn.at(tau)
        else:
            turned, omega = np.zeros(n), np.zeros(n)
        zero = np.zeros(n)
        return (np.full(n, self.x), np.full(n, self.y), self.theta0 + turned, zero, omega,
                zero.copy(), np.full(n, self.s0))


Piece = DrivePiece | RestPiece


def _sample_grid(starts: np.ndarray, pieces: Sequence[Piece], total: float,
                 sample_dt: float) -> np.ndarray:
    """Times 0, dt, 2 dt, ... plus the end, every piece's start and its kinks; a regular
    time within _MERGE_DT of one of those gives way to it."""
    marks = np.concatenate([starts, *[t0 + p.kinks for t0, p in zip(starts, pieces,
                                                                     strict=True)], [total]])
    marks = np.unique(np.clip(marks, 0.0, total))
    regular = sample_times(total, sample_dt)
    k = np.clip(np.searchsorted(marks, regular), 1, marks.size - 1)
    near = np.minimum(np.abs(regular - marks[k - 1]), np.abs(regular - marks[k]))
    t = np.unique(np.concatenate([marks, regular[near > _MERGE_DT]]))
    keep = np.concatenate([[True], np.diff(t) > _MERGE_DT])
    t = t[keep]
    t[-1] = total
    return t


def join(pieces: Sequence[Piece], sample_dt: float) -> Trajectory:
    """The trajectory of ``pieces`` driven one after the other, sampled every ``sample_dt``
    s plus at every piece's start, every turn's kinks and the end.

    A sample on the boundary between a driving piece and a resting one belongs to the driving
    piece (a ramp from or to rest is the leg's); otherwise to the piece it starts.
    """
    pieces = [p for p in pieces if p.duration > 0]
    if not pieces:
        raise InvalidInput("the plan has nothing to drive or turn", field="goal")
    durations = np.array([p.duration for p in pieces])
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    total = float(np.sum(durations))
    t = _sample_grid(starts, pieces, total, sample_dt)
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
    at_start = np.isclose(t, starts[which], rtol=0.0, atol=_MERGE_DT) & (which > 0)
    for q in np.flatnonzero(at_start):
        j = which[q]
        if isinstance(pieces[j - 1], DrivePiece) and not isinstance(pieces[j], DrivePiece):
            which[q] = j - 1
    cols = [np.empty(t.size) for _ in range(7)]
    motion = np.empty(t.size, dtype=np.int8)
    for j, piece in enumerate(pieces):
        idx = np.flatnonzero(which == j)
        if idx.size == 0:
            continue
        tau = np.clip(t[idx] - starts[j], 0.0, piece.duration)
        for col, values in zip(cols, piece.sample(tau), strict=True):
            col[idx] = values
        motion[idx] = piece.motion
    x, y, theta, v, omega, kappa, s = cols
    return Trajectory(t=t, x=x, y=y, theta=theta, v=v, omega=omega, kappa=kappa,
                      s=np.maximum.accumulate(s), motion=motion)


_KEY_POINT = re.compile(r"key_points\[(\d+)\]")


def renumber(text: str, indices: Sequence[int]) -> str:
    """``text`` (a leg's warning) with each ``key_points[j]`` of the leg's own numbering
    replaced by the problem's ``key_points[indices[j]]``."""
    return _KEY_POINT.sub(lambda m: f"key_points[{indices[int(m.group(1))]}]"
                          if int(m.group(1)) < len(indices) else m.group(0), text)


def renumbered_error(exc: PointBlocked, leg: Leg) -> PointBlocked:
    """A leg's blocked-point error as the problem names the point: the leg's start or goal
    is a key point unless it is the problem's own start or goal."""
    extra = {"x": exc.x, "y": exc.y, "nearest_free": exc.nearest_free,
             "nearest_free_point": exc.nearest_free_point, "inside": exc.inside}
    index: int | None = None
    if isinstance(exc, StartBlocked) and leg.start_key is not None:
        index = leg.start_key
    elif isinstance(exc, GoalBlocked) and leg.end_key is not None:
        index = leg.end_key
    elif isinstance(exc, KeyPointBlocked) and exc.index < len(leg.inner):
        index = leg.inner[exc.index]
    if index is None:
        return exc
    text = re.sub(r"^(start|goal)\b", f"key point key_points[{index}]",
                  renumber(exc.message, leg.inner))
    return KeyPointBlocked(text, index=index, **extra)


def dead_ends(xy: np.ndarray, waypoint_index: np.ndarray, gap: float) -> list[int]:
    """The key points (positions 0.. in waypoint_index[1:-1]) where the route ``xy`` (k, 2) m
    turns back: its way in and its way out stay within ``gap`` m of each other for more than
    2 gap on both sides (the spline stage's dead-end rule, on the grid route)."""
    if xy.shape[0] < 3:
        return []
    u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    tree = cKDTree(xy)  # one tree for every key point's spur test
    out = []
    for q, k in enumerate(waypoint_index[1:-1]):
        k = int(k)
        lo, hi = spur(xy, k, gap, tree=tree)
        if min(u[k] - u[lo], u[hi] - u[k]) > 2.0 * gap:
            out.append(q)
    return out
