"""Plans against the taut-string bound (bench.lower_bound): the scenario files' targets, and
seeded random routes the planner was never tuned on."""

from __future__ import annotations

import re
import statistics

import numpy as np
import pytest

from bench import lower_bound, quality

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _needs_shared(shared_data):
    """Every test here plans on ../shared/data (scenario files and ROS maps)."""


def test_bang_coast_bang_against_hand_cases():
    # 10 m at 1 m/s, a = 0.5, rest to rest: 2 s up and down (2 m), 8 m coasting
    assert lower_bound.bang_coast_bang(10.0, 1.0, 0.5, 0.0, 0.0) == pytest.approx(12.0)
    # 1 m is too short to reach v_max: a triangle peaking at sqrt(a L) = 0.707 m/s
    assert lower_bound.bang_coast_bang(1.0, 1.0, 0.5, 0.0, 0.0) == pytest.approx(
        2 * np.sqrt(1.0 / 0.5))
    assert lower_bound.bang_coast_bang(3.0, 1.5, None, 0.0, 0.0) == pytest.approx(2.0)


def test_taut_route_on_an_open_floor_is_the_straight_line():
    free = np.zeros((40, 60), dtype=bool)
    taut = lower_bound.taut_route(free, [(2, 3), (30, 50)], 0.1, (0.0, 0.0))
    assert taut.length == pytest.approx(0.1 * np.hypot(28, 47), rel=1e-12)
    assert taut.turning == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", quality.SCENARIOS)
def test_scenario_meets_its_duration_target(name):
    q = quality.scenario_quality(name)
    assert q.ratio <= quality.TARGETS[name], f"{name}: {q}"


@pytest.mark.parametrize("name", quality.SCENARIOS)
def test_scenario_meets_its_turning_target(name):
    q = quality.scenario_quality(name)
    assert q.turning <= q.turning_budget, f"{name}: {q}"


def test_random_routes_median_and_named_refusals():
    # random_quality catches the library's errors only: any other exception fails this test
    measured, refused = quality.random_quality(24, seed=11)
    assert len(measured) + len(refused) == 24
    ratios = [q.ratio for q in measured]
    assert statistics.median(ratios) <= 1.3, sorted(ratios)
    assert all(r >= 1.0 - 1e-6 for r in ratios), "nothing beats the bound"
    for line in refused:  # refusals are the library's own, and say where
        assert re.search(r"\(-?\d+\.\d+, -?\d+\.\d+\)", line), line
    assert len(refused) <= 2, refused
