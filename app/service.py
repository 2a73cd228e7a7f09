"""The glue the CLI and the HTTP workers share: a validated request in, library results out.

Nothing here knows HTTP; failures are the library's exceptions (or
:class:`~trackplan.app.errors.MapNotFound`), which
:func:`~trackplan.app.errors.problem_for` turns into documents.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol
from urllib.parse import urlsplit, urlunsplit

import numpy as np

from trackplan import planner
from trackplan.app import schemas
from trackplan.planner.errors import InvalidInput
from trackplan.planner.maps import check_map_bounds

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.costmap import Costmap
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import Plan, PlanOptions, Problem, RobotLimits
    from trackplan.planner.trajectory import Trajectory
    from trackplan.planner.zones import ZoneSet


class MapSource(Protocol):
    """What :func:`plan_request` needs of a map store: ``load(map_id)`` returns the grid or
    raises :class:`trackplan.app.errors.MapNotFound`."""

    def load(self, map_id: str) -> OccupancyGrid: ...

    def costmap(self, map_id: str, robot: RobotLimits, options: PlanOptions,
                zone_set: ZoneSet | None = None) -> Costmap: ...

    def zones(self, map_id: str) -> ZoneSet | None: ...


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
    # a stored map's zone set comes from the store (a request's own only with an inline map)
    resolve_zones = getattr(store, "zones", None)
    problem = schemas.to_problem(request, resolve_map=resolve, max_cells=max_cells,
                                 resolve_zones=resolve_zones)
    costmap = None
    if isinstance(request.map, schemas.MapRef):
        # A map stored before the ROS upload applied the bounds would fail deep in the fitter.
        check_map_bounds(problem.grid, field="map.map_id")
    if store is not None and isinstance(request.map, schemas.MapRef):
        # stored maps keep their inflation cached by map_id (TRACKPLAN_COSTMAP_CACHE)
        costmap = store.costmap(request.map.map_id, problem.robot, problem.options,
                                problem.zones)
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


def simulate_request(
    request: schemas.SimulationRequest, *, max_samples: int = schemas.MAX_SAMPLES
) -> tuple[Trajectory, Any]:
    """Replay the request's trajectory or built-in reference; returns ``(reference,
    SimResult)``, the result thinned to ``request.output_dt`` when that is set (the metrics
    are always over every step).

    Raises ``InvalidInput`` naming ``output_dt`` BEFORE simulating when the answer would have
    more than ``max_samples`` samples (the same limit as a plan's): the count follows from
    duration, dt and output_dt alone, and an answer is never thinned silently.
    """
    from trackplan.control.simulate import simulate

    reference = schemas.reference_trajectory(request)
    args = schemas.simulation_args(request, reference)
    check_simulation_samples(request, reference.duration, max_samples)
    result = simulate(reference, **args)
    if request.output_dt is not None:
        result = _thin(result, request.output_dt)
    return reference, result


def simulation_samples(duration: float, dt: float, output_dt: float | None) -> int:
    """How many samples a simulation of ``duration`` s at step ``dt`` answers: every step
    and the start (ceil(duration / dt) + 1), or with ``output_dt`` one per output_dt and the
    last, whichever is fewer (an upper bound of what ``_thin`` keeps)."""
    steps = math.ceil(duration / dt - 1e-9)
    if output_dt is None:
        return steps + 1
    return min(steps + 1, math.ceil(duration / output_dt - 1e-9) + 1)


def check_simulation_samples(
    request: schemas.SimulationRequest, reference_duration: float,
    max_samples: int = schemas.MAX_SAMPLES,
) -> None:
    """``InvalidInput`` naming ``output_dt`` when the answer would exceed ``max_samples``."""
    duration = request.duration if request.duration is not None else reference_duration
    n = simulation_samples(duration, request.dt, request.output_dt)
    if n <= max_samples:
        return
    need = duration / (max_samples - 1)
    scale = 10.0 ** (math.floor(math.log10(need)) - 2)
    need = math.ceil(need / scale * (1 + 1e-12)) * scale  # 3 significant digits, rounded up
    given = ("" if request.output_dt is None
             else f" at output_dt = {request.output_dt:g} s")
    raise InvalidInput(
        f"output_dt: the {duration:g} s simulation at dt = {request.dt:g} s would answer {n} "
        f"samples{given}, more than the limit of {max_samples}; set output_dt >= {need:.3g} s "
        "(the spacing of the returned samples; the simulation still steps at dt), or shorten "
        "duration",
        field="output_dt",
    )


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


def redact_url(value: str) -> str:
    """``value`` with the password of a URL replaced by ``***``
    (``postgresql://user:secret@host/db`` -> ``postgresql://user:***@host/db``); a file path
    comes back as it is."""
    try:
        parts = urlsplit(value)
        password = parts.password
    except ValueError:
        return value
    if not parts.scheme or not parts.netloc or password is None:
        return value
    user, _, host = parts.netloc.rpartition("@")
    name = user.split(":", 1)[0]
    return urlunsplit(parts._replace(netloc=f"{name}:***@{host}"))


def cli_map_not_found(exc: Exception) -> Exception:
    """A :class:`~trackplan.app.errors.MapNotFound` from the CLI, saying where it looked
    (``TRACKPLAN_DB``, any password redacted, and whether that file exists); any other
    exception comes back as it is."""
    from trackplan.app.errors import MapNotFound
    from trackplan.planner.errors import echo

    if not isinstance(exc, MapNotFound):
        return exc
    where = redact_url(_db_setting())
    path = Path(where)
    if "://" in where:
        state = "not a file the CLI can open"
    elif path.is_file():
        state = f"the file {path.resolve()}"
    else:
        state = f"no such file (from {Path.cwd()})"
    message = (f"map.map_id: no stored map has map_id {echo(exc.map_id)} in the map store "
               f"TRACKPLAN_DB={where} ({state})")
    return MapNotFound(exc.map_id, message, store=where)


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


# -- exports of a plan (the library's planner.exports on a response's JSON data) -------------
def _trajectory_of(response: dict) -> Trajectory:
    from trackplan.planner.trajectory import FIELDS, Trajectory

    samples = response["trajectory"]["samples"]
    return Trajectory(**{name: np.array([p[name] for p in samples], dtype=float)
                         for name in FIELDS})


def _motion_of(response: dict) -> list[str] | None:
    samples = response["trajectory"]["samples"]
    if samples and all("motion" in p for p in samples):
        return [str(p["motion"]) for p in samples]
    return None


def waypoints(request: dict, response: dict) -> list:
    """The order's nodes: ``start``, ``kp<i>`` for each passed key point (i its index in the
    request), ``goal``; headings where the request sets them."""
    from trackplan.planner.exports import Waypoint

    start, goal = request["start"], request["goal"]
    nodes = [Waypoint("start", start["x"], start["y"], start.get("theta"))]
    for i, kp in enumerate(response.get("key_points") or []):
        if kp.get("status") == "passed":
            nodes.append(Waypoint(f"kp{i}", kp["x"], kp["y"], kp.get("theta")))
    nodes.append(Waypoint("goal", goal["x"], goal["y"], goal.get("theta")))
    return nodes


def vda5050_order(request: dict, response: dict, *, version: str, map_id: str,
                  **header: Any) -> dict:
    """The VDA 5050 order of a plan (request and response as JSON data);
    ``header``: manufacturer, serial_number, order_id, order_update_id, header_id,
    timestamp (see :func:`trackplan.planner.exports.order`)."""
    from trackplan.planner.exports import order

    path = np.asarray(response["path"]["smoothed"], dtype=float)
    return order(path, _trajectory_of(response), waypoints(request, response),
                 version=version, map_id=map_id, **header)


def nav_path(response: dict, **options: Any) -> dict:
    """``nav_msgs/Path`` (JSON data) of a plan's samples."""
    from trackplan.planner.exports import nav_path as _nav_path

    return _nav_path(_trajectory_of(response), **options)


def trajectory_csv(response: dict) -> str:
    """A plan's samples as CSV (a ``motion`` column when the samples carry it)."""
    from trackplan.planner.exports import trajectory_csv as _csv

    return _csv(_trajectory_of(response), _motion_of(response))
