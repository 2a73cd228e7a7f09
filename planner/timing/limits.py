"""What the timing stage must respect: one frozen record of limits and boundary speeds."""

from __future__ import annotations

import math
from dataclasses import dataclass

from trackplan.planner.errors import InvalidInput
from trackplan.planner.problem import RobotLimits
from trackplan.planner.velocity import check_speed_limits


@dataclass(frozen=True)
class TimingLimits:
    """The limits of the timing stage, all optional ones None when unset.

    v_min, v_max: m/s, 0 < v_min <= v_max (v_min holds away from the rest ramps).
    omega_max: rad/s > 0; with the curvature it bounds the node speeds (docs/paper.md, step 5).
    a_max: m/s^2 > 0 or None, bounds |dv/dt| on every segment.
    alpha_max: rad/s^2 > 0 or None, bounds |d omega / dt| at both ends of every segment.
    start_speed, end_speed: m/s >= 0 or None (free); 0 means from / to rest, which needs a_max.

    A new limit of the timing stage is a new field here (and one line in :meth:`from_robot`),
    not a new parameter of :func:`assign_time`. Error messages name the request fields
    (``robot.*``, ``options.*``) these come from.
    """

    v_min: float
    v_max: float
    omega_max: float
    a_max: float | None = None
    alpha_max: float | None = None
    start_speed: float | None = None
    end_speed: float | None = None

    def __post_init__(self) -> None:
        check_speed_limits(self.v_min, self.v_max, self.omega_max)
        for name, value in (("robot.a_max", self.a_max), ("robot.alpha_max", self.alpha_max)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InvalidInput(f"{name} must be finite and > 0 or null, got {value!r}",
                                   field=name)
        for name, speed in (("options.start_speed", self.start_speed),
                            ("options.end_speed", self.end_speed)):
            if speed is not None and not (math.isfinite(speed) and speed >= 0):
                raise InvalidInput(f"{name} must be finite and >= 0, got {speed!r}", field=name)

    @classmethod
    def from_robot(cls, robot: RobotLimits, *, start_speed: float | None = None,
                   end_speed: float | None = None) -> TimingLimits:
        """The robot's kinematic limits with these boundary speeds (m/s or None)."""
        return cls(v_min=robot.v_min, v_max=robot.v_max, omega_max=robot.omega_max,
                   a_max=robot.a_max, alpha_max=robot.alpha_max,
                   start_speed=start_speed, end_speed=end_speed)

