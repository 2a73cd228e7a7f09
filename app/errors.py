"""Every failure as an RFC 9457 problem document (``application/problem+json``).

:func:`problem_for` turns any exception into ``(status, body)``; :func:`problem_headers` gives
the response headers that go with it (``Retry-After`` when overloaded). The HTTP layer and the
CLI both use them, so a client sees the same document from ``POST /v1/plans`` and from
``trackplan plan``. Each failure class has its own ``type``, an absolute URI
``https://trackplan.dev/problems/<slug>`` (:data:`PROBLEM_BASE`); the URI identifies the class,
nothing is fetched from it. ``detail`` names the offending field or point; extensions carry the
same facts as data.

=====================  ======  ==============================================================
slug                   status  raised for
=====================  ======  ==============================================================
invalid-request        422     a body that does not match the schema (pydantic), malformed
                               JSON, or a library ``InvalidInput``; ``field`` and ``errors``
                               (``[{loc, msg, type}]``, ``loc`` like ``"key_points[2].x"``)
map-invalid            422     ``MapError``: ragged rows, a bad character, an unreadable image
map-too-large          413     ``MapTooLarge``: more cells than the limit; ``cells``, ``limit``
start-blocked          422     ``StartBlocked``: ``x``, ``y``, ``nearest_free`` (m or null)
goal-blocked           422     ``GoalBlocked``: the same extensions
key-point-blocked      422     ``KeyPointBlocked``: the same plus ``index``
point-blocked          422     any other ``PointBlocked``
goal-unreachable       422     ``NoPath``: ``leg`` (0-based: start -> key point 0 is leg 0)
path-collision         422     ``PathCollision``: ``x``, ``y`` where the curve hits
curvature-infeasible   422     ``CurvatureInfeasible``
solver-failed          422     ``SolverFailed``: ``solver_status`` (IPOPT's return status)
deadline-exceeded      422     ``DeadlineExceeded`` or :class:`RequestDeadline`: the problem
                               needs more computation than the per-request budget. 422, not
                               5xx: the request as posed is what exceeds the budget, and
                               resending it unchanged fails the same way.
map-not-found          404     :class:`MapNotFound`: ``map_id``
payload-too-large      413     :class:`PayloadTooLarge`: ``limit`` (bytes)
overloaded             503     :class:`Overloaded`: ``retry_after`` (s), also as Retry-After
unavailable            503     :class:`NotReady`: starting or draining; Retry-After
internal-error         500     anything else; the detail is generic (nothing leaks)
=====================  ======  ==============================================================

Starlette / FastAPI ``HTTPException`` (unknown route, wrong method) keeps its status with
``type`` ``about:blank``, as RFC 9457 section 4.2.1 prescribes.
"""

from __future__ import annotations

import json
import math
from http import HTTPStatus
from typing import Any

from pydantic import ValidationError
from trackplan.planner import errors as pe

PROBLEM_BASE = "https://trackplan.dev/problems/"
PROBLEM_MEDIA_TYPE = "application/problem+json"

#: slug -> (status, title). Every ``type`` problem_for can produce, for OpenAPI ``responses``.
PROBLEM_TYPES: dict[str, tuple[int, str]] = {
    "invalid-request": (422, "Invalid request"),
    "map-invalid": (422, "Invalid map"),
    "map-too-large": (413, "Map too large"),
    "start-blocked": (422, "Start blocked"),
    "goal-blocked": (422, "Goal blocked"),
    "key-point-blocked": (422, "Key point blocked"),
    "point-blocked": (422, "Point blocked"),
    "goal-unreachable": (422, "Goal unreachable"),
    "path-collision": (422, "Path collides with an obstacle"),
    "curvature-infeasible": (422, "Curvature limit infeasible"),
    "solver-failed": (422, "Timing solver failed"),
    "deadline-exceeded": (422, "Compute deadline exceeded"),
    "map-not-found": (404, "Map not found"),
    "payload-too-large": (413, "Payload too large"),
    "overloaded": (503, "Service overloaded"),
    "unavailable": (503, "Service unavailable"),
    "internal-error": (500, "Internal server error"),
}

# Pydantic puts the tag of a discriminated union in ``loc``; the client never wrote it.
# ``app.schemas`` names its map tags with this prefix so they can be dropped here.
UNION_TAG_PREFIX = "map_form:"

_MAX_LISTED_ERRORS = 50


class MapNotFound(LookupError):
    """No stored map has this ``map_id``."""

    def __init__(self, map_id: str, message: str | None = None) -> None:
        super().__init__(message or f"map.map_id: no stored map has map_id {map_id!r}")
        self.map_id = map_id
        self.field = "map.map_id"


class PayloadTooLarge(Exception):
    """The request body exceeds the configured limit (``limit`` in bytes)."""

    def __init__(self, limit: int, size: int | None = None) -> None:
        got = f"{size} bytes" if size is not None else "more"
        super().__init__(f"the request body is {got}; the limit is {limit} bytes")
        self.limit = limit
        self.size = size


class Overloaded(Exception):
    """Every worker is busy and the queue is full; retry after ``retry_after`` seconds."""

    def __init__(self, retry_after: float = 1.0, message: str | None = None) -> None:
        super().__init__(message or "the service is at capacity; retry later")
        self.retry_after = retry_after


class NotReady(Exception):
    """The service is starting or draining; retry after ``retry_after`` seconds."""

    def __init__(self, retry_after: float = 1.0, message: str | None = None) -> None:
        super().__init__(message or "the service is not ready (starting or shutting down)")
        self.retry_after = retry_after


class RequestDeadline(Exception):
    """The HTTP layer's outer guard: the request ran longer than ``deadline`` seconds."""

    def __init__(self, deadline: float) -> None:
        super().__init__(f"the request did not finish within its {deadline:g} s deadline")
        self.deadline = deadline


def problem_type(slug: str) -> str:
    """The ``type`` URI of a slug in :data:`PROBLEM_TYPES`."""
    return PROBLEM_BASE + slug


def format_loc(loc: tuple | list) -> str:
    """A pydantic ``loc`` as the path a client would write: ``("key_points", 2, "x")`` ->
    ``"key_points[2].x"``; FastAPI's leading ``"body"`` and union tags are dropped."""
    parts = list(loc)
    if parts and parts[0] == "body":
        parts = parts[1:]
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.startswith(UNION_TAG_PREFIX):
            continue
        else:
            out += f".{part}" if out else str(part)
    return out


def _error_items(errors: list[dict]) -> list[dict]:
    items = []
    for err in errors:
        ctx = err.get("ctx") or {}
        # A cross-field check in a model validator names its field in ctx (loc is the model).
        loc = ctx.get("field") if isinstance(ctx.get("field"), str) else format_loc(err["loc"])
        items.append({"loc": loc or "body", "msg": str(err.get("msg", "")), "type": err["type"]})
    return items


# Extensions that are reported even when null (null is information there).
_NULLABLE = frozenset({"nearest_free"})


def _doc(slug: str, detail: str, **extensions: Any) -> tuple[int, dict]:
    status, title = PROBLEM_TYPES[slug]
    body = {"type": problem_type(slug), "title": title, "status": status, "detail": detail}
    for key, value in extensions.items():
        if value is not None or key in _NULLABLE:
            body[key] = _jsonable(value)
    return status, body


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, int | float | str | bool) or value is None:
        return value
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    try:
        return float(value)  # numpy scalars
    except (TypeError, ValueError):
        return str(value)


def _validation(errors: list[dict]) -> tuple[int, dict]:
    if any(e.get("type") == "json_invalid" for e in errors):
        first = next(e for e in errors if e.get("type") == "json_invalid")
        reason = (first.get("ctx") or {}).get("error", first.get("msg", ""))
        return _doc("invalid-request", f"the request body is not valid JSON: {reason}",
                    field="body", errors=[{"loc": "body", "msg": str(reason),
                                           "type": "json_invalid"}])
    items = _error_items(errors)
    if not items:
        return _doc("invalid-request", "the request is invalid", field="body", errors=[])
    first = items[0]
    detail = f"{first['loc']}: {first['msg']}"
    if len(items) > 1:
        detail += f" (and {len(items) - 1} more error{'s' if len(items) > 2 else ''})"
    return _doc("invalid-request", detail, field=first["loc"],
                errors=items[:_MAX_LISTED_ERRORS])


def _point(slug: str, exc: pe.PointBlocked, **extra: Any) -> tuple[int, dict]:
    return _doc(slug, exc.message, field=exc.field, x=exc.x, y=exc.y,
                nearest_free=exc.nearest_free, **extra)


def _library(exc: pe.TrackplanError) -> tuple[int, dict]:
    # Most specific first: the tree in planner/errors.py nests MapTooLarge in MapError in
    # InvalidInput, and the three blocked points in PointBlocked.
    if isinstance(exc, pe.MapTooLarge):
        return _doc("map-too-large", exc.message, field=exc.field, cells=exc.cells,
                    limit=exc.limit)
    if isinstance(exc, pe.MapError):
        return _doc("map-invalid", exc.message, field=exc.field or "map")
    if isinstance(exc, pe.StartBlocked):
        return _point("start-blocked", exc)
    if isinstance(exc, pe.GoalBlocked):
        return _point("goal-blocked", exc)
    if isinstance(exc, pe.KeyPointBlocked):
        return _point("key-point-blocked", exc, index=exc.index)
    if isinstance(exc, pe.PointBlocked):
        return _point("point-blocked", exc)
    if isinstance(exc, pe.InvalidInput):
        field = exc.field
        return _doc("invalid-request", exc.message, field=field,
                    errors=[{"loc": field or "body", "msg": exc.message, "type": "value_error"}])
    if isinstance(exc, pe.NoPath):
        return _doc("goal-unreachable", exc.message, field=exc.field, leg=exc.leg)
    if isinstance(exc, pe.PathCollision):
        return _doc("path-collision", exc.message, field=exc.field, x=exc.x, y=exc.y)
    if isinstance(exc, pe.CurvatureInfeasible):
        return _doc("curvature-infeasible", exc.message, field=exc.field)
    if isinstance(exc, pe.SolverFailed):
        return _doc("solver-failed", exc.message, field=exc.field,
                    solver_status=exc.status or None)
    if isinstance(exc, pe.DeadlineExceeded):
        return _doc("deadline-exceeded", exc.message, field=exc.field)
    return _internal()


def _internal() -> tuple[int, dict]:
    return _doc("internal-error", "an unexpected error occurred while handling the request")


def _http_exception(exc: Exception) -> tuple[int, dict] | None:
    status = getattr(exc, "status_code", None)
    if not isinstance(status, int) or not 400 <= status <= 599:
        return None
    try:
        phrase = HTTPStatus(status).phrase
    except ValueError:
        phrase = "Error"
    detail = getattr(exc, "detail", None)
    body = {"type": "about:blank", "title": phrase, "status": status,
            "detail": detail if isinstance(detail, str) else phrase}
    return status, body


def problem_for(exc: BaseException) -> tuple[int, dict]:
    """The HTTP status and RFC 9457 body for ``exc``.

    The body has ``type``, ``title``, ``status``, ``detail`` and, where they apply, ``field``
    (the offending input's path), ``errors``, ``x``, ``y``, ``nearest_free``, ``index``,
    ``leg``, ``solver_status``, ``map_id``, ``limit``, ``retry_after``. Unknown exceptions
    give a 500 whose detail says nothing about the code.
    """
    if isinstance(exc, ValidationError):
        return _validation(exc.errors(include_url=False))
    # FastAPI's RequestValidationError is not a pydantic ValidationError but has errors().
    if type(exc).__name__ == "RequestValidationError" and callable(getattr(exc, "errors", None)):
        return _validation(list(exc.errors()))
    if isinstance(exc, pe.TrackplanError):
        return _library(exc)
    if isinstance(exc, MapNotFound):
        return _doc("map-not-found", str(exc), field=exc.field, map_id=exc.map_id)
    if isinstance(exc, PayloadTooLarge):
        return _doc("payload-too-large", str(exc), limit=exc.limit)
    if isinstance(exc, Overloaded):
        return _doc("overloaded", str(exc), retry_after=exc.retry_after)
    if isinstance(exc, NotReady):
        return _doc("unavailable", str(exc), retry_after=exc.retry_after)
    if isinstance(exc, RequestDeadline):
        return _doc("deadline-exceeded", str(exc), deadline=exc.deadline)
    if isinstance(exc, json.JSONDecodeError):
        return _doc("invalid-request", f"the request is not valid JSON: {exc}", field="body",
                    errors=[{"loc": "body", "msg": str(exc), "type": "json_invalid"}])
    if isinstance(exc, UnicodeDecodeError):
        return _doc("invalid-request", "the request is not UTF-8 text", field="body",
                    errors=[{"loc": "body", "msg": str(exc), "type": "unicode_invalid"}])
    # The CLI reads the request from a file the user named; say which and why.
    if isinstance(exc, FileNotFoundError | IsADirectoryError | PermissionError) and exc.filename:
        reason = exc.strerror or type(exc).__name__
        return _doc("invalid-request", f"cannot read the request file {exc.filename!s}: {reason}",
                    field="request")
    http = _http_exception(exc) if isinstance(exc, Exception) else None
    if http is not None:
        return http
    return _internal()


def problem_headers(exc: BaseException) -> dict[str, str]:
    """Extra response headers for ``exc``: ``Retry-After`` (whole seconds, at least 1) for
    :class:`Overloaded` and :class:`NotReady`; an ``HTTPException``'s own headers."""
    if isinstance(exc, Overloaded | NotReady):
        return {"Retry-After": str(max(1, math.ceil(exc.retry_after)))}
    headers = getattr(exc, "headers", None)
    if isinstance(exc, Exception) and isinstance(headers, dict) and _http_exception(exc):
        return {str(k): str(v) for k, v in headers.items()}
    return {}
