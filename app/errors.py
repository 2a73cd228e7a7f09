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
invalid-request        422     a body that does not match the schema (pydantic), a body that
                               cannot be parsed (malformed JSON or multipart, not UTF-8,
                               nested too deeply: :class:`UnreadableBody`, on every route), or
                               a library ``InvalidInput``; ``field`` and ``errors``
                               (``[{loc, msg, type}]``, ``loc`` like ``"key_points[2].x"``)
map-invalid            422     ``MapError``: ragged rows, a bad character, an unreadable image
map-too-large          413     ``MapTooLarge``: more cells than the limit; ``cells``, ``limit``
start-blocked          422     ``StartBlocked``: ``x``, ``y``, ``nearest_free`` (m or null),
                               ``nearest_free_point`` (``{x, y}`` or null), ``inside``
                               (``obstacle``, ``inflation`` or ``outside``)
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
resource-exhausted     422     :class:`ResourceExhausted` or ``MemoryError``: the job needed
                               more memory than a worker may hold
                               (``TRACKPLAN_WORKER_MEMORY``); ``limit`` (bytes). 422: the
                               request is too big, resending it fails the same way.
map-not-found          404     :class:`MapNotFound`: ``map_id``; from the CLI also ``store``
                               (where it looked: ``TRACKPLAN_DB``, a URL's password redacted)
not-found              404     :class:`RouteNotFound`: no route serves the path; ``method``,
                               ``path``
method-not-allowed     405     :class:`MethodNotAllowed`: the path is served, not with this
                               method; ``method``, ``allow`` (also the ``Allow`` header)
plan-not-found         404     :class:`PlanNotFound`: ``plan_id`` (no stored plan has it)
zones-not-found        404     :class:`ZonesNotFound`: the stored map has no zone set;
                               ``map_id``
zone-invalid           422     ``ZoneInvalid``: a zone set that breaks the VDA 5050 3.0
                               ``zoneSet`` rules or leaves its map; ``field``, ``zone_id``
point-in-blocked-zone  422     ``PointInBlockedZone``: the start, a key point or the goal in
                               a BLOCKED zone (or within the robot radius of one); ``field``,
                               ``x``, ``y``, ``zone_id``
zone-violated          422     ``ZoneViolated``: the smoothed trajectory breaks a DIRECTED /
                               BIDIRECTED or SPEED_LIMIT zone's rule; ``field``, ``zone_id``
payload-too-large      413     :class:`PayloadTooLarge`: ``limit`` (bytes)
store-full             507     :class:`StoreFull`: a new map would take the store past
                               ``TRACKPLAN_STORE_MAX_BYTES``; ``limit``, ``used``, ``size``
overloaded             503     :class:`Overloaded`: ``retry_after`` (s), also as Retry-After;
                               the admission limit was reached, or no worker became free
                               within ``TRACKPLAN_QUEUE_TIMEOUT`` (the job never started)
unavailable            503     :class:`NotReady`: starting or draining; Retry-After
internal-error         500     anything else; the detail is generic (nothing leaks)
=====================  ======  ==============================================================

Starlette / FastAPI ``HTTPException``: an unknown route (404) becomes :class:`RouteNotFound`
and a wrong method (405) :class:`MethodNotAllowed` (in the HTTP layer's handler, which knows
the request); a 400 (an unparsable body) becomes :class:`UnreadableBody`; any other (a
Content-Type the route does not take, 415) keeps its status with ``type`` ``about:blank``, as
RFC 9457 section 4.2.1 prescribes.

Every ``detail`` is at most :data:`MAX_DETAIL` characters, and a message that repeats client
input cuts it with :func:`trackplan.planner.errors.echo` first.

How a class finds its row: the service's own errors derive from :class:`ServiceError` and
carry their slug (hence status), extensions and headers; the library's classes are listed in
:data:`LIBRARY_PROBLEMS`. :func:`problem_for` walks the exception's MRO and uses the first
class it knows, so the most specific row wins and a new subclass inherits its parent's type::

    ServiceError
    +-- MapNotFound (also LookupError)      map-not-found      404
    +-- RouteNotFound                       not-found          404
    +-- MethodNotAllowed                    method-not-allowed 405 + Allow
    +-- PlanNotFound (also LookupError)     plan-not-found     404
    +-- PayloadTooLarge                     payload-too-large  413
    +-- UnreadableBody                      invalid-request    422
    +-- StoreFull                           store-full         507
    +-- RequestDeadline                     deadline-exceeded  422
    +-- ResourceExhausted                   resource-exhausted 422
    +-- Overloaded                          overloaded         503 + Retry-After
    +-- NotReady                            unavailable        503 + Retry-After
        +-- workers.WorkerCrashed
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from http import HTTPStatus
from typing import Any, ClassVar

from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from trackplan.planner import errors as pe
from trackplan.planner.errors import echo, echo_text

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
    "resource-exhausted": (422, "Memory budget exceeded"),
    "map-not-found": (404, "Map not found"),
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "plan-not-found": (404, "Plan not found"),
    "zones-not-found": (404, "Zone set not found"),
    "zone-invalid": (422, "Invalid zone"),
    "point-in-blocked-zone": (422, "Point in a blocked zone"),
    "zone-violated": (422, "Zone rule violated"),
    "payload-too-large": (413, "Payload too large"),
    "store-full": (507, "Map store full"),
    "overloaded": (503, "Service overloaded"),
    "unavailable": (503, "Service unavailable"),
    "internal-error": (500, "Internal server error"),
}

# Pydantic puts the tag of a discriminated union in ``loc``; the client never wrote it.
# ``app.schemas`` names its map tags with this prefix so they can be dropped here.
UNION_TAG_PREFIX = "map_form:"

_MAX_LISTED_ERRORS = 50
#: Longest ``detail`` a problem document carries (a backstop: messages cut client input first).
MAX_DETAIL = 1000


class ServiceError(Exception):
    """Base of the service's own failures. Each class names its problem ``slug`` (a key of
    :data:`PROBLEM_TYPES`, which gives the status) and its extensions, so the mapping to a
    problem document needs no knowledge of the class."""

    slug: ClassVar[str] = "internal-error"

    @property
    def status(self) -> int:
        """The HTTP status of the problem type."""
        return PROBLEM_TYPES[self.slug][0]

    def extensions(self) -> dict[str, Any]:
        """The problem document's extension members (None values are left out)."""
        return {}

    def headers(self) -> dict[str, str]:
        """Extra response headers."""
        return {}


class MapNotFound(ServiceError, LookupError):
    """No stored map has this ``map_id``."""

    slug = "map-not-found"

    def __init__(self, map_id: str, message: str | None = None, *,
                 store: str | None = None) -> None:
        super().__init__(message or f"map.map_id: no stored map has map_id {echo(map_id)}")
        self.map_id = map_id
        self.field = "map.map_id"
        #: Where the CLI looked (``TRACKPLAN_DB``, any password redacted); None on the server.
        self.store = store

    def extensions(self) -> dict[str, Any]:
        return {"field": self.field, "map_id": self.map_id, "store": self.store}


class RouteNotFound(ServiceError):
    """No route serves ``path`` (with any method)."""

    slug = "not-found"

    def __init__(self, method: str, path: str) -> None:
        super().__init__(f"no resource at {echo_text(path, 200)} (see /docs for the routes)")
        self.method = echo_text(method, 20)
        self.path = echo_text(path, 200)

    def extensions(self) -> dict[str, Any]:
        return {"method": self.method, "path": self.path}


class MethodNotAllowed(ServiceError):
    """``path`` is served, but not with ``method``; ``allow`` lists the methods it takes."""

    slug = "method-not-allowed"

    def __init__(self, method: str, path: str, allow: list[str] | tuple[str, ...]) -> None:
        self.method = echo_text(method, 20)
        self.path = echo_text(path, 200)
        self.allow = sorted({m.strip().upper() for m in allow if m.strip()})
        super().__init__(f"{self.method} is not allowed on {self.path}; it takes "
                         f"{', '.join(self.allow) or 'no method'}")

    def extensions(self) -> dict[str, Any]:
        return {"method": self.method, "path": self.path, "allow": self.allow}

    def headers(self) -> dict[str, str]:
        return {"Allow": ", ".join(self.allow)}


class ZonesNotFound(ServiceError, LookupError):
    """The stored map ``map_id`` has no zone set."""

    slug = "zones-not-found"

    def __init__(self, map_id: str) -> None:
        super().__init__(f"map_id: the stored map {echo(map_id)} has no zone set (PUT one at "
                         "/v1/maps/{map_id}/zones)")
        self.map_id = map_id
        self.field = "map_id"

    def extensions(self) -> dict[str, Any]:
        return {"field": self.field, "map_id": self.map_id}


class PlanNotFound(ServiceError, LookupError):
    """No stored plan has this ``plan_id`` (never stored, deleted, or evicted by the
    retention bound)."""

    slug = "plan-not-found"

    def __init__(self, plan_id: str) -> None:
        super().__init__(f"plan_id: no stored plan has plan_id {echo(plan_id)} (plans are kept "
                         "until deleted or evicted, oldest first, past TRACKPLAN_PLAN_RETENTION)")
        self.plan_id = plan_id
        self.field = "plan_id"

    def extensions(self) -> dict[str, Any]:
        return {"field": self.field, "plan_id": self.plan_id}


class PayloadTooLarge(ServiceError):
    """The request body exceeds the configured limit (``limit`` in bytes)."""

    slug = "payload-too-large"

    def __init__(self, limit: int, size: int | None = None) -> None:
        got = f"{size} bytes" if size is not None else "more"
        super().__init__(f"the request body is {got}; the limit is {limit} bytes")
        self.limit = limit
        self.size = size

    def extensions(self) -> dict[str, Any]:
        return {"limit": self.limit}


class UnreadableBody(ServiceError):
    """The body could not be parsed at all (malformed JSON or multipart, not UTF-8, nested
    too deeply): the same 422 invalid-request on every route, ``field`` ``body``."""

    slug = "invalid-request"

    def __init__(self, reason: str) -> None:
        super().__init__(f"the request body cannot be parsed: {echo_text(reason, 300)}")
        self.reason = echo_text(reason, 300)

    @classmethod
    def from_http(cls, exc: BaseException) -> UnreadableBody:
        """From the 400 that FastAPI (JSON) or Starlette (multipart) raised; the reason is
        the underlying error's."""
        cause = exc.__cause__
        if isinstance(cause, UnicodeDecodeError):
            return cls(f"it is not UTF-8 text (byte {cause.start})")
        if isinstance(cause, RecursionError):
            return cls("it nests values too deeply")
        if isinstance(cause, ValueError) and "digits" in str(cause):
            return cls("it holds an integer of more digits than can be read")
        if cause is not None:
            return cls(str(cause) or type(cause).__name__)
        detail = getattr(exc, "detail", None)
        return cls(detail if isinstance(detail, str) else "malformed body")

    def extensions(self) -> dict[str, Any]:
        return {"field": "body",
                "errors": [{"loc": "body", "msg": self.reason, "type": "body_unreadable"}]}


class StoreFull(ServiceError):
    """Storing a new map would take the map store past its quota (``limit`` bytes)."""

    slug = "store-full"

    def __init__(self, limit: int, used: int, size: int) -> None:
        super().__init__(f"the map store is full: the map needs {size} bytes, {used} of the "
                         f"{limit} bytes allowed (TRACKPLAN_STORE_MAX_BYTES) are in use; "
                         "delete maps or raise the limit")
        self.limit = limit
        self.used = used
        self.size = size

    def extensions(self) -> dict[str, Any]:
        return {"limit": self.limit, "used": self.used, "size": self.size}


class _RetryLater(ServiceError):
    """A 503: retry after ``retry_after`` seconds (also sent as the Retry-After header)."""

    def __init__(self, retry_after: float, message: str) -> None:
        super().__init__(message)
        self.retry_after = retry_after

    def extensions(self) -> dict[str, Any]:
        return {"retry_after": self.retry_after}

    def headers(self) -> dict[str, str]:
        # Whole seconds, at least 1 (RFC 9110 delay-seconds).
        return {"Retry-After": str(max(1, math.ceil(self.retry_after)))}


class Overloaded(_RetryLater):
    """Every worker is busy and the queue is full; retry after ``retry_after`` seconds."""

    slug = "overloaded"

    def __init__(self, retry_after: float = 1.0, message: str | None = None) -> None:
        super().__init__(retry_after, message or "the service is at capacity; retry later")


class NotReady(_RetryLater):
    """The service is starting or draining; retry after ``retry_after`` seconds."""

    slug = "unavailable"

    def __init__(self, retry_after: float = 1.0, message: str | None = None) -> None:
        super().__init__(retry_after,
                         message or "the service is not ready (starting or shutting down)")


class RequestDeadline(ServiceError):
    """The HTTP layer's outer guard: the request ran longer than ``deadline`` seconds."""

    slug = "deadline-exceeded"

    def __init__(self, deadline: float) -> None:
        super().__init__(f"the request did not finish within its {deadline:g} s deadline")
        self.deadline = deadline

    def extensions(self) -> dict[str, Any]:
        return {"deadline": self.deadline}


class ResourceExhausted(ServiceError):
    """The job needed more memory than one worker process may hold (``limit`` bytes, None
    when unknown): the request itself is too big, so a retry does not help."""

    slug = "resource-exhausted"

    def __init__(self, limit: int | None, message: str | None = None) -> None:
        budget = f" of {limit} bytes (TRACKPLAN_WORKER_MEMORY)" if limit else ""
        super().__init__(message or f"the request needed more memory than the worker budget"
                         f"{budget}; make it smaller (a coarser map, fewer key points, a "
                         "larger sample_dt or dt)")
        self.limit = limit

    def extensions(self) -> dict[str, Any]:
        return {"limit": self.limit}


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
        items.append({"loc": loc or "body", "msg": echo_text(err.get("msg", ""), 300),
                      "type": err["type"]})
    return items


# Extensions that are reported even when null (null is information there).
_NULLABLE = frozenset({"nearest_free", "nearest_free_point"})


def _doc(slug: str, detail: str, **extensions: Any) -> tuple[int, dict]:
    status, title = PROBLEM_TYPES[slug]
    detail = echo_text(detail, MAX_DETAIL)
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
        reason = echo_text((first.get("ctx") or {}).get("error", first.get("msg", "")), 300)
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


def _point(exc: pe.PointBlocked) -> dict[str, Any]:
    # getattr: an error pickled by an older worker may lack the newer attributes.
    point = getattr(exc, "nearest_free_point", None)
    return {"field": exc.field, "x": exc.x, "y": exc.y, "nearest_free": exc.nearest_free,
            "nearest_free_point": None if point is None else {"x": point[0], "y": point[1]},
            "inside": getattr(exc, "inside", None)}


def _invalid_input(exc: pe.InvalidInput) -> dict[str, Any]:
    return {"field": exc.field, "errors": [{"loc": exc.field or "body", "msg": exc.message,
                                           "type": "value_error"}]}


#: Library class -> (problem slug, its extensions). :func:`problem_for` walks an exception's
#: MRO and takes the first class listed, so a subclass without its own row (a new kind of
#: MapError, say) gets its parent's problem type.
LIBRARY_PROBLEMS: dict[type[pe.TrackplanError], tuple[str, Callable[[Any], dict[str, Any]]]] = {
    pe.MapTooLarge: ("map-too-large",
                     lambda e: {"field": e.field, "cells": e.cells, "limit": e.limit}),
    pe.MapError: ("map-invalid", lambda e: {"field": e.field or "map"}),
    pe.StartBlocked: ("start-blocked", _point),
    pe.GoalBlocked: ("goal-blocked", _point),
    pe.KeyPointBlocked: ("key-point-blocked", lambda e: {**_point(e), "index": e.index}),
    pe.PointBlocked: ("point-blocked", _point),
    pe.ZoneInvalid: ("zone-invalid", lambda e: {"field": e.field, "zone_id": e.zone_id}),
    pe.PointInBlockedZone: ("point-in-blocked-zone",
                            lambda e: {"field": e.field, "x": e.x, "y": e.y,
                                       "zone_id": e.zone_id}),
    pe.InvalidInput: ("invalid-request", _invalid_input),
    pe.ZoneViolated: ("zone-violated", lambda e: {"field": e.field, "zone_id": e.zone_id}),
    pe.NoPath: ("goal-unreachable", lambda e: {"field": e.field, "leg": e.leg}),
    pe.PathCollision: ("path-collision", lambda e: {"field": e.field, "x": e.x, "y": e.y}),
    pe.CurvatureInfeasible: ("curvature-infeasible", lambda e: {"field": e.field}),
    pe.SolverFailed: ("solver-failed",
                      lambda e: {"field": e.field, "solver_status": e.status or None}),
    pe.DeadlineExceeded: ("deadline-exceeded", lambda e: {"field": e.field}),
}


def _library(exc: pe.TrackplanError) -> tuple[int, dict] | None:
    for cls in type(exc).__mro__:
        if cls in LIBRARY_PROBLEMS:
            slug, extensions = LIBRARY_PROBLEMS[cls]
            return _doc(slug, exc.message, **extensions(exc))
    return None


def _service(exc: ServiceError) -> tuple[int, dict]:
    return _doc(exc.slug, str(exc), **exc.extensions())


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
            "detail": echo_text(detail, MAX_DETAIL) if isinstance(detail, str) else phrase}
    return status, body


def _json_invalid(exc: json.JSONDecodeError) -> tuple[int, dict]:
    return _doc("invalid-request", f"the request is not valid JSON: {echo_text(exc, 300)}",
                field="body",
                errors=[{"loc": "body", "msg": echo_text(exc, 300), "type": "json_invalid"}])


def _unicode_invalid(exc: UnicodeDecodeError) -> tuple[int, dict]:
    return _doc("invalid-request", "the request is not UTF-8 text", field="body",
                errors=[{"loc": "body", "msg": echo_text(exc, 300), "type": "unicode_invalid"}])


def _memory(exc: MemoryError) -> tuple[int, dict]:
    return _service(ResourceExhausted(None, "the request needed more memory than is available "
                                      "(MemoryError); make it smaller"))


def _unreadable_file(exc: OSError) -> tuple[int, dict] | None:
    # The CLI reads the request from a file the user named; say which and why.
    if not exc.filename:
        return None
    reason = exc.strerror or type(exc).__name__
    return _doc("invalid-request", f"cannot read the request file {exc.filename!s}: {reason}",
                field="request")


#: Exception class -> the function that builds its ``(status, body)`` (None: not this one).
#: Looked up along the exception's MRO, most specific class first.
_PROBLEM_BUILDERS: dict[type[BaseException], Callable[[Any], tuple[int, dict] | None]] = {
    ValidationError: lambda e: _validation(e.errors(include_url=False)),
    # FastAPI's RequestValidationError is not a pydantic ValidationError but has errors().
    RequestValidationError: lambda e: _validation(list(e.errors())),
    pe.TrackplanError: _library,
    ServiceError: _service,
    json.JSONDecodeError: _json_invalid,
    UnicodeDecodeError: _unicode_invalid,
    MemoryError: _memory,
    FileNotFoundError: _unreadable_file,
    IsADirectoryError: _unreadable_file,
    PermissionError: _unreadable_file,
}

#: The classes the HTTP layer answers with their own problem document (anything else that
#: escapes a route is a generic 500).
PROBLEM_CLASSES: tuple[type[Exception], ...] = (
    RequestValidationError, ValidationError, pe.TrackplanError, ServiceError)


def problem_for(exc: BaseException) -> tuple[int, dict]:
    """The HTTP status and RFC 9457 body for ``exc``.

    The body has ``type``, ``title``, ``status``, ``detail`` and, where they apply, ``field``
    (the offending input's path), ``errors``, ``x``, ``y``, ``nearest_free``, ``index``,
    ``leg``, ``solver_status``, ``map_id``, ``limit``, ``retry_after``. Unknown exceptions
    give a 500 whose detail says nothing about the code.
    """
    for cls in type(exc).__mro__:
        build = _PROBLEM_BUILDERS.get(cls)
        if build is not None:
            result = build(exc)
            if result is not None:
                return result
            break
    http = _http_exception(exc) if isinstance(exc, Exception) else None
    if http is not None:
        return http
    return _internal()


def problem_headers(exc: BaseException) -> dict[str, str]:
    """Extra response headers for ``exc``: a :class:`ServiceError`'s own (``Retry-After``,
    whole seconds, at least 1, for :class:`Overloaded` and :class:`NotReady`); an
    ``HTTPException``'s own headers."""
    if isinstance(exc, ServiceError):
        return exc.headers()
    headers = getattr(exc, "headers", None)
    if isinstance(exc, Exception) and isinstance(headers, dict) and _http_exception(exc):
        return {str(k): str(v) for k, v in headers.items()}
    return {}
