"""The geometric path the timing stage works on: N + 1 nodes along the curve, N segments.

Segment i joins node i and node i + 1, ``ds_i = s[i+1] - s[i]``. This is all the timing stage
knows of the geometry, so any curve that can be sampled by arc length can be timed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import arc_chords


class ArcLengthCurve(Protocol):
    """What :meth:`TimingPath.from_curve` reads of a curve (the spline stage's SmoothPath)."""

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y (m), continuous theta (rad), signed kappa (1/m), each (n,), at arc lengths s."""
        ...

    def dkappa_ds(self, s: np.ndarray) -> np.ndarray:
        """d kappa / ds (n,), 1/m^2, at arc lengths s (n,)."""
        ...

    def kappa_abs_max_between(self, s_nodes: np.ndarray) -> np.ndarray:
        """(N+1,) 1/m, the largest |kappa| over [s_{i-1}, s_{i+1}] around each node."""
        ...


def _node_array(name: str, value: object, size: int) -> np.ndarray:
    """``value`` as a finite, read-only float copy of shape (size,); InvalidInput naming it."""
    arr = np.array(value, dtype=float)
    if arr.shape != (size,):
        raise InvalidInput(f"{name} must have shape ({size},), got {arr.shape}", field=name)
    if not np.all(np.isfinite(arr)):
        raise InvalidInput(f"{name} must be finite", field=name)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class TimingPath:
    """A path at its timing nodes (validated and frozen on construction).

    s: np.ndarray (N+1,), m, arc length, strictly increasing, N >= 1.
    theta: np.ndarray (N+1,), rad, heading at the nodes, continuous (unwrapped).
    kappa: np.ndarray (N+1,), 1/m, signed curvature at the nodes (left turn positive).
    dkappa_ds: np.ndarray (N+1,), 1/m^2, its arc-length derivative at the nodes.
    kappa_abs_max: np.ndarray (N+1,), 1/m, the largest |kappa| around each node, over
        [s_{i-1}, s_{i+1}]: the curvature that bounds the node's speed.
    dx, dy: np.ndarray (N,), m, the chord of each segment.

    Derived: ``n`` (N), ``ds`` (N,) m and ``kappa_seg`` (N,) 1/m, the curvature of the arc
    each segment is timed as by eq. (8), (theta_{i+1} - theta_i) / ds_i.
    """

    s: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    dkappa_ds: np.ndarray
    kappa_abs_max: np.ndarray
    dx: np.ndarray
    dy: np.ndarray

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        if s.ndim != 1 or s.size < 2:
            raise InvalidInput("the path needs at least 2 timing nodes", field="s")
        s = _node_array("s", s, s.size)
        ds = np.diff(s)
        if np.any(ds <= 0):
            i = int(np.argmax(ds <= 0))
            raise InvalidInput(f"arc length must increase strictly; it does not at node {i + 1} "
                               f"(s = {s[i + 1]:.6g} m)", field="s")
        object.__setattr__(self, "s", s)
        for name in ("theta", "kappa", "dkappa_ds", "kappa_abs_max"):
            object.__setattr__(self, name, _node_array(name, getattr(self, name), s.size))
        for name in ("dx", "dy"):
            object.__setattr__(self, name, _node_array(name, getattr(self, name), s.size - 1))

    @classmethod
    def from_curve(cls, curve: ArcLengthCurve, s_nodes: np.ndarray) -> TimingPath:
        """The curve (e.g. the spline stage's SmoothPath) at arc lengths s_nodes (N+1,), m."""
        x, y, theta, kappa = curve.evaluate(s_nodes)
        return cls(s=s_nodes, theta=theta, kappa=kappa, dkappa_ds=curve.dkappa_ds(s_nodes),
                   kappa_abs_max=curve.kappa_abs_max_between(s_nodes),
                   dx=np.diff(x), dy=np.diff(y))

    @classmethod
    def from_arcs(cls, s: np.ndarray, kappa: np.ndarray, theta0: float = 0.0) -> TimingPath:
        """A path of exact circular arcs through nodes at arc lengths s (N+1,) m with signed
        curvature kappa (N+1,) 1/m, starting at heading theta0 rad: segment i is the arc of the
        mean curvature of its two nodes, so eq. (8) times it exactly. dkappa_ds is the
        finite-difference slope of kappa; kappa_abs_max also covers the adjacent arcs."""
        s = np.asarray(s, dtype=float)
        kappa = np.asarray(kappa, dtype=float) * np.ones_like(s)
        ds = np.diff(s)
        kseg = 0.5 * (kappa[:-1] + kappa[1:])
        theta = theta0 + np.concatenate([[0.0], np.cumsum(kseg * ds)])
        dx, dy = arc_chords(theta[:-1], kseg * ds, ds)
        kabs = np.abs(kappa)
        kabs[:-1] = np.maximum(kabs[:-1], np.abs(kseg))
        kabs[1:] = np.maximum(kabs[1:], np.abs(kseg))
        return cls(s=s, theta=theta, kappa=kappa, dkappa_ds=np.gradient(kappa, s),
                   kappa_abs_max=kabs, dx=dx, dy=dy)

    @property
    def n(self) -> int:
        """Number of segments N."""
        return int(self.s.size - 1)

    @property
    def ds(self) -> np.ndarray:
        """(N,) m, segment arc lengths."""
        return np.diff(self.s)

    @property
    def kappa_seg(self) -> np.ndarray:
        """(N,) 1/m, (theta_{i+1} - theta_i) / ds_i: each segment's arc curvature."""
        return np.diff(self.theta) / self.ds
