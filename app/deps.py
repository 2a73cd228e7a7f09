"""Typed dependencies of the routes: ``StateDep``, ``SettingsDep``, ``PoolDep``, ``StoreDep``,
``PlanStoreDep``.

A route declares what it needs as a parameter (``pool: PoolDep``) and FastAPI fills it in
from the request's app, so no route imports :mod:`trackplan.app.main`. ``PoolDep`` and
``StoreDep`` raise :class:`~trackplan.app.errors.NotReady` (503 "unavailable") when the
service is not running. :func:`require_json` guards the routes whose body is JSON: another
Content-Type is a 415 that says which types the route takes.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from starlette.exceptions import HTTPException

from trackplan.app.plan_store import PlanStore
from trackplan.app.settings import Settings
from trackplan.app.state import ServiceState
from trackplan.app.store import MapStore
from trackplan.app.tenants import current_tenant
from trackplan.app.workers import WorkerPool
from trackplan.planner.errors import echo

#: What a JSON route takes (a missing Content-Type is read as JSON too).
JSON_MEDIA_TYPES = "application/json (or another application/*+json type)"


def get_state(request: Request) -> ServiceState:
    """The :class:`ServiceState` of the app serving ``request``."""
    return request.app.state.service


StateDep = Annotated[ServiceState, Depends(get_state)]


def get_app_settings(state: StateDep) -> Settings:
    """The settings the app was created with."""
    return state.settings


def get_pool(state: StateDep) -> WorkerPool:
    """The running worker pool."""
    return state.require_pool()


def get_store(state: StateDep) -> MapStore:
    """The open map store, in the scope of the request's tenant (:mod:`.tenants`)."""
    return state.require_store().scoped(current_tenant())


def get_plans(state: StateDep) -> PlanStore:
    """The open plan store (stored plans, in the map store's database), in the scope of the
    request's tenant."""
    return state.require_plans().scoped(current_tenant())


SettingsDep = Annotated[Settings, Depends(get_app_settings)]
PlanStoreDep = Annotated[PlanStore, Depends(get_plans)]
PoolDep = Annotated[WorkerPool, Depends(get_pool)]
StoreDep = Annotated[MapStore, Depends(get_store)]


def is_json_media_type(content_type: str) -> bool:
    """``application/json`` or ``application/<anything>+json``, parameters ignored."""
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (media.startswith("application/")
                                            and media.endswith("+json"))


def unsupported_media_type(content_type: str, takes: str) -> HTTPException:
    """The 415 of a body the route does not read, naming what it takes."""
    return HTTPException(415, f"Content-Type {echo(content_type, 100)} is not accepted here: "
                              f"send {takes}")


def require_json(request: Request) -> None:
    """Refuse a body that is not JSON with a 415 that names the types the route takes,
    instead of a schema error about the body's shape (a router dependency)."""
    content_type = request.headers.get("content-type")
    if content_type is not None and content_type.strip() and not is_json_media_type(
            content_type):
        raise unsupported_media_type(content_type, JSON_MEDIA_TYPES)
