"""Zone sets: our validator against the official VDA 5050 3.0 zoneSet schema (jsonschema),
the geometry against brute force, and the raster against exact square-polygon tests."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from trackplan.planner import zones
from trackplan.planner.errors import PointInBlockedZone, ZoneInvalid
from trackplan.planner.maps import OccupancyGrid

SQUARE = [{"x": 1.0, "y": 1.0}, {"x": 3.0, "y": 1.0}, {"x": 3.0, "y": 3.0}, {"x": 1.0, "y": 3.0}]


def zone(zone_id: str, zone_type: str, **extra) -> dict:
    return {"zoneId": zone_id, "zoneType": zone_type, "vertices": copy.deepcopy(SQUARE), **extra}


ACTION = {"actionType": "beep", "blockingType": "NONE",
          "actionParameters": [{"key": "volume", "value": 3}], "retriable": False}


def every_type() -> dict:
    return copy.deepcopy({"mapId": "site-A", "zoneSetId": "set-1", "zoneSetDescriptor": "all types",
            "zones": [
                zone("b", "BLOCKED", zoneDescriptor="rack"),
                zone("lg", "LINE_GUIDED"),
                zone("r", "RELEASE", releaseLossBehavior="STOP"),
                zone("cr", "COORDINATED_REPLANNING"),
                zone("sl", "SPEED_LIMIT", maximumSpeed=0.3),
                zone("a", "ACTION", entryActions=[ACTION], duringActions=[],
                     exitActions=[dict(ACTION, actionDescriptor="out")]),
                zone("pr", "PRIORITY", priorityFactor=0.5),
                zone("pe", "PENALTY", penaltyFactor=1),
                zone("d", "DIRECTED", direction=1.5, directedLimitation="STRICT"),
                zone("bd", "BIDIRECTED", direction=0, bidirectedLimitation="RESTRICTED"),
            ]})


@pytest.fixture(scope="module")
def official(shared_data):
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((shared_data / "vda5050" / "zoneSet.schema.v3.0.json").read_text())
    wrapper = {"$schema": schema["$schema"], "definitions": schema["definitions"],
               "$ref": "#/definitions/zoneSet"}
    cls = jsonschema.validators.validator_for(wrapper)
    cls.check_schema(wrapper)
    return cls(wrapper)


def _mutate(path, value=None, delete=False):
    def apply(data):
        obj = data
        for key in path[:-1]:
            obj = obj[key]
        if delete:
            del obj[path[-1]]
        else:
            obj[path[-1]] = value
        return data
    return apply


# (mutation, the field our error names)
INVALID = {
    "no mapId": (_mutate(["mapId"], delete=True), "mapId"),
    "mapId a number": (_mutate(["mapId"], 7), "mapId"),
    "no zoneSetId": (_mutate(["zoneSetId"], delete=True), "zoneSetId"),
    "no zones": (_mutate(["zones"], delete=True), "zones"),
    "zones an object": (_mutate(["zones"], {}), "zones"),
    "zone not an object": (_mutate(["zones", 0], 3), "zones[0]"),
    "no zoneId": (_mutate(["zones", 1, "zoneId"], delete=True), "zones[1].zoneId"),
    "no zoneType": (_mutate(["zones", 1, "zoneType"], delete=True), "zones[1].zoneType"),
    "unknown type": (_mutate(["zones", 1, "zoneType"], "KEEP_OUT"), "zones[1].zoneType"),
    "no vertices": (_mutate(["zones", 0, "vertices"], delete=True), "zones[0].vertices"),
    "two vertices": (_mutate(["zones", 0, "vertices"], SQUARE[:2]), "zones[0].vertices"),
    "vertex without y": (_mutate(["zones", 2, "vertices", 1, "y"], delete=True),
                         "zones[2].vertices[1].y"),
    "vertex x a string": (_mutate(["zones", 2, "vertices", 0, "x"], "1"),
                          "zones[2].vertices[0].x"),
    "vertex x a bool": (_mutate(["zones", 2, "vertices", 0, "x"], True),
                        "zones[2].vertices[0].x"),
    "descriptor a number": (_mutate(["zones", 0, "zoneDescriptor"], 5),
                            "zones[0].zoneDescriptor"),
    "release without behaviour": (_mutate(["zones", 2, "releaseLossBehavior"], delete=True),
                                  "zones[2].releaseLossBehavior"),
    "release behaviour unknown": (_mutate(["zones", 2, "releaseLossBehavior"], "PANIC"),
                                  "zones[2].releaseLossBehavior"),
    "speed limit without speed": (_mutate(["zones", 4, "maximumSpeed"], delete=True),
                                  "zones[4].maximumSpeed"),
    "speed a string": (_mutate(["zones", 4, "maximumSpeed"], "fast"), "zones[4].maximumSpeed"),
    "action without exitActions": (_mutate(["zones", 5, "exitActions"], delete=True),
                                   "zones[5].exitActions"),
    "action blocking type": (_mutate(["zones", 5, "entryActions", 0, "blockingType"], "ALL"),
                             "zones[5].entryActions[0].blockingType"),
    "action parameter without value": (
        _mutate(["zones", 5, "entryActions", 0, "actionParameters", 0, "value"], delete=True),
        "zones[5].entryActions[0].actionParameters[0].value"),
    "priority above 1": (_mutate(["zones", 6, "priorityFactor"], 1.5), "zones[6].priorityFactor"),
    "priority missing": (_mutate(["zones", 6, "priorityFactor"], delete=True),
                         "zones[6].priorityFactor"),
    "penalty below 0": (_mutate(["zones", 7, "penaltyFactor"], -0.1), "zones[7].penaltyFactor"),
    "directed without direction": (_mutate(["zones", 8, "direction"], delete=True),
                                   "zones[8].direction"),
    "directed limitation unknown": (_mutate(["zones", 8, "directedLimitation"], "HARD"),
                                    "zones[8].directedLimitation"),
    "bidirected STRICT": (_mutate(["zones", 9, "bidirectedLimitation"], "STRICT"),
                          "zones[9].bidirectedLimitation"),
    "bidirected without limitation": (_mutate(["zones", 9, "bidirectedLimitation"],
                                              delete=True), "zones[9].bidirectedLimitation"),
}

BOWTIE = [{"x": 0, "y": 0}, {"x": 2, "y": 2}, {"x": 2, "y": 0}, {"x": 0, "y": 2}]
# what the schema cannot express and our validator refuses
BEYOND_SCHEMA = {
    "self-intersecting": (_mutate(["zones", 0, "vertices"], BOWTIE), "zones[0].vertices"),
    "collinear": (_mutate(["zones", 0, "vertices"],
                          [{"x": 0, "y": 0}, {"x": 1, "y": 1}, {"x": 2, "y": 2}]),
                  "zones[0].vertices"),
    "repeated vertex": (_mutate(["zones", 0, "vertices"], [*SQUARE[:2], SQUARE[1], *SQUARE[2:]]),
                        "zones[0].vertices"),
    "folds back": (_mutate(["zones", 0, "vertices"],
                           [{"x": 0, "y": 0}, {"x": 2, "y": 0}, {"x": 1, "y": 0},
                            {"x": 1, "y": 1}]), "zones[0].vertices"),
    "duplicate zoneId": (_mutate(["zones", 1, "zoneId"], "b"), "zones[1].zoneId"),
    "speed zero": (_mutate(["zones", 4, "maximumSpeed"], 0), "zones[4].maximumSpeed"),
    "speed negative": (_mutate(["zones", 4, "maximumSpeed"], -1.0), "zones[4].maximumSpeed"),
}


def test_valid_sets_pass_both(official):
    for data in (every_type(), {"mapId": "m", "zoneSetId": "empty", "zones": []}):
        official.validate(data)
        parsed = zones.parse_zone_set(data)
        assert [z.zone_type for z in parsed.zones] == [z["zoneType"] for z in data["zones"]]
    parsed = zones.parse_zone_set(every_type())
    assert parsed.map_id == "site-A" and parsed.zone_set_id == "set-1"
    assert parsed.zones[4].maximum_speed == 0.3 and parsed.zones[7].factor == 1.0
    assert parsed.zones[8].limitation == "STRICT" and parsed.zones[8].direction == 1.5


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid_rejected_by_both(official, case):
    mutate, field = INVALID[case]
    data = mutate(every_type())
    assert not official.is_valid(data), f"the official schema accepts {case!r}"
    with pytest.raises(ZoneInvalid) as err:
        zones.parse_zone_set(data)
    assert err.value.field == field
    idx = field.split("]")[0].split("[")[-1] if field.startswith("zones[") else None
    if idx is not None and "zoneId" not in field and case != "zone not an object":
        zid = every_type()["zones"][int(idx)]["zoneId"]
        assert err.value.zone_id == zid and repr(zid) in str(err.value)


@pytest.mark.parametrize("case", sorted(BEYOND_SCHEMA))
def test_beyond_schema(official, case):
    mutate, field = BEYOND_SCHEMA[case]
    data = mutate(every_type())
    assert official.is_valid(data), f"the official schema now rejects {case!r} itself"
    with pytest.raises(ZoneInvalid) as err:
        zones.parse_zone_set(data, prefix="zones.")
    assert err.value.field == "zones." + field


def test_not_an_object():
    with pytest.raises(ZoneInvalid) as err:
        zones.parse_zone_set([1, 2])
    assert err.value.field == "zoneSet"


def test_zone_leaving_the_map():
    grid = OccupancyGrid(np.zeros((40, 60), dtype=bool), resolution=0.1, origin=(-1.0, 0.0, 0.0))
    data = {"mapId": "m", "zoneSetId": "s", "zones": [zone("in", "BLOCKED")]}
    zones.check_on_map(zones.parse_zone_set(data), grid)
    data["zones"].append(zone("out", "BLOCKED"))
    data["zones"][1]["vertices"][2] = {"x": 5.5, "y": 3.0}
    with pytest.raises(ZoneInvalid) as err:
        zones.check_on_map(zones.parse_zone_set(data), grid, prefix="zones.")
    assert err.value.field == "zones.zones[1].vertices[2]" and err.value.zone_id == "out"


def _square_meets_polygon(x0, y0, h, poly: np.ndarray) -> bool:
    """Brute force: a dense lattice of the closed square, any point inside the polygon, or a
    polygon edge sampled densely inside the square."""
    g = np.linspace(0, h, 21)
    pts = np.array([(x0 + a, y0 + b) for a in g for b in g])
    if np.any(zones.points_in_polygon(pts, poly)):
        return True
    t = np.linspace(0, 1, 2001)[:, None]
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = a + t * (b - a)
        if np.any((e[:, 0] >= x0 - 1e-9) & (e[:, 0] <= x0 + h + 1e-9)
                  & (e[:, 1] >= y0 - 1e-9) & (e[:, 1] <= y0 + h + 1e-9)):
            return True
    return False


@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_raster_touches_every_cell_the_polygon_meets(yaw):
    rng = np.random.default_rng(3)
    grid = OccupancyGrid(np.zeros((24, 24), dtype=bool), resolution=0.25, origin=(0.0, 0.0, yaw))
    for _ in range(4):
        # a random star-shaped (simple) polygon inside the map
        k = int(rng.integers(3, 8))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.4, 2.0, k)
        centre_uv = rng.uniform(2.5, 3.5, 2)
        uv = centre_uv + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        c, s = math.cos(yaw), math.sin(yaw)
        xy = np.column_stack([c * uv[:, 0] - s * uv[:, 1], s * uv[:, 0] + c * uv[:, 1]])
        z = zones.Zone("z", "BLOCKED", xy, 0)
        touched = zones.cells_touched(z, grid)
        centred = zones.cells_centred(z, grid)
        poly_uv = grid.world_to_local(xy) * grid.resolution  # local metres
        for r in range(grid.rows):
            for col in range(grid.cols):
                x0, y0 = col * grid.resolution, r * grid.resolution
                meets = _square_meets_polygon(x0, y0, grid.resolution, poly_uv)
                if meets:
                    assert touched[r, col], (r, col)
                centre = np.array([[x0 + 0.125, y0 + 0.125]])
                assert centred[r, col] == bool(zones.points_in_polygon(centre, poly_uv)[0])
        # conservative, not wildly so: only cells within one cell diagonal of the polygon
        centres = grid.cell_to_world(np.argwhere(touched))
        assert np.all(z.distance(centres) <= grid.resolution * math.sqrt(2) / 2 + 1e-9)


def test_points_in_blocked_zone():
    data = {"mapId": "m", "zoneSetId": "s", "zones": [zone("keep-out", "BLOCKED")]}
    zs = zones.parse_zone_set(data)
    zones.check_points(zs, [("start", 0.5, 0.5), ("goal", 3.5, 2.0)], radius=0.3)
    with pytest.raises(PointInBlockedZone) as err:
        zones.check_points(zs, [("start", 0.5, 0.5), ("key_points[0]", 2.0, 2.0)])
    assert err.value.field == "key_points[0]" and err.value.zone_id == "keep-out"
    with pytest.raises(PointInBlockedZone) as err:
        zones.check_points(zs, [("goal", 3.2, 2.0)], radius=0.3)
    assert err.value.field == "goal"


def test_content_hash_ignores_key_order():
    a = every_type()
    b = json.loads(json.dumps(a, sort_keys=True))
    assert zones.parse_zone_set(a).content_hash() == zones.parse_zone_set(b).content_hash()
    a["zones"][4]["maximumSpeed"] = 0.31
    assert zones.parse_zone_set(a).content_hash() != zones.parse_zone_set(b).content_hash()


def _line(speed: float = 0.5, heading: float = 0.0):
    from trackplan.planner.trajectory import Trajectory

    s = np.linspace(0.0, 4.0, 401)
    x, y = 0.0 + s * math.cos(heading), 2.0 + s * math.sin(heading)
    z = np.zeros_like(s)
    return Trajectory(t=s / speed, x=x, y=y, theta=np.full_like(s, heading),
                      v=np.full_like(s, speed), omega=z, kappa=z, s=s)


def _one(zone_type: str, **fields) -> zones.ZoneSet:
    return zones.parse_zone_set({"mapId": "m", "zoneSetId": "s", "zones": [
        {"zoneId": "z", "zoneType": zone_type, "vertices": copy.deepcopy(SQUARE), **fields}]})


@pytest.mark.parametrize(("zone_type", "fields", "heading", "ok"), [
    ("DIRECTED", {"direction": 0.0, "directedLimitation": "RESTRICTED"}, 0.0, True),
    ("DIRECTED", {"direction": math.pi, "directedLimitation": "RESTRICTED"}, 0.0, False),
    ("DIRECTED", {"direction": 1.5, "directedLimitation": "RESTRICTED"}, 0.0, True),
    ("DIRECTED", {"direction": 0.7, "directedLimitation": "STRICT"}, 0.0, True),
    ("DIRECTED", {"direction": 0.9, "directedLimitation": "STRICT"}, 0.0, False),
    ("DIRECTED", {"direction": math.pi, "directedLimitation": "SOFT"}, 0.0, True),
    ("BIDIRECTED", {"direction": math.pi, "bidirectedLimitation": "RESTRICTED"}, 0.0, True),
    ("BIDIRECTED", {"direction": 1.2, "bidirectedLimitation": "RESTRICTED"}, 0.0, False),
    ("BIDIRECTED", {"direction": 1.2, "bidirectedLimitation": "SOFT"}, 0.0, True),
    ("SPEED_LIMIT", {"maximumSpeed": 0.5}, 0.0, True),
    ("SPEED_LIMIT", {"maximumSpeed": 0.45}, 0.0, False),
])
def test_the_trajectory_check(zone_type, fields, heading, ok):
    from trackplan.planner.errors import ZoneViolated

    zs, traj = _one(zone_type, **fields), _line(heading=heading)
    if ok:
        zones.check_trajectory(zs, traj)
    else:
        with pytest.raises(ZoneViolated) as err:
            zones.check_trajectory(zs, traj, prefix="zones.")
        assert err.value.zone_id == "z" and err.value.field.startswith("zones.zones[0]")


def test_crossing_warnings_name_only_the_crossed_unplanned_zones():
    zs = zones.parse_zone_set({"mapId": "m", "zoneSetId": "s", "zones": [
        zone("lg", "LINE_GUIDED"), zone("cr", "COORDINATED_REPLANNING"),
        dict(zone("far", "RELEASE", releaseLossBehavior="STOP"),
             vertices=[{"x": 5, "y": 5}, {"x": 6, "y": 5}, {"x": 6, "y": 6}]),
        zone("b", "BLOCKED")]})
    traj = _line()
    warnings = zones.crossing_warnings(zs, np.column_stack([traj.x, traj.y]))
    assert len(warnings) == 2 and "'lg'" in warnings[0] and "'cr'" in warnings[1]


def test_direction_zones_may_not_overlap():
    grid = OccupancyGrid(np.zeros((40, 40), dtype=bool), resolution=0.1)
    zs = zones.parse_zone_set({"mapId": "m", "zoneSetId": "s", "zones": [
        zone("a", "DIRECTED", direction=0.0, directedLimitation="SOFT"),
        dict(zone("b", "BIDIRECTED", direction=0.0, bidirectedLimitation="SOFT"),
             vertices=[{"x": 2.5, "y": 2.5}, {"x": 3.5, "y": 2.5}, {"x": 3.5, "y": 3.5}])]})
    with pytest.raises(ZoneInvalid) as err:
        zones.direction_field(zs, grid, prefix="zones.")
    assert err.value.zone_id == "b" and "'a'" in str(err.value)


def test_speed_caps_reach_every_segment_near_the_zone():
    """Brute force: a segment is capped exactly when some point of it, sampled at 1 mm, lies
    within the zone (plus the tolerance of half the sampling step)."""
    zs = _one("SPEED_LIMIT", maximumSpeed=0.3)
    s_nodes = np.linspace(0.0, 4.0, 17)
    s = np.union1d(np.linspace(0.0, 4.0, 81), s_nodes)
    xy = np.column_stack([s, np.full_like(s, 2.0)])
    caps = zones.node_speed_caps(zs, xy, s, s_nodes, 0.1)
    fine = np.linspace(0.0, 4.0, 4001)
    inside = (fine >= 1.0) & (fine <= 3.0)
    for i in range(16):
        seg = inside[(fine >= s_nodes[i]) & (fine <= s_nodes[i + 1])]
        if seg.any():
            assert caps[i] == caps[i + 1] == 0.3
    assert np.all(np.isinf(caps[(s_nodes < 1.0 - 0.25 - 0.05) | (s_nodes > 3.0 + 0.25 + 0.05)]))
    with pytest.raises(ZoneInvalid) as err:
        zones.node_speed_caps(zs, xy, s, s_nodes, 0.35, prefix="zones.")
    assert err.value.field == "zones.zones[0].maximumSpeed"


def test_a_footprint_against_the_body_blocked_cells_stays_out_of_blocked_zones():
    """The footprint checks (planner/footprint.py) on zones.body_blocked refuse every pose
    whose rectangle overlaps the BLOCKED zone (brute force: its area sampled densely)."""
    from trackplan.planner import footprint as fp
    from trackplan.planner.problem import Pose, Problem

    grid = OccupancyGrid(np.zeros((40, 40), dtype=bool), resolution=0.1)
    zs = zones.parse_zone_set({"mapId": "m", "zoneSetId": "s", "zones": [
        dict(zone("b", "BLOCKED"), vertices=[{"x": 1.52, "y": 1.47}, {"x": 2.33, "y": 1.61},
                                            {"x": 1.91, "y": 2.38}])]})
    problem = Problem(grid=grid, start=Pose(0.5, 0.5), goal=Pose(3.5, 3.5), zones=zs)
    blocked = fp.BlockedGrid.build(zones.body_blocked(problem), grid.resolution, grid.origin)
    shape = fp.rectangle_footprint(0.6, 0.3)
    rng = np.random.default_rng(2)
    poses = np.column_stack([rng.uniform(0.6, 3.4, 300), rng.uniform(0.6, 3.4, 300),
                             rng.uniform(-np.pi, np.pi, 300)])
    hits = np.asarray(fp.colliding_poses(shape, poses, blocked), dtype=bool)
    a, b = np.meshgrid(np.linspace(-0.3, 0.3, 31), np.linspace(-0.15, 0.15, 16))
    body = np.column_stack([a.ravel(), b.ravel()])
    z = zs.zones[0]
    overlapping = 0
    for (x, y, th), hit in zip(poses, hits, strict=True):
        c, s = math.cos(th), math.sin(th)
        pts = np.column_stack([x + c * body[:, 0] - s * body[:, 1],
                               y + s * body[:, 0] + c * body[:, 1]])
        if np.any(z.contains(pts)):
            assert hit, (x, y, th)
            overlapping += 1
    assert overlapping >= 10 and not hits.all()
