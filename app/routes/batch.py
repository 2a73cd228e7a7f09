"""``POST /v1/plans/batch``: up to 64 plans in one call, admitted as one request
(:mod:`trackplan.app.batch` says how it runs).

As on ``POST /v1/plans``, the served route reads the body as bytes and the workers parse it;
the OpenAPI document shows the typed body of :data:`schema_router`'s twin (never served).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Request, Response

from trackplan.app import batch, schemas, workers
from trackplan.app.deps import PoolDep, StateDep, require_json
from trackplan.app.errors import MapNotFound, problem_for
from trackplan.app.routes.plans import job_response, read_body
from trackplan.app.schemas.batch import (
    MAX_BATCH,
    BatchRequest,
    BatchResponse,
    batch_request_example,
)

router = APIRouter(tags=["plans"], dependencies=[Depends(require_json)])
#: The route as the OpenAPI document shows it (typed body); never served.
schema_router = APIRouter(tags=["plans"])

# A map_id no map has (64 hex digits, as real ones are).
_MISSING_MAP_ID = "0" * 64
_REQUEST_EXAMPLE = batch_request_example(schemas.PLAN_REQUEST_EXAMPLE, _MISSING_MAP_ID)
_MISSING_STATUS, _MISSING_PROBLEM = problem_for(MapNotFound(_MISSING_MAP_ID))

_ROUTE: dict[str, Any] = {
    "path": "/v1/plans/batch",
    "name": "create_plan_batch",
    "response_model": BatchResponse,
    "summary": "Plan several trajectories in one call",
    "description": (
        f"`plans`: 1 to {MAX_BATCH} PlanRequests. The batch is admitted as one request; its "
        "plans are then planned by the workers, at most one per worker at a time, each with "
        "the compute deadline and memory budget of a single plan. Answers 200 with one "
        "result per plan, in order: `{\"status\": 200, \"plan\": PlanResponse}` (stored under "
        "its `plan_id`, `options.include` applied) or `{\"status\": 4xx, \"problem\": "
        "problem document}`, exactly what `POST /v1/plans` answers for that plan alone "
        "(503 `overloaded` for a plan that found no free worker within "
        "TRACKPLAN_QUEUE_TIMEOUT). One bad plan does not fail the batch; a body that is not "
        "`{\"plans\": [...]}` with 1 to 64 items is a 422 naming `plans` (or `body`)."
    ),
    "responses": {200: {"content": {"application/json": {"examples": {"two": {
        "summary": "The answer to the request example: a plan, and a map that is not stored",
        "value": {"results": [
            {"status": 200, "plan": schemas.PLAN_RESPONSE_EXAMPLE},
            {"status": _MISSING_STATUS, "problem": _MISSING_PROBLEM}]}}}}}}},
}

BATCH_EXAMPLES = {
    "two": {"summary": "The wall example, and the same on a map_id no map has",
            "value": _REQUEST_EXAMPLE},
}


@schema_router.post(**_ROUTE)
async def _create_plan_batch_schema(
    body: Annotated[BatchRequest, Body(openapi_examples=BATCH_EXAMPLES)],
) -> Response:  # pragma: no cover - documents the body, never served
    raise NotImplementedError


@router.post(**_ROUTE, include_in_schema=False)
async def create_plan_batch(request: Request, pool: PoolDep, state: StateDep) -> Response:
    def observe(result: workers.JobResult) -> None:
        state.metrics.observe_plan(result.report, result.problem_type)

    async with pool.admission():
        body = await read_body(request)
        items = await pool.execute(batch.split_job, body, raw=True)
        del body
        if isinstance(items, workers.JobResult):  # the envelope itself is invalid
            return job_response(items)
        answer = await batch.run_items(pool, items, observe)
    return Response(answer, media_type="application/json")
