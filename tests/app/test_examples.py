"""The OpenAPI examples are real: the 200 example of ``POST /v1/plans`` is the committed
answer to the request example (``python -m trackplan.app.schemas.make_examples`` writes it),
and it is not stale; the ``map_id`` examples are real ids; the document is built without
planning anything."""

from __future__ import annotations

import json

import pytest

from trackplan.app import schemas
from trackplan.app.main import create_app
from trackplan.app.schemas import make_examples

REGENERATE = "run `python -m trackplan.app.schemas.make_examples` and commit the file"


def committed() -> dict:
    return json.loads(make_examples.example_path().read_text(encoding="utf-8"))


def test_the_plan_example_is_the_plan_of_the_request_example() -> None:
    diffs = make_examples.stale(committed(), make_examples.build())
    assert not diffs, f"the committed plan example is stale ({REGENERATE}):\n" + "\n".join(
        diffs[:20])


def test_stale_sees_a_changed_number_a_new_field_and_another_length() -> None:
    fresh = committed()
    assert make_examples.stale(fresh, fresh) == []
    moved = json.loads(json.dumps(fresh))
    moved["report"]["length"] += 0.01
    assert make_examples.stale(moved, fresh) == [
        f".report.length: {moved['report']['length']!r} committed, "
        f"{fresh['report']['length']!r} now"]
    grown = json.loads(json.dumps(fresh))
    grown["report"]["a_new_field"] = {"a": 1.0}
    assert make_examples.stale(fresh, grown) == [".report.a_new_field: missing"]
    shorter = json.loads(json.dumps(fresh))
    shorter["trajectory"]["samples"].pop()
    assert make_examples.stale(shorter, fresh) == [".trajectory.samples: another length"]
    # Run-to-run timings are not compared.
    timed = json.loads(json.dumps(fresh))
    timed["report"]["stage_times"]["total"] += 1.0
    assert make_examples.stale(timed, fresh) == []


def test_the_example_is_trimmed_real_and_valid() -> None:
    example = committed()
    response = schemas.PlanResponse.model_validate(example)
    samples = response.trajectory.samples
    assert 2 <= len(samples) <= make_examples.KEEP
    assert samples[-1].t == pytest.approx(example["report"]["duration"])
    assert example["report"]["length"] > 1.0 and example["report"]["duration"] > 1.0
    assert any(s.v > 0 for s in samples) and any(s.x != samples[0].x for s in samples)


def test_openapi_shows_the_committed_example_and_plans_nothing(monkeypatch) -> None:
    from trackplan import planner

    def refuse(*args, **kwargs):
        raise AssertionError("building the OpenAPI document must not plan")

    monkeypatch.setattr(planner, "plan", refuse)
    doc = create_app().openapi()
    ok = doc["paths"]["/v1/plans"]["post"]["responses"]["200"]["content"]["application/json"]
    # As written, nulls included (FastAPI's exclude_none would drop them): the request example
    # is what "Try it out" sends, and its explicit nulls are the unbounded model.
    assert ok["examples"]["wall"]["value"] == committed()
    body = doc["paths"]["/v1/plans"]["post"]["requestBody"]["content"]["application/json"]
    assert body["examples"]["wall"]["value"] == schemas.PLAN_REQUEST_EXAMPLE
    assert body["examples"]["wall"]["value"]["robot"]["a_max"] is None


def test_map_id_examples_are_real_ids() -> None:
    grid = schemas.to_grid(schemas.RowsMap.model_validate(schemas.grid_map_example()))
    assert schemas.MAP_ID_EXAMPLE == grid.content_hash() and len(schemas.MAP_ID_EXAMPLE) == 64
    info = schemas.MAP_INFO_EXAMPLE
    assert (info["map_id"], info["rows"], info["cols"]) == (grid.content_hash(), grid.rows,
                                                            grid.cols)
    text = json.dumps(create_app().openapi())
    assert "3f2a9c0d41b7e8aa" not in text and schemas.MAP_ID_EXAMPLE in text


def test_the_example_ships_in_the_package() -> None:
    import tomllib
    from pathlib import Path

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    data = pyproject["tool"]["setuptools"]["package-data"]["trackplan.app.schemas"]
    assert make_examples.EXAMPLE_FILE in data

