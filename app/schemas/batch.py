"""Batches of plans (``POST /v1/plans/batch``): the request as the OpenAPI document shows it,
the envelope a worker reads, and the answer.

The envelope is read in two steps, both in a worker (docs/api.md, Batches): first
:class:`BatchEnvelope` (``plans`` a list of 1 to :data:`MAX_BATCH` JSON values, nothing
else), then each item on its own as the body of a single ``POST /v1/plans``, so one bad item
is that item's problem and not the batch's. :class:`BatchRequest` (items typed as
``PlanRequest``) only documents the body.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from trackplan.app.schemas.common import ProblemDocument, RequestModel, ResponseModel
from trackplan.app.schemas.plans import PlanRequest, PlanResponse

#: Most plan requests in one batch.
MAX_BATCH = 64

_PLANS_DESCRIPTION = (f"1 to {MAX_BATCH} plan requests, each a PlanRequest as `POST /v1/plans` "
                      "takes it; each is validated and planned on its own")


class BatchEnvelope(RequestModel):
    """The batch body as a worker first reads it: the items stay plain JSON values."""

    plans: list[Any] = Field(..., min_length=1, max_length=MAX_BATCH,
                             description=_PLANS_DESCRIPTION)


class BatchRequest(RequestModel):
    """``POST /v1/plans/batch``: several plans in one call (the OpenAPI form of the body)."""

    plans: list[PlanRequest] = Field(..., min_length=1, max_length=MAX_BATCH,
                                     description=_PLANS_DESCRIPTION)


class BatchResult(ResponseModel):
    """One item's outcome, in the position of its request: ``status`` 200 with ``plan``, or
    the status and problem document ``POST /v1/plans`` would have answered for that item."""

    status: int = Field(..., description="200, or the item's problem status (4xx; 503 when "
                        "no worker became free for it in time or the service is draining)")
    plan: PlanResponse | None = Field(None, description="the plan (status 200), stored under "
                                      "its `plan_id`; `options.include` of the item applies")
    problem: ProblemDocument | None = Field(None, description="the item's problem document "
                                            "(status other than 200)")


class BatchResponse(ResponseModel):
    """The answer of ``POST /v1/plans/batch``: one result per request, in order."""

    results: list[BatchResult] = Field(..., description="in the order of `plans`")


def batch_request_example(plan_request: dict[str, Any], missing_map_id: str) -> dict[str, Any]:
    """A batch of two: ``plan_request`` as it is, and the same on a map_id no map has."""
    return {"plans": [plan_request, {**plan_request, "map": {"map_id": missing_map_id}}]}
