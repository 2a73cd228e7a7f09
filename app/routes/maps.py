"""``/v1/maps``: store, list, read and delete site maps.

``POST /v1/maps`` dispatches on the Content-Type:

- ``application/json``: an inline map as in ``PlanRequest.map`` (``rows`` or ``png_base64``,
  with ``resolution``, ``origin`` and an optional ``name``).
- ``multipart/form-data``: a ROS map_server map as its files, fields ``yaml`` (the map YAML)
  and ``image`` (its PGM or PNG), and an optional ``name`` (default: the YAML file's stem).
  Two files under other field names are accepted too when exactly one is named ``*.yaml``.
  The YAML's ``resolution``, ``origin``, ``negate``, ``occupied_thresh``, ``free_thresh`` and
  ``mode`` are read as map_server reads them, by the library's one map YAML reader
  (:func:`trackplan.planner.maps.parse_ros_yaml`: the JSON forms' bounds, no anchors or
  aliases, bounded size and nesting); its ``image:`` key is ignored in favour of the uploaded
  image.

Both answer 201 with the :class:`~trackplan.app.schemas.MapInfo`; storing the same map again
answers the same id (maps are content-addressed). The route takes its admission to the worker
pool first, then reads the body (or the two files); validating, decoding, hashing, compressing
and storing run in a worker (:func:`store_inline_map`, :func:`store_ros_map`) under the
pool's queue timeout, deadline and memory budget, so the service process never holds a decoded
image or grid.
A new map that would take the store past ``TRACKPLAN_STORE_MAX_BYTES`` is 507 store-full.

``GET /v1/maps`` is paged: ``limit`` (default 100, at most 1000) and the opaque ``cursor``,
the previous answer's ``next_cursor``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import PurePath
from typing import TYPE_CHECKING, Annotated

from fastapi import APIRouter, Path, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import TypeAdapter
from starlette.datastructures import UploadFile

from trackplan.app import schemas, workers
from trackplan.app.deps import (
    PoolDep,
    StoreDep,
    is_json_media_type,
    unsupported_media_type,
)
from trackplan.app.errors import PROBLEM_MEDIA_TYPE, MapNotFound
from trackplan.app.paging import LIST_LIMIT_DEFAULT, LIST_LIMIT_MAX, PageDep, read_page
from trackplan.app.routes.plans import job_response, read_body
from trackplan.planner.errors import MapError, echo

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.app.store import MapRecord
    from trackplan.planner.maps import OccupancyGrid

router = APIRouter(tags=["maps"])

_INLINE = TypeAdapter(schemas.InlineMapSpec)
# The same bounds as PlanRequest's map.map_id; any such string is a valid id to look up.
MapId = Annotated[str, Path(min_length=1, max_length=200, description="id from POST /v1/maps")]


def map_info(record: MapRecord) -> schemas.MapInfo:
    """The API's view of a store record."""
    ox, oy, oyaw = record.origin
    return schemas.MapInfo(
        map_id=record.map_id, name=record.name, rows=record.rows, cols=record.cols,
        resolution=record.resolution, origin={"x": ox, "y": oy, "yaw": oyaw},
        created_at=record.created_at,
    )


def _inline_schema_ref() -> dict:
    return {"oneOf": [{"$ref": "#/components/schemas/RowsMap"},
                      {"$ref": "#/components/schemas/PngMap"}]}


_ROS_UPLOAD_SCHEMA = {
    "type": "object",
    "required": ["yaml", "image"],
    "properties": {
        "yaml": {"type": "string", "format": "binary",
                 "description": "the map_server YAML (resolution, origin, negate, thresholds, "
                 "mode; its image key is ignored)"},
        "image": {"type": "string", "format": "binary",
                  "description": "the map image the YAML describes (PGM or PNG)"},
        "name": {"type": "string", "maxLength": 200,
                 "description": "a label; default the YAML file's name without extension"},
    },
}

_POST_BODY = {
    "requestBody": {
        "required": True,
        "description": "an inline map (JSON), or a ROS map_server YAML and its image "
                       "(multipart/form-data)",
        "content": {
            "application/json": {
                "schema": _inline_schema_ref(),
                "examples": {
                    "rows": {"summary": "Inline text rows (top row first)",
                             "value": {**schemas.grid_map_example(), "name": "wall"}},
                    "png": {"summary": "Inline base64 PNG",
                            "value": schemas.PngMap.model_config["json_schema_extra"][
                                "examples"][0]},
                },
            },
            "multipart/form-data": {"schema": _ROS_UPLOAD_SCHEMA},
        },
    }
}


def _ros_grid(yaml_bytes: bytes, yaml_name: str, image: bytes, image_name: str,
              max_cells: int) -> OccupancyGrid:
    """Decode an uploaded ROS map: :meth:`OccupancyGrid.from_ros_upload` (the library's one
    map YAML reader), a pure function of picklable arguments."""
    from trackplan.planner.maps import OccupancyGrid

    return OccupancyGrid.from_ros_upload(yaml_bytes, image, max_cells=max_cells,
                                         yaml_name=yaml_name, image_name=image_name)


def _pick_parts(form) -> dict[str, object]:
    """The ``yaml`` and ``image`` parts by field name; failing that, two files told apart by
    the YAML's extension (clients name the fields differently: ``map_yaml``, ``file``, ...)."""
    picked = {f: form.get(f) for f in ("yaml", "image") if form.get(f) is not None}
    if len(picked) == 2:
        return picked
    files = [v for _, v in form.multi_items() if isinstance(v, UploadFile)]
    yaml_files = [f for f in files if (f.filename or "").lower().endswith((".yaml", ".yml"))]
    others = [f for f in files if f not in yaml_files]
    if len(files) == 2 and len(yaml_files) == 1:
        return {"yaml": yaml_files[0], "image": others[0]}
    missing = next(f for f in ("yaml", "image") if f not in picked)
    raise MapError(f"{missing}: the multipart upload needs a {missing!r} file field (the ROS map "
                   "YAML and its image)", field=missing)


@dataclass(frozen=True)
class RosUpload:
    """A ROS map upload as a worker gets it: the two files and the map's name."""

    yaml: bytes
    yaml_name: str
    image: bytes
    image_name: str
    name: str | None


def _stored(grid: OccupancyGrid, name: str | None) -> workers.JobResult:
    record = workers.worker_store().put(grid, name)
    return workers.JobResult(status=201, body=map_info(record).model_dump_json().encode(),
                             headers={"Location": f"/v1/maps/{record.map_id}"})


def store_inline_map(body: bytes) -> workers.JobResult:
    """In a worker: validate an inline map body, decode and store it; 201 or the problem."""
    try:
        spec = _INLINE.validate_json(body)
        return _stored(schemas.to_grid(spec, max_cells=workers.worker_max_cells()), spec.name)
    except MemoryError:
        raise
    except Exception as exc:
        return workers.problem_result(exc)


def store_ros_map(upload: RosUpload) -> workers.JobResult:
    """In a worker: read a ROS map upload, decode and store it; 201 or the problem."""
    try:
        grid = _ros_grid(upload.yaml, upload.yaml_name, upload.image, upload.image_name,
                         workers.worker_max_cells())
        return _stored(grid, upload.name)
    except MemoryError:
        raise
    except Exception as exc:
        return workers.problem_result(exc)


async def _multipart(request: Request) -> RosUpload:
    form = await request.form(max_files=2, max_fields=4)
    try:
        parts = {}
        for field, part in _pick_parts(form).items():
            if isinstance(part, UploadFile):
                parts[field] = (await part.read(), part.filename or field)
            else:
                parts[field] = (str(part).encode(), field)
        name = form.get("name")
        yaml_bytes, yaml_name = parts["yaml"]
        image_bytes, image_name = parts["image"]
    finally:
        await form.close()
    if name is not None and not isinstance(name, str):
        raise MapError("name: must be a text field", field="name")
    if name is None and yaml_name != "yaml":
        name = PurePath(yaml_name).stem or None
    if name is not None and len(name) > 200:
        raise MapError("name: at most 200 characters", field="name")
    return RosUpload(yaml_bytes, yaml_name, image_bytes, image_name, name)


@router.post(
    "/v1/maps",
    status_code=201,
    response_model=schemas.MapInfo,
    summary="Store a map (inline JSON, or a ROS map_server YAML + image upload)",
    openapi_extra=_POST_BODY,
    responses={415: {"description": "neither application/json nor multipart/form-data",
                     "content": {PROBLEM_MEDIA_TYPE: {
                         "schema": {"$ref": "#/components/schemas/ProblemDocument"}}}},
               507: {"description": "store-full: a new map would take the store past "
                                    "TRACKPLAN_STORE_MAX_BYTES (storing a map already there "
                                    "is never refused)",
                     "content": {PROBLEM_MEDIA_TYPE: {
                         "schema": {"$ref": "#/components/schemas/ProblemDocument"}}}}},
)
async def create_map(request: Request, pool: PoolDep) -> Response:
    content_type = request.headers.get("content-type", "").strip() or "application/json"
    multipart = content_type.lower().startswith("multipart/form-data")
    if not (multipart or is_json_media_type(content_type)):
        raise unsupported_media_type(content_type, "application/json (an inline map) or "
                                     "multipart/form-data (yaml and image files)")
    async with pool.admission():
        if multipart:
            result = await pool.execute(store_ros_map, await _multipart(request))
        else:
            result = await pool.execute(store_inline_map, await read_body(request), raw=True)
    return job_response(result)


@router.get("/v1/maps", response_model=schemas.MapList, summary="List the stored maps",
            description="Newest first, in pages of `limit` maps (default "
                        f"{LIST_LIMIT_DEFAULT}, at most {LIST_LIMIT_MAX}); pass the answer's "
                        "`next_cursor` as `cursor` for the next page (null: the last page).")
async def list_maps(store: StoreDep, page: PageDep) -> schemas.MapList:
    records, next_cursor = await read_page(store.page, page)
    return schemas.MapList(maps=[map_info(r) for r in records], next_cursor=next_cursor)


@router.get("/v1/maps/{map_id}", response_model=schemas.MapInfo,
            summary="A stored map's metadata")
async def get_map(map_id: MapId, store: StoreDep) -> schemas.MapInfo:
    try:
        record = await run_in_threadpool(store.info, map_id)
    except MapNotFound:
        raise _path_not_found(map_id) from None
    return map_info(record)


@router.delete("/v1/maps/{map_id}", status_code=204, response_class=Response,
               summary="Delete a stored map")
async def delete_map(map_id: MapId, store: StoreDep) -> Response:
    if not await run_in_threadpool(store.delete, map_id):
        raise _path_not_found(map_id)
    return Response(status_code=204)


def _path_not_found(map_id: str) -> MapNotFound:
    exc = MapNotFound(map_id, f"map_id: no stored map has map_id {echo(map_id)}")
    exc.field = "map_id"  # the path parameter, not a body field
    return exc
