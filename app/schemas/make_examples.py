"""Write the OpenAPI document's 200 example of ``POST /v1/plans``: the real response to
:data:`~trackplan.app.schemas.examples.PLAN_REQUEST_EXAMPLE`, trimmed to a few samples and
path points, as ``plan_response_example.json`` beside this module (package data).

Run it after a change to the planner or the response schema::

    python -m trackplan.app.schemas.make_examples          # rewrite the file
    python -m trackplan.app.schemas.make_examples --check  # exit 1 if the file is stale

The serving process only reads the file (nothing is planned to build the document);
``tests/app/test_examples.py`` re-plans the example and fails when the file is stale.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

#: The committed file, beside this module.
EXAMPLE_FILE = "plan_response_example.json"
#: Samples and path points the example keeps: the first two, one in the middle, the last.
KEEP = 4
#: Digits after the point the example keeps.
DIGITS = 6
#: Timings that differ between runs (compared by presence, not value, in :func:`stale`).
VOLATILE = frozenset({"stage_times", "solve_time"})


def example_path() -> Path:
    """Where the example lives in the source tree (``app/schemas/``)."""
    return Path(str(resources.files("trackplan.app.schemas").joinpath(EXAMPLE_FILE)))


def _thin(items: list) -> list:
    if len(items) <= KEEP:
        return list(items)
    picks = sorted({0, 1, len(items) // 2, len(items) - 1})
    return [items[i] for i in picks]


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, DIGITS) if math.isfinite(value) else value
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def trim(response: dict) -> dict:
    """A PlanResponse (JSON) cut to :data:`KEEP` samples and path points, numbers rounded."""
    out = json.loads(json.dumps(response))
    out["trajectory"]["samples"] = _thin(out["trajectory"]["samples"])
    for key in ("grid", "smoothed"):
        if isinstance(out.get("path", {}).get(key), list):
            out["path"][key] = _thin(out["path"][key])
    return _rounded(out)


def build() -> dict:
    """Plan the example request (in this process) and return the trimmed response."""
    from trackplan.app import plan_store, schemas, service

    request = schemas.PlanRequest.model_validate(schemas.PLAN_REQUEST_EXAMPLE)
    _, plan = service.plan_request(request)
    plan_id = plan_store.plan_key(plan_store.canonical_request(request))
    return trim(schemas.plan_response(plan, plan_id=plan_id).model_dump(mode="json"))


def stale(committed: Any, fresh: Any, where: str = "") -> list[str]:
    """Where ``committed`` differs from ``fresh``: other keys, lengths or strings, or numbers
    further apart than 1e-4 relative and 1e-6 absolute (run-to-run timings are ignored)."""
    if isinstance(fresh, dict):
        if not isinstance(committed, dict):
            return [f"{where or 'the example'}: not an object"]
        diffs = [f"{where}.{k}: missing" for k in fresh.keys() - committed.keys()]
        diffs += [f"{where}.{k}: no longer in the response"
                  for k in committed.keys() - fresh.keys()]
        for key in fresh.keys() & committed.keys():
            if key not in VOLATILE:
                diffs += stale(committed[key], fresh[key], f"{where}.{key}")
        return diffs
    if isinstance(fresh, list):
        if not isinstance(committed, list) or len(committed) != len(fresh):
            return [f"{where}: another length"]
        return [d for i, (c, f) in enumerate(zip(committed, fresh, strict=True))
                for d in stale(c, f, f"{where}[{i}]")]
    if isinstance(fresh, int | float) and not isinstance(fresh, bool):
        if isinstance(committed, bool) or not isinstance(committed, int | float):
            return [f"{where}: not a number"]
        if not math.isclose(committed, fresh, rel_tol=1e-4, abs_tol=1e-6):
            return [f"{where}: {committed!r} committed, {fresh!r} now"]
        return []
    return [] if committed == fresh else [f"{where}: {committed!r} committed, {fresh!r} now"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trackplan.app.schemas.make_examples",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if the committed example is stale instead of writing it")
    args = parser.parse_args(argv)
    fresh = build()
    path = example_path()
    if args.check:
        committed = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
        diffs = stale(committed, fresh)
        for diff in diffs[:20]:
            print(diff, file=sys.stderr)
        return 1 if diffs else 0
    path.write_text(json.dumps(fresh, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
