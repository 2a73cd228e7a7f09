"""The timing stage on the scenario files: the limits hold in the samples (between the timing
nodes too), the durations agree with TOPP-RA on the returned geometry, and the samples replay
without a drift warning at the default sample_dt."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from trackplan.app import schemas
from trackplan.planner import plan, timing

pytestmark = pytest.mark.slow

# (scenario file, robot overrides): synthetic_warehouse also with alpha_max 1.0 (the data
# README's alpha variant)
CASES = [
    ("n_shape", {}),
    ("nav2_depot", {}),
    ("aws_small_warehouse", {}),
    ("nav2_warehouse", {}),
    ("synthetic_warehouse", {}),
    ("synthetic_warehouse", {"alpha_max": 1.0}),
]
# Relative tolerance of the limits on the samples (the limits hold between constraint points
# to second order, and finite differences over 0.01 s average them).
SAMPLE_RTOL = 1e-3
# TOPP-RA on theta(s) of the samples, 6000 grid points, enforces the limits at its grid points
# only; the NLP keeps them everywhere and may be this much slower.
TOPPRA_RTOL = 2e-3
_PLANS: dict = {}


def scenario_problem(shared_data, name: str, robot: dict, **options):
    body = json.loads((shared_data / "scenarios" / f"{name}.json").read_text())
    body["robot"].update(robot)
    body.setdefault("options", {}).update(options)
    return schemas.to_problem(schemas.PlanRequest.model_validate(body))


def planned(shared_data, name: str, robot: dict, **options):
    key = (name, tuple(sorted(robot.items())), tuple(sorted(options.items())))
    if key not in _PLANS:
        problem = scenario_problem(shared_data, name, robot, **options)
        _PLANS[key] = (problem, plan(problem))
    return _PLANS[key]


@pytest.mark.parametrize(("name", "robot"), CASES)
def test_limits_hold_in_the_samples(shared_data, name, robot):
    problem, result = planned(shared_data, name, robot, sample_dt=0.01)
    traj, limits = result.trajectory, result.report.limits
    omega_max = limits["omega_max"]
    assert np.max(np.abs(traj.omega)) <= omega_max * (1 + SAMPLE_RTOL)
    assert np.max(traj.v) <= limits["v_max"] * (1 + SAMPLE_RTOL)
    dt = np.diff(traj.t)
    a = np.diff(traj.v) / dt
    alpha = np.diff(traj.omega) / dt
    if limits["a_max"] is not None:
        assert np.max(np.abs(a)) <= limits["a_max"] * (1 + SAMPLE_RTOL)
    if limits["alpha_max"] is not None:
        assert np.max(np.abs(alpha)) <= limits["alpha_max"] * (1 + SAMPLE_RTOL)
    peaks = result.report.peaks
    assert peaks is not None
    if limits["a_max"] is not None:
        assert peaks.a <= limits["a_max"] * (1 + 1e-6)
    if limits["alpha_max"] is not None:  # at every constraint point, to their tolerance
        assert peaks.alpha <= limits["alpha_max"] * (1 + timing.constraints.ALPHA_RTOL)


@pytest.mark.parametrize(("name", "robot"), CASES)
def test_duration_agrees_with_toppra(shared_data, name, robot):
    pytest.importorskip("toppra")
    from bench.toppra_ref import legs_duration

    _, result = planned(shared_data, name, robot)
    report = result.report
    ref = legs_duration(result.trajectory, timing.TimingLimits(**report.limits))
    assert report.duration <= ref * (1 + TOPPRA_RTOL), (report.duration, ref)
    # the samples keep the limits everywhere, TOPP-RA at its grid points: not much faster
    assert report.duration >= ref * (1 - TOPPRA_RTOL)


_UNBOUNDED = {"a_max": None, "alpha_max": None}


@pytest.mark.parametrize(("name", "robot"), [
    *CASES, *[(name, _UNBOUNDED) for name in (
        "n_shape", "synthetic_warehouse", "nav2_depot", "aws_small_warehouse",
        "nav2_warehouse")]])
def test_no_drift_warning_at_the_default_sample_dt(shared_data, name, robot):
    if robot.get("a_max", 0) is None:
        _, result = planned(shared_data, name, robot, start_speed=None, end_speed=None)
    else:
        _, result = planned(shared_data, name, robot)
    assert not [w for w in result.report.warnings if "drifts" in w]


def test_jerk_limit_on_a_scenario(shared_data):
    problem, result = planned(shared_data, "nav2_depot", {"jerk_max": 1.0}, sample_dt=0.01)
    assert result.report.timing.method == "nlp"
    assert result.report.peaks.jerk <= timing.nlp.JERK_MODEL_FACTOR * (1 + 1e-6)
    # on the samples, as the change of 0.1 s average accelerations
    traj = result.trajectory
    t = np.arange(0.0, traj.duration - 0.2, 0.01)
    v = np.interp(t, traj.t, traj.v)
    v_next = np.interp(t + 0.1, traj.t, traj.v)
    abar = (v_next - v) / 0.1
    step = 10  # 0.1 s
    jerk = (abar[step:] - abar[:-step]) / 0.1
    assert np.max(np.abs(jerk)) <= 1.0 * (1 + SAMPLE_RTOL)
    _, free = planned(shared_data, "nav2_depot", {}, sample_dt=0.01)
    assert result.report.duration >= free.report.duration


def test_closed_form_reports_the_nlp_too(shared_data):
    problem = scenario_problem(shared_data, "aws_small_warehouse", {})
    problem = replace(problem, options=replace(problem.options, timing="closed_form"))
    result = plan(problem)
    timing_report = result.report.timing
    assert timing_report.method == "closed_form"
    assert timing_report.nlp_duration is not None
    assert timing_report.max_relative_dt_deviation is not None
    assert any("robot.alpha_max" in w and "closed_form" in w for w in result.report.warnings)
