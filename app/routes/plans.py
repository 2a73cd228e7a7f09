"""``POST /v1/plans``: plan a timed trajectory in a worker process, which also stores it
(:mod:`trackplan.app.plan_store`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, Response
from trackplan.app import schemas, workers
from trackplan.app.deps import PoolDep, StateDep, require_json
from trackplan.app.errors import PROBLEM_MEDIA_TYPE
from trackplan.app.plan_store import PlanJob

# JSON bodies only (another Content-Type is a 415 naming what is taken); a request without a
# Content-Type is read as JSON, as on POST /v1/maps.
router = APIRouter(tags=["plans"], dependencies=[Depends(require_json)],
                   strict_content_type=False)

PLAN_EXAMPLES = {
    "wall": {
        "summary": "Over a wall through a key point (inline rows)",
        "value": schemas.PLAN_REQUEST_EXAMPLE,
    },
}


def job_response(result: workers.JobResult, *, status: int = 200) -> Response:
    """The HTTP response of a worker's :class:`~trackplan.app.workers.JobResult` (its body is
    already JSON, so it is sent as it is, without a second validation pass)."""
    if result.ok:
        return Response(result.body, status_code=status, media_type="application/json",
                        headers=result.headers)
    return Response(result.body, status_code=result.status, media_type=PROBLEM_MEDIA_TYPE,
                    headers=result.headers)


@router.post(
    "/v1/plans",
    response_model=schemas.PlanResponse,
    summary="Plan a timed trajectory",
    description=(
        "A* on the (inflated) map, spline smoothing through the key points, the curvature "
        "check, velocity assignment and NLP timing; returns samples at `options.sample_dt`. "
        "`map` is inline (`rows` or `png_base64`) or `{\"map_id\": ...}` of a stored map. "
        "Infeasible problems answer 422 with their own problem `type`. Every plan is stored "
        "under its `plan_id` (`GET /v1/plans/{plan_id}`; an inline map is stored too); "
        "`options.include` picks the top-level fields answered."
    ),
)
async def create_plan(
    body: Annotated[schemas.PlanRequest, Body(openapi_examples=PLAN_EXAMPLES)],
    pool: PoolDep,
    state: StateDep,
) -> Response:
    job = PlanJob(body, retention=state.settings.plan_retention)
    result = await pool.run(workers.plan_job, job)
    state.metrics.observe_plan(result.report, result.problem_type)
    return job_response(result)
