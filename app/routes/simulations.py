"""``POST /v1/simulations``: replay a trajectory with the bounded tracking controller.

As ``POST /v1/plans``: admission first, then the body goes to a worker as bytes and is
validated there (a trajectory may be tens of MB); :data:`schema_router` documents the body.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Request, Response

from trackplan.app import schemas, workers
from trackplan.app.deps import PoolDep, require_json
from trackplan.app.routes.plans import job_response, read_body

# JSON bodies only (another Content-Type is a 415 naming what is taken, before admission); a
# request without a Content-Type is read as JSON, as on POST /v1/maps.
router = APIRouter(tags=["simulations"], dependencies=[Depends(require_json)])
#: The route as the OpenAPI document shows it (typed body); never served.
schema_router = APIRouter(tags=["simulations"])

SIMULATION_EXAMPLES = {
    "paper_test1": {
        "summary": "The paper's Test 1: figure-eight from a distant start",
        "value": schemas.SIMULATION_REQUEST_EXAMPLE,
    },
}

_ROUTE: dict[str, Any] = {
    "path": "/v1/simulations",
    "name": "create_simulation",
    "response_model": schemas.SimulationResponse,
    "summary": "Replay a trajectory with the tracking controller",
    "description": (
        "Give either `trajectory` (samples as returned by `POST /v1/plans`) or a built-in "
        "`reference` (`paper_test1`, `paper_test2`). Commands are saturated to the robot's "
        "limits; `metrics` summarise the tracking error."
    ),
}


@schema_router.post(**_ROUTE)
async def _create_simulation_schema(
    body: Annotated[schemas.SimulationRequest, Body(openapi_examples=SIMULATION_EXAMPLES)],
) -> Response:  # pragma: no cover - documents the body, never served
    raise NotImplementedError


@router.post(**_ROUTE, include_in_schema=False)
async def create_simulation(request: Request, pool: PoolDep) -> Response:
    async with pool.admission():
        body = await read_body(request)
        result = await pool.execute(workers.simulate_job, body, raw=True)
    return job_response(result)
