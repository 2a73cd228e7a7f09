"""trackplan's planning library: map -> grid search -> spline -> velocity -> timing.

Pure numpy / scipy / numba / CasADi; no HTTP, no plotting.
"""

from trackplan.planner.problem import (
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
from trackplan.planner.trajectory import Trajectory


def plan(problem: Problem, *, costmap=None) -> Plan:
    """Plan a timed trajectory for ``problem`` (see :func:`planner.pipeline.plan`); callers
    that cache inflation per map pass its ``costmap``."""
    from trackplan.planner.pipeline import plan as _plan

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
