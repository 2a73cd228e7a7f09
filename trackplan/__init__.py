"""trackplan: trajectory planning for differential-drive (unicycle) robots and AGVs.

This module is the public library surface. A map, a start, a goal and the key points go in as
a :class:`Problem`; :func:`plan` returns a :class:`~trackplan.planner.problem.Plan` whose
:class:`Trajectory` (t, x, y, theta, v, omega, kappa, s) an ideal unicycle drives exactly;
:func:`simulate` replays a trajectory with the paper's bounded tracking controller.

The implementation lives in three subpackages, importable only under this namespace:
``trackplan.planner`` (map -> search -> spline -> velocity -> timing), ``trackplan.control``
(unicycle model, tracking controller, simulator) and ``trackplan.app`` (the HTTP service and
the CLI). The exception tree is :mod:`trackplan.planner.errors`::

    TrackplanError
     +-- InvalidInput (ValueError)
     |    +-- MapError
     |    |    +-- MapTooLarge
     |    +-- PointBlocked
     |         +-- StartBlocked, GoalBlocked, KeyPointBlocked
     +-- NoPath
     +-- PathCollision
     +-- CurvatureInfeasible
     +-- SolverFailed
     +-- DeadlineExceeded
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _distribution_version

from trackplan.control.simulate import simulate
from trackplan.control.tracking import Gains, SimRobot
from trackplan.planner import plan
from trackplan.planner.errors import (
    CurvatureInfeasible,
    DeadlineExceeded,
    GoalBlocked,
    InvalidInput,
    KeyPointBlocked,
    MapError,
    MapTooLarge,
    NoPath,
    PathCollision,
    PointBlocked,
    SolverFailed,
    StartBlocked,
    TrackplanError,
)
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import PlanOptions, Point, Pose, Problem, RobotLimits
from trackplan.planner.trajectory import Trajectory

try:
    # One source of the version string: the installed distribution's metadata (pyproject.toml).
    __version__ = _distribution_version("trackplan")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "CurvatureInfeasible",
    "DeadlineExceeded",
    "Gains",
    "GoalBlocked",
    "InvalidInput",
    "KeyPointBlocked",
    "MapError",
    "MapTooLarge",
    "NoPath",
    "OccupancyGrid",
    "PathCollision",
    "PlanOptions",
    "Point",
    "PointBlocked",
    "Pose",
    "Problem",
    "RobotLimits",
    "SimRobot",
    "SolverFailed",
    "StartBlocked",
    "TrackplanError",
    "Trajectory",
    "__version__",
    "plan",
    "simulate",
]
