"""The fit's settings and the state it carries from round to round.

:class:`FitSettings` holds the fixed inputs (limits, map resolution, clearance) and the
quantities derived from them; :class:`KeyPointState` what has become of each key point;
:class:`SiteWeights` the per-site arrays the repair and refine rounds steer the fit with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.spline.polish import KAPPA_TARGET
from trackplan.planner.spline.sites import Clearance, Sites

__all__ = ["FitSettings", "KeyPointState", "SiteWeights"]

_CHECK_PER_CELL = 8  # check samples per resolution of arc length
_LOOP_RADII = 1.3  # a dead end's teardrop loop has radius 1.3 / kappa_max (slack for smoothing)
# ... or, where there is room, this many smoothing lengths h0: the fit follows a loop only when
# its circle is a few h0 across (at 1.3 / kappa_max = 2.2 h0 its curvature piles up and the key
# point is given up after many rounds; from about 3 h0 on it is passed in a few)
_LOOP_H0 = 4.0
# The local smoothing length never grows past max(30 h0, 8 / kappa_max): rounding a corner to
# the robot's tightest radius needs an h of a few radii, not one of the whole map.
_H_MAX_H0 = 30.0
_H_MAX_RADII = 8.0


@dataclass(frozen=True)
class FitSettings:
    """The fit's fixed inputs: resolution (m/cell), kappa_max (1/m), clearance ((n, 2) m ->
    (n,) m to the nearest obstacle), radius (m) and the base smoothing length h0 (m)."""

    resolution: float
    kappa_max: float
    clearance: Clearance
    radius: float
    h0: float

    @classmethod
    def checked(cls, resolution: float, kappa_max: float, clearance: Clearance, radius: float,
                smoothing: float | None) -> FitSettings:
        """The settings, with h0 = smoothing or 2 resolution; InvalidInput for a resolution,
        kappa_max or smoothing that is not a positive number."""
        if not (resolution > 0 and math.isfinite(resolution)):
            raise InvalidInput(f"resolution must be > 0, got {resolution!r}",
                               field="map.resolution")
        if not (kappa_max > 0):
            raise InvalidInput(f"kappa_max must be > 0, got {kappa_max!r}",
                               field="robot.omega_max")
        h0 = 2.0 * resolution if smoothing is None else float(smoothing)
        if not (h0 > 0 and math.isfinite(h0)):
            raise InvalidInput(f"smoothing must be > 0 m, got {smoothing!r}",
                               field="options.smoothing")
        return cls(resolution, kappa_max, clearance, radius, h0)

    @property
    def step(self) -> float:
        """m: the check's sample spacing in arc length."""
        return self.resolution / _CHECK_PER_CELL

    @property
    def soft_margin(self) -> float:
        """m: the fit aims at radius + soft_margin and accepts radius."""
        return 5e-3 * self.resolution

    @property
    def kappa_target(self) -> float:
        """1/m: the curvature the fit aims under."""
        return KAPPA_TARGET * self.kappa_max

    @property
    def w_floor(self) -> float:
        """The lowest data-weight multiplier: local smoothing length max(30 h0, 8 / kappa_max)."""
        return (self.h0 / max(_H_MAX_H0 * self.h0, _H_MAX_RADII / self.kappa_max)) ** 4

    @property
    def u_turn(self) -> float:
        """m: the width of a U-turn of radius 1 / kappa_max."""
        return 2.0 / self.kappa_max

    @property
    def loop_radius(self) -> float:
        """m: the smallest radius of a dead end's teardrop loop."""
        return _LOOP_RADII / self.kappa_max

    @property
    def loop_radii(self) -> list[float]:
        """m, widest first: the radii a dead end's teardrop loop is tried with,
        max(_LOOP_H0 h0, loop_radius) and loop_radius."""
        return sorted({max(_LOOP_H0 * self.h0, self.loop_radius), self.loop_radius},
                      reverse=True)

    @property
    def cut_gaps(self) -> list[float]:
        """m, widest first: the lane gaps at which a given-up spur is cut, 3 / kappa_max (a half
        turn there needs 2/3 kappa_max) or 2 / kappa_max, at least 3 cells."""
        return sorted({max(3.0 * self.resolution, g / self.kappa_max) for g in (3.0, 2.0)},
                      reverse=True)


@dataclass
class KeyPointState:
    """What has become of the key points xy (n_kp, 2) m: pinned (n_kp,) still passed exactly;
    removed_kappa (n_kp,) 1/m the curvature that made it be given up (nan: not given up, inf:
    a dead end's); turned_back (n_kp,) given up as a dead end; dirs the tangents (2,) in use
    (None: free), spare the tangents kept as a second chance."""

    xy: np.ndarray
    pinned: np.ndarray
    removed_kappa: np.ndarray
    turned_back: np.ndarray
    dirs: list[np.ndarray | None] = field(default_factory=list)
    spare: list[np.ndarray | None] = field(default_factory=list)

    @classmethod
    def initial(cls, xy: np.ndarray, sites: Sites) -> KeyPointState:
        """Every key point pinned, but those merged into the start or the goal (the end
        constraints pass them)."""
        m = sites.u.size
        n = xy.shape[0]
        return cls(xy=xy,
                   pinned=np.array([0 < j < m - 1 for j in sites.kp_site], dtype=bool),
                   removed_kappa=np.full(n, np.nan),
                   turned_back=np.zeros(n, dtype=bool),
                   dirs=[None] * n,
                   spare=[None] * n)

    def pinned_sites(self, sites: Sites) -> list[int]:
        """The sites of the pinned key points, in key-point order."""
        return [int(sites.kp_site[i]) for i in np.flatnonzero(self.pinned)]


@dataclass
class SiteWeights:
    """Per-site arrays (m,) steering the fit: w_mult the data-weight multiplier (local
    smoothing length h0 w_mult^-1/4), kp_factor the key-point windows' factor (1 where a repair
    undid them), guarded the sites a collision repair had to pull back, moved (m) how far the
    repair has moved each site off its cell, kappa_seen (1/m) the largest |kappa| the check
    found around each site."""

    w_mult: np.ndarray
    kp_factor: np.ndarray
    guarded: np.ndarray
    moved: np.ndarray
    kappa_seen: np.ndarray

    @classmethod
    def ones(cls, m: int) -> SiteWeights:
        """Weights of m sites before any repair."""
        return cls(w_mult=np.ones(m), kp_factor=np.ones(m), guarded=np.zeros(m, dtype=bool),
                   moved=np.zeros(m), kappa_seen=np.zeros(m))

    def keep_only(self, keep: np.ndarray) -> None:
        """Drop the sites where keep (m,) is False."""
        self.w_mult, self.kp_factor, self.moved = (self.w_mult[keep], self.kp_factor[keep],
                                                   self.moved[keep])
        self.guarded, self.kappa_seen = self.guarded[keep], self.kappa_seen[keep]
