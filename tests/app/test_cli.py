"""The ``trackplan`` command in-process: plan and simulate print the response or a problem."""

from __future__ import annotations

import copy
import io
import json
import math

import numpy as np
import pytest

from trackplan import __version__
from trackplan.app import schemas
from trackplan.app.cli import main

BLOCKED_START = {
    "map": {"resolution": 0.1, "rows": ["..........", "..@@......", ".........."]},
    "start": {"x": 0.25, "y": 0.15},  # cell (row 1 from the bottom, col 2): '@'
    "goal": {"x": 0.85, "y": 0.15},
    "robot": {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785},
}


def write(tmp_path, body, name="request.json"):
    path = tmp_path / name
    path.write_text(body if isinstance(body, str) else json.dumps(body), encoding="utf-8")
    return str(path)


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def no_store(monkeypatch, tmp_path):
    """TRACKPLAN_DB pointing at a file that does not exist, settings re-read."""
    from trackplan.app.settings import get_settings

    monkeypatch.setenv("TRACKPLAN_DB", str(tmp_path / "absent.db"))
    get_settings.cache_clear()
    yield
    get_settings.cache_clear()


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for command in ("serve", "plan", "simulate"):
        assert command in out


def test_no_command_prints_help(capsys):
    code, out, _ = run([], capsys)
    assert code == 0 and "plan" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"trackplan {__version__}"


def test_plan_prints_a_plan_response(tmp_path, capsys, no_store):
    body = schemas.PLAN_REQUEST_EXAMPLE
    code, out, err = run(["plan", write(tmp_path, body)], capsys)
    assert code == 0, err
    resp = schemas.PlanResponse.model_validate_json(out)
    samples = resp.trajectory.samples
    t = np.array([s.t for s in samples])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    # spacing sample_dt, plus the final point (docs/api.md)
    dt = body["options"]["sample_dt"]
    np.testing.assert_allclose(np.diff(t)[:-1], dt, rtol=1e-9)
    assert 0 < t[-1] - t[-2] <= dt + 1e-9
    res = body["map"]["resolution"]
    assert math.hypot(samples[0].x - body["start"]["x"], samples[0].y - body["start"]["y"]) < res
    assert math.hypot(samples[-1].x - body["goal"]["x"], samples[-1].y - body["goal"]["y"]) < res
    # the robot's limits reach the planner: v in [v_min, v_max], |omega| <= omega_max (to 1e-6)
    robot = body["robot"]
    for s in samples:
        assert robot["v_min"] * (1 - 1e-6) <= s.v <= robot["v_max"] * (1 + 1e-6)
        assert abs(s.omega) <= robot["omega_max"] * (1 + 1e-6)
    assert [k.status for k in resp.key_points] in (["passed"], ["removed"])
    assert resp.report.duration == pytest.approx(t[-1], rel=1e-6)
    assert err == ""


def test_plan_from_stdin(monkeypatch, capsys, no_store):
    monkeypatch.setattr("sys.stdin", io.StringIO(json.dumps(schemas.PLAN_REQUEST_EXAMPLE)))
    code, out, err = run(["plan", "-"], capsys)
    assert code == 0, err
    assert schemas.PlanResponse.model_validate_json(out).trajectory.samples


def test_plan_blocked_start_is_a_problem_on_stderr(tmp_path, capsys, no_store):
    code, out, err = run(["plan", write(tmp_path, BLOCKED_START)], capsys)
    assert code == 1 and out == ""
    doc = json.loads(err)
    assert doc["type"].endswith("/start-blocked") and doc["status"] == 422
    assert "start" in doc["detail"]
    assert (doc["x"], doc["y"]) == (0.25, 0.15)


def test_plan_invalid_request_names_the_field(tmp_path, capsys, no_store):
    body = copy.deepcopy(BLOCKED_START)
    body["robot"]["v_max"] = 0.01
    code, out, err = run(["plan", write(tmp_path, body)], capsys)
    doc = json.loads(err)
    assert code == 1 and doc["status"] == 422 and doc["field"] == "robot.v_max"


def test_plan_bad_json(tmp_path, capsys, no_store):
    code, _, err = run(["plan", write(tmp_path, '{"map": [')], capsys)
    doc = json.loads(err)
    assert code == 1 and doc["type"].endswith("/invalid-request")
    assert "JSON" in doc["detail"]


def test_plan_missing_file(tmp_path, capsys, no_store):
    missing = str(tmp_path / "nowhere.json")
    code, _, err = run(["plan", missing], capsys)
    assert code == 1 and missing in json.loads(err)["detail"]


def test_plan_unknown_map_id_without_store(tmp_path, capsys, no_store):
    body = dict(BLOCKED_START, map={"map_id": "0123abcd"})
    code, _, err = run(["plan", write(tmp_path, body)], capsys)
    doc = json.loads(err)
    assert code == 1 and doc["status"] == 404 and doc["map_id"] == "0123abcd"


def test_plan_unknown_map_id_says_where_it_looked(tmp_path, capsys, no_store):
    body = dict(BLOCKED_START, map={"map_id": "0123abcd"})
    code, _, err = run(["plan", write(tmp_path, body)], capsys)
    doc = json.loads(err)
    where = str(tmp_path / "absent.db")
    assert code == 1 and doc["store"] == where
    assert f"TRACKPLAN_DB={where}" in doc["detail"] and "no such file" in doc["detail"]


def test_plan_unknown_map_id_redacts_a_database_password(tmp_path, capsys, monkeypatch):
    from trackplan.app.settings import get_settings

    monkeypatch.setenv("TRACKPLAN_DB", "postgresql://fleet:s3cret@db.example:5432/maps")
    get_settings.cache_clear()
    try:
        body = dict(BLOCKED_START, map={"map_id": "0123abcd"})
        code, _, err = run(["plan", write(tmp_path, body)], capsys)
    finally:
        get_settings.cache_clear()
    assert code == 1 and "s3cret" not in err
    doc = json.loads(err)
    assert doc["status"] == 404 and doc["store"] == "postgresql://fleet:***@db.example:5432/maps"
    assert "TRACKPLAN_DB=postgresql://fleet:***@db.example:5432/maps" in doc["detail"]


@pytest.mark.parametrize(("given", "shown"), [
    ("trackplan.db", "trackplan.db"),
    ("/var/lib/maps.db", "/var/lib/maps.db"),
    ("postgresql://u:p@h/db", "postgresql://u:***@h/db"),
    ("postgresql://u@h/db", "postgresql://u@h/db"),
    ("postgresql://u:p:q@h:1/db?sslmode=require", "postgresql://u:***@h:1/db?sslmode=require"),
    ("postgresql://u:p%40x@h/db", "postgresql://u:***@h/db"),
])
def test_redact_url(given, shown):
    from trackplan.app.service import redact_url

    assert redact_url(given) == shown


def test_plan_by_map_id_from_the_store(tmp_path, capsys, monkeypatch):
    from trackplan.app.settings import get_settings
    from trackplan.app.store import MapStore

    db = tmp_path / "maps.db"
    example = schemas.PLAN_REQUEST_EXAMPLE
    grid = schemas.to_grid(schemas.RowsMap.model_validate(example["map"]))
    store = MapStore(db)
    map_id = store.put(grid, name="wall").map_id
    store.close()
    monkeypatch.setenv("TRACKPLAN_DB", str(db))
    get_settings.cache_clear()
    try:
        code, out, err = run(["plan", write(tmp_path, dict(example, map={"map_id": map_id}))],
                             capsys)
        inline_code, inline_out, _ = run(["plan", write(tmp_path, example, "inline.json")],
                                         capsys)
        unknown = dict(example, map={"map_id": "not-" + map_id})
        missing_code, _, missing_err = run(["plan", write(tmp_path, unknown, "u.json")], capsys)
    finally:
        get_settings.cache_clear()
    assert code == 0 and inline_code == 0, err
    by_id = schemas.PlanResponse.model_validate_json(out)
    inline = schemas.PlanResponse.model_validate_json(inline_out)
    # the stored map is the same grid, so the same trajectory
    assert by_id.trajectory == inline.trajectory
    assert missing_code == 1 and json.loads(missing_err)["status"] == 404


SIM_TEST1 = {
    "reference": "paper_test1",
    "initial_pose": {"x": -2.0, "y": -1.0, "theta": 3.56},
    "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0},
    "dt": 0.01, "duration": 3.0,
}


def test_simulate_paper_test1(tmp_path, capsys):
    code, out, err = run(["simulate", write(tmp_path, SIM_TEST1)], capsys)
    assert code == 0, err
    resp = schemas.SimulationResponse.model_validate_json(out)
    first = resp.samples[0]
    assert (first.x, first.y, first.theta) == (-2.0, -1.0, 3.56)
    assert resp.samples[-1].t == pytest.approx(3.0)
    assert len(resp.samples) == 301
    assert resp.metrics.bound_violations == 0
    for s in resp.samples:
        assert 0.5 - 1e-9 <= s.v <= 1.5 + 1e-9 and abs(s.omega) <= 5.0 + 1e-9
        assert s.error == pytest.approx(math.hypot(s.x_ref - s.x, s.y_ref - s.y), abs=1e-9)
    # the reference starts at the origin: the first error is |(-2, -1)|
    assert first.error == pytest.approx(math.sqrt(5.0), abs=1e-9)


def test_simulate_output_dt_thins_the_samples(tmp_path, capsys):
    code, out, err = run(["simulate", write(tmp_path, dict(SIM_TEST1, output_dt=0.5))], capsys)
    assert code == 0, err
    resp = schemas.SimulationResponse.model_validate_json(out)
    np.testing.assert_allclose([s.t for s in resp.samples], np.arange(0.0, 3.01, 0.5),
                               atol=1e-9)


def test_simulate_tracks_a_given_straight_line_exactly(tmp_path, capsys):
    # zero initial error on a straight line at a speed inside the limits: the law's
    # correction terms vanish, so the robot follows the reference to rounding error
    t = np.linspace(0.0, 2.0, 21)
    samples = [{"t": float(ti), "x": float(ti), "y": 1.0, "theta": 0.0, "v": 1.0, "omega": 0.0}
               for ti in t]
    body = {"trajectory": {"samples": samples},
            "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0}, "dt": 0.01}
    code, out, err = run(["simulate", write(tmp_path, body)], capsys)
    assert code == 0, err
    resp = schemas.SimulationResponse.model_validate_json(out)
    assert resp.metrics.max_error < 1e-9
    assert resp.samples[-1].t == pytest.approx(2.0)
    assert resp.samples[-1].x == pytest.approx(2.0, abs=1e-9)


def test_simulate_both_references_is_a_problem(tmp_path, capsys):
    body = dict(SIM_TEST1, trajectory={"samples": [
        {"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 1.0, "omega": 0.0},
        {"t": 1.0, "x": 1.0, "y": 0.0, "theta": 0.0, "v": 1.0, "omega": 0.0}]})
    code, out, err = run(["simulate", write(tmp_path, body)], capsys)
    doc = json.loads(err)
    assert code == 1 and out == ""
    assert doc["status"] == 422 and doc["field"] == "reference"
    assert "trajectory or reference" in doc["detail"]


def test_plan_matches_the_library_on_the_paper_n_shape(tmp_path, capsys, no_store):
    # the same problem through JSON and the CLI, and built directly: the same trajectory (to
    # the NLP's tolerance: a reused solver may be warm-started differently)
    from trackplan import planner
    from trackplan.planner.examples import paper_n_shape

    problem = paper_n_shape()
    grid = problem.grid
    body = {
        "map": {"resolution": grid.resolution,
                "rows": ["." * grid.occupied.shape[1]] * grid.occupied.shape[0]},
        "start": {"x": problem.start.x, "y": problem.start.y},
        "goal": {"x": problem.goal.x, "y": problem.goal.y},
        "key_points": [{"x": p.x, "y": p.y} for p in problem.key_points],
        "robot": {"v_min": problem.robot.v_min, "v_max": problem.robot.v_max,
                  "omega_max": problem.robot.omega_max, "a_max": None, "alpha_max": None},
    }
    code, out, err = run(["plan", write(tmp_path, body)], capsys)
    assert code == 0, err
    resp = schemas.PlanResponse.model_validate_json(out)
    direct = planner.plan(problem)
    for name in ("t", "x", "y", "v", "omega"):
        np.testing.assert_allclose([getattr(s, name) for s in resp.trajectory.samples],
                                   getattr(direct.trajectory, name), rtol=1e-4, atol=1e-4)
    assert [k.status for k in resp.key_points] == [k.status for k in direct.key_points]
    # at least the straight-line distance, driven no faster than v_max
    straight = math.hypot(problem.goal.x - problem.start.x, problem.goal.y - problem.start.y)
    assert resp.report.length >= straight
    assert resp.report.duration >= resp.report.length / problem.robot.v_max * (1 - 1e-9)
    assert resp.trajectory.samples[-1].s == pytest.approx(resp.report.length, rel=1e-3)


def _is_png(path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_plan_and_simulate_plot(tmp_path, capsys, no_store):
    plan_png = tmp_path / "plan.png"
    body = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    code, out, err = run(["plan", write(tmp_path, body), "--plot", str(plan_png)], capsys)
    assert code == 0, err
    schemas.PlanResponse.model_validate_json(out)
    assert _is_png(plan_png) and plan_png.stat().st_size > 10_000
    sim_png = tmp_path / "sim.png"
    code, out, err = run(["simulate", write(tmp_path, SIM_TEST1, "sim.json"), "--plot",
                          str(sim_png)], capsys)
    assert code == 0, err
    assert _is_png(sim_png) and sim_png.stat().st_size > 10_000


def test_plot_without_matplotlib_explains_the_extra(tmp_path, capsys, no_store, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    body = copy.deepcopy(schemas.PLAN_REQUEST_EXAMPLE)
    with pytest.raises(SystemExit) as exc:
        main(["plan", write(tmp_path, body), "--plot", str(tmp_path / "p.png")])
    assert exc.value.code == 3
    _, err = capsys.readouterr()
    assert "trackplan[plot]" in err
    assert not (tmp_path / "p.png").exists()
