"""trackplan's simulator: unicycle model, the paper's bounded tracking controller, replay.

``trackplan.control`` consumes a :class:`trackplan.planner.trajectory.Trajectory` and knows
nothing else of the planner (``references.paper_test2`` plans the paper's example through
``trackplan.planner.plan``). The layers are app -> control -> planner (docs/architecture.md).
"""

from trackplan.control.simulate import Disturbance, SimMetrics, SimResult, simulate
from trackplan.control.tracking import Gains, SimRobot

__all__ = ["Disturbance", "Gains", "SimMetrics", "SimResult", "SimRobot", "simulate"]
