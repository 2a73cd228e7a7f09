"""The paper's built-in references: Test 1's figure-eight and Test 2's N-shaped trajectory.

Test 1 (docs/paper.md, "The paper's simulation tests"): v_r = 1 m/s and
omega_r(t) = 1.218 cos(0.24 t) / (11.446 sin^2(0.24 t) + 1), from (0, 0, 0). That omega_r is
the derivative of theta_r(t) = 1.5 atan(3.383 sin(0.24 t)) to the printed digits
(1.5 * 3.383 * 0.24 = 1.21788, 3.383^2 = 11.4447), so this module uses the closed form for
theta_r and its exact derivative for omega_r (the trajectory is then self-consistent), and
integrates x_r = int cos theta_r, y_r = int sin theta_r by 5-point Gauss-Legendre quadrature
on every sample interval (error far below 1e-12 m at dt = 0.01 s). theta_r has period
T = 2 pi / 0.24 = 26.18 s and the curve closes after one period.

Test 2: the planner's plan of the paper's Section II-D example
(``trackplan.planner.examples.paper_n_shape``), imported lazily: ``trackplan.control`` knows
nothing else of the planner but the Trajectory type and the errors.
"""

from __future__ import annotations

import math

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

TEST1_AMPLITUDE = 1.5  # theta_r = A atan(B sin(W t))
TEST1_B = 3.383
TEST1_W = 0.24  # rad/s
TEST1_SPEED = 1.0  # m/s
TEST1_PERIOD = 2 * math.pi / TEST1_W  # s, 26.18
TEST1_RUN = 60.0  # s, the length of the paper's Test 1 simulation
BUILTIN = ("paper_test1", "paper_test2")

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(5)


def test1_heading(t):
    """theta_r(t) = 1.5 atan(3.383 sin(0.24 t)), rad (continuous)."""
    return TEST1_AMPLITUDE * np.arctan(TEST1_B * np.sin(TEST1_W * np.asarray(t, dtype=float)))


def test1_turn_rate(t):
    """omega_r(t) = d theta_r / dt, rad/s; equals the paper's printed formula to 4 digits."""
    s = np.sin(TEST1_W * np.asarray(t, dtype=float))
    c = np.cos(TEST1_W * np.asarray(t, dtype=float))
    return TEST1_AMPLITUDE * TEST1_B * TEST1_W * c / (1.0 + TEST1_B**2 * s * s)


def sample_times(duration: float, dt: float) -> np.ndarray:
    """0, dt, 2 dt, ... below ``duration``, plus ``duration`` itself."""
    n = int(math.floor(duration / dt + 1e-9))
    t = dt * np.arange(n + 1)
    if duration - t[-1] > 1e-9 * max(duration, 1.0):
        t = np.append(t, duration)
    else:
        t[-1] = duration
    return t


def paper_test1(duration: float = TEST1_PERIOD, dt: float = 0.01) -> Trajectory:
    """The paper's Test 1 reference sampled every ``dt`` s over ``duration`` s (default one
    period, 26.18 s), starting at (0, 0, 0)."""
    for name, value in (("duration", duration), ("dt", dt)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise InvalidInput(f"{name} must be finite and > 0, got {value!r}", field=name)
    if duration / dt > 10_000_000:
        raise InvalidInput(f"duration / dt = {duration / dt:.0f} samples is too many",
                           field="duration")
    t = sample_times(float(duration), float(dt))
    h = np.diff(t)
    nodes = t[:-1, None] + 0.5 * h[:, None] * (_GAUSS_NODES[None, :] + 1.0)
    th_nodes = test1_heading(nodes)
    dx = 0.5 * h * (np.cos(th_nodes) @ _GAUSS_WEIGHTS) * TEST1_SPEED
    dy = 0.5 * h * (np.sin(th_nodes) @ _GAUSS_WEIGHTS) * TEST1_SPEED
    x = np.concatenate(([0.0], np.cumsum(dx)))
    y = np.concatenate(([0.0], np.cumsum(dy)))
    omega = test1_turn_rate(t)
    v = np.full_like(t, TEST1_SPEED)
    return Trajectory(t=t, x=x, y=y, theta=test1_heading(t), v=v, omega=omega,
                      kappa=omega / TEST1_SPEED, s=TEST1_SPEED * t)


def paper_test2() -> Trajectory:
    """The N-shaped trajectory the planner makes for the paper's Section II-D example."""
    from trackplan import planner
    from trackplan.planner.examples import paper_n_shape

    return planner.plan(paper_n_shape()).trajectory


def builtin(name: str, *, duration: float | None = None) -> Trajectory:
    """A built-in reference by name: "paper_test1" or "paper_test2".

    "paper_test1" lasts ``duration`` s, default 60 s, the paper's Test 1 run (the figure-eight
    is an analytic function of time, so the reference repeats its laps rather than ending
    after one period and holding); at least one period. "paper_test2" is the planned
    trajectory and ignores ``duration``.
    """
    if name == "paper_test1":
        wanted = TEST1_RUN if duration is None else float(duration)
        return paper_test1(duration=max(wanted, TEST1_PERIOD))
    if name == "paper_test2":
        return paper_test2()
    raise InvalidInput(
        f"reference must be one of {', '.join(BUILTIN)}, got {name!r}", field="reference"
    )
