"""``/v1/maps/{map_id}/zones``: a stored map's site zones, a VDA 5050 3.0 ``zoneSet``.

``PUT`` stores (or replaces) the zone set: the body is the ``zoneSet`` object itself
(``mapId``, ``zoneSetId``, ``zones``; the schema's ``definitions/zoneSet``, without the
message header). A worker reads it, validates it (:func:`trackplan.planner.zones.parse_zone_set`
and, against the decoded map, :func:`~trackplan.planner.zones.check_on_map`) and stores it, so
the service process never decodes a grid; a bad zone is 422 ``zone-invalid`` naming the zone
and the field. ``GET`` answers it as stored, ``DELETE`` removes it; a map without one is 404
``zones-not-found``, an unknown map 404 ``map-not-found``. Plans on the map honour it
(docs/api.md, Zones); deleting the map deletes it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

from fastapi import APIRouter, Depends, Path, Request, Response
from fastapi.concurrency import run_in_threadpool

from trackplan.app import workers
from trackplan.app.deps import PoolDep, StoreDep, require_json
from trackplan.app.errors import MapNotFound, UnreadableBody, ZonesNotFound
from trackplan.app.routes.plans import job_response, read_body
from trackplan.planner.errors import echo

router = APIRouter(tags=["maps"])

MapId = Annotated[str, Path(min_length=1, max_length=200, description="id from POST /v1/maps")]

#: The zone set of docs/api.md's example, on the example map (app/schemas/examples.py: 4 x
#: 1.6 m, a wall at x = 1.8 .. 2.2 m up to y = 1 m).
ZONE_SET_EXAMPLE = {
    "mapId": "hall-1",
    "zoneSetId": "hall-1-zones-v7",
    "zoneSetDescriptor": "hall 1, late shift",
    "zones": [
        {"zoneId": "pallet-drop", "zoneType": "BLOCKED",
         "vertices": [{"x": 0.0, "y": 1.2}, {"x": 0.4, "y": 1.2}, {"x": 0.4, "y": 1.6},
                      {"x": 0.0, "y": 1.6}]},
        {"zoneId": "crossing", "zoneType": "SPEED_LIMIT", "maximumSpeed": 0.3,
         "vertices": [{"x": 2.6, "y": 0.0}, {"x": 3.2, "y": 0.0}, {"x": 3.2, "y": 1.6},
                      {"x": 2.6, "y": 1.6}]},
        {"zoneId": "handover", "zoneType": "RELEASE", "releaseLossBehavior": "STOP",
         "vertices": [{"x": 3.3, "y": 0.2}, {"x": 3.8, "y": 0.2}, {"x": 3.8, "y": 0.8},
                      {"x": 3.3, "y": 0.8}]},
    ],
}

_ZONE_SET_SCHEMA = {
    "type": "object",
    "description": "a VDA 5050 3.0 zoneSet (its schema's definitions/zoneSet): mapId, "
                   "zoneSetId, optional zoneSetDescriptor, and zones, each with zoneId, "
                   "zoneType (BLOCKED, LINE_GUIDED, RELEASE, COORDINATED_REPLANNING, "
                   "SPEED_LIMIT, ACTION, PRIORITY, PENALTY, DIRECTED, BIDIRECTED), at least "
                   "3 vertices {x, y} (m, a simple polygon on the map) and its type's fields",
    "required": ["mapId", "zoneSetId", "zones"],
    "properties": {
        "mapId": {"type": "string"},
        "zoneSetId": {"type": "string"},
        "zoneSetDescriptor": {"type": "string"},
        "zones": {"type": "array", "items": {"type": "object",
                                             "required": ["zoneId", "zoneType", "vertices"]}},
    },
    "example": ZONE_SET_EXAMPLE,
}
_JSON_ZONE_SET = {"application/json": {"schema": _ZONE_SET_SCHEMA, "examples": {
    "hall": {"summary": "A keep-out area, a slow crossing and a release zone",
             "value": ZONE_SET_EXAMPLE}}}}


@dataclass(frozen=True)
class ZonesPut:
    """A zone set for a worker to validate and store: the map and the raw JSON body."""

    map_id: str
    body: bytes


def _path_not_found(map_id: str) -> MapNotFound:
    exc = MapNotFound(map_id, f"map_id: no stored map has map_id {echo(map_id)}")
    exc.field = "map_id"  # the path parameter, not a body field
    return exc


def _no_constant(name: str) -> None:
    """JSON has no NaN or Infinity (Python's reader would take them)."""
    raise ValueError(f"{name} is not a JSON number")


def put_zones_job(job: ZonesPut) -> workers.JobResult:
    """In a worker: parse, validate (on the decoded map) and store a zone set; 200 with it,
    or the problem document."""
    from trackplan.planner.zones import check_on_map, parse_zone_set

    try:
        store = workers.worker_store()
        try:
            grid = store.load(job.map_id)
        except MapNotFound:
            raise _path_not_found(job.map_id) from None
        try:
            data = json.loads(job.body, parse_constant=_no_constant)
        except (ValueError, RecursionError) as exc:
            raise UnreadableBody(str(exc)) from None
        zone_set = parse_zone_set(data)
        check_on_map(zone_set, grid)
        store.put_zones(job.map_id, zone_set)
        return workers.JobResult(status=200, body=json.dumps(zone_set.data).encode(),
                                 headers={"Location": f"/v1/maps/{job.map_id}/zones"})
    except MemoryError:
        raise
    except Exception as exc:
        return workers.problem_result(exc)


@router.put(
    "/v1/maps/{map_id}/zones", summary="Store a map's zone set (VDA 5050 3.0 zoneSet)",
    dependencies=[Depends(require_json)],
    description="Replaces the map's zone set. Plans on the map honour it: BLOCKED zones are "
                "kept clear by the robot's body, SPEED_LIMIT caps the speed while the "
                "robot's centre is inside, PENALTY / PRIORITY weigh the search, DIRECTED / "
                "BIDIRECTED restrict the heading of travel; the other types are reported "
                "in the plan's warnings (docs/api.md, Zones). Answers the zone set as stored.",
    openapi_extra={"requestBody": {"required": True, "content": _JSON_ZONE_SET}},
    responses={200: {"description": "the zone set as stored", "content": _JSON_ZONE_SET}},
)
async def put_zones(map_id: MapId, request: Request, pool: PoolDep) -> Response:
    async with pool.admission():
        result = await pool.execute(put_zones_job, ZonesPut(map_id, bytes(await read_body(
            request))))
    return job_response(result)


@router.get("/v1/maps/{map_id}/zones", summary="A map's zone set",
            responses={200: {"description": "the zone set as stored",
                             "content": _JSON_ZONE_SET}})
async def get_zones(map_id: MapId, store: StoreDep) -> Response:
    try:
        data = await run_in_threadpool(store.zones_data, map_id)
    except MapNotFound:
        raise _path_not_found(map_id) from None
    if data is None:
        raise ZonesNotFound(map_id)
    return Response(json.dumps(data), media_type="application/json")


@router.delete("/v1/maps/{map_id}/zones", status_code=204, response_class=Response,
               summary="Delete a map's zone set")
async def delete_zones(map_id: MapId, store: StoreDep) -> Response:
    try:
        deleted = await run_in_threadpool(store.delete_zones, map_id)
    except MapNotFound:
        raise _path_not_found(map_id) from None
    if not deleted:
        raise ZonesNotFound(map_id)
    return Response(status_code=204)
