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


def plan(problem: Problem) -> Plan:
    """Plan a timed trajectory for ``problem`` (see :mod:`planner.pipeline`)."""
    from planner.pipeline import plan as _plan

    return _plan(problem)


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
