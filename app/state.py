"""What the routes share: :class:`ServiceState`, one per app at ``app.state.service``.

The state holds the settings, the metrics, the map store and the worker pool (both opened by
the lifespan in :mod:`trackplan.app.main`) and the readiness flags. Routes never reach it
directly: they ask for it, or for the pool or the store, through :mod:`trackplan.app.deps`.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

from trackplan.app.errors import NotReady
from trackplan.app.metrics import Metrics

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.app.plan_store import PlanStore
    from trackplan.app.settings import Settings
    from trackplan.app.store import MapStore
    from trackplan.app.workers import WorkerPool


class ServiceState:
    """Settings, metrics, the map store and the worker pool, and the readiness flags.

    ``ready`` turns true once every worker has warmed up; ``draining`` once shutdown (or
    SIGTERM) has begun; ``clean_shutdown`` (None until then) whether the drain ended with no
    admitted job left. ``store`` and ``pool`` are None outside the lifespan.
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.metrics = Metrics()
        self.store: MapStore | None = None
        self.pool: WorkerPool | None = None
        self.plans: PlanStore | None = None
        self.ready = False
        self.draining = False
        self.clean_shutdown: bool | None = None
        self.warm_task: asyncio.Task | None = None

    def require_store(self) -> MapStore:
        """The open map store; raises :class:`NotReady` outside the lifespan."""
        if self.store is None:
            raise NotReady(message="the map store is not open (the service is not running)")
        return self.store

    def require_plans(self) -> PlanStore:
        """The open plan store; raises :class:`NotReady` outside the lifespan."""
        if self.plans is None:
            raise NotReady(message="the plan store is not open (the service is not running)")
        return self.plans

    def require_pool(self) -> WorkerPool:
        """The running worker pool; raises :class:`NotReady` outside the lifespan."""
        if self.pool is None:
            raise NotReady(message="the worker pool is not running")
        return self.pool
