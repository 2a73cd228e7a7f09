"""``nav_msgs/Path`` as JSON data, for ROS bridges (rosbridge, a ROS 2 node that reads JSON).

The message is ROS 2's: ``header`` {``stamp`` {``sec``, ``nanosec``}, ``frame_id``} and
``poses``, a list of ``geometry_msgs/PoseStamped`` with ``pose.position`` {x, y, z = 0} and
``pose.orientation`` the heading as a unit quaternion about z, w >= 0. One pose per
trajectory sample; each pose's stamp is ``stamp`` plus the sample's ``t``, so the timing
travels with the path.
"""

from __future__ import annotations

import math
from datetime import datetime

import numpy as np

from trackplan.planner.trajectory import Trajectory


def yaw_quaternion(theta: float) -> dict[str, float]:
    """The unit quaternion of a rotation by ``theta`` rad about z: x = y = 0,
    z = sin(theta / 2), w = cos(theta / 2), with theta wrapped to (-pi, pi] first (w >= 0)."""
    wrapped = math.atan2(math.sin(theta), math.cos(theta))
    if wrapped <= -math.pi:
        wrapped = math.pi
    half = 0.5 * wrapped
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _stamp(epoch_seconds: float) -> dict[str, int]:
    sec = math.floor(epoch_seconds)
    nanosec = min(int(round((epoch_seconds - sec) * 1e9)), 999_999_999)
    return {"sec": int(sec), "nanosec": nanosec}


def nav_path(trajectory: Trajectory, *, frame_id: str = "map",
             stamp: datetime | None = None) -> dict:
    """``nav_msgs/Path`` of ``trajectory`` in ``frame_id``; ``stamp`` (default: the epoch)
    is the header's time and the time of the first sample."""
    base = stamp.timestamp() if stamp is not None else 0.0
    t = np.asarray(trajectory.t, dtype=float)
    poses = []
    for ti, x, y, theta in zip(t.tolist(), np.asarray(trajectory.x).tolist(),
                               np.asarray(trajectory.y).tolist(),
                               np.asarray(trajectory.theta).tolist(), strict=True):
        poses.append({
            "header": {"stamp": _stamp(base + ti), "frame_id": frame_id},
            "pose": {"position": {"x": x, "y": y, "z": 0.0},
                     "orientation": yaw_quaternion(theta)},
        })
    return {"header": {"stamp": _stamp(base), "frame_id": frame_id}, "poses": poses}
