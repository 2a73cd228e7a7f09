"""``POST /v1/plans``: the request (map, poses, key points, robot, options) and the response
(trajectory, paths, key points, report)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

from trackplan.app.schemas.common import (
    MAX_KEY_POINTS,
    RATE_BOUND,
    Angle,
    Coord,
    RequestModel,
    ResponseModel,
    example_config,
)
from trackplan.app.schemas.examples import (
    LIMITS_EXAMPLE,
    PEAKS_EXAMPLE,
    PLAN_REQUEST_EXAMPLE,
    PLAN_RESPONSE_EXAMPLE,
    REPORT_EXAMPLE,
    ROBOT_EXAMPLE,
    SAMPLE_EXAMPLE,
    TIMING_EXAMPLE,
)
from trackplan.app.schemas.maps import MapSpec
from trackplan.planner.problem import (
    AT_REST_IF_A_MAX,
    DEFAULT_A_MAX,
    DEFAULT_ALPHA_MAX,
    WHEEL_FIELDS,
    BoundarySpeed,
)


class PoseIn(RequestModel):
    """A world position with an optional heading."""

    model_config = example_config({"x": 0.5, "y": 0.5, "theta": None})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle | None = Field(None, description="rad, CCW from +x; null leaves it free")


class PointIn(RequestModel):
    """A world position the route must pass through."""

    model_config = example_config({"x": 2.0, "y": 1.3})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")


class RobotIn(RequestModel):
    """The robot's radius and kinematic limits.

    Omitted acceleration limits take documented defaults (a_max 0.5 m/s^2, alpha_max
    1.0 rad/s^2); an explicit null is the paper's unbounded model. The three wheel fields come
    together or not at all."""

    model_config = example_config(ROBOT_EXAMPLE)

    radius: float = Field(0.0, ge=0, le=1e3, description="m; obstacles are inflated by it")
    v_min: float = Field(..., gt=0, le=RATE_BOUND, description="m/s, the least forward speed (> 0)")
    v_max: float = Field(..., gt=0, le=RATE_BOUND, description="m/s, >= v_min")
    omega_max: float = Field(..., gt=0, le=RATE_BOUND, description="rad/s, the largest turn rate")
    a_max: float | None = Field(
        DEFAULT_A_MAX, gt=0, le=RATE_BOUND,
        description=f"m/s^2, acceleration limit; omitted: {DEFAULT_A_MAX}; null: none (the "
        "paper's unbounded model)")
    alpha_max: float | None = Field(
        DEFAULT_ALPHA_MAX, gt=0, le=RATE_BOUND,
        description=f"rad/s^2, angular acceleration limit; omitted: {DEFAULT_ALPHA_MAX}; "
        "null: none")
    jerk_max: float | None = Field(
        None, gt=0, le=RATE_BOUND,
        description="m/s^3, limit on the change of acceleration; null or omitted: none")
    # >= 0.1 mm, as the simulator's: a subnormal width would divide by zero
    wheel_radius: float | None = Field(None, ge=1e-4, le=100,
                                       description="m; needs track_width and wheel_speed_max")
    track_width: float | None = Field(None, ge=1e-4, le=100,
                                      description="m, wheel to wheel; needs the other two")
    wheel_speed_max: float | None = Field(
        None, gt=0, le=1e5, description="rad/s per wheel: |v +- omega track_width / 2| / "
        "wheel_radius stays under it; needs wheel_radius and track_width")

    @field_validator("v_max")
    @classmethod
    def _v_order(cls, value: float, info: ValidationInfo) -> float:
        v_min = info.data.get("v_min")
        if v_min is not None and value < v_min:
            raise PydanticCustomError("v_order", "v_max ({v_max}) must be >= v_min ({v_min})",
                                      {"v_max": value, "v_min": v_min})
        return value

    @model_validator(mode="after")
    def _wheels(self) -> RobotIn:
        given = [name for name in WHEEL_FIELDS if getattr(self, name) is not None]
        if given and len(given) < len(WHEEL_FIELDS):
            missing = [name for name in WHEEL_FIELDS if name not in given]
            raise PydanticCustomError(
                "wheels_incomplete",
                "the wheel speed limit needs robot.wheel_radius, robot.track_width and "
                "robot.wheel_speed_max together; missing {missing}",
                {"field": f"robot.{missing[0]}",
                 "missing": ", ".join(f"robot.{m}" for m in missing)})
        return self


#: The top-level fields of a PlanResponse that ``options.include`` and ``?include=`` choose from.
RESPONSE_FIELDS = ("trajectory", "path", "key_points", "report")
ResponseField = Literal["trajectory", "path", "key_points", "report"]


class OptionsIn(RequestModel):
    """How to plan; every field is optional (see planner.problem.PlanOptions)."""

    model_config = example_config({"timing": "nlp", "sample_dt": 0.05})

    timing: Literal["nlp", "closed_form"] = Field(
        "nlp", description="'nlp' (CasADi, default) or 'closed_form' (the paper's eq. 8)")
    sample_dt: float = Field(0.05, ge=1e-4, le=10,
                             description="s, spacing of the returned samples (>= 0.1 ms)")
    # omitted and null differ (see boundary_speed): the default None only stands for "omitted"
    start_speed: float | None = Field(
        None, ge=0, le=RATE_BOUND,
        description="m/s; omitted: 0 (from rest) when an a_max is in force (given or "
        "defaulted), else free; null: free in [v_min, v_max]; 0 starts from rest (needs a_max)")
    end_speed: float | None = Field(
        None, ge=0, le=RATE_BOUND,
        description="m/s; omitted: 0 (to rest) when an a_max is in force (given or "
        "defaulted), else free; null: free in [v_min, v_max]; 0 stops at rest (needs a_max)")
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
    include: list[ResponseField] | None = Field(
        None, max_length=len(RESPONSE_FIELDS),
        description="the top-level response fields to return (plan_id always is); null: all. "
        "Not part of the plan: the plan_id and the stored plan are the same whatever it says")

    def boundary_speed(self, name: str) -> float | None | BoundarySpeed:
        """``start_speed`` or ``end_speed`` as the library takes it: the number, None for an
        explicit null, AT_REST_IF_A_MAX when the field was omitted."""
        return getattr(self, name) if name in self.model_fields_set else AT_REST_IF_A_MAX



class PlanRequest(RequestModel):
    """Plan a timed trajectory from ``start`` through ``key_points`` (in order) to ``goal``."""

    model_config = example_config(PLAN_REQUEST_EXAMPLE)

    map: MapSpec = Field(..., description="inline rows, inline png_base64, or a stored map_id")
    start: PoseIn = Field(..., description="where the robot starts")
    goal: PoseIn = Field(..., description="where it stops")
    key_points: list[PointIn] = Field(default_factory=list, max_length=MAX_KEY_POINTS,
                                      description="points to pass through, in order")
    robot: RobotIn = Field(..., description="radius and kinematic limits")
    options: OptionsIn = Field(default_factory=OptionsIn, description="how to plan")
    zones: dict[str, Any] | None = Field(
        None, description="the map's site zones, a VDA 5050 3.0 `zoneSet` object (`mapId`, "
        "`zoneSetId`, `zones`; docs/api.md, Zones), only with an inline map: a stored map's "
        "zone set is PUT at /v1/maps/{map_id}/zones. Bad zones are 422 zone-invalid")

    @model_validator(mode="after")
    def _zones_need_an_inline_map(self) -> PlanRequest:
        if self.zones is not None and getattr(self.map, "map_id", None) is not None:
            raise PydanticCustomError(
                "zones_with_map_id",
                "zones go with an inline map; a stored map's zone set is PUT at "
                "/v1/maps/{{map_id}}/zones", {"field": "zones"})
        return self

    @model_validator(mode="after")
    def _speeds(self) -> PlanRequest:
        for name in ("start_speed", "end_speed"):
            speed = self.options.boundary_speed(name)
            if not isinstance(speed, float | int):  # free, or at rest only with an a_max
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


class Sample(ResponseModel):
    """One trajectory sample."""

    model_config = example_config(SAMPLE_EXAMPLE)

    t: float = Field(..., description="s from the start")
    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    theta: float = Field(..., description="rad, heading (continuous, unwrapped)")
    v: float = Field(..., description="m/s, forward speed")
    omega: float = Field(..., description="rad/s, turn rate")
    kappa: float = Field(..., description="1/m, signed curvature (left positive)")
    s: float = Field(..., description="m, arc length from the start")


class TrajectoryOut(ResponseModel):
    """The timed trajectory, samples ordered by strictly increasing ``t``."""

    model_config = example_config({"samples": [SAMPLE_EXAMPLE]})

    samples: list[Sample]


class PathOut(ResponseModel):
    """The geometric paths as [x, y] pairs in m."""

    model_config = example_config(
        {"grid": [[0.1, 0.1], [0.15, 0.1]], "smoothed": [[0.1, 0.1], [0.15, 0.1]]}
    )

    grid: list[tuple[float, float]] = Field(..., description="A* cell centres")
    smoothed: list[tuple[float, float]] = Field(..., description="the final spline, densely")


class KeyPointOut(ResponseModel):
    """What became of a key point."""

    model_config = example_config({"x": 0.3, "y": 0.05, "status": "passed", "deviation": 0.0})

    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    status: Literal["passed", "removed"] = Field(..., description="'passed' or 'removed' by "
                                                 "the curvature check")
    deviation: float = Field(..., description="m, smallest distance from the trajectory")


class TimingOut(ResponseModel):
    """How time was assigned."""

    model_config = example_config(TIMING_EXAMPLE)

    method: str = Field(..., description="'nlp' or 'closed_form'")
    status: str = Field(..., description="the solver's status, e.g. Solve_Succeeded")
    iterations: int = Field(..., description="NLP iterations (0 for the closed form)")
    points: int = Field(..., description="path points the timing was solved on")
    solve_time: float = Field(..., description="s, the NLP's wall time")
    closed_form_duration: float = Field(..., description="s, eq. 8's total time")
    nlp_duration: float | None = Field(..., description="s, the NLP's total time")
    max_relative_dt_deviation: float | None = Field(
        ..., description="largest relative difference of segment times, NLP vs closed form")


class LimitsOut(ResponseModel):
    """The limits the timing enforced, after defaults (null: no limit, or a free boundary
    speed)."""

    model_config = example_config(LIMITS_EXAMPLE)

    v_min: float = Field(..., description="m/s")
    v_max: float = Field(..., description="m/s")
    omega_max: float = Field(..., description="rad/s")
    a_max: float | None = Field(..., description="m/s^2")
    alpha_max: float | None = Field(..., description="rad/s^2")
    jerk_max: float | None = Field(..., description="m/s^3")
    wheel_radius: float | None = Field(..., description="m")
    track_width: float | None = Field(..., description="m")
    wheel_speed_max: float | None = Field(..., description="rad/s per wheel")
    start_speed: float | None = Field(..., description="m/s; null: free")
    end_speed: float | None = Field(..., description="m/s; null: free")


class PeaksOut(ResponseModel):
    """The largest values the plan reaches, on its timing model (constant acceleration per
    segment, checked between the nodes too)."""

    model_config = example_config(PEAKS_EXAMPLE)

    a: float = Field(..., description="m/s^2, largest |dv/dt|")
    alpha: float = Field(..., description="rad/s^2, largest |d omega / dt|")
    jerk: float = Field(..., description="m/s^3, largest change of acceleration over the time "
                        "between the midpoints of two timing segments")
    wheel_speed: float | None = Field(..., description="rad/s, the faster wheel's; null "
                                      "without the wheel fields")


class ReportOut(ResponseModel):
    """Summary numbers of a plan."""

    model_config = example_config(REPORT_EXAMPLE)

    length: float = Field(..., description="m")
    duration: float = Field(..., description="s")
    max_abs_kappa: float = Field(..., description="1/m, largest |curvature| on the trajectory")
    kappa_max: float = Field(..., description="1/m, omega_max / v_min")
    timing: TimingOut
    stage_times: dict[str, float] = Field(..., description="s per stage, plus 'total'")
    warnings: list[str] = Field(default_factory=list)
    limits: LimitsOut | None = Field(None, description="the limits enforced, after defaults")
    peaks: PeaksOut | None = Field(None, description="the largest values the plan reaches")


class PlanResponse(ResponseModel):
    """A planned trajectory, its paths, what became of the key points, and a report; stored
    under ``plan_id``. A field that ``options.include`` (or ``?include=``) leaves out is
    omitted, never null."""

    model_config = example_config(PLAN_RESPONSE_EXAMPLE)

    plan_id: str = Field(..., description="the stored plan's id (GET /v1/plans/{plan_id}): a "
                         "content address of the request, the map's zones and the planner "
                         "version")
    trajectory: TrajectoryOut | None = None
    path: PathOut | None = None
    key_points: list[KeyPointOut] | None = None
    report: ReportOut | None = None
