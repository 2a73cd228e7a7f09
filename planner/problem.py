"""The planning problem and its result, as plain frozen dataclasses.

``app/schemas.py`` converts the HTTP JSON to a :class:`Problem` and a :class:`Plan` back to
JSON; nothing here knows about HTTP. Units are SI: m, s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from trackplan.planner.errors import InvalidInput

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.trajectory import Trajectory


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


@dataclass(frozen=True)
class RobotLimits:
    """The robot's geometry and kinematic limits.

    radius: m, obstacles are inflated by it. v_min, v_max: m/s, 0 < v_min <= v_max.
    omega_max: rad/s > 0. a_max: m/s^2 or None (no limit, as in the paper).
    alpha_max: rad/s^2 or None.
    """

    radius: float = 0.0
    v_min: float = 0.1
    v_max: float = 1.0
    omega_max: float = 0.785
    a_max: float | None = None
    alpha_max: float | None = None

    def __post_init__(self) -> None:
        checks = [
            ("robot.radius", self.radius, self.radius >= 0, ">= 0"),
            ("robot.v_min", self.v_min, self.v_min > 0, "> 0"),
            ("robot.v_max", self.v_max, self.v_max >= self.v_min, f">= v_min ({self.v_min})"),
            ("robot.omega_max", self.omega_max, self.omega_max > 0, "> 0"),
        ]
        if self.a_max is not None:
            checks.append(("robot.a_max", self.a_max, self.a_max > 0, "> 0 or null"))
        if self.alpha_max is not None:
            checks.append(("robot.alpha_max", self.alpha_max, self.alpha_max > 0, "> 0 or null"))
        for name, value, ok, rule in checks:
            if not (math.isfinite(value) and ok):
                raise InvalidInput(f"{name} must be finite and {rule}, got {value!r}", field=name)

    @property
    def kappa_max(self) -> float:
        """Largest curvature the robot can drive, 1/m: omega_max / v_min (docs/paper.md,
        eq. (2))."""
        return self.omega_max / self.v_min

    @property
    def kappa_min(self) -> float:
        """Curvature above which v_max cannot be held, 1/m: omega_max / v_max."""
        return self.omega_max / self.v_max


@dataclass(frozen=True)
class PlanOptions:
    """How to plan.

    timing: "nlp" (CasADi) or "closed_form" (docs/paper.md, eq. (8)).
    sample_dt: s, spacing of the returned samples.
    start_speed, end_speed: m/s or None (free in [v_min, v_max]); 0 means from / to rest,
        which needs a_max.
    smoothing: smoothing strength override for the spline stage (None: from the resolution).
    inflation_radius: m, outer edge of the clearance cost band (None: radius + 0.5 m).
    cost_scaling: 1/m, exponential decay rate of the cost band (nav2's cost_scaling_factor).
    unknown_is_free: treat unknown map cells as free.
    nlp_max_wall_time: s, IPOPT's wall-time limit.
    max_expansions: A* expansion budget over the whole route (None: unlimited).
    """

    timing: Literal["nlp", "closed_form"] = "nlp"
    sample_dt: float = 0.05
    start_speed: float | None = None
    end_speed: float | None = None
    smoothing: float | None = None
    inflation_radius: float | None = None
    cost_scaling: float = 3.0
    unknown_is_free: bool = False
    nlp_max_wall_time: float = 5.0
    max_expansions: int | None = None


@dataclass(frozen=True)
class Problem:
    """Everything :func:`planner.plan` needs."""

    grid: OccupancyGrid
    start: Pose
    goal: Pose
    key_points: tuple[Point, ...] = ()
    robot: RobotLimits = field(default_factory=RobotLimits)
    options: PlanOptions = field(default_factory=PlanOptions)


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
class PlanReport:
    """Summary numbers: length m, duration s, max_abs_kappa and kappa_max 1/m,
    stage_times s per stage name (plus "total"), warnings as human-readable strings."""

    length: float
    duration: float
    max_abs_kappa: float
    kappa_max: float
    timing: TimingReport
    stage_times: dict[str, float]
    warnings: tuple[str, ...]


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
