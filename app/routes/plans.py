"""``POST /v1/plans``: plan a timed trajectory in a worker process, which also stores it
(:mod:`trackplan.app.plan_store`).

The route takes its admission first, then reads the body as bytes and hands them to a worker,
which validates them (``PlanRequest``) and plans: neither parsing nor validating a large body
runs in the service process. The OpenAPI document still shows the typed body: it is built
from :data:`schema_router`, whose twin route declares ``PlanRequest`` and is never served.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Request, Response

from trackplan.app import schemas, workers
from trackplan.app.deps import PoolDep, StateDep, require_json
from trackplan.app.errors import PROBLEM_MEDIA_TYPE

# JSON bodies only (another Content-Type is a 415 naming what is taken, before admission); a
# request without a Content-Type is read as JSON, as on POST /v1/maps.
router = APIRouter(tags=["plans"], dependencies=[Depends(require_json)])
#: The routes as the OpenAPI document shows them (typed bodies); never served.
schema_router = APIRouter(tags=["plans"])

PLAN_EXAMPLES = {
    "wall": {
        "summary": "Over a wall through a key point (inline rows)",
        "value": schemas.PLAN_REQUEST_EXAMPLE,
    },
}

_ROUTE: dict[str, Any] = {
    "path": "/v1/plans",
    "name": "create_plan",
    "response_model": schemas.PlanResponse,
    "summary": "Plan a timed trajectory",
    "description": (
        "A* on the (inflated) map, spline smoothing through the key points, the curvature "
        "check, velocity assignment and NLP timing; returns samples at `options.sample_dt`. "
        "`map` is inline (`rows` or `png_base64`) or `{\"map_id\": ...}` of a stored map. "
        "Infeasible problems answer 422 with their own problem `type`. Every plan is stored "
        "under its `plan_id` (`GET /v1/plans/{plan_id}`; an inline map is stored too); "
        "`options.include` picks the top-level fields answered."
    ),
    # The real answer to the request example, trimmed (app/schemas/make_examples.py).
    "responses": {200: {"content": {"application/json": {"examples": {"wall": {
        "summary": "The answer to the request example (a few of its samples)",
        "value": schemas.PLAN_RESPONSE_EXAMPLE}}}}}},
}


def job_response(result: workers.JobResult) -> Response:
    """The HTTP response of a worker's :class:`~trackplan.app.workers.JobResult` (its body is
    already JSON, so it is sent as it is, without a second validation pass)."""
    media_type = "application/json" if result.ok else PROBLEM_MEDIA_TYPE
    return Response(result.body, status_code=result.status, media_type=media_type,
                    headers=result.headers)


async def read_body(request: Request) -> bytearray:
    """The request body, read into one buffer (no second copy); the body limit is enforced
    while it streams (:class:`trackplan.app.main.RequestContext`)."""
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
    return body


@schema_router.post(**_ROUTE)
async def _create_plan_schema(
    body: Annotated[schemas.PlanRequest, Body(openapi_examples=PLAN_EXAMPLES)],
) -> Response:  # pragma: no cover - documents the body, never served
    raise NotImplementedError


@router.post(**_ROUTE, include_in_schema=False)
async def create_plan(request: Request, pool: PoolDep, state: StateDep) -> Response:
    async with pool.admission():
        body = await read_body(request)
        result = await pool.execute(workers.plan_job, body, raw=True)
    state.metrics.observe_plan(result.report, result.problem_type)
    return job_response(result)
