"""The converters between wire models and library objects.

Requests to the library: :func:`to_grid`, :func:`to_problem` (request -> ``planner.Problem``),
:func:`to_trajectory`, :func:`reference_trajectory`, :func:`simulation_args` (keyword
arguments of ``control.simulate.simulate``). Library results to responses:
:func:`plan_response` (``planner.Plan`` -> :class:`PlanResponse`) and
:func:`simulation_response`; :func:`output_indices` picks the simulation steps returned.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ValidationError

from trackplan.app.errors import MapNotFound
from trackplan.app.schemas.common import DEFAULT_MAX_CELLS, MAX_SIM_STEPS
from trackplan.app.schemas.maps import MapRef, PngMap, RowsMap
from trackplan.app.schemas.plans import PlanRequest, PlanResponse
from trackplan.app.schemas.simulations import SimulationRequest, SimulationResponse, TrajectoryIn
from trackplan.planner.errors import InvalidInput, MapTooLarge, echo
from trackplan.planner.problem import PlanOptions, Point, Pose, Problem, RobotLimits
from trackplan.planner.trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import Plan
    from trackplan.planner.zones import ZoneSet


class ResponseBuildError(RuntimeError):
    """A library result did not fit the response schema (a bug, reported as a 500)."""


def _build(model: type[BaseModel], data: dict) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        # Not the client's fault: keep it away from the 422 mapping of app.errors.
        raise ResponseBuildError(f"{model.__name__} did not validate: {exc}") from None


def to_grid(
    map_spec: RowsMap | PngMap | MapRef,
    *,
    resolve_map: Callable[[str], OccupancyGrid] | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> OccupancyGrid:
    """The ``OccupancyGrid`` of a map spec; a ``MapRef`` goes through ``resolve_map``, which
    raises :class:`trackplan.app.errors.MapNotFound` for an unknown id."""
    from trackplan.planner.maps import OccupancyGrid

    if isinstance(map_spec, MapRef):
        if resolve_map is None:
            raise MapNotFound(map_spec.map_id,
                              f"map.map_id {echo(map_spec.map_id)}: no map store is configured")
        return resolve_map(map_spec.map_id)
    if isinstance(map_spec, RowsMap):
        cells = len(map_spec.rows) * len(map_spec.rows[0])
        if cells > max_cells:
            raise MapTooLarge(
                f"map has {len(map_spec.rows)} x {len(map_spec.rows[0])} = {cells} cells, "
                f"more than the limit of {max_cells}", cells=cells, limit=max_cells)
        return OccupancyGrid.from_rows(map_spec.rows, map_spec.resolution,
                                       map_spec.origin.as_tuple(), max_cells=max_cells)
    if isinstance(map_spec, PngMap):
        return OccupancyGrid.from_image(
            map_spec.png_bytes, map_spec.resolution, map_spec.origin.as_tuple(),
            map_spec.negate, map_spec.occupied_thresh, map_spec.free_thresh,
            mode=map_spec.mode, max_cells=max_cells)
    raise TypeError(f"not a map spec: {type(map_spec).__name__}")


_OPTION_FIELDS = {f.name for f in dataclasses.fields(PlanOptions)}


def to_problem(
    req: PlanRequest,
    *,
    resolve_map: Callable[[str], OccupancyGrid] | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
    resolve_zones: Callable[[str], ZoneSet | None] | None = None,
) -> Problem:
    """The ``planner.Problem`` of a validated request; its zones are the request's own
    (inline map) or, for a stored map, ``resolve_zones(map_id)`` (None: none)."""
    from trackplan.planner.zones import parse_zone_set

    options = {k: v for k, v in req.options.model_dump().items() if k in _OPTION_FIELDS}
    # an omitted boundary speed is not a null one (docs/api.md, PlanRequest)
    for name in ("start_speed", "end_speed"):
        options[name] = req.options.boundary_speed(name)
    return Problem(
        grid=to_grid(req.map, resolve_map=resolve_map, max_cells=max_cells),
        start=Pose(req.start.x, req.start.y, req.start.theta),
        goal=Pose(req.goal.x, req.goal.y, req.goal.theta),
        key_points=tuple(Point(p.x, p.y) for p in req.key_points),
        robot=RobotLimits(**req.robot.model_dump()),
        options=PlanOptions(**options),
        zones=(parse_zone_set(req.zones, prefix="zones.") if req.zones is not None
               else resolve_zones(req.map.map_id)
               if resolve_zones is not None and isinstance(req.map, MapRef) else None),
    )


def _xy_pairs(points: np.ndarray) -> list[list[float]]:
    arr = np.asarray(points, dtype=float).reshape(-1, 2)
    return arr.tolist()


def _optional(value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def plan_response(plan: Plan, *, plan_id: str) -> PlanResponse:
    """The :class:`PlanResponse` of a ``planner.Plan`` stored (or, in the CLI, to be
    stored) under ``plan_id``."""
    traj = plan.trajectory
    columns = [np.asarray(getattr(traj, name), dtype=float).tolist()
               for name in ("t", "x", "y", "theta", "v", "omega", "kappa", "s")]
    samples = [
        {"t": t, "x": x, "y": y, "theta": th, "v": v, "omega": w, "kappa": k, "s": s}
        for t, x, y, th, v, w, k, s in zip(*columns, strict=True)
    ]
    report = plan.report
    timing = report.timing
    data = {
        "plan_id": plan_id,
        "trajectory": {"samples": samples},
        "path": {"grid": _xy_pairs(plan.grid_path), "smoothed": _xy_pairs(plan.smoothed)},
        "key_points": [
            {"x": float(k.x), "y": float(k.y), "status": k.status, "deviation": float(k.deviation)}
            for k in plan.key_points
        ],
        "report": {
            "length": float(report.length),
            "duration": float(report.duration),
            "max_abs_kappa": float(report.max_abs_kappa),
            "kappa_max": float(report.kappa_max),
            "timing": {
                "method": str(timing.method),
                "status": str(timing.status),
                "iterations": int(timing.iterations),
                "points": int(timing.points),
                "solve_time": float(timing.solve_time),
                "closed_form_duration": float(timing.closed_form_duration),
                "nlp_duration": _optional(timing.nlp_duration),
                "max_relative_dt_deviation": _optional(timing.max_relative_dt_deviation),
            },
            "stage_times": {str(k): float(v) for k, v in report.stage_times.items()},
            "warnings": [str(w) for w in report.warnings],
            "limits": ({k: _optional(v) for k, v in report.limits.items()}
                       if report.limits else None),
            "peaks": (None if report.peaks is None else {
                "a": float(report.peaks.a), "alpha": float(report.peaks.alpha),
                "jerk": float(report.peaks.jerk),
                "wheel_speed": _optional(report.peaks.wheel_speed)}),
        },
    }
    return _build(PlanResponse, data)


def to_trajectory(trajectory_in: TrajectoryIn) -> Trajectory:
    """The ``planner.Trajectory`` of a request's samples; a missing ``kappa`` is omega / v
    (0 where v = 0), a missing ``s`` the accumulated distance between the samples."""
    samples = trajectory_in.samples
    cols = {name: np.array([getattr(p, name) for p in samples], dtype=float)
            for name in ("t", "x", "y", "theta", "v", "omega")}
    kappa_given = [p.kappa for p in samples]
    if all(k is not None for k in kappa_given):
        kappa = np.array(kappa_given, dtype=float)
    else:
        v, omega = cols["v"], cols["omega"]
        derived = np.divide(omega, v, out=np.zeros_like(v), where=v != 0)
        kappa = np.array([d if k is None else k for k, d in zip(kappa_given, derived,
                                                                strict=True)])
    s_given = [p.s for p in samples]
    if all(s is not None for s in s_given):
        s = np.array(s_given, dtype=float)
    else:
        steps = np.hypot(np.diff(cols["x"]), np.diff(cols["y"]))
        s = np.concatenate([[0.0], np.cumsum(steps)])
    return Trajectory(kappa=kappa, s=s, **cols)


def reference_trajectory(req: SimulationRequest) -> Trajectory:
    """The trajectory a simulation tracks: the request's own, or a built-in reference."""
    if req.trajectory is not None:
        return to_trajectory(req.trajectory)
    from trackplan.control.references import builtin

    return builtin(req.reference)


def simulation_args(req: SimulationRequest, reference: Trajectory | None = None) -> dict:
    """Keyword arguments of ``control.simulate.simulate`` (all but the reference).

    With ``reference`` given, a null ``duration`` is checked against the step limit using the
    reference's duration.
    """
    from trackplan.control.simulate import Disturbance, Gains, SimRobot

    if req.duration is None and reference is not None:
        steps = reference.duration / req.dt
        if steps > MAX_SIM_STEPS:
            raise InvalidInput(
                f"dt = {req.dt} over the reference's {reference.duration:g} s gives "
                f"{steps:.0f} steps, more than the limit of {MAX_SIM_STEPS}; raise dt or set "
                "a shorter duration", field="dt")
    pose = req.initial_pose
    return {
        "robot": SimRobot(**req.robot.model_dump()),
        "gains": Gains(**req.controller.model_dump()),
        "dt": req.dt,
        "duration": req.duration,
        "initial_pose": None if pose is None else (pose.x, pose.y, pose.theta),
        "disturbance": Disturbance(**req.disturbance.model_dump()),
    }


def output_indices(t: np.ndarray, output_dt: float | None) -> np.ndarray:
    """Indices of the steps to return: every step, or the first step at or after each
    multiple of ``output_dt``, always with the last."""
    n = t.size
    # as many marks as steps or more: every step is returned (and no huge arange is built)
    if output_dt is None or n < 2 or t[-1] - t[0] >= n * output_dt:
        return np.arange(n)
    marks = np.arange(t[0], t[-1], output_dt)
    idx = np.unique(np.searchsorted(t, marks - 1e-9 * output_dt))
    idx = idx[idx < n]
    return np.unique(np.append(idx, n - 1))


def simulation_response(result: Any, *, output_dt: float | None = None) -> SimulationResponse:
    """The :class:`SimulationResponse` of a ``control.simulate.SimResult``; ``output_dt``
    thins the samples (metrics are always over every step)."""
    names = ("t", "x", "y", "theta", "v", "omega", "x_ref", "y_ref", "theta_ref", "error")
    arrays = {name: np.asarray(getattr(result, name), dtype=float) for name in names}
    idx = output_indices(arrays["t"], output_dt)
    columns = [arrays[name][idx].tolist() for name in names]
    samples = [dict(zip(names, row, strict=True)) for row in zip(*columns, strict=True)]
    m = result.metrics
    data = {
        "samples": samples,
        "metrics": {
            "rms_error": float(m.rms_error),
            "max_error": float(m.max_error),
            "final_error": float(m.final_error),
            "settling_time": _optional(m.settling_time),
            "saturation_fraction": float(m.saturation_fraction),
            "bound_violations": int(m.bound_violations),
        },
        "warnings": [str(w) for w in getattr(result, "warnings", ())],
    }
    return _build(SimulationResponse, data)
