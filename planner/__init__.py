"""trackplan's planning library: map -> grid search -> spline -> velocity -> timing.

Pure numpy / scipy / numba / CasADi; no HTTP, no plotting.
"""

from planner.problem import (
    KeyPointResult,
    Plan,
    PlanOptions,
    PlanReport,
    Point,
    Pose,
    Problem,
    RobotLimits,
    TimingReport,
)
from planner.trajectory import Trajectory

__version__ = "0.1.0"


def plan(problem: Problem, *, costmap=None) -> Plan:
    """Plan a timed trajectory for ``problem`` (see :func:`planner.pipeline.plan`); callers
    that cache inflation per map pass its ``costmap``."""
    from planner.pipeline import plan as _plan

    return _plan(problem, costmap=costmap)


__all__ = [
    "KeyPointResult",
    "Plan",
    "PlanOptions",
    "PlanReport",
    "Point",
    "Pose",
    "Problem",
    "RobotLimits",
    "TimingReport",
    "Trajectory",
    "plan",
]
