"""Built-in example problems.

The paper's Section II-D example plans an "N-shaped" path through three key points with
v in [0.1, 3] m/s and omega_max = pi/4 rad/s; it prints no coordinates, so this module fixes
them: an empty 8 m x 8 m site at 0.05 m/cell, start at the lower left, key points at the top
left, the centre and the lower right, goal at the upper right. The strokes of the N meet at
the first and third key points, which turn the path by 135 degrees, where the curvature
limit (kappa_max = (pi/4)/0.1 = 2.5 pi, docs/paper.md, note 2) is what shapes the corner.
"""

from __future__ import annotations

import math

import numpy as np

from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import PlanOptions, Point, Pose, Problem, RobotLimits

PAPER_LIMITS = RobotLimits(radius=0.0, v_min=0.1, v_max=3.0, omega_max=math.pi / 4,
                           a_max=None, alpha_max=None)


def paper_n_shape(*, options: PlanOptions | None = None) -> Problem:
    """The N-shaped example of the paper's Section II-D (coordinates chosen here, see above)."""
    grid = OccupancyGrid(occupied=np.zeros((160, 160), dtype=bool), resolution=0.05)
    return Problem(
        grid=grid,
        start=Pose(1.0, 1.0),
        goal=Pose(7.0, 7.0),
        key_points=(Point(1.0, 7.0), Point(4.0, 4.0), Point(7.0, 1.0)),
        robot=PAPER_LIMITS,
        options=options or PlanOptions(),
    )
