"""Segment times of the paper's closed form, docs/paper.md eq. (8), and of arc length over speed.

Segment i is taken as a circular arc of curvature ``kappa_seg_i`` with initial heading
theta_i and chord (dx_i, dy_i), driven at the segment's mean speed vbar_i = (v_i + v_{i+1}) / 2
with omega_i = kappa_seg_i * vbar_i (docs/paper.md, note 5).
"""

from __future__ import annotations

import numpy as np

# Below this |kappa * chord| eq. (8)'s difference arcsin(.) - theta loses digits to
# cancellation (relative error ~ 1e-16 / |kappa chord|), so it is evaluated through the exact
# identity arcsin(p) - arcsin(q) = 2 atan((p - q) / (sqrt(1 - p^2) + sqrt(1 - q^2))), whose
# kappa -> 0 limit is the straight-segment time chord / (v cos theta).
_EQ8_SMALL_TURN = 1e-4


def _atan_over(z: np.ndarray) -> np.ndarray:
    """atan(z) / z, with its limit 1 at z = 0."""
    small = np.abs(z) < 1e-6
    zs = np.where(small, 1.0, z)
    return np.where(small, 1.0 - z * z / 3.0, np.arctan(zs) / zs)


def closed_form_segment_times(
    theta: np.ndarray,
    kappa_seg: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    vbar: np.ndarray,
) -> np.ndarray:
    """Segment times by eq. (8): dt = (arcsin(kappa dx + sin theta) - theta) / omega.

    theta: np.ndarray (N+1,) or (N,), rad, heading at each segment's start (any unwrapping).
    kappa_seg: np.ndarray (N,), 1/m, signed curvature of each segment's arc.
    dx, dy: np.ndarray (N,), m, the segment's chord.
    vbar: np.ndarray (N,), m/s > 0, the speed the segment is driven at; omega = kappa_seg * vbar.
    Returns dt: np.ndarray (N,), s.

    Eq. (8) is derived from x alone (eq. (7)), so in world axes it fails where the heading passes
    +-pi/2 on the segment (the arcsin argument leaves [-1, 1], or arcsin returns the wrong
    branch): docs/paper.md, note 5. It is therefore evaluated in each segment's chord frame (x along
    the chord, dx' = |chord|, theta' = theta - atan2(dy, dx)). A circular arc is symmetric
    about its chord, so theta' = -kappa L / 2 and the argument kappa dx' + sin theta' =
    sin(kappa L / 2) is in [-1, 1] for any heading and either turn direction; for arcs under
    180 degrees arcsin returns the end heading kappa L / 2 directly, and for longer ones
    (|theta'| > pi/2) the other branch sign(kappa) pi - arcsin(.) is taken. Rounding can push
    the argument of a segment that is not exactly an arc past +-1; it is clipped.
    omega = 0 (and |kappa chord| < 1e-4, where the literal form cancels) uses the identity
    described at ``_EQ8_SMALL_TURN``, whose limit is chord / (v cos theta').
    """
    kappa_seg = np.asarray(kappa_seg, dtype=float)
    n = kappa_seg.size
    theta = np.asarray(theta, dtype=float)[:n]
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    vbar = np.asarray(vbar, dtype=float)
    chord = np.hypot(dx, dy)
    th = np.angle(np.exp(1j * (theta - np.arctan2(dy, dx))))  # theta' in (-pi, pi]
    k = kappa_seg
    turn = k * chord
    arg = np.clip(turn + np.sin(th), -1.0, 1.0)
    cos_th = np.cos(th)

    # Eq. (8) as written, in the chord frame.
    end = np.where(cos_th >= 0.0, np.arcsin(arg), np.sign(k) * np.pi - np.arcsin(arg))
    omega = k * vbar
    literal = (np.abs(turn) >= _EQ8_SMALL_TURN) | (cos_th < 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_literal = (end - th) / omega

    # Small turn / straight: arcsin(arg) - th = 2 atan(turn / d), d = sqrt(1-arg^2) + cos th.
    d = np.sqrt(np.maximum(1.0 - arg * arg, 0.0)) + np.maximum(cos_th, 0.0)
    d = np.where(d > 0.0, d, 1.0)
    dt_small = 2.0 * chord * _atan_over(turn / d) / (d * vbar)
    return np.where(literal, dt_literal, dt_small)


def arc_segment_times(ds: np.ndarray, vbar: np.ndarray) -> np.ndarray:
    """Segment times as arc length over speed, ds / vbar, s (np.ndarray (N,)); the closed form
    eq. (8) is this for a circular arc (docs/paper.md, note 5)."""
    return np.asarray(ds, dtype=float) / np.asarray(vbar, dtype=float)

