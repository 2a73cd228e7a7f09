"""The PNG pictures: they are written, and a missing matplotlib is explained."""

import sys

import numpy as np
import pytest
from PIL import Image

from trackplan.app.plot import MISSING_MATPLOTLIB, PlottingUnavailable, plot_plan, plot_simulation
from trackplan.control.references import paper_test1
from trackplan.control.simulate import SimRobot, simulate
from trackplan.planner.maps import OccupancyGrid
from trackplan.planner.problem import (
    KeyPointResult,
    Plan,
    PlanReport,
    Point,
    Pose,
    Problem,
    RobotLimits,
    TimingReport,
)
from trackplan.planner.trajectory import Trajectory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def small_plan(yaw=0.0):
    occupied = np.zeros((40, 60), dtype=bool)
    occupied[10:30, 25:30] = True
    grid = OccupancyGrid(occupied=occupied, resolution=0.05, origin=(1.0, -0.5, yaw))
    t = np.linspace(0.0, 3.0, 61)
    x = 1.2 + 0.8 * t
    y = -0.3 + 0.5 * np.sin(t)
    theta = np.arctan2(0.5 * np.cos(t), 0.8 * np.ones_like(t))
    v = np.hypot(0.8, 0.5 * np.cos(t))
    omega = np.gradient(theta, t)
    traj = Trajectory(t=t, x=x, y=y, theta=theta, v=v, omega=omega, kappa=omega / v,
                      s=np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y))))))
    problem = Problem(grid=grid, start=Pose(1.2, -0.3), goal=Pose(x[-1], y[-1]),
                      key_points=(Point(2.0, 0.1), Point(3.0, 0.0)),
                      robot=RobotLimits(v_min=0.1, v_max=1.0, omega_max=0.785, a_max=None,
                                        alpha_max=None))
    timing = TimingReport("nlp", "Solve_Succeeded", 10, 100, 0.01, 3.1, 3.0, 0.02)
    report = PlanReport(length=float(traj.s[-1]), duration=3.0, max_abs_kappa=1.0,
                        kappa_max=7.85, timing=timing, stage_times={"total": 0.1},
                        warnings=())
    plan = Plan(trajectory=traj, grid_path=np.column_stack([x, y + 0.02]),
                smoothed=np.column_stack([x, y]),
                key_points=(KeyPointResult(2.0, 0.1, "passed", 0.0),
                            KeyPointResult(3.0, 0.0, "removed", 0.12)),
                report=report)
    return problem, plan


def assert_png(path, min_size=(600, 400)):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    with Image.open(path) as im:
        assert im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        # not a blank canvas: the picture has many colours
        assert len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 50


@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_plot_plan_writes_a_png(tmp_path, yaw):
    problem, plan = small_plan(yaw)
    out = plot_plan(problem, plan, tmp_path / "plan.png")
    assert out == tmp_path / "plan.png"
    assert_png(out)


def test_plot_simulation_writes_a_png(tmp_path):
    ref = paper_test1(duration=10.0, dt=0.05)
    result = simulate(ref, robot=SimRobot(0.5, 1.5, 5.0), initial_pose=(-1.0, -0.5, 2.0))
    out = plot_simulation(ref, result, tmp_path / "sim.png")
    assert_png(out)


@pytest.mark.parametrize("draw", ["plan", "simulation"])
def test_missing_matplotlib_is_explained(tmp_path, monkeypatch, draw):
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    with pytest.raises(PlottingUnavailable) as info:
        if draw == "plan":
            plot_plan(*small_plan(), tmp_path / "x.png")
        else:
            ref = paper_test1(duration=2.0, dt=0.1)
            plot_simulation(ref, simulate(ref, robot=SimRobot(0.5, 1.5, 5.0)), tmp_path / "x.png")
    assert str(info.value) == "plotting needs matplotlib: pip install 'trackplan[plot]'"
    assert str(info.value) == MISSING_MATPLOTLIB
    assert isinstance(info.value, RuntimeError)
    assert not (tmp_path / "x.png").exists()


def test_rates_are_finite_differences_at_midpoints():
    from trackplan.app.plot import rates

    t = np.array([0.0, 0.5, 1.0, 2.0])
    mid, d = rates(t, np.array([0.0, 1.0, 1.5, 1.5]))
    assert mid.tolist() == [0.25, 0.75, 1.5] and d.tolist() == [2.0, 1.0, 0.0]
    mid, d = rates(np.array([0.0, 1.0, 1.0, 2.0]), np.array([0.0, 1.0, 5.0, 7.0]))
    assert mid.tolist() == [0.5, 1.5] and d.tolist() == [1.0, 2.0]  # a repeated t is skipped


def test_plot_plan_has_a_and_alpha_panels_and_the_legend_outside_the_map():
    import dataclasses

    from trackplan.app.plot import plan_figure, rates

    problem, plan = small_plan()
    problem = dataclasses.replace(
        problem, robot=RobotLimits(v_min=0.1, v_max=1.0, omega_max=0.785, a_max=0.5,
                                   alpha_max=1.0))
    fig = plan_figure(problem, plan)
    fig.canvas.draw()
    map_ax, *charts = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert [ax.get_ylabel() for ax in charts] == [
        "v (m/s)", "omega (rad/s)", "kappa (1/m)", "a (m/s^2)", "alpha (rad/s^2)"]
    traj = plan.trajectory
    for ax, values in ((charts[3], traj.v), (charts[4], traj.omega)):
        t_mid, expected = rates(traj.t, values)
        x, y = ax.lines[0].get_data()
        assert np.allclose(x, t_mid) and np.allclose(y, expected)
    # the limits are dotted: +-a_max, +-alpha_max
    assert sorted(line.get_ydata()[0] for line in charts[3].lines[1:]) == [-0.5, 0.5]
    assert sorted(line.get_ydata()[0] for line in charts[4].lines[1:]) == [-1.0, 1.0]
    legend = map_ax.get_legend()
    labels = [text.get_text() for text in legend.get_texts()]
    assert {"start", "goal", "smoothed path", "key point, passed", "key point, removed"} <= set(
        labels)
    renderer = fig.canvas.get_renderer()
    box, frame = legend.get_window_extent(renderer), map_ax.get_window_extent(renderer)
    assert box.y1 <= frame.y0, "the legend lies below the map, outside it"
    label = map_ax.xaxis.label.get_window_extent(renderer)
    top = max(t.get_window_extent(renderer).y1 for t in legend.get_texts())
    assert top <= label.y0, "and below its x label"
    width, height = fig.canvas.get_width_height()
    assert box.y0 >= 0 and box.x0 >= 0 and box.x1 <= width, "and inside the picture"


def test_plot_plan_draws_the_footprint_along_the_path_and_the_turns_in_place():
    import dataclasses
    import math

    from trackplan.app.plot import FOOTPRINT_POSES, plan_figure

    problem, plan = small_plan()
    # drive 1 s along x, turn on the spot by 1 rad in 2 s, drive 1 s along the new heading
    t = np.arange(0.0, 4.0 + 1e-9, 0.05)
    v = np.where((t > 1.0) & (t < 3.0), 0.0, 0.4)
    omega = np.where((t > 1.0) & (t < 3.0), 0.5, 0.0)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * 0.05)])
    x = 1.2 + np.concatenate([[0.0], np.cumsum(v[1:] * np.cos(theta[1:]) * 0.05)])
    y = -0.3 + np.concatenate([[0.0], np.cumsum(v[1:] * np.sin(theta[1:]) * 0.05)])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    traj = Trajectory(t=t, x=x, y=y, theta=theta, v=v, omega=omega,
                      kappa=np.divide(omega, v, out=np.zeros_like(v), where=v != 0), s=s)
    agv = [(0.3, 0.2), (-0.3, 0.2), (-0.3, -0.2), (0.3, -0.2)]
    problem = dataclasses.replace(problem, robot=RobotLimits(
        v_min=0.1, v_max=1.0, omega_max=0.785, footprint=agv))
    plan = dataclasses.replace(plan, trajectory=traj)
    fig = plan_figure(problem, plan)
    fig.canvas.draw()
    map_ax = fig.axes[0]
    outlines = [p for p in map_ax.patches if p.get_gid() == "footprint"]
    assert len(outlines) == FOOTPRINT_POSES
    # each outline is the rectangle moved to a sample's pose (the transform done here), at
    # times evenly spaced to within a sample
    body = np.array(agv)
    matched = []
    for patch in outlines:
        xy = patch.get_xy()[:4]
        for i in range(len(t)):
            c, sn = math.cos(theta[i]), math.sin(theta[i])
            world = np.column_stack([x[i] + c * body[:, 0] - sn * body[:, 1],
                                     y[i] + sn * body[:, 0] + c * body[:, 1]])
            if np.allclose(xy, world, atol=1e-9):
                matched.append(t[i])
                break
        else:
            raise AssertionError(f"an outline at no sample's pose: {xy.tolist()}")
    matched = np.sort(matched)
    assert matched[0] == 0.0 and matched[-1] == t[-1]
    assert np.all(np.abs(np.diff(matched) - t[-1] / (FOOTPRINT_POSES - 1)) <= 0.05 + 1e-9)
    # the turning marks sit exactly on the samples with v = 0 and omega != 0
    (marks,) = [line for line in map_ax.lines if line.get_gid() == "turning"]
    mx, my = marks.get_data()
    turning = (v == 0) & (omega != 0)
    np.testing.assert_array_equal(mx, x[turning])
    np.testing.assert_array_equal(my, y[turning])
    labels = [text.get_text() for text in map_ax.get_legend().get_texts()]
    assert "turning on the spot" in labels
    assert any(label.startswith("robot outline") for label in labels)
    # the a and alpha panels follow the turn: alpha jumps where it starts
    charts = [ax for ax in fig.axes[1:] if ax.get_label() != "<colorbar>"]
    assert [ax.get_ylabel() for ax in charts][-2:] == ["a (m/s^2)", "alpha (rad/s^2)"]
