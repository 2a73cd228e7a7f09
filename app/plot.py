"""PNG pictures of a plan and of a simulation (``trackplan plan|simulate --plot FILE.png``).

matplotlib is an optional extra (``pip install 'trackplan[plot]'``): it is imported inside the
functions, and :class:`PlottingUnavailable` says how to install it when it is missing. The
figures are drawn on matplotlib's Agg canvas directly (no pyplot), so nothing here touches
global backend state or needs a display.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.control.simulate import SimResult
    from trackplan.planner.problem import Plan, Problem
    from trackplan.planner.trajectory import Trajectory

MISSING_MATPLOTLIB = "plotting needs matplotlib: pip install 'trackplan[plot]'"


class PlottingUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _figure(width: float, height: float) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlottingUnavailable(MISSING_MATPLOTLIB) from exc
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, format="png")
    return path


def _draw_map(ax: Any, grid: Any) -> None:
    """The occupancy grid in world coordinates: occupied black, unknown grey, free white."""
    from matplotlib.transforms import Affine2D

    occupied = np.asarray(grid.occupied, dtype=bool)
    unknown = getattr(grid, "unknown", None)
    image = np.where(occupied, 0.0, 1.0)
    if unknown is not None:
        image = np.where(np.asarray(unknown, dtype=bool) & ~occupied, 0.6, image)
    rows, cols = occupied.shape
    res = float(grid.resolution)
    x0, y0, yaw = (float(v) for v in grid.origin)
    # row 0 is the lowest y (docs/architecture.md), hence origin="lower"; the image is drawn in the
    # grid frame and rotated by the origin's yaw about the lower-left corner
    im = ax.imshow(image, origin="lower", cmap="gray", vmin=0.0, vmax=1.0,
                   extent=(x0, x0 + cols * res, y0, y0 + rows * res), interpolation="nearest")
    if yaw != 0.0:
        im.set_transform(Affine2D().rotate_around(x0, y0, yaw) + ax.transData)
        corners = np.array([[0, 0], [cols, 0], [cols, rows], [0, rows]]) * res
        c, s = math.cos(yaw), math.sin(yaw)
        wx = x0 + c * corners[:, 0] - s * corners[:, 1]
        wy = y0 + s * corners[:, 0] + c * corners[:, 1]
        ax.set_xlim(wx.min(), wx.max())
        ax.set_ylim(wy.min(), wy.max())


def _time_series(ax: Any, t: np.ndarray, series: list[tuple[np.ndarray, str, dict]],
                 ylabel: str, limits: tuple[float, ...] = ()) -> None:
    for values, label, style in series:
        ax.plot(t, values, label=label, **style)
    for value in limits:
        ax.axhline(value, color="0.5", linestyle=":", linewidth=1)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if len(series) > 1:
        ax.legend(loc="best", fontsize="small")


def rates(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite differences of ``values`` over ``t``: (the midpoints of consecutive samples,
    d values / dt between them); equal times (none in a trajectory) are skipped."""
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    dt = np.diff(t)
    keep = dt > 0
    mid = (t[:-1] + t[1:])[keep] / 2.0
    return mid, np.diff(values)[keep] / dt[keep]


#: The map's legend sits below it (outside: it never hides the path), in this many columns.
LEGEND_COLUMNS = 3
#: The robot's outline is drawn at this many poses evenly spaced in time (ends included).
FOOTPRINT_POSES = 12


def outline(robot: Any, x: float, y: float, theta: float) -> np.ndarray | None:
    """The robot's outline (k, 2) in the world at pose (x m, y m, theta rad): its
    ``footprint`` polygon moved there, or a 48-gon of its ``radius``; None for a point robot."""
    footprint = getattr(robot, "footprint", None)
    if footprint is not None:
        return footprint.at(x, y, theta)
    radius = float(getattr(robot, "radius", 0.0) or 0.0)
    if radius <= 0:
        return None
    a = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
    return np.column_stack([x + radius * np.cos(a), y + radius * np.sin(a)])


def footprint_indices(t: np.ndarray, count: int = FOOTPRINT_POSES) -> np.ndarray:
    """Indices of the samples nearest ``count`` times evenly spaced from the first sample's
    to the last's (each once)."""
    t = np.asarray(t, dtype=float)
    marks = np.linspace(t[0], t[-1], max(2, count))
    idx = np.clip(np.searchsorted(t, marks), 0, t.size - 1)
    return np.unique(idx)


def _draw_robot(ax: Any, problem: Any, traj: Any) -> None:
    """The robot's outline at even times along the trajectory and the samples where it turns
    on the spot (``control.motion.sample_motion``: v = 0, omega != 0)."""
    from matplotlib.patches import Polygon

    from trackplan.control.motion import TURN, sample_motion

    label = f"robot outline, every {traj.duration / max(1, FOOTPRINT_POSES - 1):.1f} s"
    for i in footprint_indices(traj.t):
        shape = outline(problem.robot, float(traj.x[i]), float(traj.y[i]), float(traj.theta[i]))
        if shape is None:
            return
        ax.add_patch(Polygon(shape, closed=True, fill=False, edgecolor="tab:purple",
                             linewidth=0.8, alpha=0.8, zorder=3.5, label=label,
                             gid="footprint"))
        label = "_nolegend_"
    turning = np.flatnonzero(sample_motion(traj) == TURN)
    if turning.size:
        ax.plot(traj.x[turning], traj.y[turning], linestyle="none", marker="D", markersize=7,
                markerfacecolor="none", markeredgecolor="tab:red", zorder=4.5,
                label="turning on the spot", gid="turning")


def plan_figure(problem: Problem, plan: Plan) -> Any:
    """The figure of :func:`plot_plan` (matplotlib ``Figure``): the map axes first, then v,
    omega, kappa, a and alpha against t."""
    fig = _figure(14, 9)
    grid_spec = fig.add_gridspec(5, 2, width_ratios=(1.3, 1))
    ax = fig.add_subplot(grid_spec[:, 0])
    _draw_map(ax, problem.grid)
    traj = plan.trajectory
    gp = np.asarray(plan.grid_path, dtype=float).reshape(-1, 2)
    sm = np.asarray(plan.smoothed, dtype=float).reshape(-1, 2)
    ax.plot(gp[:, 0], gp[:, 1], color="tab:orange", linewidth=1, alpha=0.8,
            label="grid path (A*)")
    ax.plot(sm[:, 0], sm[:, 1], color="tab:blue", linewidth=1.5, label="smoothed path")
    sc = ax.scatter(traj.x, traj.y, c=traj.v, s=6, cmap="viridis", zorder=3,
                    label="trajectory samples")
    fig.colorbar(sc, ax=ax, shrink=0.6, label="v (m/s)")
    _draw_robot(ax, problem, traj)
    for status, marker, color in (("passed", "o", "green"), ("removed", "x", "red")):
        points = [k for k in plan.key_points if k.status == status]
        if not points:
            continue
        ax.plot([k.x for k in points], [k.y for k in points], marker=marker, color=color,
                markersize=9, markerfacecolor="none" if status == "passed" else None,
                zorder=4, linestyle="none", label=f"key point, {status}")
    for k in plan.key_points:
        ax.annotate(f"{k.status} ({k.deviation:.3f} m)", (k.x, k.y), fontsize=7,
                    textcoords="offset points", xytext=(6, 6))
    ax.plot(problem.start.x, problem.start.y, "s", color="black", label="start")
    ax.plot(problem.goal.x, problem.goal.y, "*", color="black", markersize=11, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    # Outside the map, below its x label: a legend inside would hide part of the path.
    # (borderaxespad is in font sizes: 3.5 clears the tick labels and the x label.)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=3.5,
              ncol=LEGEND_COLUMNS, fontsize="small", frameon=False)
    r = plan.report
    ax.set_title(f"length {r.length:.2f} m, duration {r.duration:.2f} s, "
                 f"max |kappa| {r.max_abs_kappa:.2f} / {r.kappa_max:.2f} 1/m")

    robot = problem.robot
    a_max = getattr(robot, "a_max", None)
    alpha_max = getattr(robot, "alpha_max", None)
    t_a, a = rates(traj.t, traj.v)
    t_alpha, alpha = rates(traj.t, traj.omega)
    axes = [fig.add_subplot(grid_spec[i, 1]) for i in range(5)]
    for above, below in zip(axes[1:], axes[:-1], strict=True):
        above.sharex(below)
    _time_series(axes[0], traj.t, [(traj.v, "v", {})], "v (m/s)", (robot.v_min, robot.v_max))
    _time_series(axes[1], traj.t, [(traj.omega, "omega", {})], "omega (rad/s)",
                 (-robot.omega_max, robot.omega_max))
    _time_series(axes[2], traj.t, [(traj.kappa, "kappa", {})], "kappa (1/m)",
                 (-robot.kappa_max, robot.kappa_max))
    _time_series(axes[3], t_a, [(a, "a", {"color": "tab:purple"})], "a (m/s^2)",
                 () if a_max is None else (-a_max, a_max))
    _time_series(axes[4], t_alpha, [(alpha, "alpha", {"color": "tab:brown"})],
                 "alpha (rad/s^2)", () if alpha_max is None else (-alpha_max, alpha_max))
    axes[4].set_xlabel("t (s)")
    return fig


def plot_plan(problem: Problem, plan: Plan, path: str | Path) -> Path:
    """Write a PNG of ``plan``: the map with the grid path, the smoothed path, the key points
    (passed: green, removed: red), the trajectory coloured by v, the robot's outline (its
    footprint, or its radius) at FOOTPRINT_POSES even times, the samples where it turns on the
    spot, and a legend below the map;
    and v, omega, kappa, a and alpha over t (a and alpha by finite differences of the
    samples, at the midpoints) with the robot's limits dotted (a_max, alpha_max when set).
    Returns the path written; raises PlottingUnavailable without matplotlib."""
    return _save(plan_figure(problem, plan), path)


def plot_simulation(reference: Trajectory, result: SimResult, path: str | Path) -> Path:
    """Write a PNG of a simulation: the reference and the robot's paths; the commanded v and
    omega against the reference's; the position error over time (log scale, with the 0.05 m
    settling threshold). Returns the path written; raises PlottingUnavailable without
    matplotlib."""
    fig = _figure(13, 7)
    grid_spec = fig.add_gridspec(3, 2, width_ratios=(1.1, 1))
    ax = fig.add_subplot(grid_spec[:, 0])
    ax.plot(reference.x, reference.y, color="tab:blue", linewidth=2, alpha=0.6,
            label="reference")
    ax.plot(result.x, result.y, color="tab:red", linewidth=1, label="robot")
    ax.plot(result.x[0], result.y[0], "o", color="tab:red", label="robot start")
    ax.plot(reference.x[0], reference.y[0], "s", color="tab:blue", label="reference start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    m = result.metrics
    settle = "never" if m.settling_time is None else f"{m.settling_time:.2f} s"
    ax.set_title(f"rms {m.rms_error:.3g} m, max {m.max_error:.3g} m, final "
                 f"{m.final_error:.3g} m, settled {settle}", fontsize="medium")

    t = result.t
    axes = [fig.add_subplot(grid_spec[i, 1]) for i in range(3)]
    ref_style = {"color": "tab:blue", "alpha": 0.7}
    cmd_style = {"color": "tab:red", "linewidth": 1}
    _time_series(axes[0], t, [(result.v_ref, "reference", ref_style),
                              (result.v, "commanded", cmd_style)], "v (m/s)")
    _time_series(axes[1], t, [(result.omega_ref, "reference", ref_style),
                              (result.omega, "commanded", cmd_style)], "omega (rad/s)")
    # floor at 1 nm so a zero initial error does not stretch the log axis to rounding noise
    error = np.maximum(np.asarray(result.error, dtype=float), 1e-9)
    axes[2].semilogy(t, error, color="tab:red", linewidth=1)
    axes[2].axhline(0.05, color="0.5", linestyle=":", linewidth=1)
    axes[2].set_ylabel("position error (m)")
    axes[2].set_xlabel("t (s)")
    axes[2].grid(True, alpha=0.3)
    return _save(fig, path)
