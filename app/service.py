"""The glue the CLI and the HTTP workers share: a validated request in, library results out.

Nothing here knows HTTP; failures are the library's exceptions (or
:class:`~trackplan.app.errors.MapNotFound`), which
:func:`~trackplan.app.errors.problem_for` turns into documents.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from trackplan.app import schemas
from trackplan.planner.errors import InvalidInput

from trackplan import planner

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.costmap import Costmap
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import Plan, PlanOptions, Problem, RobotLimits
    from trackplan.planner.trajectory import Trajectory


class MapSource(Protocol):
    """What :func:`plan_request` needs of a map store: ``load(map_id)`` returns the grid or
    raises :class:`trackplan.app.errors.MapNotFound`."""

    def load(self, map_id: str) -> OccupancyGrid: ...

    def costmap(self, map_id: str, robot: RobotLimits, options: PlanOptions) -> Costmap: ...


def plan_request(
    request: schemas.PlanRequest,
    *,
    store: MapSource | None = None,
    max_cells: int = schemas.DEFAULT_MAX_CELLS,
    max_samples: int = schemas.MAX_SAMPLES,
) -> tuple[Problem, Plan]:
    """Build the problem (resolving a ``map_id`` through ``store``) and plan it.

    Raises ``InvalidInput`` naming ``options.sample_dt`` when the trajectory would have more
    than ``max_samples`` samples.
    """
    resolve = store.load if store is not None else None
    problem = schemas.to_problem(request, resolve_map=resolve, max_cells=max_cells)
    costmap = None
    if store is not None and isinstance(request.map, schemas.MapRef):
        # stored maps keep their inflation cached by map_id (TRACKPLAN_COSTMAP_CACHE)
        costmap = store.costmap(request.map.map_id, problem.robot, problem.options)
    plan = planner.plan(problem, costmap=costmap)
    n = len(plan.trajectory)
    if n > max_samples:
        dt = problem.options.sample_dt
        duration = plan.trajectory.duration
        raise InvalidInput(
            f"options.sample_dt = {dt:g} s over the {duration:g} s trajectory gives {n} samples, "
            f"more than the limit of {max_samples}; use sample_dt >= {duration / max_samples:.3g}",
            field="options.sample_dt",
        )
    return problem, plan


def simulate_request(request: schemas.SimulationRequest) -> tuple[Trajectory, Any]:
    """Replay the request's trajectory or built-in reference; returns ``(reference,
    SimResult)``, the result thinned to ``request.output_dt`` when that is set (the metrics
    are always over every step)."""
    from trackplan.control.simulate import simulate

    reference = schemas.reference_trajectory(request)
    result = simulate(reference, **schemas.simulation_args(request, reference))
    if request.output_dt is not None:
        result = _thin(result, request.output_dt)
    return reference, result



def _thin(result: Any, output_dt: float) -> Any:
    t = np.asarray(result.t, dtype=float)
    idx = schemas.output_indices(t, output_dt)
    n = t.size
    changes = {}
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == n:
            changes[f.name] = value[idx]
    return dataclasses.replace(result, **changes)


def cli_store() -> MapSource | None:
    """The map store the CLI resolves ``map_id`` with: ``app.store.MapStore`` on the
    ``TRACKPLAN_DB`` file when that file exists, else None (the CLI never creates a store)."""
    try:
        from trackplan.app.store import MapStore
    except ImportError:
        return None
    path = Path(_db_setting())
    if not path.is_file():
        return None
    return MapStore(path)


def _db_setting() -> str:
    try:
        from trackplan.app.settings import get_settings

        settings = get_settings()
    except Exception:  # settings not importable or invalid: fall back to the variable itself
        return os.environ.get("TRACKPLAN_DB", "trackplan.db")
    for name in ("db", "db_path", "database", "database_path"):
        value = getattr(settings, name, None)
        if value:
            return str(value)
    return os.environ.get("TRACKPLAN_DB", "trackplan.db")
