"""``/v1/plans/...``: the stored plans (:mod:`trackplan.app.plan_store`) and their exports.

- ``GET /v1/plans`` lists them, paged as ``GET /v1/maps`` is (``limit`` default 100, at most
  1000; the opaque ``cursor`` is the previous answer's ``next_cursor``), newest first.
- ``GET /v1/plans/{plan_id}`` answers the stored PlanResponse, the same bytes ``POST
  /v1/plans`` answered; ``?include=`` picks the top-level fields as ``options.include`` does
  (repeated, or comma-separated). ``GET /v1/plans/{plan_id}/request`` is the request as
  planned; ``DELETE`` removes the plan (204). An unknown id is 404 plan-not-found.
- Exports, by the library (:mod:`trackplan.planner.exports`): ``/vda5050`` (a VDA 5050
  order), ``/path`` (``nav_msgs/Path`` as JSON) and ``/trajectory.csv``. They are CPU work
  (the NURBS fit), so they run in a worker under the request deadline, as plans do.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Response
from fastapi.concurrency import run_in_threadpool

from trackplan.app import schemas, workers
from trackplan.app.deps import PlanStoreDep, PoolDep
from trackplan.app.errors import PROBLEM_MEDIA_TYPE
from trackplan.app.paging import LIST_LIMIT_DEFAULT, LIST_LIMIT_MAX, PageDep, read_page
from trackplan.app.plan_store import PARTS, ExportJob, PlanRecord
from trackplan.planner.errors import InvalidInput, echo

router = APIRouter(tags=["plans"])

PlanId = Annotated[str, Path(min_length=1, max_length=200,
                             description="plan_id from POST /v1/plans")]
_NOT_FOUND = {404: {"description": "plan-not-found: no stored plan has this plan_id",
                    "content": {PROBLEM_MEDIA_TYPE: {
                        "schema": {"$ref": "#/components/schemas/ProblemDocument"}}}}}


def plan_info(record: PlanRecord) -> schemas.PlanInfo:
    """The API's view of a plan record."""
    return schemas.PlanInfo(
        plan_id=record.plan_id, map_id=record.map_id, planner_version=record.planner_version,
        length=record.length, duration=record.duration, created_at=record.created_at)


def parse_include(values: list[str] | None) -> list[str] | None:
    """``?include=`` values (repeated or comma-separated) as field names; None: all.
    Raises InvalidInput naming ``include``."""
    if values is None:
        return None
    names = [name.strip() for value in values for name in value.split(",") if name.strip()]
    for name in names:
        if name not in PARTS:
            raise InvalidInput(f"include: {echo(name, 60)} is not a response field; choose "
                               f"from {', '.join(PARTS)}", field="include")
    return names


@router.get("/v1/plans", response_model=schemas.PlanList, summary="List the stored plans",
            description="Newest first, in pages of `limit` plans (default "
                        f"{LIST_LIMIT_DEFAULT}, at most {LIST_LIMIT_MAX}); pass the answer's "
                        "`next_cursor` as `cursor` for the next page (null: the last page).")
async def list_plans(plans: PlanStoreDep, page: PageDep) -> schemas.PlanList:
    records, next_cursor = await read_page(plans.page, page)
    return schemas.PlanList(plans=[plan_info(r) for r in records], next_cursor=next_cursor)


@router.get("/v1/plans/{plan_id}", response_model=schemas.PlanResponse,
            summary="A stored plan", responses=_NOT_FOUND,
            description="The PlanResponse `POST /v1/plans` answered, byte for byte; "
                        "`include` (repeated or comma-separated: `trajectory`, `path`, "
                        "`key_points`, `report`) returns only those fields (`plan_id` always).")
async def get_plan(
    plan_id: PlanId,
    plans: PlanStoreDep,
    include: Annotated[list[str] | None, Query(
        max_length=16, description="top-level fields to return; omit for all")] = None,
) -> Response:
    names = parse_include(include)
    body = await run_in_threadpool(plans.response, plan_id, names)
    return Response(body, media_type="application/json")


@router.get("/v1/plans/{plan_id}/request", summary="The request a stored plan was planned from",
            responses={**_NOT_FOUND, 200: {"content": {"application/json": {
                "schema": {"$ref": "#/components/schemas/PlanRequest"}}}}},
            description="The validated request with its defaults filled in (without "
                        "`options.include`); posting it again gives the same `plan_id`.")
async def get_plan_request(plan_id: PlanId, plans: PlanStoreDep) -> Response:
    body = await run_in_threadpool(plans.request, plan_id)
    return Response(body, media_type="application/json")


@router.delete("/v1/plans/{plan_id}", status_code=204, response_class=Response,
               summary="Delete a stored plan", responses=_NOT_FOUND)
async def delete_plan(plan_id: PlanId, plans: PlanStoreDep) -> Response:
    if not await run_in_threadpool(plans.delete, plan_id):
        from trackplan.app.errors import PlanNotFound

        raise PlanNotFound(plan_id)
    return Response(status_code=204)


# -- exports ----------------------------------------------------------------------------------
async def _export(pool, kind: str, plan_id: str, options: dict, filename: str | None = None
                  ) -> Response:
    """Run an export in a worker (CPU-bound, under the request deadline); its response."""
    from trackplan.app.routes.plans import job_response

    result = await pool.run(workers.export_job, ExportJob(kind, plan_id, options))
    if not result.ok:
        return job_response(result)
    headers = {k: v for k, v in result.headers.items() if k.lower() != "content-type"}
    if filename:
        headers["Content-Disposition"] = f'attachment; filename="{filename}"'
    return Response(result.body, media_type=result.headers.get("Content-Type"), headers=headers)


def _now() -> datetime:
    return datetime.now(UTC)


VdaVersion = Literal["2.0.0", "2.1.0", "3.0.0"]


@router.get(
    "/v1/plans/{plan_id}/vda5050", summary="A stored plan as a VDA 5050 order",
    responses=_NOT_FOUND,
    description="An order message of the chosen VDA 5050 `version` (2.0.0, 2.1.0, 3.0.0) that "
                "validates against that version's official order schema: nodes at the start, "
                "each passed key point and the goal; edges between them carry the planned "
                "path as a clamped cubic NURBS (within 1 cm of the plan), the largest planned "
                "speed (`maxSpeed`, `maximumSpeed` in 3.0) and the arc length. `timestamp` "
                "is the time of the export.")
async def get_plan_vda5050(
    plan_id: PlanId,
    pool: PoolDep,
    version: Annotated[VdaVersion, Query(description="VDA 5050 version")] = "2.1.0",
    manufacturer: Annotated[str, Query(min_length=1, max_length=200)] = "trackplan",
    serial_number: Annotated[str, Query(alias="serialNumber", min_length=1,
                                        max_length=200)] = "unknown",
    order_id: Annotated[str | None, Query(alias="orderId", min_length=1, max_length=200,
                                          description="default: the plan_id")] = None,
    order_update_id: Annotated[int, Query(alias="orderUpdateId", ge=0, le=2**53)] = 0,
    header_id: Annotated[int, Query(alias="headerId", ge=0, le=2**53)] = 0,
    map_id: Annotated[str | None, Query(alias="mapId", min_length=1, max_length=200,
                                        description="default: the plan's map_id")] = None,
) -> Response:
    options = {"version": version, "map_id": map_id, "manufacturer": manufacturer,
               "serial_number": serial_number, "order_id": order_id,
               "order_update_id": order_update_id, "header_id": header_id,
               "timestamp": _now()}
    return await _export(pool, "vda5050", plan_id, options)


@router.get("/v1/plans/{plan_id}/path", summary="A stored plan as nav_msgs/Path (JSON)",
            responses=_NOT_FOUND,
            description="`header.frame_id` `map`; one PoseStamped per trajectory sample, its "
                        "heading as a quaternion about z, its stamp the export time plus the "
                        "sample's `t` (ROS 2 `builtin_interfaces/Time`: sec, nanosec).")
async def get_plan_path(
    plan_id: PlanId, pool: PoolDep,
    frame_id: Annotated[str, Query(min_length=1, max_length=200)] = "map",
) -> Response:
    return await _export(pool, "path", plan_id, {"frame_id": frame_id, "stamp": _now()})


@router.get("/v1/plans/{plan_id}/trajectory.csv", summary="A stored plan's samples as CSV",
            responses={**_NOT_FOUND, 200: {"content": {"text/csv": {}}}},
            response_class=Response,
            description="A header line `t,x,y,theta,v,omega,kappa,s` (and `motion` last once "
                        "samples carry it), then one line per sample (RFC 4180, CRLF).")
async def get_plan_csv(plan_id: PlanId, pool: PoolDep) -> Response:
    return await _export(pool, "csv", plan_id, {}, filename="trajectory.csv")
