"""The exception tree: every class crosses a process boundary intact (worker pools)."""

from __future__ import annotations

import pickle

import pytest

from trackplan.planner import errors

CASES = [
    errors.InvalidInput("robot.v_min must be > 0", field="robot.v_min"),
    errors.MapError("row 3 has 9 characters, expected 10", field="map.rows[3]"),
    errors.MapTooLarge("too many cells", cells=30_000_000, limit=25_000_000),
    errors.StartBlocked("start at (1.00, 2.00) is blocked", x=1.0, y=2.0, nearest_free=0.35,
                        field="start"),
    errors.GoalBlocked("goal outside", x=9.0, y=9.0, field="goal"),
    errors.KeyPointBlocked("key_points[2] blocked", index=2, x=3.0, y=4.0, nearest_free=None),
    errors.NoPath("no path from the start to the goal", leg=0),
    errors.PathCollision("too close at (1.0, 1.0)", x=1.0, y=1.0),
    errors.CurvatureInfeasible("kappa 12 > 7.85"),
    errors.SolverFailed("IPOPT failed", status="Infeasible_Problem_Detected"),
    errors.DeadlineExceeded("A* expansion budget of 1000 exhausted"),
]


@pytest.mark.parametrize("exc", CASES, ids=lambda e: type(e).__name__)
def test_errors_pickle_round_trip(exc):
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc)
    assert str(back) == str(exc)
    assert back.__dict__ == exc.__dict__
    assert isinstance(back, errors.TrackplanError)


def test_user_errors_are_value_errors():
    assert issubclass(errors.KeyPointBlocked, errors.PointBlocked)
    assert issubclass(errors.PointBlocked, ValueError)
    assert errors.KeyPointBlocked("x", index=4, x=0, y=0).field == "key_points[4]"
