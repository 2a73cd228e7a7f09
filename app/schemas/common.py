"""What every wire model shares: the request and response bases, the numeric bounds, and the
RFC 9457 problem document.

Requests forbid unknown keys, so a typo is reported by name, reject NaN and infinity, and are
strict about JSON types (``"0.1"`` or ``true`` is not a number). Bounds that docs/api.md does
not state (coordinates within 1e6 m, at most 1000 key points, ...) keep every accepted request
computable; they are far outside any real robot's range.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from trackplan.planner.trajectory import MAX_SAMPLES as _PLANNER_MAX_SAMPLES

#: Default map cell limit (25 million cells); the HTTP settings may lower it.
DEFAULT_MAX_CELLS = 25_000_000
#: Most samples a planned trajectory may have (duration / options.sample_dt): the planner's.
MAX_SAMPLES = _PLANNER_MAX_SAMPLES
#: Most simulation steps (duration / dt) and seconds.
MAX_SIM_STEPS = 1_000_000
MAX_SIM_DURATION = 3600.0
#: Most key points in one request.
MAX_KEY_POINTS = 1000
#: Most samples in a trajectory sent to /v1/simulations.
MAX_TRAJECTORY_SAMPLES = 500_000

COORD_BOUND = 1e6  # m: bound on coordinates, far beyond any site
ANGLE_BOUND = 1e4  # rad: bound on headings (they may be unwrapped)
RATE_BOUND = 1e4  # bound on speeds (m/s), rates (rad/s) and accelerations
_ROW_CHARS = ".@#OT?"
_ROW_PATTERN = r"^[.@#OT?]+$"

Coord = Annotated[float, Field(ge=-COORD_BOUND, le=COORD_BOUND)]
Angle = Annotated[float, Field(ge=-ANGLE_BOUND, le=ANGLE_BOUND)]


def example_config(value: dict) -> ConfigDict:
    """A model config whose JSON schema shows ``value`` as the example (in /docs)."""
    return ConfigDict(json_schema_extra={"examples": [value]})


class RequestModel(BaseModel):
    """Request models: unknown keys are errors that name the key; NaN and inf are rejected;
    JSON types are strict (an integer is a number, a string or a boolean is not)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class ResponseModel(BaseModel):
    """Response models: plain, built from library results."""



class ValidationErrorItem(ResponseModel):
    """One schema violation."""

    model_config = example_config(
        {"loc": "key_points[2].x", "msg": "Input should be a valid number", "type": "float_type"}
    )

    loc: str = Field(..., description="path of the offending input, e.g. key_points[2].x")
    msg: str
    type: str


class ProblemDocument(ResponseModel):
    """An RFC 9457 problem document (``application/problem+json``)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "https://trackplan.dev/problems/start-blocked", "title": "Start blocked",
        "status": 422, "detail": "start (0.1, 0.1) is in an occupied cell", "field": "start",
        "x": 0.1, "y": 0.1, "nearest_free": 0.05,
    }]})

    type: str = Field(..., description="URI of the problem class")
    title: str
    status: int
    detail: str = Field(..., description="what went wrong, naming the offending input")
    instance: str | None = None
    field: str | None = Field(None, description="path of the offending input")
    errors: list[ValidationErrorItem] | None = None
