"""``POST /v1/simulations``: replay a trajectory with the bounded tracking controller."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, Response
from trackplan.app import schemas, workers
from trackplan.app.deps import PoolDep, require_json
from trackplan.app.routes.plans import job_response

# JSON bodies only (another Content-Type is a 415 naming what is taken); a request without a
# Content-Type is read as JSON, as on POST /v1/maps.
router = APIRouter(tags=["simulations"], dependencies=[Depends(require_json)],
                   strict_content_type=False)

SIMULATION_EXAMPLES = {
    "paper_test1": {
        "summary": "The paper's Test 1: figure-eight from a distant start",
        "value": schemas.SIMULATION_REQUEST_EXAMPLE,
    },
}


@router.post(
    "/v1/simulations",
    response_model=schemas.SimulationResponse,
    summary="Replay a trajectory with the tracking controller",
    description=(
        "Give either `trajectory` (samples as returned by `POST /v1/plans`) or a built-in "
        "`reference` (`paper_test1`, `paper_test2`). Commands are saturated to the robot's "
        "limits; `metrics` summarise the tracking error."
    ),
)
async def create_simulation(
    body: Annotated[schemas.SimulationRequest, Body(openapi_examples=SIMULATION_EXAMPLES)],
    pool: PoolDep,
) -> Response:
    result = await pool.run(workers.simulate_job, body)
    return job_response(result)
