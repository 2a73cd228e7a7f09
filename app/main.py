"""The composition root: ``create_app(settings) -> FastAPI`` wires the routers, the lifespan,
the exception handlers and the middleware around one :class:`~trackplan.app.state.ServiceState`
(``app.state.service``), which routes reach only through :mod:`trackplan.app.deps`.

Lifespan: open the map store, start the worker pool and warm it in the background (``/readyz``
answers 503 "unavailable" until every worker has built its solvers); on shutdown mark the
service draining (``/readyz`` 503 again), wait up to ``graceful_shutdown_timeout`` for admitted
jobs, stop the workers and close the store. SIGTERM marks it draining at once (the handler is
chained in front of uvicorn's, which then stops accepting connections and lets in-flight
requests finish before the lifespan's shutdown runs).

Every error leaves as ``application/problem+json`` built by
:func:`trackplan.app.errors.problem_for`: validation errors (422 with each field's ``loc``),
unknown routes and methods (404 / 405, ``about:blank``), library and service errors (their own
types), and anything unexpected (a generic 500, logged with its traceback, never sent). The
outermost middleware (:class:`RequestContext`) enforces the body limit before the body is read
(413 from Content-Length, or while counting a streamed body), honours or creates
``X-Request-ID`` and returns it, records the request metrics and writes one JSON access-log
line per request; inside it, responses of 1 kB or more are gzip-compressed for clients that
accept it.

The docs pages (/docs, /redoc) are fastapi-offline's (``FastAPIOffline``): they load their
scripts and styles from this service (``/static/docs/``, that package's files), never from
another host.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import json
import logging
import re
import signal
import threading
import time
import uuid
from collections.abc import AsyncIterator
from urllib.parse import quote

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi_offline import FastAPIOffline
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.gzip import GZipMiddleware
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from trackplan.app.errors import (
    PROBLEM_CLASSES,
    PROBLEM_MEDIA_TYPE,
    PROBLEM_TYPES,
    PayloadTooLarge,
    UnreadableBody,
    problem_for,
    problem_headers,
    problem_type,
)
from trackplan.app.logs import configure_logging
from trackplan.app.plan_store import PlanStore
from trackplan.app.settings import Settings, get_settings
from trackplan.app.state import ServiceState
from trackplan.app.store import MapStore
from trackplan.app.workers import WorkerPool

from trackplan import __version__

log = logging.getLogger("trackplan.http")

DOCS_STATIC = "/static/docs"
#: Responses of at least this many bytes are gzip-compressed when the client accepts it.
GZIP_MINIMUM_SIZE = 1000
REQUEST_ID_HEADER = "X-Request-ID"
# A client's request id is echoed only if it is short and plain (it goes into logs).
_REQUEST_ID_RE = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")
# Problem responses every operation may give (the OpenAPI document declares them all).
COMMON_PROBLEMS = {
    "404": "Unknown map_id, or no such resource",
    "413": "The request body or the map exceeds the configured limit",
    "415": "A Content-Type the operation does not take (the detail names the ones it does)",
    "422": "Invalid request (a body that cannot be parsed, or does not match the schema), or "
           "an infeasible planning problem (its own problem type)",
    "500": "Unexpected server error (generic detail)",
    "503": "Overloaded, starting or draining; see Retry-After",
}


def problem_response(exc: BaseException) -> JSONResponse:
    """The problem+json response of ``exc``."""
    status, body = problem_for(exc)
    return JSONResponse(body, status_code=status, headers=problem_headers(exc),
                        media_type=PROBLEM_MEDIA_TYPE)


# -- lifespan ---------------------------------------------------------------------------------
async def _warm(state: ServiceState) -> None:
    pool = state.require_pool()
    for attempt in range(1, 4):
        try:
            pids = await pool.warm()
            state.ready = not state.draining
            log.info("ready: %d worker processes warmed", len(pids), extra={"pids": pids})
            return
        except Exception:
            log.exception("warming the worker pool failed (attempt %d of 3)", attempt)
            pool.restart("warm-up failed")
    log.error("the worker pool could not be started; /readyz stays 503")


def _chain_sigterm(state: ServiceState):
    """Mark the service draining on SIGTERM, then run the previous handler (uvicorn's)."""
    if threading.current_thread() is not threading.main_thread():
        return None  # TestClient runs the lifespan in another thread; no signals there
    previous = signal.getsignal(signal.SIGTERM)

    def handler(signum, frame):
        state.draining = True
        state.ready = False
        if callable(previous):
            previous(signum, frame)
        elif previous == signal.SIG_DFL:
            raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    return previous


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    state: ServiceState = app.state.service
    s = state.settings
    state.store = MapStore(s.db, map_cache=s.map_cache, costmap_cache=s.costmap_cache,
                           max_bytes=s.store_max_bytes)
    state.plans = PlanStore(s.db)
    state.pool = WorkerPool(s, on_event=state.metrics.event)
    state.pool.start()
    pool = state.pool
    state.metrics.jobs_in_flight.set_function(lambda: pool.admitted)
    state.warm_task = asyncio.create_task(_warm(state))
    previous = _chain_sigterm(state)
    log.info("starting", extra={"db": s.db, "workers": s.workers,
                                "admission_limit": s.admission_limit})
    try:
        yield
    finally:
        state.draining = True
        state.ready = False
        drained = await pool.drain(s.graceful_shutdown_timeout)
        if not drained:
            log.warning("shutting down with %d jobs still admitted", pool.admitted)
        if state.warm_task is not None and not state.warm_task.done():
            state.warm_task.cancel()
        await asyncio.get_running_loop().run_in_executor(
            None, lambda: pool.shutdown(force=not drained))
        state.store.close()
        state.plans.close()
        if previous is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, previous)
        log.info("stopped")


# -- middleware -------------------------------------------------------------------------------
class _BodyTooLarge(StarletteHTTPException):
    """Raised from ``receive`` when a streamed body passes the limit; an HTTPException so that
    FastAPI's body parsing re-raises it instead of turning it into a 400."""

    def __init__(self, limit: int) -> None:
        super().__init__(status_code=413, detail=f"the request body exceeds {limit} bytes")
        self.limit = limit


class RequestContext:
    """Request id, body limit, metrics and the access log, as a pure ASGI middleware (it sees
    the body as it streams, which ``BaseHTTPMiddleware`` would buffer)."""

    def __init__(self, app: ASGIApp, *, state: ServiceState, fastapi_app: FastAPI) -> None:
        self.app = app
        self.state = state
        self.fastapi_app = fastapi_app

    def _route(self, scope: Scope) -> str:
        route = scope.get("route")
        if route is not None and getattr(route, "path", None):
            return route.path
        for candidate in self.fastapi_app.router.routes:
            match, _ = candidate.matches(scope)
            if match == Match.FULL:
                return getattr(candidate, "path", "unmatched")
        return "unmatched"

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        given = headers.get(REQUEST_ID_HEADER.lower(), "")
        request_id = given if _REQUEST_ID_RE.match(given) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id
        limit = self.state.settings.max_body_bytes
        status = 500
        response_started = False
        metrics = self.state.metrics

        async def send_with_id(message: Message) -> None:
            nonlocal status, response_started
            if message["type"] == "http.response.start":
                status = message["status"]
                response_started = True
                MutableHeaders(scope=message)[REQUEST_ID_HEADER] = request_id
            await send(message)

        received = 0

        async def counted_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise _BodyTooLarge(limit)
            return message

        metrics.in_progress.inc()
        try:
            declared = headers.get("content-length")
            too_large = declared is not None and declared.isdigit() and int(declared) > limit
            if too_large:
                metrics.rejected.labels("payload_too_large").inc()
                # Answer before reading: the server discards the rest of the body.
                await problem_response(PayloadTooLarge(limit, int(declared)))(
                    scope, receive, send_with_id)
            else:
                try:
                    await self.app(scope, counted_receive, send_with_id)
                except _BodyTooLarge:
                    metrics.rejected.labels("payload_too_large").inc()
                    if response_started:
                        raise
                    await problem_response(PayloadTooLarge(limit))(scope, receive, send_with_id)
                except Exception as exc:
                    log.error("unhandled error", exc_info=exc, extra={"request_id": request_id})
                    if response_started:
                        raise
                    status = 500
                    await problem_response(exc if _is_known(exc) else _Internal())(
                        scope, receive, send_with_id)
        finally:
            metrics.in_progress.dec()
            elapsed = time.perf_counter() - started
            route = self._route(scope)
            metrics.observe_request(scope["method"], route, status, elapsed)
            log.info(
                "%s %s %d", scope["method"], scope["path"], status,
                extra={"request_id": request_id, "method": scope["method"], "route": route,
                       "path": scope["path"], "status": status,
                       "duration_ms": round(elapsed * 1000, 3)},
            )


class _Internal(Exception):
    """Stands in for an unexpected exception so its text never reaches the client."""


def _is_known(exc: BaseException) -> bool:
    return isinstance(exc, PROBLEM_CLASSES)


# -- handlers ---------------------------------------------------------------------------------
def _install_handlers(app: FastAPI) -> None:
    async def on_http(request, exc: StarletteHTTPException):
        if isinstance(exc, _BodyTooLarge):
            app.state.service.metrics.rejected.labels("payload_too_large").inc()
            return problem_response(PayloadTooLarge(exc.limit))
        if exc.status_code == 400:
            # FastAPI's "error parsing the body" (JSON that is not UTF-8, too deep, an integer
            # past the digit limit) and Starlette's malformed multipart: one answer everywhere.
            return problem_response(UnreadableBody.from_http(exc))
        if exc.status_code == 404:
            redirect = _slash_redirect(app, request.scope)
            if redirect is not None:
                return redirect
        return problem_response(exc)

    async def on_known(request, exc: Exception):
        return problem_response(exc)

    async def on_unexpected(request, exc: Exception):
        log.error("unhandled error", exc_info=exc,
                  extra={"request_id": request.scope.get("state", {}).get("request_id")})
        return problem_response(_Internal())

    app.add_exception_handler(StarletteHTTPException, on_http)
    for cls in PROBLEM_CLASSES:
        app.add_exception_handler(cls, on_known)
    app.add_exception_handler(Exception, on_unexpected)


def _slash_redirect(app: FastAPI, scope: Scope) -> Response | None:
    """The 307 to the same path with its trailing slash toggled, when a route serves that
    path; ``Location`` is relative (the path and query only), never built from the Host
    header. Starlette's own redirect (turned off in :func:`create_app`) would build an
    absolute URL from whatever Host the client sent."""
    path = scope.get("path", "")
    if scope.get("type") != "http" or path in ("", "/"):
        return None
    other = dict(scope)
    other["path"] = path.rstrip("/") if path.endswith("/") else path + "/"
    if not other["path"] or not any(route.matches(other)[0] is not Match.NONE
                                    for route in app.router.routes):
        return None
    query = scope.get("query_string", b"").decode("latin-1")
    # One leading slash: "//host/..." would be a network-path reference to another host.
    target = "/" + quote(other["path"], safe="/:@!$&'()*+,;=-._~").lstrip("/")
    location = target + (f"?{query}" if query else "")
    return RedirectResponse(location, status_code=307)


# -- OpenAPI ----------------------------------------------------------------------------------
def _problem_content(code: str) -> dict:
    """The problem+json content of a status, with one example per problem type it has."""
    examples = {
        slug: {"summary": title, "value": {"type": problem_type(slug), "title": title,
                                           "status": status, "detail": f"({title.lower()})"}}
        for slug, (status, title) in PROBLEM_TYPES.items() if str(status) == code
    }
    media: dict = {"schema": {"$ref": "#/components/schemas/ProblemDocument"}}
    if examples:
        media["examples"] = examples
    return {PROBLEM_MEDIA_TYPE: media}


def _openapi(app: FastAPI) -> dict:
    """FastAPI's document with the problem responses declared on every operation (and
    FastAPI's default application/json 422 replaced by the problem+json one)."""
    if app.openapi_schema:
        return app.openapi_schema
    from trackplan.app.schemas import ProblemDocument

    doc = get_openapi(title=app.title, version=app.version, description=app.description,
                      routes=app.routes)
    components = doc.setdefault("components", {}).setdefault("schemas", {})
    problem_schema = ProblemDocument.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in problem_schema.pop("$defs", {}).items():
        components.setdefault(name, sub)
    components["ProblemDocument"] = problem_schema
    for path_item in doc.get("paths", {}).values():
        for method, operation in path_item.items():
            if method not in ("get", "post", "put", "delete", "patch"):
                continue
            responses = operation.setdefault("responses", {})
            for code, description in COMMON_PROBLEMS.items():
                if code == "415" and "requestBody" not in operation:
                    continue
                entry = copy.deepcopy(responses.get(code, {}))
                if code == "422" or not entry.get("description"):
                    entry["description"] = description
                if code == "422" or "content" not in entry:
                    entry["content"] = _problem_content(code)
                if code == "503":
                    entry["headers"] = {"Retry-After": {
                        "description": "seconds to wait before retrying",
                        "schema": {"type": "integer", "minimum": 1}}}
                responses[code] = entry
    # FastAPI's own 422 schemas are no longer referenced once the problem document replaces them.
    text = json.dumps(doc["paths"])
    for unused in ("HTTPValidationError", "ValidationError"):
        if f'"#/components/schemas/{unused}"' not in text:
            components.pop(unused, None)
    app.openapi_schema = doc
    return doc


# -- the app ----------------------------------------------------------------------------------
def create_app(settings: Settings | None = None) -> FastAPI:
    """The trackplan service with ``settings`` (default:
    :func:`trackplan.app.settings.get_settings`)."""
    from trackplan.app.routes import health, maps, plans, simulations, stored_plans, viewer

    settings = settings or get_settings()
    configure_logging(settings.log_level)
    # The access log is RequestContext's JSON line; uvicorn's own would log each request twice.
    logging.getLogger("uvicorn.access").disabled = True
    state = ServiceState(settings)
    app = FastAPIOffline(
        title="trackplan",
        version=__version__,
        description=(
            "Timed, trackable trajectories for differential-drive robots. Store a site map "
            "once (`POST /v1/maps`), then plan by `map_id` (`POST /v1/plans`) and replay a "
            "trajectory with the bounded tracking controller (`POST /v1/simulations`). "
            "Every error is `application/problem+json` (RFC 9457)."
        ),
        # The docs pages load swagger-ui and redoc from this service (the files of the
        # fastapi-offline package), never from another host; the default validator badge
        # would load an image from one.
        static_url=DOCS_STATIC,
        swagger_ui_parameters={"validatorUrl": None, "tryItOutEnabled": True},
        lifespan=_lifespan,
    )
    app.state.service = state
    # Trailing-slash redirects come from _slash_redirect (a relative Location) instead.
    app.router.redirect_slashes = False
    for module in (plans, stored_plans, simulations, maps, health, viewer):
        app.include_router(module.router)
    _install_handlers(app)
    # Inside RequestContext: JSON of 1 kB or more is gzip-compressed for clients that accept
    # it (a plan of 400 kB leaves as about 100 kB); images and compressed types pass as they are.
    app.add_middleware(GZipMiddleware, minimum_size=GZIP_MINIMUM_SIZE, compresslevel=6)
    app.add_middleware(RequestContext, state=state, fastapi_app=app)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app

