"""The stored plans' resources: ``PlanInfo`` (one entry of ``GET /v1/plans``) and ``PlanList``
(a page of them)."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from trackplan.app.schemas.common import ResponseModel, example_config
from trackplan.app.schemas.examples import PLAN_INFO_EXAMPLE


class PlanInfo(ResponseModel):
    """A stored plan's summary."""

    model_config = example_config(PLAN_INFO_EXAMPLE)

    plan_id: str = Field(..., description="GET /v1/plans/{plan_id} returns the plan")
    map_id: str = Field(..., description="the map it was planned on (an inline map is stored "
                        "under this id too; the plan stays readable if the map is deleted)")
    planner_version: str = Field(..., description="the trackplan version that planned it")
    length: float = Field(..., description="m")
    duration: float = Field(..., description="s")
    created_at: datetime = Field(..., description="when the plan was first stored (UTC)")


class PlanList(ResponseModel):
    """One page of the stored plans (``GET /v1/plans?limit=&cursor=``), newest first."""

    model_config = example_config({"plans": [PLAN_INFO_EXAMPLE], "next_cursor": None})

    plans: list[PlanInfo] = Field(default_factory=list, description="newest first")
    next_cursor: str | None = Field(
        None, description="pass as `cursor` for the next page; null: this is the last page")
