"""The composition root: ``create_app(settings) -> FastAPI`` wires the routers, the lifespan,
the exception handlers and the middleware around one :class:`~trackplan.app.state.ServiceState`
(``app.state.service``), which routes reach only through :mod:`trackplan.app.deps`.

Lifespan: open the map store (metadata only: this process decodes no grids, so its store keeps
no cache), start the worker pool and warm it in the background (``/readyz`` answers 503
"unavailable" until every worker has built its solvers); on shutdown mark the service draining
(``/readyz`` 503 again), wait up to ``graceful_shutdown_timeout`` for admitted jobs, stop the
workers and close the store. SIGTERM starts the drain at once and keeps serving while it runs:
``/readyz`` answers 503 "draining", jobs that have not started are answered 503, running ones
finish; only then is uvicorn's own handler called (it stops accepting connections and runs the
lifespan's shutdown). ``clean_shutdown`` on the service state records whether the drain ended
with no job left, which ``trackplan serve`` turns into its exit status (0).

Every error leaves as ``application/problem+json`` built by
:func:`trackplan.app.errors.problem_for`: validation errors (422 with each field's ``loc``),
unknown routes and methods (404 ``not-found``, 405 ``method-not-allowed`` with ``Allow``),
library and service errors (their own types), and anything unexpected (a generic 500,
logged with its traceback, never sent). The outermost middleware (:class:`RequestContext`)
enforces the body limit before the body is read (413 from Content-Length, or while counting
a streamed body), honours or creates ``X-Request-ID`` and returns it, records the request
metrics and writes one JSON access-log line per request; inside it, responses of 1 kB or more
are gzip-compressed for clients that accept it.

The docs pages (/docs, /redoc) are fastapi-offline's (``FastAPIOffline``): they load their
scripts and styles from this service (``/static/docs/``, that package's files), never from
another host.
"""

from __future__ import annotations

import asyncio
import contextlib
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

from trackplan import __version__
from trackplan.app.errors import (
    PROBLEM_CLASSES,
    PROBLEM_MEDIA_TYPE,
    PROBLEM_TYPES,
    MethodNotAllowed,
    PayloadTooLarge,
    RouteNotFound,
    UnreadableBody,
    problem_for,
    problem_headers,
    problem_type,
)
from trackplan.app.logs import configure_logging
from trackplan.app.plan_store import PlanStore
from trackplan.app.service import redact_url
from trackplan.app.settings import Settings, get_settings
from trackplan.app.state import ServiceState
from trackplan.app.store import MapStore
from trackplan.app.workers import WorkerPool

log = logging.getLogger("trackplan.http")

DOCS_STATIC = "/static/docs"
#: Responses of at least this many bytes are gzip-compressed when the client accepts it.
GZIP_MINIMUM_SIZE = 1000
#: The gzip level (nginx's default): in the event loop a 1300-sample plan (335 kB) takes about
#: 3 ms at level 1 against 20 ms at level 6, for an answer about 10 % larger (115 kB, not 105).
GZIP_LEVEL = 1
REQUEST_ID_HEADER = "X-Request-ID"
# A client's request id is echoed only if it is short and plain (it goes into logs).
_REQUEST_ID_RE = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")
# The problem types each operation can answer, by (method, path template); the OpenAPI
# document lists exactly these under their statuses (an operation missing here is a test
# failure), plus 415 (``about:blank``) on operations with a request body and internal-error
# (500) everywhere. Unknown paths (404 not-found) and methods (405 method-not-allowed) belong
# to no operation; the document's description names them.
_BODY = ("invalid-request", "payload-too-large")
_STORED = ("invalid-request", "map-not-found", "unavailable")
_PLAN = ("invalid-request", "plan-not-found", "unavailable")
_EXPORT = (*_PLAN, "deadline-exceeded", "resource-exhausted", "overloaded")
ROUTE_PROBLEMS: dict[tuple[str, str], tuple[str, ...]] = {
    ("post", "/v1/plans"): (
        *_BODY, "map-invalid", "map-too-large", "map-not-found", "start-blocked",
        "goal-blocked", "key-point-blocked", "point-blocked", "goal-unreachable",
        "path-collision", "curvature-infeasible", "heading-unreachable", "key-point-removed",
        "direction-conflict", "solver-failed", "deadline-exceeded",
        "resource-exhausted", "overloaded", "unavailable", "zone-invalid",
        "point-in-blocked-zone", "zone-violated"),
    # the batch's own problems (its envelope); each plan's problem is inside the 200 answer
    ("post", "/v1/plans/batch"): (*_BODY, "deadline-exceeded", "resource-exhausted",
                                  "overloaded", "unavailable"),
    ("post", "/v1/simulations"): (*_BODY, "deadline-exceeded", "resource-exhausted",
                                  "overloaded", "unavailable"),
    # uploads are decoded and stored by the workers, under admission, deadline and budget
    ("post", "/v1/maps"): (*_BODY, "map-invalid", "map-too-large", "store-full",
                           "deadline-exceeded", "resource-exhausted", "overloaded",
                           "unavailable"),
    ("get", "/v1/maps"): ("invalid-request", "unavailable"),
    ("get", "/v1/maps/{map_id}"): _STORED,
    ("delete", "/v1/maps/{map_id}"): _STORED,
    ("get", "/v1/maps/{map_id}/image"): _STORED,
    # zone sets are validated against the decoded map in a worker
    ("put", "/v1/maps/{map_id}/zones"): (*_BODY, "map-not-found", "zone-invalid",
                                         "deadline-exceeded", "resource-exhausted",
                                         "overloaded", "unavailable"),
    ("get", "/v1/maps/{map_id}/zones"): (*_STORED, "zones-not-found"),
    ("delete", "/v1/maps/{map_id}/zones"): (*_STORED, "zones-not-found"),
    ("get", "/v1/plans"): ("invalid-request", "unavailable"),
    ("get", "/v1/plans/{plan_id}"): _PLAN,
    ("get", "/v1/plans/{plan_id}/request"): _PLAN,
    ("delete", "/v1/plans/{plan_id}"): _PLAN,
    # exports run in a worker, under admission, deadline and memory budget
    ("get", "/v1/plans/{plan_id}/vda5050"): _EXPORT,
    ("get", "/v1/plans/{plan_id}/path"): _EXPORT,
    ("get", "/v1/plans/{plan_id}/trajectory.csv"): _EXPORT,
    ("get", "/livez"): (),
    ("get", "/readyz"): ("unavailable",),
    ("get", "/metrics"): (),
}
# With API keys (TRACKPLAN_API_KEYS_FILE) every /v1 operation may answer 401 unauthorized,
# and those naming a map or plan (a path id, or a plan's map_id) 403 forbidden.
for (_method, _path), _slugs in list(ROUTE_PROBLEMS.items()):
    if _path.startswith("/v1/"):
        _names_one = "{" in _path or (_method == "post" and _path.startswith("/v1/plans"))
        ROUTE_PROBLEMS[(_method, _path)] = (*_slugs, "unauthorized",
                                            *(("forbidden",) if _names_one else ()))
_STATUS_TEXT = {
    "401": "No valid API key (see WWW-Authenticate)",
    "403": "The key's tenant does not own this resource",
    "404": "Not found", "413": "Too large", "415": "A Content-Type the operation does not "
    "take (`about:blank`; the detail names the ones it does)", "422": "Invalid or infeasible",
    "500": "Unexpected server error (generic detail)", "503": "Retry later (see Retry-After)",
    "507": "Insufficient storage",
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
    """On SIGTERM mark the service draining, drain the pool while still serving, then run the
    previous handler (uvicorn's). A second SIGTERM runs it at once."""
    if threading.current_thread() is not threading.main_thread():
        return None  # TestClient runs the lifespan in another thread; no signals there
    previous = signal.getsignal(signal.SIGTERM)
    loop = asyncio.get_running_loop()
    tasks: set[asyncio.Task] = set()

    def stop(signum, frame):
        if callable(previous):
            previous(signum, frame)
        elif previous == signal.SIG_DFL:
            raise SystemExit(128 + signum)

    async def drain_then_stop(signum, frame) -> None:
        pool = state.pool
        drained = True
        if pool is not None:
            drained = await pool.drain(state.settings.graceful_shutdown_timeout)
        state.clean_shutdown = drained
        log.info("drained" if drained else "drain timed out", extra={
            "jobs_left": pool.admitted if pool is not None else 0})
        stop(signum, frame)

    def start_drain(signum, frame) -> None:
        if state.pool is not None:
            state.pool.begin_drain()
        task = loop.create_task(drain_then_stop(signum, frame))
        tasks.add(task)
        task.add_done_callback(tasks.discard)

    def handler(signum, frame):
        if state.draining:
            stop(signum, frame)
            return
        state.draining = True
        state.ready = False
        log.info("SIGTERM: draining")
        loop.call_soon_threadsafe(start_drain, signum, frame)

    signal.signal(signal.SIGTERM, handler)
    return previous


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    state: ServiceState = app.state.service
    s = state.settings
    # Maps are decoded, stored and planned on in the workers: this process reads metadata only.
    state.store = MapStore(s.db, map_cache=0, costmap_cache=0, max_bytes=s.store_max_bytes,
                           pool_size=s.db_pool_size)
    state.plans = PlanStore(s.db, pool_size=s.db_pool_size)
    state.pool = WorkerPool(s, on_event=state.metrics.event)
    state.pool.start()
    pool = state.pool
    state.metrics.jobs_in_flight.set_function(lambda: pool.admitted)
    state.warm_task = asyncio.create_task(_warm(state))
    previous = _chain_sigterm(state)
    log.info("starting", extra={"db": redact_url(s.db), "workers": s.workers,
                                "admission_limit": s.admission_limit})
    try:
        yield
    finally:
        state.draining = True
        state.ready = False
        drained = await pool.drain(s.graceful_shutdown_timeout)
        state.clean_shutdown = state.clean_shutdown is not False and drained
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
            return problem_response(RouteNotFound(request.method, request.url.path))
        if exc.status_code == 405:
            return problem_response(MethodNotAllowed(request.method, request.url.path,
                                                     _allowed_methods(app, request.scope, exc)))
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


def _allowed_methods(app: FastAPI, scope: Scope, exc: StarletteHTTPException) -> list[str]:
    """Every method some route serves this path with (Starlette's own ``Allow`` names only the
    first route that matched the path, and ``GET`` and ``POST /v1/maps`` are two routes)."""
    methods: set[str] = set()

    def walk(routes) -> None:
        for route in routes:
            included = getattr(route, "original_router", None)  # an include_router()
            if included is not None:
                walk(included.routes)
            elif getattr(route, "methods", None) and route.matches(scope)[0] is not Match.NONE:
                methods.update(route.methods)

    walk(app.router.routes)
    if not methods:
        given = (exc.headers or {}).get("Allow", "")
        methods.update(m.strip() for m in given.split(","))
    return sorted(methods)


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
def _problem_content(slugs: list[str]) -> dict:
    """The problem+json content of one status: one example per problem type."""
    examples = {}
    for slug in slugs:
        status, title = PROBLEM_TYPES[slug]
        value = {"type": problem_type(slug), "title": title, "status": status,
                 "detail": f"({title.lower()})"}
        if slug == "invalid-request":
            value.update(detail="the request body is not valid JSON: Expecting value",
                         field="body", errors=[{"loc": "body", "msg": "Expecting value",
                                                "type": "json_invalid"}])
        examples[slug] = {"summary": f"{slug}: {title}", "value": value}
    return {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemDocument"},
                                 "examples": examples}}


def _problem_responses(method: str, path: str, operation: dict) -> dict[str, dict]:
    """The error responses of one operation, from :data:`ROUTE_PROBLEMS`."""
    slugs = [*ROUTE_PROBLEMS.get((method, path), ()), "internal-error"]
    by_status: dict[str, list[str]] = {}
    for slug in slugs:
        by_status.setdefault(str(PROBLEM_TYPES[slug][0]), []).append(slug)
    out: dict[str, dict] = {}
    for code, group in by_status.items():
        entry = {"description": f"{_STATUS_TEXT.get(code, 'Error')}: "
                                + ", ".join(f"`{slug}`" for slug in group),
                 "content": _problem_content(group)}
        if code == "503":
            entry["headers"] = {"Retry-After": {
                "description": "seconds to wait before retrying",
                "schema": {"type": "integer", "minimum": 1}}}
        out[code] = entry
    if "requestBody" in operation:
        out["415"] = {"description": _STATUS_TEXT["415"], "content": {PROBLEM_MEDIA_TYPE: {
            "schema": {"$ref": "#/components/schemas/ProblemDocument"}}}}
    return out


def _examples_as_written(doc: dict, routes: list) -> None:
    """Put each route's request and response examples back as written: FastAPI writes the
    document with ``exclude_none``, which drops an example's explicit nulls (``"a_max": null``
    is the unbounded model, leaving it out means the default), so "Try it out" would send
    another request than the example shows."""
    for route in routes:
        for method in getattr(route, "methods", None) or ():
            operation = doc.get("paths", {}).get(route.path, {}).get(method.lower())
            if operation is None:
                continue
            field = getattr(route, "body_field", None)
            examples = getattr(getattr(field, "field_info", None), "openapi_examples", None)
            for content in operation.get("requestBody", {}).get("content", {}).values():
                if examples and "examples" in content:
                    content["examples"] = json.loads(json.dumps(examples))
            for code, response in (getattr(route, "responses", None) or {}).items():
                for media, given in (response.get("content") or {}).items():
                    shown = operation.get("responses", {}).get(str(code), {}).get(
                        "content", {}).get(media)
                    if shown is not None and "examples" in given:
                        shown["examples"] = json.loads(json.dumps(given["examples"]))


def _openapi(app: FastAPI) -> dict:
    """FastAPI's document with each operation's problem responses (:data:`ROUTE_PROBLEMS`,
    replacing FastAPI's default application/json 422) and the real plan example."""
    if app.openapi_schema:
        return app.openapi_schema
    from trackplan.app.schemas import ProblemDocument

    # The served job routes read their bodies as bytes; their typed twins document them.
    doc = get_openapi(title=app.title, version=app.version, description=app.description,
                      routes=[*app.routes, *app.state.schema_routes])
    _examples_as_written(doc, [*app.routes, *app.state.schema_routes])
    components = doc.setdefault("components", {}).setdefault("schemas", {})
    problem_schema = ProblemDocument.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in problem_schema.pop("$defs", {}).items():
        components.setdefault(name, sub)
    components["ProblemDocument"] = problem_schema
    for path, path_item in doc.get("paths", {}).items():
        for method, operation in path_item.items():
            if method not in ("get", "post", "put", "delete", "patch"):
                continue
            responses = operation.setdefault("responses", {})
            # Only the operation's own problem types: FastAPI's default 422 and any error
            # response a route declared are replaced by the table's.
            for code in [c for c in responses if c[:1] in ("4", "5")]:
                del responses[code]
            responses.update(_problem_responses(method, path, operation))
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
    from trackplan.app.routes import (
        batch,
        health,
        maps,
        plans,
        simulations,
        stored_plans,
        viewer,
        zones,
    )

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
            "Every error is `application/problem+json` (RFC 9457) with its own `type` "
            "(`https://trackplan.dev/problems/<slug>`); each operation lists the types it can "
            "answer. A path no route serves is 404 `not-found`, a method the path does not "
            "take 405 `method-not-allowed` (with `Allow`); a body that cannot be parsed "
            "(malformed JSON) is 422 `invalid-request` with `field` `body`."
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
    for module in (plans, batch, stored_plans, simulations, maps, zones, health, viewer):
        app.include_router(module.router)
    app.state.schema_routes = [*plans.schema_router.routes, *batch.schema_router.routes,
                               *simulations.schema_router.routes]
    _install_handlers(app)
    # Inside RequestContext: JSON of 1 kB or more is gzip-compressed for clients that accept
    # it (a plan of 400 kB leaves as about 130 kB); images and compressed types pass as they are.
    if settings.api_keys_file:  # inside RequestContext: refusals get a request id and a log line
        from trackplan.app.tenants import TenantAuth, load_keys

        app.add_middleware(TenantAuth, keys=load_keys(settings.api_keys_file))
    app.add_middleware(GZipMiddleware, minimum_size=GZIP_MINIMUM_SIZE, compresslevel=GZIP_LEVEL)
    app.add_middleware(RequestContext, state=state, fastapi_app=app)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app

