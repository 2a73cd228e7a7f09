"""Exports of a planned trajectory for fleet managers and robots: library functions on
plain arrays, which the HTTP layer and the CLI only call.

- :mod:`.nurbs`: a clamped cubic B-spline (NURBS with unit weights) fitted to a planar path
  within a tolerance;
- :mod:`.vda5050`: a VDA 5050 order (2.0.0, 2.1.0, 3.0.0) whose edges carry those NURBS;
- :mod:`.ros`: ``nav_msgs/Path`` as JSON data;
- :mod:`.csv`: the samples as CSV text.
"""

from trackplan.planner.exports.csv import CSV_COLUMNS, trajectory_csv
from trackplan.planner.exports.nurbs import Nurbs, fit_nurbs
from trackplan.planner.exports.ros import nav_path, yaw_quaternion
from trackplan.planner.exports.vda5050 import VDA5050_VERSIONS, Waypoint, order

__all__ = ["CSV_COLUMNS", "VDA5050_VERSIONS", "Nurbs", "Waypoint", "fit_nurbs", "nav_path",
           "order", "trajectory_csv", "yaw_quaternion"]
