"""What the timing stage must respect: one frozen record of limits and boundary speeds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.problem import RobotLimits, check_positive_or_none, check_wheels
from trackplan.planner.velocity import check_speed_limits


@dataclass(frozen=True)
class TimingLimits:
    """The limits of the timing stage, all optional ones None when unset.

    v_min, v_max: m/s, 0 < v_min <= v_max (v_min holds away from the rest ramps).
    omega_max: rad/s > 0; with the curvature it bounds the speed (docs/paper.md, step 5).
    a_max: m/s^2 > 0 or None, bounds |dv/dt| on every segment.
    alpha_max: rad/s^2 > 0 or None, bounds |d omega / dt| at every constraint point.
    jerk_max: m/s^3 > 0 or None, bounds the change of the segment accelerations over the time
        between the segments' midpoints, |a_{i+1} - a_i| / ((dt_i + dt_{i+1}) / 2).
    wheel_radius (m), track_width (m), wheel_speed_max (rad/s): all three or none; each wheel
        of a differential drive turns at |v +- omega track_width / 2| / wheel_radius.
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
    jerk_max: float | None = None
    wheel_radius: float | None = None
    track_width: float | None = None
    wheel_speed_max: float | None = None

    def __post_init__(self) -> None:
        check_speed_limits(self.v_min, self.v_max, self.omega_max)
        for name in ("a_max", "alpha_max", "jerk_max"):
            check_positive_or_none(f"robot.{name}", getattr(self, name))
        check_wheels(self.wheel_radius, self.track_width, self.wheel_speed_max)
        for name, speed in (("options.start_speed", self.start_speed),
                            ("options.end_speed", self.end_speed)):
            if speed is not None and not (math.isfinite(speed) and speed >= 0):
                raise InvalidInput(f"{name} must be finite and >= 0, got {speed!r}", field=name)

    @property
    def wheels(self) -> bool:
        """Whether the wheel speed limit is set."""
        return self.wheel_speed_max is not None

    def speed_limit(self, kappa: np.ndarray) -> np.ndarray:
        """The largest speed (m/s, same shape as kappa 1/m) that v_max, omega_max (|kappa| v
        <= omega_max) and the wheel limit allow: v (1 + |kappa| track_width / 2) <=
        wheel_radius wheel_speed_max for v >= 0. Not clipped to v_min."""
        k = np.abs(np.asarray(kappa, dtype=float))
        with np.errstate(divide="ignore"):
            u = np.minimum(self.v_max, self.omega_max / k)
        if self.wheels:
            assert self.wheel_radius is not None and self.track_width is not None
            assert self.wheel_speed_max is not None
            u = np.minimum(u, self.wheel_radius * self.wheel_speed_max
                           / (1.0 + 0.5 * self.track_width * k))
        return u

    def wheel_speeds(self, v: float | np.ndarray, kappa: float | np.ndarray) -> np.ndarray:
        """The faster wheel's speed, rad/s, |v| (1 + |kappa| track_width / 2) / wheel_radius, at
        speeds v (m/s) and curvatures kappa (1/m); zeros without the wheel fields."""
        v = np.abs(np.asarray(v, dtype=float))
        if not self.wheels:
            return np.zeros_like(v)
        assert self.wheel_radius is not None and self.track_width is not None
        return v * (1.0 + 0.5 * self.track_width * np.abs(kappa)) / self.wheel_radius

    @classmethod
    def from_robot(cls, robot: RobotLimits, *, start_speed: float | None = None,
                   end_speed: float | None = None) -> TimingLimits:
        """The robot's kinematic limits with these boundary speeds (m/s or None)."""
        return cls(v_min=robot.v_min, v_max=robot.v_max, omega_max=robot.omega_max,
                   a_max=robot.a_max, alpha_max=robot.alpha_max,
                   start_speed=start_speed, end_speed=end_speed, jerk_max=robot.jerk_max,
                   wheel_radius=robot.wheel_radius, track_width=robot.track_width,
                   wheel_speed_max=robot.wheel_speed_max)

    def as_dict(self) -> dict[str, float | None]:
        """Every limit by its request name (robot.* without the prefix, start_speed and
        end_speed), as the report echoes them."""
        return {name: getattr(self, name) for name in (
            "v_min", "v_max", "omega_max", "a_max", "alpha_max", "jerk_max", "wheel_radius",
            "track_width", "wheel_speed_max", "start_speed", "end_speed")}
