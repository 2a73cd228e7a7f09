"""The spatial velocity assignment: docs/paper.md, step 5, with the fixes of its notes 1 and 3.

Every point of the path gets the (v, omega) an ideal unicycle would use there, from the
curvature alone (no time yet):

- |kappa| <= kappa_min = omega_max / v_max: v = v_max, omega = kappa * v_max (note 3: the paper
  prints omega = kappa_min * v_max = omega_max, which contradicts eq. (1));
- kappa_min < |kappa| <= kappa_max = omega_max / v_min: v = omega_max / |kappa|,
  omega = sign(kappa) * omega_max.

Curvature is signed, left turns positive (note 1), so omega = kappa * v (eq. (1)) in both cases
and v is continuous in kappa. Curvature above kappa_max (eq. (2)) is the spline stage's job to
prevent; meeting it here is a caller error, :class:`CurvatureInfeasible`.
"""

from __future__ import annotations

import numpy as np

from trackplan.planner.errors import CurvatureInfeasible, InvalidInput

# Relative slack on kappa_max: curvature computed by the spline stage that sits on the limit
# may exceed it by rounding; such points get v = v_min (speed_limits clips to it).
KAPPA_MAX_RTOL = 1e-9


def check_speed_limits(v_min: float, v_max: float, omega_max: float) -> None:
    """InvalidInput naming the robot field unless 0 < v_min <= v_max and omega_max > 0."""
    for name, value in (("v_min", v_min), ("v_max", v_max), ("omega_max", omega_max)):
        if not (np.isfinite(value) and value > 0):
            raise InvalidInput(f"robot.{name} must be finite and > 0, got {value!r}",
                               field=f"robot.{name}")
    if v_max < v_min:
        raise InvalidInput(f"robot.v_max ({v_max}) must be >= robot.v_min ({v_min})",
                           field="robot.v_max")


def speed_limits(
    kappa_abs: np.ndarray,
    v_min: float,
    v_max: float,
    omega_max: float,
    *,
    s: np.ndarray | None = None,
) -> np.ndarray:
    """Largest speed at each point such that |kappa| v <= omega_max and v <= v_max (step 5).

    kappa_abs: np.ndarray (n,), 1/m, |kappa| (the sign is ignored).
    s: optional np.ndarray (n,), m, arc length of the points, only used to say where in the
        error message.
    Returns u: np.ndarray (n,), m/s, in [v_min, v_max]: v_max where |kappa| <= kappa_min,
    else omega_max / |kappa|.
    Raises CurvatureInfeasible where |kappa| > kappa_max = omega_max / v_min (eq. (2)).
    """
    check_speed_limits(v_min, v_max, omega_max)
    k = np.abs(np.asarray(kappa_abs, dtype=float))
    if not np.all(np.isfinite(k)):
        raise InvalidInput("curvature must be finite", field="kappa")
    kappa_max = omega_max / v_min
    over = k > kappa_max * (1.0 + KAPPA_MAX_RTOL)
    if np.any(over):
        i = int(np.argmax(k))
        where = f"at s = {float(np.asarray(s)[i]):.4f} m" if s is not None else f"at point {i}"
        raise CurvatureInfeasible(
            f"|kappa| = {k[i]:.6g} 1/m {where} exceeds kappa_max = omega_max / v_min = "
            f"{kappa_max:.6g} 1/m ({int(np.count_nonzero(over))} point(s) over the limit)"
        )
    with np.errstate(divide="ignore"):
        u = np.where(k * v_max <= omega_max, v_max, omega_max / np.maximum(k, 1e-300))
    # Only rounding (within KAPPA_MAX_RTOL) can push u below v_min.
    return np.clip(u, v_min, v_max)


def spatial_velocities(
    kappa: np.ndarray,
    v_min: float,
    v_max: float,
    omega_max: float,
    *,
    s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's spatial (v, omega) assignment (step 5, notes 1 and 3).

    kappa: np.ndarray (n,), 1/m, signed curvature (left turn positive).
    s: optional np.ndarray (n,), m, arc length, only for the error message.
    Returns (v, omega): np.ndarray (n,) each; v m/s in [v_min, v_max], omega = kappa * v rad/s
    (eq. (1)), so |omega| <= omega_max.
    Raises CurvatureInfeasible where |kappa| > kappa_max.
    """
    k = np.asarray(kappa, dtype=float)
    v = speed_limits(k, v_min, v_max, omega_max, s=s)
    return v, k * v
