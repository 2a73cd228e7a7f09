"""The unicycle (differential-drive) model: integration and wheel-speed conversion.

State (x, y, theta): position in m, heading in rad, CCW from +x, continuous (never wrapped:
docs/paper.md, note 9). Inputs (v, omega): forward speed m/s, turn rate rad/s (docs/paper.md,
eq. (9)).

Two integrators of one step with constant inputs:
- :func:`step` integrates the circular arc exactly (constant v and omega trace an arc of
  radius v / omega), written with sinc so it is exact and stable as omega -> 0;
- :func:`step_rk4` is classical Runge-Kutta, kept as the independent alternative the tests
  compare against (fourth-order, so it differs from the exact arc by O(dt^5) per step).

Differential drive: the wheel angular speeds (rad/s) for wheel radius r (m) and track width
b (m, distance between the wheels' contact points) are
w_right = (v + omega b / 2) / r,  w_left = (v - omega b / 2) / r.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Pose = tuple[float, float, float]


@njit(cache=True)
def arc_step(x: float, y: float, theta: float, v: float, omega: float, dt: float):
    """One exact-arc step (scalars); returns (x, y, theta) after ``dt`` s.

    The chord of an arc turning by dth = omega dt has length v dt sinc(dth / 2) and points
    along the mean heading theta + dth / 2.
    """
    half = 0.5 * omega * dt
    if abs(half) < 1e-4:
        # sin(h)/h by its series: error below h^4/120 < 1e-18
        sinc = 1.0 - half * half / 6.0
    else:
        sinc = math.sin(half) / half
    chord = v * dt * sinc
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + 2.0 * half


def step(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Advance ``pose`` (x m, y m, theta rad) by ``dt`` s with constant (v m/s, omega rad/s),
    integrating the circular arc exactly."""
    x, y, theta = pose
    return arc_step(float(x), float(y), float(theta), float(v), float(omega), float(dt))


def step_rk4(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Advance ``pose`` by ``dt`` s with constant (v, omega) by one classical RK4 step of
    eq. (9)."""
    x, y, theta = (float(p) for p in pose)

    def f(th: float) -> tuple[float, float, float]:
        return v * math.cos(th), v * math.sin(th), omega

    k1 = f(theta)
    k2 = f(theta + 0.5 * dt * k1[2])
    k3 = f(theta + 0.5 * dt * k2[2])
    k4 = f(theta + dt * k3[2])
    return (
        x + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
        y + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
        theta + dt / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
    )


def rollout(
    pose: Pose, v: np.ndarray, omega: np.ndarray, dt: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate piecewise-constant inputs from ``pose`` with exact arcs (vectorised).

    v, omega: (n,) inputs held over the n steps; dt: scalar or (n,) step lengths, s.
    Returns x, y, theta, each (n + 1,), starting with ``pose``.
    """
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    dt = np.broadcast_to(np.asarray(dt, dtype=float), v.shape)
    half = 0.5 * omega * dt
    theta = pose[2] + np.concatenate(([0.0], np.cumsum(2.0 * half)))
    chord = v * dt * np.sinc(half / np.pi)  # np.sinc(u) = sin(pi u) / (pi u)
    mid = theta[:-1] + half
    x = pose[0] + np.concatenate(([0.0], np.cumsum(chord * np.cos(mid))))
    y = pose[1] + np.concatenate(([0.0], np.cumsum(chord * np.sin(mid))))
    return x, y, theta


def wheel_speeds(v, omega, wheel_radius: float, track_width: float):
    """Wheel angular speeds (w_left, w_right) in rad/s for body velocities (v m/s, omega rad/s).

    Works on scalars or arrays; wheel_radius and track_width in m.
    """
    half_b = 0.5 * track_width
    return (v - omega * half_b) / wheel_radius, (v + omega * half_b) / wheel_radius


def body_velocity(w_left, w_right, wheel_radius: float, track_width: float):
    """Body velocities (v m/s, omega rad/s) for wheel angular speeds (rad/s); the inverse of
    :func:`wheel_speeds`."""
    return (
        0.5 * wheel_radius * (w_right + w_left),
        wheel_radius * (w_right - w_left) / track_width,
    )
