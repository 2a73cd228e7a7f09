"""A planned route as a VDA 5050 order message (versions 2.0.0, 2.1.0 and 3.0.0).

Nodes are the waypoints in order (the start, each passed key point, the goal), with
``nodePosition`` {x, y, theta where a heading is set, mapId}; an edge joins each pair of
consecutive nodes. Sequence ids run 0, 1, 2, ... across nodes and edges in travel order
(nodes even, edges odd), every node and edge is ``released`` (the whole order is the base,
no horizon), and ``actions`` are empty. Each edge carries:

- ``trajectory``: the planned path between its nodes as a clamped cubic NURBS
  (:func:`~trackplan.planner.exports.nurbs.fit_nurbs`, ``degree`` 3, ``knotVector`` in
  [0, 1], ``controlPoints`` in m, no weights: all are 1) within ``tolerance`` of the path;
- ``maxSpeed`` (``maximumSpeed`` in 3.0): the largest planned |v| on it, m/s;
  ``maxRotationSpeed``: the largest planned |omega|, rad/s;
- ``length``: its arc length, m;
- a reversed leg (the robot drives backwards: v < 0) has ``orientation`` pi with
  ``orientationType`` TANGENTIAL, the standard's way to say so;
- ``startNodeId`` / ``endNodeId`` before 3.0 (3.0 dropped them: the sequence ids order the
  graph).

The path: ``path`` is the planner's smoothed curve as points (a cell apart); a cubic
interpolant through them in chord length is the reference the nodes are placed on and the
edges are fitted to (sampled every few mm). A key point's node is the reference point
nearest to it, searched in order along the path (the earliest close pass after the previous
node), so a node sits exactly where its two edges meet.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from scipy.interpolate import make_interp_spline

from trackplan.planner.errors import InvalidInput
from trackplan.planner.exports.nurbs import Nurbs, fit_nurbs
from trackplan.planner.trajectory import Trajectory

VDA5050_VERSIONS = ("2.0.0", "2.1.0", "3.0.0")
#: Spacing of the reference points an edge's NURBS is fitted to, m.
FIT_SPACING = 0.004
_MAX_FIT_POINTS = 100_000


@dataclass(frozen=True)
class Waypoint:
    """A node of the order: its id, position (m) and heading (rad, None: free)."""

    node_id: str
    x: float
    y: float
    theta: float | None = None


@dataclass(frozen=True)
class Leg:
    """The path between two consecutive nodes: reference arc lengths ``s0`` .. ``s1`` (m),
    its NURBS, the largest |v| and |omega| planned on it and whether it is driven in
    reverse."""

    s0: float
    s1: float
    nurbs: Nurbs
    max_speed: float
    max_rotation_speed: float
    reverse: bool

    @property
    def length(self) -> float:
        return self.s1 - self.s0


class Reference:
    """A cubic interpolant through the path's points, by chord length ``s`` (m)."""

    def __init__(self, path: np.ndarray) -> None:
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if pts.shape[0] == 0:
            raise InvalidInput("the path has no points", field="path")
        steps = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
        pts = pts[np.concatenate([[True], steps > 1e-12])]
        self.points = pts
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        self.length = float(self.s[-1])
        k = min(3, len(pts) - 1)
        self._spline = make_interp_spline(self.s, pts, k=k) if k >= 1 else None

    def __call__(self, s: np.ndarray) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        if self._spline is None:
            return np.repeat(self.points[:1], s.size, axis=0)
        return np.asarray(self._spline(s))

    def dense(self, s0: float, s1: float) -> np.ndarray:
        n = int(min(_MAX_FIT_POINTS, max(8, math.ceil((s1 - s0) / FIT_SPACING) + 1)))
        return self(np.linspace(s0, s1, n))

    def arc_length(self, s0: float, s1: float) -> float:
        pts = self.dense(s0, s1)
        return float(np.hypot(*np.diff(pts, axis=0).T).sum())

    def locate(self, x: float, y: float, after: float, slack: float) -> float:
        """The reference arc length of the earliest close pass at (x, y) at or after
        ``after``: the first vertex within ``slack`` of the nearest one, refined between
        its neighbours."""
        i0 = int(np.searchsorted(self.s, after, side="left"))
        cand = self.points[i0:]
        if cand.shape[0] == 0:
            return self.length
        d = np.hypot(cand[:, 0] - x, cand[:, 1] - y)
        near = np.flatnonzero(d <= d.min() + slack)
        i = i0 + int(near[0])
        lo = max(self.s[max(i - 1, 0)], after)
        hi = self.s[min(i + 1, len(self.s) - 1)]
        if hi <= lo:
            return float(lo)
        grid = np.linspace(lo, hi, 401)
        pts = self(grid)
        return float(grid[int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))])


def _wrap(theta: float) -> float:
    wrapped = math.atan2(math.sin(theta), math.cos(theta))
    return min(max(wrapped, -3.14159265359), 3.14159265359)


def legs(path: np.ndarray, trajectory: Trajectory, waypoints: Sequence[Waypoint], *,
         tolerance: float = 0.002) -> tuple[list[float], list[Leg], Reference]:
    """Split ``path`` at the waypoints (the first is its start, the last its end) and fit
    each leg; returns the waypoints' reference arc lengths, the legs and the reference."""
    if len(waypoints) < 2:
        raise InvalidInput("an order needs at least a start and a goal", field="waypoints")
    ref = Reference(path)
    slack = 0.5 * float(np.median(np.diff(ref.s))) if len(ref.s) > 1 else 0.0
    cuts = [0.0]
    for wp in waypoints[1:-1]:
        cuts.append(ref.locate(wp.x, wp.y, cuts[-1], slack))
    cuts.append(ref.length)
    # The samples' arc lengths on the reference (the two agree to a fraction of a mm per m).
    s_traj = np.asarray(trajectory.s, dtype=float)
    total = float(s_traj[-1] - s_traj[0])
    scale = ref.length / total if total > 0 else 0.0
    s_ref = (s_traj - s_traj[0]) * scale
    v = np.asarray(trajectory.v, dtype=float)
    omega = np.asarray(trajectory.omega, dtype=float)
    out = []
    for k, (s0, s1) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        nurbs = fit_nurbs(ref.dense(s0, s1), tolerance=tolerance)
        eps = 1e-6 + 1e-9 * ref.length
        inside = (s_ref >= s0 - eps) & (s_ref <= s1 + eps)
        if k == len(cuts) - 2:
            inside[-1] = True
        if k == 0:
            inside[0] = True
        moving = inside & (np.abs(v) > 1e-9)
        reverse = bool(moving.any() and np.count_nonzero(v[moving] < 0) > moving.sum() / 2)
        out.append(Leg(s0=float(s0), s1=float(s1), nurbs=nurbs,
                       max_speed=float(np.abs(v[inside]).max(initial=0.0)),
                       max_rotation_speed=float(np.abs(omega[inside]).max(initial=0.0)),
                       reverse=reverse))
    return cuts, out, ref


def _timestamp(when: datetime) -> str:
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return when.astimezone(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _trajectory(nurbs: Nurbs) -> dict:
    return {
        "degree": int(nurbs.degree),
        "knotVector": [min(max(float(k), 0.0), 1.0) for k in nurbs.knots],
        "controlPoints": [{"x": float(x), "y": float(y)} for x, y in nurbs.control_points],
    }


def order(path: np.ndarray, trajectory: Trajectory, waypoints: Sequence[Waypoint], *,
          version: str = "2.1.0", map_id: str, manufacturer: str = "trackplan",
          serial_number: str = "unknown", order_id: str, order_update_id: int = 0,
          header_id: int = 0, timestamp: datetime | None = None,
          tolerance: float = 0.002) -> dict:
    """The VDA 5050 ``version`` order of the route (see the module docstring); ``timestamp``
    defaults to now."""
    if version not in VDA5050_VERSIONS:
        raise InvalidInput(f"version: {version!r} is not one of {', '.join(VDA5050_VERSIONS)}",
                           field="version")
    v3 = version.startswith("3.")
    cuts, route, ref = legs(path, trajectory, waypoints, tolerance=tolerance)
    nodes = []
    for i, (wp, s) in enumerate(zip(waypoints, cuts, strict=True)):
        x, y = (float(c) for c in ref(np.array([s]))[0])
        position: dict = {"x": x, "y": y}
        if wp.theta is not None:
            position["theta"] = _wrap(float(wp.theta))
        position["mapId"] = map_id
        nodes.append({"nodeId": wp.node_id, "sequenceId": 2 * i, "released": True,
                      "nodePosition": position, "actions": []})
    edges = []
    for i, leg in enumerate(route):
        start, end = waypoints[i], waypoints[i + 1]
        edge: dict = {"edgeId": f"{start.node_id}-{end.node_id}", "sequenceId": 2 * i + 1,
                      "released": True}
        if not v3:
            edge["startNodeId"] = start.node_id
            edge["endNodeId"] = end.node_id
        edge["maximumSpeed" if v3 else "maxSpeed"] = leg.max_speed
        edge["maxRotationSpeed"] = leg.max_rotation_speed
        if leg.reverse:
            edge["orientation"] = math.pi  # the schemas' bound is 3.14159265359
            edge["orientationType"] = "TANGENTIAL"
        edge["length"] = ref.arc_length(leg.s0, leg.s1)
        edge["trajectory"] = _trajectory(leg.nurbs)
        edge["actions"] = []
        edges.append(edge)
    return {
        "headerId": int(header_id),
        "timestamp": _timestamp(timestamp or datetime.now(UTC)),
        "version": version,
        "manufacturer": manufacturer,
        "serialNumber": serial_number,
        "orderId": order_id,
        "orderUpdateId": int(order_update_id),
        "nodes": nodes,
        "edges": edges,
    }
