"""The JSON contract of API.md as pydantic models, and the converters to and from the library.

Requests (``PlanRequest``, ``SimulationRequest``, the map forms) forbid unknown keys, so a typo
is reported by name, reject NaN and infinity, and are strict about JSON types (``"0.1"`` or
``true`` is not a number). Responses are built from the library's
results by :func:`plan_response` and :func:`simulation_response`. Bounds that API.md does not
state (coordinates within 1e6 m, at most 1000 key points, ...) keep every accepted request
computable; they are far outside any real robot's range.

Converters: :func:`to_grid`, :func:`to_problem` (request -> ``planner.Problem``),
:func:`plan_response` (``planner.Plan`` -> :class:`PlanResponse`), :func:`to_trajectory`,
:func:`reference_trajectory`, :func:`simulation_args` (keyword arguments of
``control.simulate.simulate``) and :func:`simulation_response`.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import math
from collections.abc import Callable
from datetime import datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError
from trackplan.app.errors import UNION_TAG_PREFIX, MapNotFound
from trackplan.planner.errors import InvalidInput, MapTooLarge
from trackplan.planner.problem import PlanOptions, Point, Pose, Problem, RobotLimits
from trackplan.planner.trajectory import MAX_SAMPLES as _PLANNER_MAX_SAMPLES
from trackplan.planner.trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import Plan

#: Default map cell limit (issue 2: 25 million cells); the HTTP settings may lower it.
DEFAULT_MAX_CELLS = 25_000_000
#: Most samples a planned trajectory may have (duration / options.sample_dt): the planner's.
MAX_SAMPLES = _PLANNER_MAX_SAMPLES
#: Most simulation steps (duration / dt) and seconds.
MAX_SIM_STEPS = 1_000_000
MAX_SIM_DURATION = 3600.0
#: Most key points in one request.
MAX_KEY_POINTS = 1000
#: Most samples in a trajectory sent to /v1/simulations.
MAX_TRAJECTORY_SAMPLES = 500_000

_COORD = 1e6  # m: bound on coordinates, far beyond any site
_ANGLE = 1e4  # rad: bound on headings (they may be unwrapped)
_RATE = 1e4  # bound on speeds (m/s), rates (rad/s) and accelerations
_ROW_CHARS = ".@#OT?"
_ROW_PATTERN = r"^[.@#OT?]+$"

Coord = Annotated[float, Field(ge=-_COORD, le=_COORD)]
Angle = Annotated[float, Field(ge=-_ANGLE, le=_ANGLE)]


def _example(value: dict) -> ConfigDict:
    """A model config whose JSON schema shows ``value`` as the example (in /docs)."""
    return ConfigDict(json_schema_extra={"examples": [value]})


class _Request(BaseModel):
    """Request models: unknown keys are errors that name the key; NaN and inf are rejected;
    JSON types are strict (an integer is a number, a string or a boolean is not)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class _Response(BaseModel):
    """Response models: plain, built from library results."""


# Examples of the response models, from API.md (shown in /docs).
_SAMPLE_EXAMPLE = {"t": 0.0, "x": 0.1, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0,
                   "kappa": 0.0, "s": 0.0}
_TIMING_EXAMPLE = {"method": "nlp", "status": "Solve_Succeeded", "iterations": 12, "points": 1000,
                   "solve_time": 0.01, "closed_form_duration": 0.0, "nlp_duration": 0.0,
                   "max_relative_dt_deviation": 0.0}
_REPORT_EXAMPLE = {"length": 0.0, "duration": 0.0, "max_abs_kappa": 0.0, "kappa_max": 7.85,
                   "timing": _TIMING_EXAMPLE,
                   "stage_times": {"search": 0.0, "smoothing": 0.0, "timing": 0.0, "total": 0.0},
                   "warnings": []}
_PLAN_RESPONSE_EXAMPLE = {
    "trajectory": {"samples": [_SAMPLE_EXAMPLE]},
    "path": {"grid": [[0.1, 0.1]], "smoothed": [[0.1, 0.1]]},
    "key_points": [{"x": 0.3, "y": 0.05, "status": "passed", "deviation": 0.0}],
    "report": _REPORT_EXAMPLE,
}
_SIM_SAMPLE_EXAMPLE = {"t": 0.0, "x": -2.0, "y": -1.0, "theta": 3.56, "v": 0.5, "omega": -5.0,
                       "x_ref": 0.0, "y_ref": 0.0, "theta_ref": 0.0, "error": 2.236}
_SIM_METRICS_EXAMPLE = {"rms_error": 0.0, "max_error": 0.0, "final_error": 0.0,
                        "settling_time": 10.2, "saturation_fraction": 0.01, "bound_violations": 0}

# --------------------------------------------------------------------------- maps


class Origin(_Request):
    """World pose of the lower-left corner of the map's lower-left cell (ROS convention)."""

    model_config = _example({"x": 0.0, "y": 0.0, "yaw": 0.0})

    x: Coord = Field(0.0, description="m")
    y: Coord = Field(0.0, description="m")
    yaw: Angle = Field(0.0, description="rad, counter-clockwise from +x")

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


def _check_row(row: str) -> str:
    if not row:
        raise PydanticCustomError("row_empty", "a map row must not be empty")
    for col, char in enumerate(row):
        if char not in _ROW_CHARS:
            raise PydanticCustomError(
                "row_char",
                "unknown character {char} at column {col}; use '.' free, '@' '#' 'O' 'T' "
                "occupied, '?' unknown",
                {"char": repr(char), "col": col},
            )
    return row


Row = Annotated[
    str,
    AfterValidator(_check_row),
    Field(json_schema_extra={"pattern": _ROW_PATTERN, "minLength": 1}),
]


class RowsMap(_Request):
    """An inline map as text rows, TOP row first: '.' free; '@', '#', 'O', 'T' occupied;
    '?' unknown. All rows have the same length."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{
            "resolution": 0.05, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "rows": ["..........", "...@@.....", ".........."],
        }]}
    )

    resolution: float = Field(..., gt=0, le=1e3, description="m per cell")
    origin: Origin = Field(default_factory=Origin, description="world pose of the lower-left "
                           "corner of the lower-left cell")
    rows: list[Row] = Field(..., min_length=1, description="text rows, top row first")
    name: str | None = Field(None, max_length=200,
                             description="a label kept by the map store; ignored when planning")

    @field_validator("rows")
    @classmethod
    def _rectangular(cls, rows: list[str]) -> list[str]:
        width = len(rows[0])
        for i, row in enumerate(rows):
            if len(row) != width:
                raise PydanticCustomError(
                    "rows_ragged",
                    "row {index} has {got} cells but row 0 has {width}: rows must be equally long",
                    {"index": i, "got": len(row), "width": width},
                )
        return rows


class PngMap(_Request):
    """An inline image map (PNG, or any format Pillow reads), base64-encoded, read as ROS
    map_server does: p = (255 - v) / 255 (v / 255 when ``negate``); p > occupied_thresh is
    occupied, p < free_thresh free, else unknown (mode "trinary")."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{
            # a 4 x 4 grey-scale PNG: black (occupied) top row, the rest white (free)
            "png_base64": "iVBORw0KGgoAAAANSUhEUgAAAAQAAAAECAAAAACMmsGiAAAAFUlEQVR42mNgYGBgYPzP"
                          "wMDAxAAjAA4zAQVpOPaiAAAAAElFTkSuQmCC",
            "resolution": 0.05, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        }]}
    )

    png_base64: str = Field(..., min_length=1, description="the image file, base64-encoded")
    resolution: float = Field(..., gt=0, le=1e3, description="m per cell (pixel)")
    origin: Origin = Field(default_factory=Origin, description="world pose of the lower-left "
                           "corner of the lower-left pixel")
    negate: bool = Field(False, description="as in ROS map YAML: white is occupied")
    occupied_thresh: float = Field(0.65, ge=0, le=1, description="occupancy probability above "
                                   "which a pixel is occupied")
    free_thresh: float = Field(0.196, ge=0, le=1, description="occupancy probability below which "
                               "a pixel is free")
    mode: Literal["trinary", "scale", "raw"] = Field("trinary", description="ROS map mode")
    name: str | None = Field(None, max_length=200,
                             description="a label kept by the map store; ignored when planning")

    _png: bytes = PrivateAttr(b"")

    @field_validator("png_base64")
    @classmethod
    def _decodes(cls, value: str) -> str:
        try:
            base64.b64decode(value, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise PydanticCustomError("base64_invalid", "not valid base64: {reason}",
                                      {"reason": str(exc)}) from None
        return value

    @field_validator("free_thresh")
    @classmethod
    def _thresholds(cls, value: float, info: ValidationInfo) -> float:
        occupied = info.data.get("occupied_thresh")
        if occupied is not None and value > occupied:
            raise PydanticCustomError(
                "thresholds", "free_thresh ({free}) must not exceed occupied_thresh ({occ})",
                {"free": value, "occ": occupied},
            )
        return value

    @property
    def png_bytes(self) -> bytes:
        """The decoded image file."""
        if not self._png:
            self._png = base64.b64decode(self.png_base64, validate=True)
        return self._png


class MapRef(_Request):
    """A map stored earlier with ``POST /v1/maps``."""

    model_config = _example({"map_id": "3f2a9c0d41b7e8aa"})

    map_id: str = Field(..., min_length=1, max_length=200, description="id from POST /v1/maps")


_MAP_KEYS = (("rows", "rows"), ("png_base64", "png"), ("map_id", "ref"))
_MAP_FORM_ERROR = (
    "map must have exactly one of the keys 'rows' (inline text rows with resolution and "
    "origin), 'png_base64' (an inline image with resolution and origin) or 'map_id' (a stored map)"
)


def _map_form(value: Any) -> str | None:
    """The discriminator: which of the map forms ``value`` is, by the key it has."""
    if isinstance(value, dict):
        found = [tag for key, tag in _MAP_KEYS if key in value]
        return UNION_TAG_PREFIX + found[0] if len(found) == 1 else None
    for cls, tag in ((RowsMap, "rows"), (PngMap, "png"), (MapRef, "ref")):
        if isinstance(value, cls):
            return UNION_TAG_PREFIX + tag
    return None


MapSpec = Annotated[
    Annotated[RowsMap, Tag(UNION_TAG_PREFIX + "rows")]
    | Annotated[PngMap, Tag(UNION_TAG_PREFIX + "png")]
    | Annotated[MapRef, Tag(UNION_TAG_PREFIX + "ref")],
    Discriminator(_map_form, custom_error_type="map_form", custom_error_message=_MAP_FORM_ERROR),
]
#: The body of ``POST /v1/maps``: the inline forms only.
InlineMapSpec = Annotated[
    Annotated[RowsMap, Tag(UNION_TAG_PREFIX + "rows")]
    | Annotated[PngMap, Tag(UNION_TAG_PREFIX + "png")],
    Discriminator(_map_form, custom_error_type="map_form", custom_error_message=_MAP_FORM_ERROR),
]


MAP_INFO_EXAMPLE: dict = {
    "map_id": "3f2a9c0d41b7e8aa", "name": "depot", "rows": 3, "cols": 10, "resolution": 0.05,
    "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "created_at": "2026-01-01T12:00:00Z",
}


class OriginOut(_Response):
    """World pose of a stored map's lower-left corner (m, m, rad)."""

    model_config = _example({"x": -10.0, "y": -10.0, "yaw": 0.0})

    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    yaw: float = Field(..., description="rad, counter-clockwise from +x")


class MapInfo(_Response):
    """A stored map's metadata (``POST /v1/maps``, ``GET /v1/maps/{map_id}``)."""

    model_config = _example(MAP_INFO_EXAMPLE)

    map_id: str = Field(..., description="content address: the same grid, resolution and "
                        "origin give the same id")
    name: str | None = Field(None, description="the label given when storing")
    rows: int = Field(..., description="cells along y")
    cols: int = Field(..., description="cells along x")
    resolution: float = Field(..., description="m per cell")
    origin: OriginOut = Field(..., description="world pose of the lower-left corner")
    created_at: datetime = Field(..., description="when the map was first stored (UTC)")


class MapList(_Response):
    """Every stored map (``GET /v1/maps``)."""

    model_config = _example({"maps": [MAP_INFO_EXAMPLE]})

    maps: list[MapInfo] = Field(default_factory=list, description="newest first")


# --------------------------------------------------------------------------- plan request


_ROBOT_EXAMPLE = {"radius": 0.1, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785,
                  "a_max": None, "alpha_max": None}


class PoseIn(_Request):
    """A world position with an optional heading."""

    model_config = _example({"x": 0.5, "y": 0.5, "theta": None})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle | None = Field(None, description="rad, CCW from +x; null leaves it free")


class PointIn(_Request):
    """A world position the route must pass through."""

    model_config = _example({"x": 2.0, "y": 1.3})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")


class RobotIn(_Request):
    """The robot's radius and kinematic limits."""

    model_config = _example(_ROBOT_EXAMPLE)

    radius: float = Field(0.0, ge=0, le=1e3, description="m; obstacles are inflated by it")
    v_min: float = Field(..., gt=0, le=_RATE, description="m/s, the least forward speed (> 0)")
    v_max: float = Field(..., gt=0, le=_RATE, description="m/s, >= v_min")
    omega_max: float = Field(..., gt=0, le=_RATE, description="rad/s, the largest turn rate")
    a_max: float | None = Field(None, gt=0, le=_RATE,
                                description="m/s^2, acceleration limit; null: none (the paper)")
    alpha_max: float | None = Field(None, gt=0, le=_RATE,
                                    description="rad/s^2, angular acceleration limit; null: none")

    @field_validator("v_max")
    @classmethod
    def _v_order(cls, value: float, info: ValidationInfo) -> float:
        v_min = info.data.get("v_min")
        if v_min is not None and value < v_min:
            raise PydanticCustomError("v_order", "v_max ({v_max}) must be >= v_min ({v_min})",
                                      {"v_max": value, "v_min": v_min})
        return value


class OptionsIn(_Request):
    """How to plan; every field is optional (see planner.problem.PlanOptions)."""

    model_config = _example({"timing": "nlp", "sample_dt": 0.05})

    timing: Literal["nlp", "closed_form"] = Field(
        "nlp", description="'nlp' (CasADi, default) or 'closed_form' (the paper's eq. 8)")
    sample_dt: float = Field(0.05, ge=1e-4, le=10,
                             description="s, spacing of the returned samples (>= 0.1 ms)")
    start_speed: float | None = Field(
        None, ge=0, le=_RATE,
        description="m/s; null leaves it free in [v_min, v_max]; 0 starts from rest (needs a_max)")
    end_speed: float | None = Field(
        None, ge=0, le=_RATE,
        description="m/s; null leaves it free in [v_min, v_max]; 0 stops at rest (needs a_max)")
    smoothing: float | None = Field(None, ge=0, le=1e6,
                                    description="spline smoothing override; null: from the map")
    inflation_radius: float | None = Field(
        None, ge=0, le=1e3, description="m, outer edge of the clearance cost band; null: "
        "radius + 0.5 m")
    cost_scaling: float = Field(3.0, gt=0, le=1e3,
                                description="1/m, decay rate of the clearance cost band")
    unknown_is_free: bool = Field(False, description="treat unknown ('?') cells as free")
    nlp_max_wall_time: float = Field(5.0, gt=0, le=60, description="s, IPOPT's wall-time limit")
    max_expansions: int | None = Field(None, ge=1, le=10**9,
                                       description="A* expansion budget; null: unlimited")


def grid_map_example() -> dict:
    # 40 x 16 cells of 0.1 m: a wall from the floor to y = 1 m at x = 1.8 .. 2.2 m.
    rows = ["." * 40 for _ in range(6)] + ["." * 18 + "####" + "." * 18 for _ in range(10)]
    return {"resolution": 0.1, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "rows": rows}


#: A request that plans: over the wall through a key point. Used as the /docs example.
PLAN_REQUEST_EXAMPLE: dict = {
    "map": grid_map_example(),
    "start": {"x": 0.5, "y": 0.5, "theta": None},
    "goal": {"x": 3.5, "y": 0.5, "theta": None},
    "key_points": [{"x": 2.0, "y": 1.3}],
    "robot": dict(_ROBOT_EXAMPLE),
    "options": {"timing": "nlp", "sample_dt": 0.05},
}


class PlanRequest(_Request):
    """Plan a timed trajectory from ``start`` through ``key_points`` (in order) to ``goal``."""

    model_config = _example(PLAN_REQUEST_EXAMPLE)

    map: MapSpec = Field(..., description="inline rows, inline png_base64, or a stored map_id")
    start: PoseIn = Field(..., description="where the robot starts")
    goal: PoseIn = Field(..., description="where it stops")
    key_points: list[PointIn] = Field(default_factory=list, max_length=MAX_KEY_POINTS,
                                      description="points to pass through, in order")
    robot: RobotIn = Field(..., description="radius and kinematic limits")
    options: OptionsIn = Field(default_factory=OptionsIn, description="how to plan")

    @model_validator(mode="after")
    def _speeds(self) -> PlanRequest:
        for name in ("start_speed", "end_speed"):
            speed = getattr(self.options, name)
            if speed is None:
                continue
            if speed > self.robot.v_max:
                raise PydanticCustomError(
                    "speed_above_v_max", "{speed} must not exceed robot.v_max ({v_max})",
                    {"field": f"options.{name}", "speed": speed, "v_max": self.robot.v_max})
            if speed < self.robot.v_min and self.robot.a_max is None:
                raise PydanticCustomError(
                    "speed_needs_a_max",
                    "{speed} is below robot.v_min ({v_min}): a ramp from or to rest needs "
                    "robot.a_max",
                    {"field": f"options.{name}", "speed": speed, "v_min": self.robot.v_min})
        return self


# --------------------------------------------------------------------------- plan response


class Sample(_Response):
    """One trajectory sample."""

    model_config = _example(_SAMPLE_EXAMPLE)

    t: float = Field(..., description="s from the start")
    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    theta: float = Field(..., description="rad, heading (continuous, unwrapped)")
    v: float = Field(..., description="m/s, forward speed")
    omega: float = Field(..., description="rad/s, turn rate")
    kappa: float = Field(..., description="1/m, signed curvature (left positive)")
    s: float = Field(..., description="m, arc length from the start")


class TrajectoryOut(_Response):
    """The timed trajectory, samples ordered by strictly increasing ``t``."""

    model_config = _example({"samples": [_SAMPLE_EXAMPLE]})

    samples: list[Sample]


class PathOut(_Response):
    """The geometric paths as [x, y] pairs in m."""

    model_config = _example(
        {"grid": [[0.1, 0.1], [0.15, 0.1]], "smoothed": [[0.1, 0.1], [0.15, 0.1]]}
    )

    grid: list[tuple[float, float]] = Field(..., description="A* cell centres")
    smoothed: list[tuple[float, float]] = Field(..., description="the final spline, densely")


class KeyPointOut(_Response):
    """What became of a key point."""

    model_config = _example({"x": 0.3, "y": 0.05, "status": "passed", "deviation": 0.0})

    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    status: Literal["passed", "removed"] = Field(..., description="'passed' or 'removed' by "
                                                 "the curvature check")
    deviation: float = Field(..., description="m, smallest distance from the trajectory")


class TimingOut(_Response):
    """How time was assigned."""

    model_config = _example(_TIMING_EXAMPLE)

    method: str = Field(..., description="'nlp' or 'closed_form'")
    status: str = Field(..., description="the solver's status, e.g. Solve_Succeeded")
    iterations: int = Field(..., description="NLP iterations (0 for the closed form)")
    points: int = Field(..., description="path points the timing was solved on")
    solve_time: float = Field(..., description="s, the NLP's wall time")
    closed_form_duration: float = Field(..., description="s, eq. 8's total time")
    nlp_duration: float | None = Field(..., description="s, the NLP's total time")
    max_relative_dt_deviation: float | None = Field(
        ..., description="largest relative difference of segment times, NLP vs closed form")


class ReportOut(_Response):
    """Summary numbers of a plan."""

    model_config = _example(_REPORT_EXAMPLE)

    length: float = Field(..., description="m")
    duration: float = Field(..., description="s")
    max_abs_kappa: float = Field(..., description="1/m, largest |curvature| on the trajectory")
    kappa_max: float = Field(..., description="1/m, omega_max / v_min")
    timing: TimingOut
    stage_times: dict[str, float] = Field(..., description="s per stage, plus 'total'")
    warnings: list[str] = Field(default_factory=list)


class PlanResponse(_Response):
    """A planned trajectory, its paths, what became of the key points, and a report."""

    model_config = _example(_PLAN_RESPONSE_EXAMPLE)

    trajectory: TrajectoryOut
    path: PathOut
    key_points: list[KeyPointOut]
    report: ReportOut


# --------------------------------------------------------------------------- simulation


class SampleIn(_Request):
    """A reference sample, as returned by /v1/plans; ``kappa`` and ``s`` may be omitted."""

    model_config = _example({"t": 0.0, "x": 0.1, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0})

    t: float = Field(..., ge=-1e7, le=1e7, description="s, strictly increasing")
    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle = Field(..., description="rad")
    v: float = Field(..., ge=-_RATE, le=_RATE, description="m/s")
    omega: float = Field(..., ge=-_RATE, le=_RATE, description="rad/s")
    kappa: float | None = Field(None, ge=-1e6, le=1e6,
                                description="1/m; null: omega / v")
    s: float | None = Field(None, ge=-1e9, le=1e9,
                            description="m; null: accumulated from x, y")


class TrajectoryIn(_Request):
    """A reference trajectory to track (as in a PlanResponse)."""

    model_config = _example(
        {"samples": [_SAMPLE_EXAMPLE, {**_SAMPLE_EXAMPLE, "t": 0.1, "x": 0.2, "s": 0.1}]}
    )

    samples: list[SampleIn] = Field(..., min_length=2, max_length=MAX_TRAJECTORY_SAMPLES,
                                    description="at least 2, t strictly increasing")

    @field_validator("samples")
    @classmethod
    def _increasing(cls, samples: list[SampleIn]) -> list[SampleIn]:
        for i in range(1, len(samples)):
            if not samples[i].t > samples[i - 1].t:
                raise PydanticCustomError(
                    "t_not_increasing",
                    "t = {t} does not increase (previous t = {prev})",
                    {"field": f"trajectory.samples[{i}].t", "t": samples[i].t,
                     "prev": samples[i - 1].t})
        return samples


class InitialPoseIn(_Request):
    """The robot's pose when the simulation starts."""

    model_config = _example({"x": -2.0, "y": -1.0, "theta": 3.56})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle = Field(..., description="rad")


class SimRobotIn(_Request):
    """The simulated robot's limits; the wheel fields add a differential-drive model."""

    model_config = _example({"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0})

    v_min: float = Field(..., ge=0, le=_RATE, description="m/s, >= 0")
    v_max: float = Field(..., gt=0, le=_RATE, description="m/s, >= v_min")
    omega_max: float = Field(..., gt=0, le=_RATE, description="rad/s")
    # >= 0.1 mm: a subnormal width would make the wheel conversion divide by zero
    wheel_radius: float | None = Field(None, ge=1e-4, le=100, description="m")
    track_width: float | None = Field(None, ge=1e-4, le=100, description="m, wheel to wheel")
    wheel_speed_max: float | None = Field(None, gt=0, le=1e5,
                                          description="rad/s per wheel; needs the two above")

    @field_validator("v_max")
    @classmethod
    def _v_order(cls, value: float, info: ValidationInfo) -> float:
        v_min = info.data.get("v_min")
        if v_min is not None and value < v_min:
            raise PydanticCustomError("v_order", "v_max ({v_max}) must be >= v_min ({v_min})",
                                      {"v_max": value, "v_min": v_min})
        return value

    @model_validator(mode="after")
    def _wheels(self) -> SimRobotIn:
        if self.wheel_speed_max is not None and (
            self.wheel_radius is None or self.track_width is None
        ):
            raise PydanticCustomError(
                "wheels_incomplete",
                "wheel_speed_max needs robot.wheel_radius and robot.track_width",
                {"field": "robot.wheel_speed_max"})
        return self


class ControllerIn(_Request):
    """Gains of the bounded tracking law (PAPER.md eq. 11)."""

    model_config = _example({"c1": 0.5, "c2": 10.0, "c3": 5.0})

    c1: float = Field(0.5, gt=0, le=1e4, description="m/s, bounds the speed correction")
    c2: float = Field(10.0, gt=0, le=1e4, description="1/m, lateral error gain")
    c3: float = Field(5.0, gt=0, le=1e4, description="rad/s, bounds the turn-rate correction")


class DisturbanceIn(_Request):
    """Seeded, reproducible disturbances (all off by default)."""

    model_config = _example({"position_noise": 0.01, "heading_noise": 0.0, "seed": 0})

    position_noise: float = Field(0.0, ge=0, le=100, description="m, std of position noise")
    heading_noise: float = Field(0.0, ge=0, le=100, description="rad, std of heading noise")
    wheel_slip: float = Field(0.0, ge=0, lt=1, description="fraction of commanded motion lost")
    control_period: float | None = Field(
        None, gt=0, le=100, description="s, commands held between updates; null: every step")
    terrain_amplitude: float = Field(0.0, ge=0, le=100,
                                     description="m, bound of the rough-terrain perturbation")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed")


#: The paper's Test 1, used as the /docs example.
SIMULATION_REQUEST_EXAMPLE: dict = {
    "reference": "paper_test1",
    "initial_pose": {"x": -2.0, "y": -1.0, "theta": 3.56},
    "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0},
    "controller": {"c1": 0.5, "c2": 10.0, "c3": 5.0},
    "dt": 0.01, "duration": 60.0, "output_dt": 0.1,
    "disturbance": {"position_noise": 0.0, "heading_noise": 0.0, "seed": 0},
}


class SimulationRequest(_Request):
    """Replay ``trajectory`` (or a built-in ``reference``) with the tracking controller."""

    model_config = _example(SIMULATION_REQUEST_EXAMPLE)

    trajectory: TrajectoryIn | None = Field(None, description="a trajectory to track")
    reference: Literal["paper_test1", "paper_test2"] | None = Field(
        None, description="a built-in reference: the paper's figure-eight or N-shape")
    initial_pose: InitialPoseIn | None = Field(None, description="null: the reference's start")
    robot: SimRobotIn = Field(..., description="limits the commands are saturated to")
    controller: ControllerIn = Field(default_factory=ControllerIn, description="gains")
    dt: float = Field(0.01, gt=0, le=1, description="s, integration step")
    duration: float | None = Field(None, gt=0, le=MAX_SIM_DURATION,
                                   description="s; null: the reference's duration")
    output_dt: float | None = Field(None, gt=0, le=MAX_SIM_DURATION,
                                    description="s, spacing of returned samples; null: every step")
    disturbance: DisturbanceIn = Field(default_factory=DisturbanceIn,
                                       description="seeded disturbances; none by default")

    @model_validator(mode="after")
    def _one_reference(self) -> SimulationRequest:
        if (self.trajectory is None) == (self.reference is None):
            both = self.trajectory is not None
            raise PydanticCustomError(
                "reference_choice",
                "give exactly one of trajectory or reference ({what})",
                {"field": "reference" if both else "trajectory",
                 "what": "both were given" if both else "neither was given"})
        if self.duration is not None and self.duration / self.dt > MAX_SIM_STEPS:
            raise PydanticCustomError(
                "too_many_steps",
                "duration / dt = {steps:.0f} steps exceeds the limit of {limit}",
                {"field": "duration", "steps": self.duration / self.dt, "limit": MAX_SIM_STEPS})
        return self


class SimSample(_Response):
    """One simulation step: the robot's state and command, the reference, the error."""

    model_config = _example(_SIM_SAMPLE_EXAMPLE)

    t: float = Field(..., description="s")
    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    theta: float = Field(..., description="rad")
    v: float = Field(..., description="m/s, commanded")
    omega: float = Field(..., description="rad/s, commanded")
    x_ref: float = Field(..., description="m")
    y_ref: float = Field(..., description="m")
    theta_ref: float = Field(..., description="rad")
    error: float = Field(..., description="m, position error")


class SimMetricsOut(_Response):
    """How well the robot tracked."""

    model_config = _example(_SIM_METRICS_EXAMPLE)

    rms_error: float = Field(..., description="m")
    max_error: float = Field(..., description="m")
    final_error: float = Field(..., description="m")
    settling_time: float | None = Field(
        ..., description="s, first time after which the error stays below 0.05 m; null: never")
    saturation_fraction: float = Field(..., description="fraction of steps with a saturated "
                                       "command")
    bound_violations: int = Field(..., description="steps whose command left the limits (0)")


class SimulationResponse(_Response):
    """The simulated run."""

    model_config = _example(
        {"samples": [_SIM_SAMPLE_EXAMPLE], "metrics": _SIM_METRICS_EXAMPLE, "warnings": []}
    )

    samples: list[SimSample]
    metrics: SimMetricsOut
    warnings: list[str] = Field(default_factory=list)


# --------------------------------------------------------------------------- problem document


class ValidationErrorItem(_Response):
    """One schema violation."""

    model_config = _example(
        {"loc": "key_points[2].x", "msg": "Input should be a valid number", "type": "float_type"}
    )

    loc: str = Field(..., description="path of the offending input, e.g. key_points[2].x")
    msg: str
    type: str


class ProblemDocument(_Response):
    """An RFC 9457 problem document (``application/problem+json``)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "https://trackplan.dev/problems/start-blocked", "title": "Start blocked",
        "status": 422, "detail": "start (0.1, 0.1) is in an occupied cell", "field": "start",
        "x": 0.1, "y": 0.1, "nearest_free": 0.05,
    }]})

    type: str = Field(..., description="URI of the problem class")
    title: str
    status: int
    detail: str = Field(..., description="what went wrong, naming the offending input")
    instance: str | None = None
    field: str | None = Field(None, description="path of the offending input")
    errors: list[ValidationErrorItem] | None = None


# --------------------------------------------------------------------------- converters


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
    raises :class:`app.errors.MapNotFound` for an unknown id."""
    from trackplan.planner.maps import OccupancyGrid

    if isinstance(map_spec, MapRef):
        if resolve_map is None:
            raise MapNotFound(map_spec.map_id,
                              f"map.map_id {map_spec.map_id!r}: no map store is configured")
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
) -> Problem:
    """The ``planner.Problem`` of a validated request."""
    options = {k: v for k, v in req.options.model_dump().items() if k in _OPTION_FIELDS}
    return Problem(
        grid=to_grid(req.map, resolve_map=resolve_map, max_cells=max_cells),
        start=Pose(req.start.x, req.start.y, req.start.theta),
        goal=Pose(req.goal.x, req.goal.y, req.goal.theta),
        key_points=tuple(Point(p.x, p.y) for p in req.key_points),
        robot=RobotLimits(**req.robot.model_dump()),
        options=PlanOptions(**options),
    )


def _xy_pairs(points: np.ndarray) -> list[list[float]]:
    arr = np.asarray(points, dtype=float).reshape(-1, 2)
    return arr.tolist()


def _optional(value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def plan_response(plan: Plan) -> PlanResponse:
    """The :class:`PlanResponse` of a ``planner.Plan``."""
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


def _output_indices(t: np.ndarray, output_dt: float | None) -> np.ndarray:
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
    idx = _output_indices(arrays["t"], output_dt)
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
