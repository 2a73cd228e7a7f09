"""Typed dependencies of the routes: ``StateDep``, ``SettingsDep``, ``PoolDep``, ``StoreDep``.

A route declares what it needs as a parameter (``pool: PoolDep``) and FastAPI fills it in
from the request's app, so no route imports :mod:`trackplan.app.main`. ``PoolDep`` and
``StoreDep`` raise :class:`~trackplan.app.errors.NotReady` (503 "unavailable") when the
service is not running.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from trackplan.app.settings import Settings
from trackplan.app.state import ServiceState
from trackplan.app.store import MapStore
from trackplan.app.workers import WorkerPool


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
    """The open map store."""
    return state.require_store()


SettingsDep = Annotated[Settings, Depends(get_app_settings)]
PoolDep = Annotated[WorkerPool, Depends(get_pool)]
StoreDep = Annotated[MapStore, Depends(get_store)]
