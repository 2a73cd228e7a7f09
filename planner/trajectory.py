"""The timed trajectory: the planner's result and the simulator's input.

A :class:`Trajectory` holds equal-length 1-D arrays sampled in time. ``control`` consumes it
and knows nothing else of ``planner``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import InvalidInput

FIELDS = ("t", "x", "y", "theta", "v", "omega", "kappa", "s")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A trajectory sampled at times ``t``.

    t: np.ndarray (n,), s, strictly increasing, t[0] = 0 for planned trajectories.
    x, y: np.ndarray (n,), m, world position.
    theta: np.ndarray (n,), rad, heading, continuous (unwrapped).
    v: np.ndarray (n,), m/s, forward speed.
    omega: np.ndarray (n,), rad/s, turn rate (= kappa * v, PAPER.md eq. 1).
    kappa: np.ndarray (n,), 1/m, signed curvature (left turn positive).
    s: np.ndarray (n,), m, arc length from the start.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    kappa: np.ndarray
    s: np.ndarray

    def __post_init__(self) -> None:
        n = None
        for name in FIELDS:
            arr = np.ascontiguousarray(getattr(self, name), dtype=float)
            if arr.ndim != 1:
                raise InvalidInput(f"trajectory.{name} must be 1-D", field=f"trajectory.{name}")
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise InvalidInput(
                    f"trajectory.{name} has {arr.size} samples, expected {n}",
                    field=f"trajectory.{name}",
                )
            if not np.all(np.isfinite(arr)):
                raise InvalidInput(
                    f"trajectory.{name} contains a non-finite value", field=f"trajectory.{name}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if n is None or n < 2:
            raise InvalidInput("a trajectory needs at least 2 samples", field="trajectory.samples")
        bad = np.flatnonzero(np.diff(self.t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InvalidInput(
                f"trajectory sample {i}: t = {self.t[i]!r} does not increase "
                f"(previous t = {self.t[i - 1]!r})",
                field=f"trajectory.samples[{i}].t",
            )

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        """Total arc length, m."""
        return float(self.s[-1] - self.s[0])

    def __len__(self) -> int:
        return int(self.t.size)
