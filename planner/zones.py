"""Site zones: the VDA 5050 3.0 ``zoneSet`` object, validated, and what each zone type does to
a plan (docs/api.md, Zones).

:func:`parse_zone_set` validates the JSON data of a zone set (its own rules, written after the
3.0 schema's ``definitions/zoneSet``, plus what a JSON schema cannot say: simple polygons,
unique zone ids, a positive ``maximumSpeed``) and raises :class:`ZoneInvalid` naming the zone
and the field. :func:`check_on_map` refuses a zone that leaves the map.

What the planner does with each type (the zone applies where the robot's centre is, except
BLOCKED, which the whole body avoids):

- ``BLOCKED``: :func:`blocked_cells` rasterizes the polygon conservatively (every cell its
  closed polygon touches) into the blocked cells before inflation, so the robot radius (and a
  footprint checked against the costmap) keeps the body out of it;
- ``SPEED_LIMIT``: :func:`node_speed_caps` caps both nodes of every timing segment that comes
  within reach of the polygon (the timing stage's per-node cap, ``TimingPath.v_cap``), so the
  speed is at most ``maximumSpeed`` while the centre is inside and the robot slows before it
  within a_max;
- ``PENALTY`` / ``PRIORITY``: :func:`search_costs` adds to the search's step-cost array
  (:data:`PENALTY_BASE` ** factor - 1 inside a PENALTY zone; with a PRIORITY zone in the set a
  :data:`PRIORITY_BAND` everywhere, which a PRIORITY zone of factor f lowers, with the
  inflation band, by (1 - f) inside it). Every addition is >= 0, so no step costs less than
  its length and the octile heuristic stays admissible;
- ``DIRECTED`` / ``BIDIRECTED``: :func:`direction_field` gives the search a per-cell rule
  (:class:`DirectionField`): a SOFT cost against the direction (across its axis for
  BIDIRECTED), moves forbidden against it (RESTRICTED DIRECTED: heading within 90 degrees of
  the direction), or off it (STRICT DIRECTED, RESTRICTED BIDIRECTED: within
  :data:`STRICT_TOLERANCE` of the direction, or of it or its opposite);
  :func:`check_trajectory` verifies the final samples' heading of travel in the zone and
  raises :class:`ZoneViolated` by name when smoothing broke a rule;
- the other types (LINE_GUIDED, RELEASE, COORDINATED_REPLANNING, ACTION) are kept and
  reported back; :func:`crossing_warnings` says which ones a plan's centre crosses.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from trackplan.planner.errors import (
    PointInBlockedZone,
    ZoneInvalid,
    ZoneViolated,
    echo,
    echo_text,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.trajectory import Trajectory

ZONE_TYPES = ("BLOCKED", "LINE_GUIDED", "RELEASE", "COORDINATED_REPLANNING", "SPEED_LIMIT",
              "ACTION", "PRIORITY", "PENALTY", "DIRECTED", "BIDIRECTED")
#: Types the planner acts on; the others are stored and reported (crossing_warnings).
PLANNED_TYPES = ("BLOCKED", "SPEED_LIMIT", "PRIORITY", "PENALTY", "DIRECTED", "BIDIRECTED")
RELEASE_LOSS_BEHAVIORS = ("STOP", "CONTINUE", "EVACUATE")
BLOCKING_TYPES = ("NONE", "SOFT", "SINGLE", "HARD")
DIRECTED_LIMITATIONS = ("SOFT", "RESTRICTED", "STRICT")
BIDIRECTED_LIMITATIONS = ("SOFT", "RESTRICTED")
_ACTION_LISTS = ("entryActions", "duringActions", "exitActions")

#: Most zones per set and vertices per zone (the raster and the checks are linear in them).
MAX_ZONES = 1000
MAX_VERTICES = 1000

#: A PENALTY zone of factor p adds PENALTY_BASE ** p - 1 to the step-cost multiplier of its
#: cells (p = 0: nothing; p = 0.5: a step costs about 32 times its length; p = 1: 1000 times,
#: so the route crosses it only when no detour under 1000 times as long exists).
PENALTY_BASE = 1000.0
#: With any PRIORITY zone in the set every cell's step cost carries this band (a step costs
#: 1 + PRIORITY_BAND times its length); inside a PRIORITY zone of factor f the band (and the
#: inflation band) is multiplied by (1 - f): factor 1 makes the zone's steps cost their plain
#: length, half of the others'.
PRIORITY_BAND = 1.0
#: DIRECTED SOFT: a step against the direction costs up to this much more per length
#: (times the cosine of the angle beyond 90 degrees); BIDIRECTED SOFT the same across the
#: axis (times |sin| of the angle to it).
SOFT_WEIGHT = 2.0
#: STRICT DIRECTED and RESTRICTED BIDIRECTED: the heading of travel stays within this angle
#: (rad) of the direction (or of its opposite, BIDIRECTED). An 8-connected grid move is at
#: most 22.5 degrees from any direction, so 45 degrees always leaves two moves along it.
STRICT_TOLERANCE = math.pi / 4
#: RESTRICTED DIRECTED: the search takes only moves strictly within 90 degrees of the
#: direction (cosine above this), so the smoothed curve keeps a margin; the trajectory is
#: then checked against 90 degrees itself.
RESTRICTED_MIN_COS = 1e-6
#: RESTRICTED and STRICT rules reach this many cells beyond their polygon in the search
#: (into cells no direction zone holds), as far as the smoothed curve may cut the grid
#: route's corners (the pipeline keeps the same margin from obstacles).
DIRECTION_MARGIN_CELLS = 2.0
#: Samples that move less than this (m) between neighbours have no heading of travel
#: (turning in place, stops): the direction rules do not judge them.
MIN_TRAVEL = 1e-6
#: Relative tolerance of the speed check on the samples (the timing's own check is 1e-6).
SPEED_RTOL = 1e-6

# Direction kinds of a cell (DirectionField.kind).
NO_RULE, DIRECTED_SOFT, DIRECTED_RESTRICTED, DIRECTED_STRICT = 0, 1, 2, 3
BIDIRECTED_SOFT, BIDIRECTED_RESTRICTED = 4, 5
_KINDS = {("DIRECTED", "SOFT"): DIRECTED_SOFT, ("DIRECTED", "RESTRICTED"): DIRECTED_RESTRICTED,
          ("DIRECTED", "STRICT"): DIRECTED_STRICT, ("BIDIRECTED", "SOFT"): BIDIRECTED_SOFT,
          ("BIDIRECTED", "RESTRICTED"): BIDIRECTED_RESTRICTED}


@dataclass(frozen=True, eq=False)
class Zone:
    """One zone. zone_id: the set's own id; zone_type: one of ZONE_TYPES; vertices: (k, 2)
    float64 world x, y in m, k >= 3, a simple polygon (either orientation); index: its
    position in the set's ``zones``. Type fields (None where the type has none):
    maximum_speed m/s (SPEED_LIMIT), factor in [0, 1] (PRIORITY / PENALTY), direction rad and
    limitation (DIRECTED / BIDIRECTED)."""

    zone_id: str
    zone_type: str
    vertices: np.ndarray
    index: int
    maximum_speed: float | None = None
    factor: float | None = None
    direction: float | None = None
    limitation: str | None = None

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(n,) bool: the points (n, 2) m lie inside the polygon or on its boundary."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        return points_in_polygon(pts, self.vertices) | (
            polygon_distance(pts, self.vertices) <= 1e-12)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """(n,) m: from each point (n, 2) to the polygon (0 inside)."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.where(points_in_polygon(pts, self.vertices), 0.0,
                        polygon_distance(pts, self.vertices))


@dataclass(frozen=True, eq=False)
class ZoneSet:
    """A validated zone set: map_id (the site's own name for the map, echoed in exports),
    zone_set_id, zones, and data, the JSON object as given (stored and answered back)."""

    map_id: str
    zone_set_id: str
    zones: tuple[Zone, ...]
    data: dict

    def content_hash(self) -> str:
        """sha256 hex digest of the set's canonical JSON (sorted keys): the costmap cache's
        and the plan id's zone part."""
        text = json.dumps(self.data, sort_keys=True, separators=(",", ":"),
                          ensure_ascii=False)
        return "zones:" + hashlib.sha256(text.encode()).hexdigest()

    def of_type(self, *types: str) -> tuple[Zone, ...]:
        """The zones of these types, in order."""
        return tuple(z for z in self.zones if z.zone_type in types)


# --------------------------------------------------------------------------- validation


def _fail(message: str, field: str, zone_id: str | None = None,
          index: int | None = None) -> ZoneInvalid:
    where = "" if index is None else (
        f"zone {echo_text(zone_id, 80)!r} (zones[{index}])" if zone_id is not None
        else f"zones[{index}]")
    text = f"{where}: {message}" if where else message
    return ZoneInvalid(f"{text} (field {field})", zone_id=zone_id, field=field)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(
        value)


def _string(obj: dict, key: str, field: str, zone_id: str | None, index: int | None,
            required: bool) -> str | None:
    if key not in obj:
        if required:
            raise _fail(f"the required field {key} is missing", field, zone_id, index)
        return None
    value = obj[key]
    if not isinstance(value, str):
        raise _fail(f"{key} must be a string, got {echo(value, 60)}", field, zone_id, index)
    return value


def _number(obj: dict, key: str, field: str, zone_id: str, index: int,
            lo: float | None = None, hi: float | None = None) -> float:
    if key not in obj:
        raise _fail(f"the required field {key} is missing", field, zone_id, index)
    value = obj[key]
    if not _is_number(value):
        raise _fail(f"{key} must be a finite number, got {echo(value, 60)}", field, zone_id,
                    index)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise _fail(f"{key} must be in [{lo}, {hi}], got {value!r}", field, zone_id, index)
    return float(value)


def _enum(obj: dict, key: str, allowed: Sequence[str], field: str, zone_id: str | None,
          index: int | None) -> str:
    value = _string(obj, key, field, zone_id, index, required=True)
    if value not in allowed:
        raise _fail(f"{key} must be one of {', '.join(allowed)}, got {echo(value, 60)}", field,
                    zone_id, index)
    assert value is not None
    return value


def _vertices(obj: dict, field: str, zone_id: str, index: int) -> np.ndarray:
    if "vertices" not in obj:
        raise _fail("the required field vertices is missing", field, zone_id, index)
    value = obj["vertices"]
    if not isinstance(value, list):
        raise _fail(f"vertices must be an array of {{x, y}}, got {echo(value, 60)}", field,
                    zone_id, index)
    if len(value) < 3:
        raise _fail(f"a zone needs at least 3 vertices, got {len(value)}", field, zone_id,
                    index)
    if len(value) > MAX_VERTICES:
        raise _fail(f"at most {MAX_VERTICES} vertices per zone, got {len(value)}", field,
                    zone_id, index)
    out = np.empty((len(value), 2))
    for j, vertex in enumerate(value):
        vf = f"{field}[{j}]"
        if not isinstance(vertex, dict):
            raise _fail(f"vertices[{j}] must be an object {{x, y}}, got {echo(vertex, 60)}", vf,
                        zone_id, index)
        for k, key in enumerate(("x", "y")):
            if key not in vertex:
                raise _fail(f"vertices[{j}]: the required field {key} is missing",
                            f"{vf}.{key}", zone_id, index)
            if not _is_number(vertex[key]):
                raise _fail(f"vertices[{j}].{key} must be a finite number (m), got "
                            f"{echo(vertex[key], 60)}", f"{vf}.{key}", zone_id, index)
            out[j, k] = float(vertex[key])
    _check_simple(out, field, zone_id, index)
    return out


def _check_actions(obj: dict, field: str, zone_id: str, index: int) -> None:
    for key in _ACTION_LISTS:
        kf = f"{field}.{key}"
        if key not in obj:
            raise _fail(f"the required field {key} is missing (ACTION zones)", kf, zone_id,
                        index)
        actions = obj[key]
        if not isinstance(actions, list):
            raise _fail(f"{key} must be an array of actions, got {echo(actions, 60)}", kf,
                        zone_id, index)
        for j, action in enumerate(actions):
            af = f"{kf}[{j}]"
            if not isinstance(action, dict):
                raise _fail(f"{key}[{j}] must be an object, got {echo(action, 60)}", af,
                            zone_id, index)
            _string(action, "actionType", f"{af}.actionType", zone_id, index, required=True)
            _enum(action, "blockingType", BLOCKING_TYPES, f"{af}.blockingType", zone_id, index)
            _string(action, "actionDescriptor", f"{af}.actionDescriptor", zone_id, index,
                    required=False)
            if "retriable" in action and not isinstance(action["retriable"], bool):
                raise _fail("retriable must be true or false", f"{af}.retriable", zone_id,
                            index)
            params = action.get("actionParameters", [])
            if not isinstance(params, list):
                raise _fail("actionParameters must be an array", f"{af}.actionParameters",
                            zone_id, index)
            for m, param in enumerate(params):
                pf = f"{af}.actionParameters[{m}]"
                if not isinstance(param, dict):
                    raise _fail("an action parameter must be an object {key, value}", pf,
                                zone_id, index)
                _string(param, "key", f"{pf}.key", zone_id, index, required=True)
                if "value" not in param:
                    raise _fail("the required field value is missing", f"{pf}.value",
                                zone_id, index)
                if param["value"] is None:
                    raise _fail("value must not be null", f"{pf}.value", zone_id, index)


def _zone(obj: Any, index: int, prefix: str, seen: dict[str, int]) -> Zone:
    field = f"{prefix}zones[{index}]"
    if not isinstance(obj, dict):
        raise _fail(f"a zone must be an object, got {echo(obj, 60)}", field, None, index)
    zone_id = _string(obj, "zoneId", f"{field}.zoneId", None, index, required=True)
    assert zone_id is not None
    if zone_id in seen:
        raise _fail(f"zoneId is not unique in the set (also zones[{seen[zone_id]}])",
                    f"{field}.zoneId", zone_id, index)
    seen[zone_id] = index
    zone_type = _enum(obj, "zoneType", ZONE_TYPES, f"{field}.zoneType", zone_id, index)
    _string(obj, "zoneDescriptor", f"{field}.zoneDescriptor", zone_id, index, required=False)
    vertices = _vertices(obj, f"{field}.vertices", zone_id, index)
    kw: dict[str, Any] = {}
    if zone_type == "RELEASE":
        _enum(obj, "releaseLossBehavior", RELEASE_LOSS_BEHAVIORS,
              f"{field}.releaseLossBehavior", zone_id, index)
    elif zone_type == "SPEED_LIMIT":
        speed = _number(obj, "maximumSpeed", f"{field}.maximumSpeed", zone_id, index)
        if speed <= 0:
            raise _fail(f"maximumSpeed must be > 0 m/s, got {speed!r}", f"{field}.maximumSpeed",
                        zone_id, index)
        kw["maximum_speed"] = speed
    elif zone_type == "ACTION":
        _check_actions(obj, field, zone_id, index)
    elif zone_type in ("PRIORITY", "PENALTY"):
        key = "priorityFactor" if zone_type == "PRIORITY" else "penaltyFactor"
        kw["factor"] = _number(obj, key, f"{field}.{key}", zone_id, index, 0.0, 1.0)
    elif zone_type in ("DIRECTED", "BIDIRECTED"):
        kw["direction"] = _number(obj, "direction", f"{field}.direction", zone_id, index)
        key = "directedLimitation" if zone_type == "DIRECTED" else "bidirectedLimitation"
        allowed = DIRECTED_LIMITATIONS if zone_type == "DIRECTED" else BIDIRECTED_LIMITATIONS
        kw["limitation"] = _enum(obj, key, allowed, f"{field}.{key}", zone_id, index)
    return Zone(zone_id=zone_id, zone_type=zone_type, vertices=vertices, index=index, **kw)


def parse_zone_set(data: Any, *, prefix: str = "") -> ZoneSet:
    """The validated :class:`ZoneSet` of ``data`` (the JSON object of a VDA 5050 3.0
    ``zoneSet``: mapId, zoneSetId, zones, optional zoneSetDescriptor).

    ``prefix`` is put before every field name (``"zones."`` when the set is a plan request's
    ``zones``). Raises :class:`ZoneInvalid` naming the zone id and the field: a missing
    required field, a wrong type, an unknown zoneType or limitation, fewer than 3 vertices, a
    factor outside [0, 1], a self-intersecting or degenerate polygon, a repeated zoneId, a
    maximumSpeed <= 0.
    """
    name = prefix.rstrip(".") or "zone set"
    if not isinstance(data, dict):
        raise _fail(f"the {name} must be an object (mapId, zoneSetId, zones), got "
                    f"{echo(data, 60)}", prefix.rstrip(".") or "zoneSet")
    map_id = _string(data, "mapId", f"{prefix}mapId", None, None, required=True)
    set_id = _string(data, "zoneSetId", f"{prefix}zoneSetId", None, None, required=True)
    _string(data, "zoneSetDescriptor", f"{prefix}zoneSetDescriptor", None, None,
            required=False)
    if "zones" not in data:
        raise _fail("the required field zones is missing", f"{prefix}zones")
    zones = data["zones"]
    if not isinstance(zones, list):
        raise _fail(f"zones must be an array, got {echo(zones, 60)}", f"{prefix}zones")
    if len(zones) > MAX_ZONES:
        raise _fail(f"at most {MAX_ZONES} zones per set, got {len(zones)}", f"{prefix}zones")
    seen: dict[str, int] = {}
    parsed = tuple(_zone(z, i, prefix, seen) for i, z in enumerate(zones))
    assert map_id is not None and set_id is not None
    return ZoneSet(map_id=map_id, zone_set_id=set_id, zones=parsed, data=data)


def check_on_map(zone_set: ZoneSet, grid: OccupancyGrid, *, prefix: str = "") -> None:
    """:class:`ZoneInvalid` naming the first vertex (zone and field) outside ``grid``'s
    extent: a zone must lie on its map (its polygon inside the map's rectangle, which holds
    when every vertex does)."""
    rows, cols = grid.shape
    for zone in zone_set.zones:
        uv = grid.world_to_local(zone.vertices)
        tol = 1e-9 * max(rows, cols)
        out = (uv[:, 0] < -tol) | (uv[:, 0] > cols + tol) | (uv[:, 1] < -tol) | (
            uv[:, 1] > rows + tol)
        if np.any(out):
            j = int(np.argmax(out))
            x, y = zone.vertices[j]
            raise _fail(
                f"vertex {j} at ({x:.3f}, {y:.3f}) lies outside the map (its grid covers "
                f"{cols * grid.resolution:.3f} x {rows * grid.resolution:.3f} m from the origin "
                f"({grid.origin[0]:.3f}, {grid.origin[1]:.3f}))",
                f"{prefix}zones[{zone.index}].vertices[{j}]", zone.zone_id, zone.index)


# --------------------------------------------------------------------------- geometry


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def _check_simple(v: np.ndarray, field: str, zone_id: str, index: int) -> None:
    """ZoneInvalid unless the closed polygon v (k, 2) is simple: no zero-length edge, no two
    non-adjacent edges that meet (touching counts), adjacent edges meeting only at their
    shared vertex, and a non-zero area."""
    k = len(v)
    nxt = np.roll(v, -1, axis=0)
    d = nxt - v
    scale = max(float(np.max(np.abs(v))), 1.0)
    eps = 1e-12 * scale * scale
    short = np.hypot(d[:, 0], d[:, 1]) <= 1e-12 * scale
    if np.any(short):
        first = int(np.argmax(short))
        raise _fail(f"vertices {first} and {(first + 1) % k} coincide (a zero-length edge)",
                    field, zone_id, index)
    pairs = np.triu_indices(k, 1)
    i, j = np.asarray(pairs[0]), np.asarray(pairs[1])
    p, r, q, s = v[i], d[i], v[j], d[j]
    qp = q - p
    rxs = _cross(r[:, 0], r[:, 1], s[:, 0], s[:, 1])
    o1 = _cross(r[:, 0], r[:, 1], qp[:, 0], qp[:, 1])  # q against edge i
    o2 = _cross(r[:, 0], r[:, 1], qp[:, 0] + s[:, 0], qp[:, 1] + s[:, 1])  # q + s against i
    o3 = _cross(s[:, 0], s[:, 1], -qp[:, 0], -qp[:, 1])  # p against edge j
    o4 = _cross(s[:, 0], s[:, 1], -qp[:, 0] + r[:, 0], -qp[:, 1] + r[:, 1])  # p + r against j
    crossing = (o1 * o2 <= eps) & (o3 * o4 <= eps)
    collinear = (np.abs(rxs) <= eps) & (np.abs(o1) <= eps)
    # collinear edges meet only if their projections overlap
    rr = np.maximum(np.sum(r * r, axis=1), eps)
    t0 = np.sum(qp * r, axis=1) / rr
    t1 = t0 + np.sum(s * r, axis=1) / rr
    overlap = np.minimum(np.maximum(t0, t1), 1.0) - np.maximum(np.minimum(t0, t1), 0.0)
    meets = np.where(collinear, overlap >= -1e-12, crossing)
    adjacent = (j == i + 1) | ((i == 0) & (j == k - 1))
    # adjacent edges share one vertex: they meet elsewhere only when they fold back on
    # themselves (collinear with overlap beyond the shared point)
    bad = np.where(adjacent, collinear & (overlap > 1e-12), meets)
    if np.any(bad):
        m = int(np.argmax(bad))
        a, b = int(i[m]), int(j[m])
        raise _fail(f"the polygon intersects itself: edge {a} ({a}-{(a + 1) % k}) meets edge "
                    f"{b} ({b}-{(b + 1) % k})", field, zone_id, index)
    area = 0.5 * float(np.sum(_cross(v[:, 0], v[:, 1], nxt[:, 0], nxt[:, 1])))
    if abs(area) <= eps:
        raise _fail("the polygon has no area", field, zone_id, index)


def points_in_polygon(xy: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(n,) bool, even-odd rule: the points (n, 2) lie strictly inside the polygon (k, 2)
    (points on the boundary may go either way; see :meth:`Zone.contains`)."""
    x, y = xy[:, 0][:, None], xy[:, 1][:, None]
    ax, ay = vertices[:, 0][None, :], vertices[:, 1][None, :]
    bx, by = np.roll(vertices[:, 0], -1)[None, :], np.roll(vertices[:, 1], -1)[None, :]
    spans = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (y - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(spans & (x < xc), axis=1) % 2 == 1


def polygon_distance(xy: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(n,) m: distance from each point (n, 2) to the polygon's boundary (k, 2)."""
    a = vertices[None, :, :]
    d = np.roll(vertices, -1, axis=0)[None, :, :] - a
    p = xy[:, None, :] - a
    t = np.clip(np.sum(p * d, axis=2) / np.maximum(np.sum(d * d, axis=2), 1e-300), 0.0, 1.0)
    diff = p - t[:, :, None] * d
    return np.sqrt(np.min(np.sum(diff * diff, axis=2), axis=1))


# --------------------------------------------------------------------------- raster


@numba.njit(cache=True)
def _fill_centres(poly, rows, cols, out):  # pragma: no cover - compiled
    """Mark every cell (row, col) whose centre (col + 0.5, row + 0.5), in grid units, is
    inside the polygon ``poly`` (k, 2) (u, v) by the even-odd rule, row by row."""
    k = poly.shape[0]
    vmin, vmax = poly[:, 1].min(), poly[:, 1].max()
    r0 = max(int(math.floor(vmin - 0.5)), 0)
    r1 = min(int(math.ceil(vmax - 0.5)), rows - 1)
    xs = np.empty(k)
    for r in range(r0, r1 + 1):
        yc = r + 0.5
        m = 0
        for i in range(k):
            ax, ay = poly[i, 0], poly[i, 1]
            bx, by = poly[(i + 1) % k, 0], poly[(i + 1) % k, 1]
            if (ay > yc) != (by > yc):
                xs[m] = ax + (yc - ay) * (bx - ax) / (by - ay)
                m += 1
        crossings = np.sort(xs[:m])
        for j in range(0, m - 1, 2):
            c0 = max(int(math.ceil(crossings[j] - 0.5)), 0)
            c1 = min(int(math.floor(crossings[j + 1] - 0.5)), cols - 1)
            for c in range(c0, c1 + 1):
                if c + 0.5 > crossings[j] and c + 0.5 < crossings[j + 1]:
                    out[r, c] = True


@numba.njit(cache=True)
def _touch_edges(poly, rows, cols, eps, out):  # pragma: no cover - compiled
    """Mark every cell whose closed unit square an edge of ``poly`` (k, 2) (grid units)
    touches, widened by eps cells: per edge, per row band [r, r + 1] the edge crosses, the
    columns its clipped piece spans."""
    k = poly.shape[0]
    for i in range(k):
        ax, ay = poly[i, 0], poly[i, 1]
        bx, by = poly[(i + 1) % k, 0], poly[(i + 1) % k, 1]
        lo, hi = min(ay, by), max(ay, by)
        r0 = max(int(math.floor(lo - eps)), 0)
        r1 = min(int(math.floor(hi + eps)), rows - 1)
        for r in range(r0, r1 + 1):
            # the edge's part with v in [r - eps, r + 1 + eps]
            if by != ay:
                t0 = (r - eps - ay) / (by - ay)
                t1 = (r + 1 + eps - ay) / (by - ay)
                ta, tb = max(min(t0, t1), 0.0), min(max(t0, t1), 1.0)
                if ta > tb:
                    continue
            else:
                ta, tb = 0.0, 1.0
            ua = ax + ta * (bx - ax)
            ub = ax + tb * (bx - ax)
            c0 = max(int(math.floor(min(ua, ub) - eps)), 0)
            c1 = min(int(math.floor(max(ua, ub) + eps)), cols - 1)
            for c in range(c0, c1 + 1):
                out[r, c] = True


def _local(zone: Zone, grid: OccupancyGrid) -> np.ndarray:
    return np.ascontiguousarray(grid.world_to_local(zone.vertices), dtype=np.float64)


def zone_window(zone: Zone, grid: OccupancyGrid, *, touched: bool
                ) -> tuple[tuple[slice, slice], np.ndarray]:
    """((rows, cols) slices of the grid, bool mask over them): the cells of the polygon's
    bounding box (plus a cell, clipped to the grid) that it touches (``touched``: every cell
    whose closed square meets the closed polygon, widened by 1e-9 cells, so a polygon along a
    cell border marks both sides) or whose centre lies inside it. Only the window is
    allocated, so many small zones on a large map cost their own size."""
    poly = _local(zone, grid)
    r0 = max(int(math.floor(float(poly[:, 1].min()))) - 1, 0)
    c0 = max(int(math.floor(float(poly[:, 0].min()))) - 1, 0)
    r1 = min(int(math.floor(float(poly[:, 1].max()))) + 1, grid.rows - 1)
    c1 = min(int(math.floor(float(poly[:, 0].max()))) + 1, grid.cols - 1)
    where = (slice(r0, max(r1 + 1, r0)), slice(c0, max(c1 + 1, c0)))
    out = np.zeros((max(r1 - r0 + 1, 0), max(c1 - c0 + 1, 0)), dtype=np.bool_)
    if out.size == 0:
        return where, out
    shifted = np.ascontiguousarray(poly - np.array([c0, r0], dtype=float))
    _fill_centres(shifted, out.shape[0], out.shape[1], out)
    if touched:
        _touch_edges(shifted, out.shape[0], out.shape[1], 1e-9, out)
    return where, out


def cells_touched(zone: Zone, grid: OccupancyGrid) -> np.ndarray:
    """bool (rows, cols): every cell whose closed square meets the closed polygon (see
    :func:`zone_window`)."""
    out = np.zeros(grid.shape, dtype=np.bool_)
    where, mask = zone_window(zone, grid, touched=True)
    out[where] = mask
    return out


def cells_centred(zone: Zone, grid: OccupancyGrid) -> np.ndarray:
    """bool (rows, cols): the cells whose centre lies inside the polygon."""
    out = np.zeros(grid.shape, dtype=np.bool_)
    where, mask = zone_window(zone, grid, touched=False)
    out[where] = mask
    return out


def blocked_cells(zone_set: ZoneSet | None, grid: OccupancyGrid) -> np.ndarray | None:
    """bool (rows, cols): the cells the set's BLOCKED zones touch (None without any), to be
    added to the map's blocked cells before inflation."""
    blocked = zone_set.of_type("BLOCKED") if zone_set is not None else ()
    if not blocked:
        return None
    out = np.zeros(grid.shape, dtype=bool)
    for zone in blocked:
        where, mask = zone_window(zone, grid, touched=True)
        out[where] |= mask
    return out


def search_costs(zone_set: ZoneSet | None, grid: OccupancyGrid,
                 band: np.ndarray) -> np.ndarray:
    """The search's step-cost array (float32, the grid's shape, >= 0): the inflation band
    ``band`` with the PENALTY and PRIORITY zones' additions (module doc; a cell belongs to a
    zone when its centre lies inside). Overlapping PENALTY zones take the largest penalty,
    overlapping PRIORITY zones the largest factor. ``band`` itself comes back without them."""
    penalties = zone_set.of_type("PENALTY") if zone_set is not None else ()
    priorities = zone_set.of_type("PRIORITY") if zone_set is not None else ()
    if not penalties and not priorities:
        return band
    cost = np.asarray(band, dtype=np.float32).copy()
    if priorities:
        keep = np.ones(grid.shape, dtype=np.float32)
        for zone in priorities:
            assert zone.factor is not None
            where, inside = zone_window(zone, grid, touched=False)
            window = keep[where]
            window[inside] = np.minimum(window[inside], np.float32(1.0 - zone.factor))
        cost += np.float32(PRIORITY_BAND)
        cost *= keep
    for zone in penalties:
        assert zone.factor is not None
        where, inside = zone_window(zone, grid, touched=False)
        window = cost[where]
        # overlapping penalties: the largest one counts, added once to the (priority) band
        extra = np.float32(PENALTY_BASE ** zone.factor - 1.0)
        base = np.asarray(band, dtype=np.float32)[where]
        if priorities:
            base = (base + np.float32(PRIORITY_BAND)) * keep[where]
        window[inside] = np.maximum(window[inside], base[inside] + extra)
    return cost


@dataclass(frozen=True, eq=False)
class DirectionField:
    """The DIRECTED / BIDIRECTED rules per cell for the search (see search.astar).

    kind: uint8 (rows, cols): NO_RULE or one of the DIRECTED_* / BIDIRECTED_* codes.
    cos, sin: float64 (rows, cols): the zone's direction in the grid's own frame (the world
        direction minus the map's yaw). zone_index: int32 (rows, cols), the zone's index in the
        set (-1: none), to name it.
    """

    kind: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    zone_index: np.ndarray


def direction_field(zone_set: ZoneSet | None, grid: OccupancyGrid, *,
                    prefix: str = "") -> DirectionField | None:
    """The set's DIRECTED / BIDIRECTED zones on ``grid`` (cells whose centre is inside), or
    None without any. Two such zones may not share a cell: :class:`ZoneInvalid` naming the
    later one."""
    directed = zone_set.of_type("DIRECTED", "BIDIRECTED") if zone_set is not None else ()
    if not directed:
        return None
    kind = np.zeros(grid.shape, dtype=np.uint8)
    cos = np.zeros(grid.shape)
    sin = np.zeros(grid.shape)
    owner = np.full(grid.shape, -1, dtype=np.int32)
    yaw = grid.origin[2]

    def claim(zone: Zone, where: tuple[slice, slice], cells: np.ndarray) -> None:
        assert zone.direction is not None and zone.limitation is not None
        kind[where][cells] = _KINDS[(zone.zone_type, zone.limitation)]
        cos[where][cells] = math.cos(zone.direction - yaw)
        sin[where][cells] = math.sin(zone.direction - yaw)
        owner[where][cells] = zone.index

    for zone in directed:
        where, inside = zone_window(zone, grid, touched=False)
        mine = owner[where]
        clash = inside & (mine >= 0)
        if np.any(clash):
            other = zone_set.zones[int(mine[clash][0])]  # type: ignore[union-attr]
            raise _fail(f"overlaps {other.zone_type} zone {echo_text(other.zone_id, 80)!r}: "
                        "two direction zones may not share a cell",
                        f"{prefix}zones[{zone.index}].vertices", zone.zone_id, zone.index)
        claim(zone, where, inside)
    # the rules that forbid moves reach DIRECTION_MARGIN_CELLS beyond their zone, into cells
    # no zone holds (in the set's order), so the smoothed curve, which may cut the grid
    # route's corners by about that much, does not clip the zone the wrong way
    for zone in directed:
        if zone.limitation == "SOFT":
            continue
        where, ring = margin_window(zone, grid, DIRECTION_MARGIN_CELLS)
        claim(zone, where, ring & (owner[where] < 0))
    return DirectionField(kind=kind, cos=cos, sin=sin, zone_index=owner)


def margin_window(zone: Zone, grid: OccupancyGrid, cells: float
                  ) -> tuple[tuple[slice, slice], np.ndarray]:
    """((rows, cols) slices, bool mask): the cells whose centre lies outside the polygon but
    within ``cells`` cells of it."""
    poly = _local(zone, grid)
    pad = int(math.ceil(cells)) + 1
    r0 = max(int(math.floor(float(poly[:, 1].min()))) - pad, 0)
    c0 = max(int(math.floor(float(poly[:, 0].min()))) - pad, 0)
    r1 = min(int(math.floor(float(poly[:, 1].max()))) + pad, grid.rows - 1)
    c1 = min(int(math.floor(float(poly[:, 0].max()))) + pad, grid.cols - 1)
    where = (slice(r0, max(r1 + 1, r0)), slice(c0, max(c1 + 1, c0)))
    out = np.zeros((max(r1 - r0 + 1, 0), max(c1 - c0 + 1, 0)), dtype=bool)
    if out.size == 0:
        return where, out
    inside = np.zeros(out.shape, dtype=np.bool_)
    _fill_centres(np.ascontiguousarray(poly - np.array([c0, r0], dtype=float)),
                  out.shape[0], out.shape[1], inside)
    rr, cc = np.nonzero(~inside)
    centres = np.column_stack([cc + 0.5, rr + 0.5])
    for i in range(0, len(centres), 65536):  # bounded memory: cells x edges per chunk
        chunk = slice(i, i + 65536)
        near = polygon_distance(centres[chunk], poly - np.array([c0, r0], dtype=float)) <= cells
        out[rr[chunk][near], cc[chunk][near]] = True
    return where, out


# --------------------------------------------------------------------------- points, timing


def check_points(zone_set: ZoneSet | None, points: Sequence[tuple[str, float, float]],
                 radius: float = 0.0) -> None:
    """:class:`PointInBlockedZone` for the first (name, x, y) point (the start, a key point,
    the goal) inside a BLOCKED zone or closer than ``radius`` m (the robot's body) to one."""
    blocked = zone_set.of_type("BLOCKED") if zone_set is not None else ()
    for name, x, y in points:
        for zone in blocked:
            dist = float(zone.distance(np.array([[x, y]]))[0])
            if dist > 0 and dist >= radius:
                continue
            where = ("inside" if dist == 0 else
                     f"{dist:.3f} m from, closer than the robot radius {radius:g} m to,")
            label = name if name.startswith("key_points") else f"the {name}"
            raise PointInBlockedZone(
                f"{label} at ({x:.3f}, {y:.3f}) is {where} BLOCKED zone "
                f"{echo_text(zone.zone_id, 80)!r} (zones[{zone.index}])",
                x=x, y=y, zone_id=zone.zone_id, field=name)


def node_speed_caps(zone_set: ZoneSet | None, xy: np.ndarray, s_xy: np.ndarray,
                    s_nodes: np.ndarray, robot_v_min: float, *,
                    prefix: str = "") -> np.ndarray | None:
    """(N + 1,) m/s: the cap of each timing node from the SPEED_LIMIT zones (inf where none),
    or None without such zones.

    xy (m, 2) m: the path sampled densely at arc lengths s_xy (m,), spacing h. A segment
    [s_i, s_{i+1}] is capped when any sample on it (the nodes' own positions interpolated)
    lies within h / 2 of the polygon: between two samples the curve moves at most h, so no
    point of it inside the zone is missed. Both of its nodes then take the zone's
    maximumSpeed, so b = v^2, linear between them, stays under the cap on the whole segment.
    A maximumSpeed below robot.v_min is a :class:`ZoneInvalid` (the robot cannot be that
    slow while moving).
    """
    zones = zone_set.of_type("SPEED_LIMIT") if zone_set is not None else ()
    if not zones:
        return None
    caps = np.full(s_nodes.size, np.inf)
    h = float(np.max(np.diff(s_xy))) if s_xy.size > 1 else 0.0
    seg = np.clip(np.searchsorted(s_nodes, s_xy, side="right") - 1, 0, s_nodes.size - 2)
    for zone in zones:
        assert zone.maximum_speed is not None
        near = zone.distance(xy) <= 0.5 * h + 1e-12
        if not np.any(near):
            continue
        if zone.maximum_speed < robot_v_min:
            raise _fail(f"maximumSpeed = {zone.maximum_speed:g} m/s is below robot.v_min = "
                        f"{robot_v_min:g} m/s, and the planned path crosses the zone",
                        f"{prefix}zones[{zone.index}].maximumSpeed", zone.zone_id, zone.index)
        hit = np.unique(seg[near])
        # a sample exactly on a node belongs to both segments around it
        on_node = np.isin(s_xy[near], s_nodes)
        hit = np.union1d(hit, np.clip(seg[near][on_node] - 1, 0, s_nodes.size - 2))
        for nodes in (hit, hit + 1):
            caps[nodes] = np.minimum(caps[nodes], zone.maximum_speed)
    return caps


# --------------------------------------------------------------------------- the trajectory


def _travel_headings(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(midpoints (n-1, 2), heading of travel (n-1,) rad, moving (n-1,) bool) of each step
    between consecutive samples."""
    x, y = np.asarray(traj.x), np.asarray(traj.y)
    dx, dy = np.diff(x), np.diff(y)
    mid = np.column_stack([0.5 * (x[1:] + x[:-1]), 0.5 * (y[1:] + y[:-1])])
    return mid, np.arctan2(dy, dx), np.hypot(dx, dy) > MIN_TRAVEL


def _angle_off(heading: np.ndarray, direction: float) -> np.ndarray:
    """|heading - direction| wrapped to [0, pi]."""
    return np.abs(np.angle(np.exp(1j * (heading - direction))))


def _direction_broken(zone: Zone, heading: np.ndarray) -> tuple[np.ndarray, str]:
    """(bool per heading: the rule is broken, what the rule is)."""
    assert zone.direction is not None
    off = _angle_off(heading, zone.direction)
    if zone.zone_type == "DIRECTED" and zone.limitation == "RESTRICTED":
        return off > math.pi / 2 + 1e-9, "within 90 degrees of"
    if zone.zone_type == "DIRECTED" and zone.limitation == "STRICT":
        return off > STRICT_TOLERANCE + 1e-9, f"within {math.degrees(STRICT_TOLERANCE):g} " \
            "degrees of"
    if zone.zone_type == "BIDIRECTED" and zone.limitation == "RESTRICTED":
        axis = np.minimum(off, math.pi - off)
        return axis > STRICT_TOLERANCE + 1e-9, (
            f"within {math.degrees(STRICT_TOLERANCE):g} degrees of either way along")
    return np.zeros(heading.shape, dtype=bool), ""


def check_trajectory(zone_set: ZoneSet | None, traj: Trajectory, *, prefix: str = "") -> None:
    """:class:`ZoneViolated` naming the zone when the samples break one: a step between two
    samples whose midpoint is in a RESTRICTED / STRICT DIRECTED or RESTRICTED BIDIRECTED zone
    heading the wrong way, or a sample in a SPEED_LIMIT zone faster than its maximumSpeed
    (by more than SPEED_RTOL)."""
    if zone_set is None or not zone_set.zones:
        return
    mid, heading, moving = _travel_headings(traj)
    pts = np.column_stack([traj.x, traj.y])
    speed = np.abs(np.asarray(traj.v))
    for zone in zone_set.zones:
        if zone.zone_type in ("DIRECTED", "BIDIRECTED"):
            inside = zone.contains(mid) & moving
            broken, rule = _direction_broken(zone, heading)
            bad = inside & broken
            if np.any(bad):
                j = int(np.argmax(bad))
                assert zone.direction is not None
                raise ZoneViolated(
                    f"the smoothed trajectory heads {math.degrees(heading[j]):.1f} degrees at "
                    f"({mid[j, 0]:.3f}, {mid[j, 1]:.3f}) (t = {traj.t[j]:.2f} s) inside "
                    f"{zone.zone_type} {zone.limitation} zone {echo_text(zone.zone_id, 80)!r}, "
                    f"which allows only {rule} its direction "
                    f"{math.degrees(zone.direction):.1f} degrees",
                    zone_id=zone.zone_id, field=f"{prefix}zones[{zone.index}]")
        elif zone.zone_type == "SPEED_LIMIT":
            assert zone.maximum_speed is not None
            bad = zone.contains(pts) & (speed > zone.maximum_speed * (1 + SPEED_RTOL))
            if np.any(bad):
                j = int(np.argmax(bad))
                raise ZoneViolated(
                    f"the trajectory drives {speed[j]:.4f} m/s at ({pts[j, 0]:.3f}, "
                    f"{pts[j, 1]:.3f}) inside SPEED_LIMIT zone "
                    f"{echo_text(zone.zone_id, 80)!r} (maximumSpeed {zone.maximum_speed:g})",
                    zone_id=zone.zone_id, field=f"{prefix}zones[{zone.index}].maximumSpeed")


def crossing_warnings(zone_set: ZoneSet | None, path_xy: np.ndarray) -> list[str]:
    """One warning per zone of a type the planner does not act on (LINE_GUIDED, RELEASE,
    COORDINATED_REPLANNING, ACTION) that the path (m, 2), densely sampled, enters."""
    if zone_set is None:
        return []
    out = []
    pts = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    for zone in zone_set.zones:
        if zone.zone_type in PLANNED_TYPES or not np.any(zone.contains(pts)):
            continue
        out.append(f"the path crosses {zone.zone_type} zone {echo_text(zone.zone_id, 80)!r} "
                   f"(zones[{zone.index}]), which the planner does not act on: its rules are "
                   "the fleet's")
    return out


def zone_set_or_none(data: Any, *, prefix: str = "") -> ZoneSet | None:
    """:func:`parse_zone_set` of ``data`` (a ZoneSet comes back as it is), or None for None."""
    if data is None or isinstance(data, ZoneSet):
        return data
    return parse_zone_set(data, prefix=prefix)


# --------------------------------------------------------------------------- the pipeline's calls
#: Plan-time errors name the zones as a plan request carries them.
PLAN_PREFIX = "zones."
#: The path is sampled this many cells apart to find the timing segments a SPEED_LIMIT zone
#: reaches (node_speed_caps: a segment counts when a sample is within half this of the zone).
CAP_SAMPLE_CELLS = 0.25


def zones_hash(zone_set: ZoneSet | None) -> str:
    """The zone set's content hash, or ``"zones:none"`` without one (the costmap cache's and
    the plan id's zone part)."""
    return "zones:none" if zone_set is None else zone_set.content_hash()


def blocked_with_zones(blocked: np.ndarray, zone_set: ZoneSet | None,
                       grid: OccupancyGrid) -> np.ndarray:
    """The map's blocked cells (rows, cols) with the BLOCKED zones' cells added (a new array
    when there are any)."""
    extra = blocked_cells(zone_set, grid)
    return blocked if extra is None else (np.asarray(blocked, dtype=bool) | extra)


def body_blocked(problem: Any) -> np.ndarray:
    """bool (rows, cols): the cells the robot's body may not overlap, the map's blocked cells
    (unknown ones unless options.unknown_is_free) with the BLOCKED zones' cells: what a
    footprint check (planner/footprint.py, BlockedGrid.build) must run against for the
    footprint to keep out of BLOCKED zones as the radius does."""
    grid = problem.grid
    return blocked_with_zones(grid.blocked(unknown_is_free=problem.options.unknown_is_free),
                              problem.zones, grid)


def with_search_layers(cmap: Any, zone_set: ZoneSet | None, grid: OccupancyGrid) -> Any:
    """The costmap ``cmap`` with its ``search_cost`` (PENALTY / PRIORITY, 0 on lethal cells)
    and ``directions`` (DIRECTED / BIDIRECTED) set from the zone set; ``cmap`` itself when
    the set has none of those zones."""
    from dataclasses import replace

    cost = search_costs(zone_set, grid, cmap.cost)
    field = direction_field(zone_set, grid, prefix=PLAN_PREFIX)
    if cost is cmap.cost and field is None:
        return cmap
    search_cost = None if cost is cmap.cost else np.where(cmap.lethal, np.float32(0), cost)
    cells = np.zeros(grid.shape, dtype=bool) if field is None else field.kind != NO_RULE
    assert zone_set is not None
    for zone in zone_set.of_type("PRIORITY", "PENALTY"):
        where, mask = zone_window(zone, grid, touched=False)
        cells[where] |= mask
    return replace(cmap, search_cost=search_cost, directions=field, zone_cells=cells)


def _visited(cells: np.ndarray, zone_cells: np.ndarray) -> np.ndarray:
    """bool mask of the zone cells among the (k, 2) (row, col) cells (off-grid ones dropped),
    grown by one cell (8-neighbourhood)."""
    rows, cols = zone_cells.shape
    ok = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
    cells = cells[ok]
    hit = np.zeros(zone_cells.shape, dtype=bool)
    hit[cells[:, 0], cells[:, 1]] = True
    hit &= zone_cells
    grown = hit.copy()
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            grown[max(dr, 0):rows + min(dr, 0), max(dc, 0):cols + min(dc, 0)] |= hit[
                max(-dr, 0):rows + min(-dr, 0), max(-dc, 0):cols + min(-dc, 0)]
    return grown


def sites_follow_route(cmap: Any, grid: OccupancyGrid, route_cells: np.ndarray,
                       sites_xy: np.ndarray) -> bool:
    """Whether the any-angle route's polyline ``sites_xy`` (m, 2) keeps to the grid route's
    zones: pulled taut on the obstacles alone, it could cut through a PENALTY zone the search
    went round, leave a PRIORITY zone it kept to, or cross a DIRECTED zone against its
    direction. Accepted when the search zones' cells the polyline passes (sampled every
    quarter cell) and those of ``route_cells`` (k, 2) lie within a cell of each other; True
    without such zones."""
    zone_cells = getattr(cmap, "zone_cells", None)
    if zone_cells is None or not np.any(zone_cells):
        return True
    pts = np.asarray(sites_xy, dtype=float).reshape(-1, 2)
    seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    dense = [pts[:1]]
    for a, b, length in zip(pts[:-1], pts[1:], seg, strict=True):
        n = max(1, int(np.ceil(length / (0.25 * grid.resolution))))
        dense.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    line = grid.world_to_cell(np.vstack(dense))
    route = np.asarray(route_cells, dtype=np.int64).reshape(-1, 2)
    # each one's zone cells, grown by a cell, must hold the other's
    on_line, on_route = _visited(line, zone_cells), _visited(route, zone_cells)
    line_cells = np.zeros(zone_cells.shape, dtype=bool)
    ok = grid.in_bounds(line)
    line_cells[line[ok, 0], line[ok, 1]] = True
    route_mask = np.zeros(zone_cells.shape, dtype=bool)
    route_mask[route[:, 0], route[:, 1]] = True
    return bool(np.all(on_route[line_cells & zone_cells])
                and np.all(on_line[route_mask & zone_cells]))


def check_problem(problem: Any) -> None:
    """Before planning: every zone on the map (:func:`check_on_map`) and the start, the key
    points and the goal out of the BLOCKED zones by the robot radius (:func:`check_points`)."""
    zone_set = problem.zones
    if zone_set is None:
        return
    check_on_map(zone_set, problem.grid, prefix=PLAN_PREFIX)
    points = [("start", problem.start.x, problem.start.y)]
    points += [(f"key_points[{i}]", p.x, p.y) for i, p in enumerate(problem.key_points)]
    points.append(("goal", problem.goal.x, problem.goal.y))
    check_points(zone_set, points, radius=problem.robot.radius)


def cap_timing_path(problem: Any, curve: Any, nodes: Any) -> Any:
    """The timing path ``nodes`` (a planner.timing.TimingPath of ``curve``) with the
    SPEED_LIMIT zones' per-node caps (:func:`node_speed_caps`) as its ``v_cap``; ``nodes``
    itself without such zones on the way."""
    from dataclasses import replace

    if problem.zones is None or not problem.zones.of_type("SPEED_LIMIT"):
        return nodes
    length = float(nodes.s[-1] - nodes.s[0])
    h = CAP_SAMPLE_CELLS * problem.grid.resolution
    s = np.union1d(np.linspace(nodes.s[0], nodes.s[-1], max(2, int(length / h) + 2)),
                   nodes.s)
    x, y = curve.evaluate(s)[:2]
    caps = node_speed_caps(problem.zones, np.column_stack([x, y]), s, nodes.s,
                           problem.robot.v_min, prefix=PLAN_PREFIX)
    if caps is None or not np.any(np.isfinite(caps)):
        return nodes
    return replace(nodes, v_cap=caps)


def check_plan(problem: Any, trajectory: Trajectory, path_xy: np.ndarray) -> list[str]:
    """After planning: :func:`check_trajectory` (raises :class:`ZoneViolated`) and the
    warnings of :func:`crossing_warnings` on the samples and the dense path (m, 2)."""
    if problem.zones is None:
        return []
    check_trajectory(problem.zones, trajectory, prefix=PLAN_PREFIX)
    pts = np.vstack([np.column_stack([trajectory.x, trajectory.y]), path_xy])
    return crossing_warnings(problem.zones, pts)
