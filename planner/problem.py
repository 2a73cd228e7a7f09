"""The planning problem and its result, as plain frozen dataclasses.

``app/schemas.py`` converts the HTTP JSON to a :class:`Problem` and a :class:`Plan` back to
JSON; nothing here knows about HTTP. Units are SI: m, s, rad.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from trackplan.planner.errors import InvalidInput

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.trajectory import Trajectory
    from trackplan.planner.zones import ZoneSet


@dataclass(frozen=True)
class Pose:
    """A world position (m) with an optional heading (rad, CCW from +x; None = free)."""

    x: float
    y: float
    theta: float | None = None


@dataclass(frozen=True)
class Point:
    """A world position in m."""

    x: float
    y: float


# Documented defaults of an omitted acceleration limit (docs/api.md, PlanRequest): a robot
# that states nothing about its acceleration is assumed to be a modest indoor one. None (an
# explicit null on the wire) is the paper's unbounded model.
DEFAULT_A_MAX = 0.5  # m/s^2
DEFAULT_ALPHA_MAX = 1.0  # rad/s^2
WHEEL_FIELDS = ("wheel_radius", "track_width", "wheel_speed_max")


def check_positive_or_none(name: str, value: float | None) -> None:
    """InvalidInput naming ``name`` unless value is None or a finite number > 0."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0):
        raise InvalidInput(f"{name} must be finite and > 0 or null, got {value!r}", field=name)


def check_wheels(radius: float | None, track: float | None, speed_max: float | None) -> None:
    """InvalidInput naming the field unless the three wheel fields (robot.wheel_radius m,
    robot.track_width m, robot.wheel_speed_max rad/s) are all None or all finite and > 0."""
    values = dict(zip(WHEEL_FIELDS, (radius, track, speed_max), strict=True))
    for name, value in values.items():
        check_positive_or_none(f"robot.{name}", value)
    given = [name for name, value in values.items() if value is not None]
    if given and len(given) < len(WHEEL_FIELDS):
        missing = [name for name in WHEEL_FIELDS if name not in given]
        raise InvalidInput(
            "the wheel speed limit needs robot.wheel_radius, robot.track_width and "
            f"robot.wheel_speed_max together; got {', '.join('robot.' + g for g in given)} "
            f"without {', '.join('robot.' + m for m in missing)}", field=f"robot.{missing[0]}")


@dataclass(frozen=True)
class RobotLimits:
    """The robot's geometry and kinematic limits.

    radius: m, obstacles are inflated by it. v_min, v_max: m/s, 0 < v_min <= v_max.
    omega_max: rad/s > 0.
    a_max: m/s^2, default DEFAULT_A_MAX; None is no limit (the paper's model).
    alpha_max: rad/s^2, default DEFAULT_ALPHA_MAX; None is no limit.
    jerk_max: m/s^3 or None (no limit, the default).
    wheel_radius (m), track_width (m), wheel_speed_max (rad/s per wheel): all three or none
        (the default); each wheel of the differential drive then turns at
        |v +- omega track_width / 2| / wheel_radius <= wheel_speed_max.
    """

    radius: float = 0.0
    v_min: float = 0.1
    v_max: float = 1.0
    omega_max: float = 0.785
    a_max: float | None = DEFAULT_A_MAX
    alpha_max: float | None = DEFAULT_ALPHA_MAX
    jerk_max: float | None = None
    wheel_radius: float | None = None
    track_width: float | None = None
    wheel_speed_max: float | None = None

    def __post_init__(self) -> None:
        checks = [
            ("robot.radius", self.radius, self.radius >= 0, ">= 0"),
            ("robot.v_min", self.v_min, self.v_min > 0, "> 0"),
            ("robot.v_max", self.v_max, self.v_max >= self.v_min, f">= v_min ({self.v_min})"),
            ("robot.omega_max", self.omega_max, self.omega_max > 0, "> 0"),
        ]
        for name, value, ok, rule in checks:
            if not (math.isfinite(value) and ok):
                raise InvalidInput(f"{name} must be finite and {rule}, got {value!r}", field=name)
        for name in ("a_max", "alpha_max", "jerk_max"):
            check_positive_or_none(f"robot.{name}", getattr(self, name))
        check_wheels(self.wheel_radius, self.track_width, self.wheel_speed_max)

    @property
    def kappa_max(self) -> float:
        """Largest curvature the robot can drive, 1/m: omega_max / v_min (docs/paper.md,
        eq. (2))."""
        return self.omega_max / self.v_min

    @property
    def kappa_min(self) -> float:
        """Curvature above which v_max cannot be held, 1/m: omega_max / v_max."""
        return self.omega_max / self.v_max


class BoundarySpeed(enum.Enum):
    """The default of an omitted start or end speed: at rest (0 m/s) when an acceleration
    limit is in force, free (None) otherwise (docs/api.md, PlanRequest)."""

    AT_REST_IF_A_MAX = "at_rest_if_a_max"


AT_REST_IF_A_MAX = BoundarySpeed.AT_REST_IF_A_MAX


@dataclass(frozen=True)
class PlanOptions:
    """How to plan.

    timing: "nlp" (CasADi) or "closed_form" (docs/paper.md, eq. (8)).
    sample_dt: s, spacing of the returned samples.
    start_speed, end_speed: m/s, None (free in [v_min, v_max]) or AT_REST_IF_A_MAX (the
        default: 0 when the robot has an a_max, else free); 0 means from / to rest, which
        needs a_max. :meth:`boundary_speeds` resolves the default.
    smoothing: smoothing strength override for the spline stage (None: from the resolution).
    inflation_radius: m, outer edge of the clearance cost band (None: radius + 0.5 m).
    cost_scaling: 1/m, exponential decay rate of the cost band (nav2's cost_scaling_factor).
    unknown_is_free: treat unknown map cells as free.
    nlp_max_wall_time: s, IPOPT's wall-time limit.
    max_expansions: A* expansion budget over the whole route (None: unlimited).
    """

    timing: Literal["nlp", "closed_form"] = "nlp"
    sample_dt: float = 0.05
    start_speed: float | None | BoundarySpeed = AT_REST_IF_A_MAX
    end_speed: float | None | BoundarySpeed = AT_REST_IF_A_MAX
    smoothing: float | None = None
    inflation_radius: float | None = None
    cost_scaling: float = 3.0
    unknown_is_free: bool = False
    nlp_max_wall_time: float = 5.0
    max_expansions: int | None = None

    def boundary_speeds(self, robot: RobotLimits) -> tuple[float | None, float | None]:
        """(start, end) speed, m/s or None (free), with the default resolved for ``robot``."""
        rest = 0.0 if robot.a_max is not None else None
        return tuple(rest if isinstance(v, BoundarySpeed) else v  # type: ignore[return-value]
                     for v in (self.start_speed, self.end_speed))


@dataclass(frozen=True)
class Problem:
    """Everything :func:`planner.plan` needs. zones: the map's zone set
    (planner/zones.py), or None."""

    grid: OccupancyGrid
    start: Pose
    goal: Pose
    key_points: tuple[Point, ...] = ()
    robot: RobotLimits = field(default_factory=RobotLimits)
    options: PlanOptions = field(default_factory=PlanOptions)
    zones: ZoneSet | None = None


@dataclass(frozen=True)
class KeyPointResult:
    """What became of a key point: status "passed" or "removed"; deviation in m is the
    smallest distance between the point and the returned path."""

    x: float
    y: float
    status: Literal["passed", "removed"]
    deviation: float


@dataclass(frozen=True)
class TimingReport:
    """How time was assigned. Durations in s; solve_time is the NLP's wall time in s."""

    method: str
    status: str
    iterations: int
    points: int
    solve_time: float
    closed_form_duration: float
    nlp_duration: float | None
    max_relative_dt_deviation: float | None


@dataclass(frozen=True)
class Peaks:
    """The largest values the timed plan reaches (on its timing model: constant acceleration
    per segment, checked at every constraint point). a: m/s^2, max |dv/dt|; alpha: rad/s^2,
    max |d omega / dt|; jerk: m/s^3, max change of the segment accelerations over the time
    between their midpoints; wheel_speed: rad/s, the faster wheel's (None without the wheel
    fields)."""

    a: float
    alpha: float
    jerk: float
    wheel_speed: float | None


@dataclass(frozen=True)
class PlanReport:
    """Summary numbers: length m, duration s, max_abs_kappa and kappa_max 1/m,
    stage_times s per stage name (plus "total"), warnings as human-readable strings.
    limits: the limits the timing enforced, after defaults (v_min, v_max, omega_max, a_max,
    alpha_max, jerk_max, wheel_radius, track_width, wheel_speed_max, start_speed, end_speed;
    None: no limit / free). peaks: what the plan reaches (:class:`Peaks`)."""

    length: float
    duration: float
    max_abs_kappa: float
    kappa_max: float
    timing: TimingReport
    stage_times: dict[str, float]
    warnings: tuple[str, ...]
    limits: dict[str, float | None] = field(default_factory=dict)
    peaks: Peaks | None = None


@dataclass(frozen=True)
class Plan:
    """A planned, timed trajectory.

    grid_path: np.ndarray (k, 2), world x, y of the A* cell centres, m.
    smoothed: np.ndarray (m, 2), world x, y of the final spline sampled densely, m.
    """

    trajectory: Trajectory
    grid_path: np.ndarray
    smoothed: np.ndarray
    key_points: tuple[KeyPointResult, ...]
    report: PlanReport
