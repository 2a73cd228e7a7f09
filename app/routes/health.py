"""``GET /livez``, ``GET /readyz`` and ``GET /metrics``."""

from __future__ import annotations

from fastapi import APIRouter, Response
from pydantic import BaseModel, Field

from trackplan.app.deps import StateDep
from trackplan.app.errors import NotReady

router = APIRouter(tags=["health"])


class Health(BaseModel):
    """A health answer."""

    status: str = Field(..., description="'ok' (alive) or 'ready'")
    workers: int | None = Field(None, description="worker processes (readiness only)")


@router.get("/livez", response_model=Health, response_model_exclude_none=True,
            summary="Liveness: the process answers")
async def livez() -> Health:
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Health,
    summary="Readiness: 503 while the workers warm up or the service drains",
)
async def readyz(state: StateDep) -> Health:
    if not state.ready or state.draining:
        phase = "draining" if state.draining else "starting (warming the worker processes)"
        raise NotReady(retry_after=state.settings.retry_after,
                       message=f"the service is {phase}")
    return Health(status="ready", workers=state.settings.workers)


@router.get(
    "/metrics",
    summary="Prometheus metrics (text format)",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                     "description": "Prometheus text exposition format 0.0.4"}},
)
async def metrics(state: StateDep) -> Response:
    return Response(state.metrics.render(), media_type=state.metrics.content_type)
