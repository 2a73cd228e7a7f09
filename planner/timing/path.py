"""The geometric path the timing stage works on: N + 1 nodes along the curve, N segments, and
a few points inside every segment where the limits are checked between the nodes.

Segment i joins node i and node i + 1, ``ds_i = s[i+1] - s[i]``. Between the nodes the speed
model is b = v^2 linear in s (constant acceleration), so a limit that holds at the nodes can
still break inside a segment where |kappa| or |dkappa/ds| peaks. Every segment therefore
carries Q constraint points at fractions ``lam`` of its length (the two ends, evenly spaced
interior points, and the points where |kappa| and |dkappa/ds| peak), with kappa and dkappa/ds
there. This is all the timing stage knows of the geometry, so any curve that can be sampled by
arc length can be timed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import arc_chords

# Evenly spaced interior fractions of every segment, besides its two ends and its two peaks.
# Speed: the box bound of constraints.py keeps the chord under the limit between the points
# (their sag is corrected, so the sparser the points the more conservative). alpha: each point
# is a row of the NLP; between the points alpha(lam) is smooth (a product of smooth
# dkappa/ds, kappa and the linear b). With one interior point instead of four the samples of
# the synthetic warehouse's alpha variant exceed alpha_max by 0.4 % and its plan is 0.4 %
# slower than TOPP-RA; with these four both stay within 1e-3 and 0.2 %.
INTERIOR_FRACTIONS = (0.2, 0.4, 0.6, 0.8)
# Constraint points per segment: both ends, INTERIOR_FRACTIONS, the |kappa| and |dkappa/ds| peak.
POINTS_PER_SEGMENT = len(INTERIOR_FRACTIONS) + 4
# Pieces per segment of the sampling that locates the two peaks.
PEAK_PIECES = 8


class ArcLengthCurve(Protocol):
    """What :meth:`TimingPath.from_curve` reads of a curve (the spline stage's SmoothPath)."""

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y (m), continuous theta (rad), signed kappa (1/m), each (n,), at arc lengths s."""
        ...

    def dkappa_ds(self, s: np.ndarray) -> np.ndarray:
        """d kappa / ds (n,), 1/m^2, at arc lengths s (n,)."""
        ...

    def evaluate_with_slope(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                          np.ndarray, np.ndarray]:
        """``evaluate`` and ``dkappa_ds`` together (a curve may share their work)."""
        ...

    def kappa_abs_max_between(self, s_nodes: np.ndarray) -> np.ndarray:
        """(n,) 1/m, the largest |kappa| over [s_{i-1}, s_{i+1}] around each of the sorted
        arc lengths s_nodes (n,)."""
        ...


def _node_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a finite, read-only float copy of ``shape``; InvalidInput naming it."""
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise InvalidInput(f"{name} must have shape {shape}, got {arr.shape}", field=name)
    if not np.all(np.isfinite(arr)):
        raise InvalidInput(f"{name} must be finite", field=name)
    arr.setflags(write=False)
    return arr


def _parabola_peak(lam: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(N,) fraction in [0, 1] where the parabola through the largest sample of f (N, m) at
    fractions lam (m,) and its two neighbours peaks (the largest sample's own fraction at an
    end, or where the three samples are not concave)."""
    j = np.clip(np.argmax(f, axis=1), 1, lam.size - 2)
    rows = np.arange(f.shape[0])
    f0, f1, f2 = f[rows, j - 1], f[rows, j], f[rows, j + 1]
    h = lam[1] - lam[0]
    denom = f0 - 2.0 * f1 + f2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(denom < 0, 0.5 * h * (f0 - f2) / denom, 0.0)
    peak = lam[j] + np.clip(shift, -h, h)
    at_end = np.argmax(f, axis=1)
    return np.where((at_end == 0) | (at_end == lam.size - 1), lam[at_end], peak)


def constraint_fractions(curve: ArcLengthCurve, s_nodes: np.ndarray) -> np.ndarray:
    """(N, POINTS_PER_SEGMENT) sorted fractions of each segment where the limits are checked:
    0, INTERIOR_FRACTIONS, 1 and the peaks of |kappa| and |dkappa/ds| (each found on a
    PEAK_PIECES-piece sampling of the segment, then by the parabola through the largest
    sample and its neighbours)."""
    ds = np.diff(s_nodes)
    fine = np.linspace(0.0, 1.0, PEAK_PIECES + 1)
    s = (s_nodes[:-1, None] + ds[:, None] * fine).ravel()
    shape = curve.evaluate_with_slope(s)
    kappa = np.abs(shape[3]).reshape(ds.size, fine.size)
    dkappa = np.abs(shape[4]).reshape(ds.size, fine.size)
    peaks = np.column_stack([_parabola_peak(fine, kappa), _parabola_peak(fine, dkappa)])
    base = np.broadcast_to(np.array([0.0, *INTERIOR_FRACTIONS, 1.0]),
                           (ds.size, len(INTERIOR_FRACTIONS) + 2))
    return np.sort(np.concatenate([base, peaks], axis=1), axis=1)


# Marks a constraint-point field left to its default (the segment ends alone).
_UNSET = np.empty((0, 0))


def neighbour_max(k: np.ndarray) -> np.ndarray:
    """(N, Q): at each point of k (N, Q) the largest of it and its neighbours along the path
    (within the segment, and across the node into the next / previous segment)."""
    flat = np.concatenate([k[:, :-1].ravel(), [k[-1, -1]]])  # every point once, in order
    wide = flat.copy()
    wide[1:] = np.maximum(wide[1:], flat[:-1])
    wide[:-1] = np.maximum(wide[:-1], flat[1:])
    n, q = k.shape
    idx = np.arange(n)[:, None] * (q - 1) + np.arange(q)[None, :]
    return wide[idx]


def _kappa_bounds(curve: ArcLengthCurve, s_nodes: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """(N, Q) 1/m: the curve's largest |kappa| between every constraint point and its
    neighbours (kappa_abs_max_between on all points in order, repeated ones merged)."""
    ds = np.diff(s_nodes)
    s = s_nodes[:-1, None] + ds[:, None] * lam
    s[:, -1] = s_nodes[1:]
    flat = np.concatenate([s[:, :-1].ravel(), [s_nodes[-1]]])
    uniq, inverse = np.unique(flat, return_inverse=True)
    bound = np.asarray(curve.kappa_abs_max_between(uniq), dtype=float)[inverse]
    n, q = lam.shape
    idx = np.arange(n)[:, None] * (q - 1) + np.arange(q)[None, :]
    return bound[idx]


@dataclass(frozen=True, eq=False)
class TimingPath:
    """A path at its timing nodes and constraint points (validated and frozen).

    s: np.ndarray (N+1,), m, arc length, strictly increasing, N >= 1.
    theta: np.ndarray (N+1,), rad, heading at the nodes, continuous (unwrapped).
    kappa: np.ndarray (N+1,), 1/m, signed curvature at the nodes (left turn positive).
    dkappa_ds: np.ndarray (N+1,), 1/m^2, its arc-length derivative at the nodes.
    dx, dy: np.ndarray (N,), m, the chord of each segment.
    lam: np.ndarray (N, Q), fractions in [0, 1] of each segment's length where the limits are
        checked between the nodes, sorted, with lam[:, 0] = 0 and lam[:, -1] = 1 (default: the
        two ends alone, Q = 2).
    kappa_pts, dkappa_pts: np.ndarray (N, Q), 1/m and 1/m^2, kappa and dkappa/ds there (at the
        ends they equal the node values; default: the node values).
    kappa_abs_pts: np.ndarray (N, Q), 1/m, the largest |kappa| between each constraint point
        and its neighbours in the segment (the point before and after; at the ends, the
        neighbouring segment's too): a speed limit from it at every point keeps the linear b
        under the limit all along the segment, not only at the points (default: the largest
        |kappa_pts| of the point and its neighbours, exact where kappa is linear between
        points).

    v_cap: np.ndarray (N+1,), m/s, an extra speed cap per node (> 0, inf where none; default
        none): the node box's upper bound is at most v_cap, and as b = v^2 is linear between
        the nodes, a segment whose two nodes are capped stays under the cap all along (site
        speed limits, planner/zones.py). Every timing method honours it through the node
        bounds (:func:`~trackplan.planner.timing.constraints.speed_bounds`).

    Derived: ``n`` (N), ``ds`` (N,) m, ``kappa_seg`` (N,) 1/m (the curvature of the arc each
    segment is timed as by eq. (8), (theta_{i+1} - theta_i) / ds_i) and ``kappa_abs_max``
    (N+1,) 1/m (the largest |kappa| at the constraint points of the node's two segments).
    """

    s: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    dkappa_ds: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    lam: np.ndarray = field(default_factory=lambda: _UNSET, repr=False)
    kappa_pts: np.ndarray = field(default_factory=lambda: _UNSET, repr=False)
    dkappa_pts: np.ndarray = field(default_factory=lambda: _UNSET, repr=False)
    kappa_abs_pts: np.ndarray = field(default_factory=lambda: _UNSET, repr=False)
    start_xy: tuple[float, float] = (0.0, 0.0)
    v_cap: np.ndarray = field(default_factory=lambda: _UNSET, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        if s.ndim != 1 or s.size < 2:
            raise InvalidInput("the path needs at least 2 timing nodes", field="s")
        s = _node_array("s", s, (s.size,))
        ds = np.diff(s)
        if np.any(ds <= 0):
            i = int(np.argmax(ds <= 0))
            raise InvalidInput(f"arc length must increase strictly; it does not at node {i + 1} "
                               f"(s = {s[i + 1]:.6g} m)", field="s")
        object.__setattr__(self, "s", s)
        for name in ("theta", "kappa", "dkappa_ds"):
            object.__setattr__(self, name, _node_array(name, getattr(self, name), (s.size,)))
        for name in ("dx", "dy"):
            object.__setattr__(self, name, _node_array(name, getattr(self, name), (s.size - 1,)))
        self._set_points()
        self._set_cap()

    def _set_cap(self) -> None:
        """Validate (or default to inf) v_cap."""
        if self.v_cap is _UNSET:
            cap = np.full(self.s.size, np.inf)
        else:
            cap = np.array(self.v_cap, dtype=float)
            if cap.shape != self.s.shape:
                raise InvalidInput(f"v_cap must have shape {self.s.shape}, got {cap.shape}",
                                   field="v_cap")
            if np.any(np.isnan(cap)) or np.any(cap <= 0):
                raise InvalidInput("v_cap must be > 0 (inf: no cap) at every node",
                                   field="v_cap")
        cap.setflags(write=False)
        object.__setattr__(self, "v_cap", cap)

    def xy_at(self, node: int) -> tuple[float, float]:
        """World position (m) of timing node ``node``: start_xy plus the chords before it, so
        errors can name the place on the map."""
        return (float(self.start_xy[0] + np.sum(self.dx[:node])),
                float(self.start_xy[1] + np.sum(self.dy[:node])))

    def _set_points(self) -> None:
        """Validate (or default) lam, kappa_pts and dkappa_pts."""
        n = self.s.size - 1
        if self.lam is _UNSET:
            object.__setattr__(self, "lam", np.tile([0.0, 1.0], (n, 1)))
            object.__setattr__(self, "kappa_pts", np.column_stack([self.kappa[:-1],
                                                                   self.kappa[1:]]))
            object.__setattr__(self, "dkappa_pts", np.column_stack([self.dkappa_ds[:-1],
                                                                    self.dkappa_ds[1:]]))
        lam = np.asarray(self.lam, dtype=float)
        shape = (n, lam.shape[-1] if lam.ndim == 2 else 0)
        lam = _node_array("lam", lam, shape)
        if shape[1] < 2 or np.any(lam[:, 0] != 0) or np.any(lam[:, -1] != 1) or np.any(
                np.diff(lam, axis=1) < 0):
            raise InvalidInput("lam must be sorted fractions from 0 to 1 per segment",
                               field="lam")
        object.__setattr__(self, "lam", lam)
        for name in ("kappa_pts", "dkappa_pts"):
            object.__setattr__(self, name, _node_array(name, getattr(self, name), shape))
        if self.kappa_abs_pts is _UNSET:
            object.__setattr__(self, "kappa_abs_pts", neighbour_max(np.abs(self.kappa_pts)))
        object.__setattr__(self, "kappa_abs_pts",
                           _node_array("kappa_abs_pts", self.kappa_abs_pts, shape))

    @classmethod
    def from_curve(cls, curve: ArcLengthCurve, s_nodes: np.ndarray) -> TimingPath:
        """The curve (e.g. the spline stage's SmoothPath) at arc lengths s_nodes (N+1,), m,
        with the constraint points of :func:`constraint_fractions`."""
        s_nodes = np.asarray(s_nodes, dtype=float)
        x, y, theta, kappa, dkappa = curve.evaluate_with_slope(s_nodes)
        lam = constraint_fractions(curve, s_nodes)
        inner = lam[:, 1:-1]
        s_in = (s_nodes[:-1, None] + np.diff(s_nodes)[:, None] * inner).ravel()
        _, _, _, k_in, dk_in = curve.evaluate_with_slope(s_in)
        k_in, dk_in = k_in.reshape(inner.shape), np.asarray(dk_in, float).reshape(inner.shape)
        return cls(s=s_nodes, theta=theta, kappa=kappa, dkappa_ds=dkappa,
                   dx=np.diff(x), dy=np.diff(y), lam=lam,
                   kappa_pts=np.column_stack([kappa[:-1], k_in, kappa[1:]]),
                   dkappa_pts=np.column_stack([dkappa[:-1], dk_in, dkappa[1:]]),
                   kappa_abs_pts=_kappa_bounds(curve, s_nodes, lam),
                   start_xy=(float(x[0]), float(y[0])))

    @classmethod
    def from_arcs(cls, s: np.ndarray, kappa: np.ndarray, theta0: float = 0.0) -> TimingPath:
        """A path timed as exact circular arcs through nodes at arc lengths s (N+1,) m with
        signed curvature kappa (N+1,) 1/m, starting at heading theta0 rad: segment i is the arc
        of the mean curvature of its two nodes, so eq. (8) times it exactly. For the limits,
        kappa is linear between the nodes (dkappa/ds the segment's slope inside it, the
        finite-difference slope at the nodes), checked at the ends and INTERIOR_FRACTIONS."""
        s = np.asarray(s, dtype=float)
        kappa = np.asarray(kappa, dtype=float) * np.ones_like(s)
        ds = np.diff(s)
        kseg = 0.5 * (kappa[:-1] + kappa[1:])
        theta = theta0 + np.concatenate([[0.0], np.cumsum(kseg * ds)])
        dx, dy = arc_chords(theta[:-1], kseg * ds, ds)
        dkappa = np.gradient(kappa, s) if s.size > 2 else np.full(2, (kappa[1] - kappa[0]) / ds[0])
        lam = np.tile([0.0, *INTERIOR_FRACTIONS, 1.0], (ds.size, 1))
        k_pts = kappa[:-1, None] + np.diff(kappa)[:, None] * lam
        dk_pts = np.repeat((np.diff(kappa) / ds)[:, None], lam.shape[1], axis=1)
        dk_pts[:, 0], dk_pts[:, -1] = dkappa[:-1], dkappa[1:]
        return cls(s=s, theta=theta, kappa=kappa, dkappa_ds=dkappa, dx=dx, dy=dy, lam=lam,
                   kappa_pts=k_pts, dkappa_pts=dk_pts)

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

    @property
    def kappa_abs_max(self) -> np.ndarray:
        """(N+1,) 1/m, the largest |kappa| at the constraint points of node i's segments."""
        seg = np.max(np.abs(self.kappa_pts), axis=1)
        out = np.abs(self.kappa).copy()
        out[:-1] = np.maximum(out[:-1], seg)
        out[1:] = np.maximum(out[1:], seg)
        return out

    @property
    def s_pts(self) -> np.ndarray:
        """(N, Q) m, arc length of the constraint points."""
        return self.s[:-1, None] + self.ds[:, None] * self.lam
