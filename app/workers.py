"""CPU and memory work off the event loop: a pool of worker processes with admission control,
a queue timeout, a compute deadline and a memory budget per worker.

Why processes: A* and the CasADi NLP hold the GIL or are not thread-safe, so threads give
neither parallelism nor safety. Each worker process builds its solvers once (the initializer
runs a tiny plan, which also compiles the numba search) and keeps its own map store
connection and caches (decoded grids, inflated costmaps; both bounded by count and bytes).

Why our own pool: a job past its deadline may be stuck in native code that cannot be
interrupted, so the only remedy is to kill the one process running it and start another.
``concurrent.futures.ProcessPoolExecutor`` cannot kill one worker (only by reaching into its
private ``_processes`` and breaking the whole pool); pebble's ``ProcessPool`` can, but offers
no public way to know its workers' pids or to wait until every worker has finished its
initializer, which ``/readyz`` needs. So each worker here is a ``multiprocessing`` process we
own, talking over its own pipe: one job at a time, ``(fn, arg, raw)`` in (with ``raw`` the
argument follows as one byte message, so a 30 MB request body is never pickled or copied in
the service process) and ``("ok", result)``, ``("error", exception)`` or ``("memory",
detail)`` out, after one ``("ready", pid)`` when its initializer is done. The public seam is
:class:`WorkerPool`: :meth:`~WorkerPool.run` (or :meth:`~WorkerPool.admission` then
:meth:`~WorkerPool.execute`, for a route that must hold its admission while it reads the
body), :meth:`~WorkerPool.warm`, :meth:`~WorkerPool.drain`, :meth:`~WorkerPool.restart`
(every worker), :meth:`~WorkerPool.pids`, and ``generation``, which counts replacements.

- Start method: ``forkserver`` where available (``spawn`` elsewhere), never ``fork``: the
  service process runs threads (uvicorn, sqlite, the pipe readers), and forking a threaded
  process can copy held locks.
- Admission: at most ``settings.admission_limit`` jobs are admitted at once (reading their
  body, waiting for a worker or running); the next one raises
  :class:`trackplan.app.errors.Overloaded` (503 with Retry-After) at once instead of queueing
  without bound. Routes with a body take their admission *before* reading it, so the service
  process holds at most that many bodies.
- Two budgets, counted apart. Queue: an admitted job waits at most
  ``settings.queue_timeout`` s for a ready worker; past it the job never started, nothing is
  killed, and the answer is :class:`~trackplan.app.errors.Overloaded` (503, Retry-After).
  Compute: ``settings.request_timeout`` s from the moment the job is handed to a worker; past
  it that one worker is killed and replaced (the others keep serving) and the request gets
  :class:`~trackplan.app.errors.RequestDeadline` (422 deadline-exceeded: the job as posed needs
  more). Only ready workers are handed jobs: a replacement's warm-up counts as queue time of
  whoever waits for it, never as anyone's compute time.
- Memory: each worker may hold ``settings.worker_memory_limit`` bytes (resident). Two guards
  enforce it. In the worker, once its initializer is done, ``RLIMIT_DATA`` is set to its data
  size then plus the budget left over its resident size then, so a large numpy (or numba, or
  malloc) allocation fails at once with ``MemoryError`` instead of swapping or meeting the OOM
  killer; the worker answers ``("memory", detail)`` and exits. In the service process, the
  thread that waits for a job's answer samples the worker's resident size (``/proc/<pid>/statm``,
  every 0.1 s) and kills it past the budget: that catches what the rlimit does not count
  (file-backed and shared pages) and allocators that do not raise. Either way the worker is
  replaced and the request gets :class:`~trackplan.app.errors.ResourceExhausted` (422
  resource-exhausted: the request is too big, resending it fails the same way). A worker that
  dies on its own with its last sampled size at 90 % of the budget or more is counted the same
  way (native code that aborts when an allocation fails).
- A worker that dies under a job otherwise (a crash) is replaced the same way and the job is
  retried once on another worker; a second crash raises :class:`WorkerCrashed`, a
  :class:`~trackplan.app.errors.NotReady`, which the app answers as 503 "unavailable" with
  Retry-After.
- Draining (:meth:`~WorkerPool.drain`, on SIGTERM): jobs still waiting for a worker and new
  ones are answered :class:`~trackplan.app.errors.NotReady` (503, Retry-After) at once; the
  running ones finish.
- Workers never outlive the service process. Each worker asks the kernel for SIGKILL when its
  parent dies (``prctl(PR_SET_PDEATHSIG)`` through ctypes, Linux) and closes its copy of the
  forkserver's "alive" pipe, whose last writer is then the service process: when that dies
  (even by kill -9) the forkserver reads EOF and exits, and the kernel kills its children,
  the workers, wherever they are (in native code too). A watchdog thread in each worker is
  the fallback elsewhere: it exits the process when the service process is gone (a pidfd, or
  polling the parent pid).
- Workers run at ``nice`` +5 (:data:`WORKER_NICENESS`): when every worker is busy, the service
  process (``/livez``, admission, the pipes) still gets the CPU at once.
- Results cross the process boundary as :class:`JobResult` (status, JSON body bytes, headers
  and a small report summary for the metrics), never as exceptions: some ``planner.errors``
  classes take required keyword-only arguments and so do not unpickle.
- Blocking pipe reads run in a small thread pool of the parent (one thread per busy worker,
  and one short-lived thread per starting worker), never on the event loop.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import ctypes
import functools
import gc
import json
import logging
import multiprocessing
import multiprocessing.process
import os
import select
import signal
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from trackplan.app.errors import NotReady, Overloaded, RequestDeadline, ResourceExhausted
from trackplan.app.tenants import as_tenant, current_tenant

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.app.settings import Settings
    from trackplan.app.store import MapStore

log = logging.getLogger("trackplan.workers")

#: s between two looks at a busy worker (its answer, its resident size, the deadline).
POLL_INTERVAL = 0.1
#: s a new worker may take to import and warm up before it is given up as stuck.
START_TIMEOUT = 300.0
#: Replacement workers that may die while starting in a row before the pool stops trying.
MAX_START_FAILURES = 3
#: A worker that died with this share of its budget resident is counted as out of memory.
NEAR_BUDGET = 0.9
#: Workers run this much nicer than the service process, so that health checks, admission
#: and the pipes keep their share of the CPU when every worker is busy.
WORKER_NICENESS = 5


@dataclass(frozen=True)
class JobResult:
    """What a worker returns: an HTTP status, the JSON body (a response or a problem document,
    UTF-8 bytes), extra headers, and for plans a summary of the report for the metrics:
    ``{"stage_times": {stage: s}, "timing_method": str, "timing_status": str,
    "iterations": int}``. ``problem_type`` is the problem's ``type`` URI on failure."""

    status: int
    body: bytes
    headers: dict[str, str] = field(default_factory=dict)
    report: dict[str, Any] | None = None
    problem_type: str | None = None

    @property
    def ok(self) -> bool:
        return self.status < 400


@dataclass(frozen=True)
class WorkerOptions:
    """What a new worker process needs: its store and caches, the cell limit, whether to warm
    up, the log level, its memory budget (bytes, None: none), the service process's pid and
    the store quota (TRACKPLAN_STORE_MAX_BYTES: uploads are stored by the workers)."""

    db: str
    map_cache: int
    map_cache_bytes: int
    costmap_cache: int
    costmap_cache_bytes: int
    max_cells: int
    warmup: bool
    log_level: str
    memory_limit: int | None
    service_pid: int
    store_max_bytes: int | None = None
    plan_retention: int = 10_000
    db_pool_size: int = 4

    @classmethod
    def of(cls, s: Settings) -> WorkerOptions:
        return cls(db=s.db, map_cache=s.map_cache, map_cache_bytes=s.map_cache_limit,
                   costmap_cache=s.costmap_cache, costmap_cache_bytes=s.costmap_cache_limit,
                   max_cells=s.max_cells, warmup=s.warmup, log_level=s.log_level,
                   memory_limit=s.worker_memory_limit, service_pid=os.getpid(),
                   store_max_bytes=s.store_max_bytes, plan_retention=s.plan_retention,
                   db_pool_size=s.db_pool_size)


# -- the worker side --------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(options: WorkerOptions) -> None:
    """Initializer of each worker process: its own store connection, then the warm-up."""
    # Ctrl-C reaches the whole process group; the parent decides when workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from trackplan.app.logs import configure_logging
    from trackplan.app.store import MapStore

    configure_logging(options.log_level)
    from trackplan.planner import search

    # One worker per core already keeps the cores busy: a route searched on more threads
    # than that halves the service's throughput (bench service, synthetic warehouse).
    search.limit_search_threads(1)
    _WORKER["store"] = MapStore(
        options.db, map_cache=options.map_cache, costmap_cache=options.costmap_cache,
        map_cache_bytes=options.map_cache_bytes, costmap_cache_bytes=options.costmap_cache_bytes,
        max_bytes=options.store_max_bytes, pool_size=options.db_pool_size)
    _WORKER["max_cells"] = options.max_cells
    _WORKER["plan_retention"] = options.plan_retention
    if options.warmup:
        warm()


def warm() -> float:
    """Build this process's solvers and compiled search once by planning a tiny problem with
    each timing method; returns the wall time in s. Also used at image build time so numba's
    cache files are written into the image."""
    from trackplan.planner import Pose, Problem, RobotLimits, plan
    from trackplan.planner.maps import OccupancyGrid
    from trackplan.planner.problem import PlanOptions

    t0 = time.perf_counter()
    grid = OccupancyGrid.from_rows(
        ["............", "....@@......", "....@@......", "............"], resolution=0.25
    )
    robot = RobotLimits(radius=0.0, v_min=0.1, v_max=1.0, omega_max=0.785, a_max=1.0)
    for timing in ("closed_form", "nlp"):
        problem = Problem(
            grid=grid, start=Pose(0.125, 0.125), goal=Pose(2.875, 0.875), robot=robot,
            options=PlanOptions(timing=timing),
        )
        try:
            plan(problem)
        except Exception:  # a failed warm-up only costs the first request its build time
            log.warning("warm-up plan (%s timing) failed", timing, exc_info=True)
    from trackplan.planner.timing.barrier import warm_up

    warm_up()  # the alpha NLP's barrier method, which the tiny plan does not reach
    elapsed = time.perf_counter() - t0
    log.info("worker %d warmed in %.2f s", os.getpid(), elapsed)
    return elapsed


def worker_store() -> MapStore:
    """This worker process's map store, in the scope of the job's tenant."""
    return _WORKER["store"].scoped(current_tenant())


def worker_max_cells() -> int:
    """The map cell limit of this worker process."""
    return int(_WORKER.get("max_cells", 25_000_000))


def problem_result(exc: BaseException) -> JobResult:
    """The :class:`JobResult` of a failure: its problem document and headers."""
    from trackplan.app.errors import problem_for, problem_headers

    status, body = problem_for(exc)
    if status >= 500:
        log.error("job failed", exc_info=exc)
    headers = {str(k): str(v) for k, v in dict(problem_headers(exc) or {}).items()}
    return JobResult(
        status=int(status), body=json.dumps(body).encode(), headers=headers,
        problem_type=body.get("type"),
    )


def report_summary(report: Any) -> dict[str, Any]:
    """The metrics-relevant part of a :class:`planner.PlanReport` as plain data."""
    return {
        "stage_times": {str(k): float(v) for k, v in report.stage_times.items()},
        "timing_method": str(report.timing.method),
        "timing_status": str(report.timing.status),
        "iterations": int(report.timing.iterations),
    }


def plan_job(body: bytes | Any) -> JobResult:
    """Validate a ``PlanRequest`` (its JSON body, an already validated request, or a
    :class:`~trackplan.app.plan_store.PlanJob`) and run it in this worker, storing the plan
    (:mod:`trackplan.app.plan_store`): 200 with the PlanResponse JSON, or the problem document
    of whatever the validation or the pipeline raised. A ``MemoryError`` propagates (the worker
    retires)."""
    from trackplan.app import plan_store, schemas, service

    try:
        if isinstance(body, plan_store.PlanJob):
            job = body
        else:
            request = (schemas.PlanRequest.model_validate_json(body)
                       if isinstance(body, bytes | bytearray) else body)
            job = plan_store.PlanJob(request, retention=_WORKER.get(
                "plan_retention", plan_store.DEFAULT_RETENTION))
        problem, plan = service.plan_request(job.request, store=worker_store(),
                                             max_cells=worker_max_cells())
        body = plan_store.store_plan(job, problem, plan, worker_store())
        return JobResult(status=200, body=body, report=report_summary(plan.report))
    except MemoryError:
        raise
    except Exception as exc:
        return problem_result(exc)


def export_job(job: Any) -> JobResult:
    """Export a stored plan in this worker (a :class:`~trackplan.app.plan_store.ExportJob`):
    200 with the export's bytes (its media type in ``headers``), or the problem document
    (404 plan-not-found)."""
    from trackplan.app import plan_store

    try:
        body, media_type = plan_store.run_export(job, worker_store())
        return JobResult(status=200, body=body, headers={"Content-Type": media_type})
    except MemoryError:
        raise
    except Exception as exc:
        return problem_result(exc)


def simulate_job(body: bytes | Any) -> JobResult:
    """Validate a ``SimulationRequest`` (its JSON body, or a validated request) and run it in
    this worker."""
    from trackplan.app import schemas, service

    try:
        request = (schemas.SimulationRequest.model_validate_json(body)
                   if isinstance(body, bytes | bytearray) else body)
        _reference, result = service.simulate_request(request)
        body = schemas.simulation_response(result).model_dump_json().encode()
        return JobResult(status=200, body=body)
    except MemoryError:
        raise
    except Exception as exc:
        return problem_result(exc)


def _status_bytes(pid: int | str, *keys: str) -> dict[str, int]:
    """``/proc/<pid>/status`` fields in bytes (Linux; empty elsewhere)."""
    out: dict[str, int] = {}
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                name, _, value = line.partition(":")
                if name in keys and value.strip().endswith("kB"):
                    out[name] = int(value.split()[0]) * 1024
    except OSError:
        pass
    return out


def _limit_memory(limit: int | None) -> None:
    """Set ``RLIMIT_DATA`` so that this process can grow by what the budget leaves over its
    resident size now (see the module docstring)."""
    if not limit:
        return
    try:
        import resource
    except ImportError:  # pragma: no cover - not on a POSIX system
        return
    usage = _status_bytes("self", "VmData", "VmRSS")
    if len(usage) < 2:
        return
    room = limit - usage["VmRSS"]
    if room < 64 * 2**20:
        log.error("worker %d holds %d bytes after its start, more than its budget of %d bytes "
                  "(TRACKPLAN_WORKER_MEMORY) allows: its jobs will fail as resource-exhausted",
                  os.getpid(), usage["VmRSS"], limit)
        room = max(room, 0)
    _, hard = resource.getrlimit(resource.RLIMIT_DATA)
    soft = usage["VmData"] + room
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))


def _die_with(service_pid: int) -> None:
    """Make this worker exit when the service process dies (see the module docstring)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass
    # The forkserver stays up while any process holds its alive pipe's write end; a worker
    # starts none, so it lets go of its copy and only the service process keeps it alive.
    try:
        from multiprocessing import forkserver

        alive = forkserver._forkserver._forkserver_alive_fd  # type: ignore[attr-defined]
        if alive is not None:
            os.close(alive)
            forkserver._forkserver._forkserver_alive_fd = None  # type: ignore[attr-defined]
    except (ImportError, AttributeError, OSError):  # pragma: no cover - spawn, or changed
        pass
    parent = os.getppid()

    def watch() -> None:
        pidfd = None
        with contextlib.suppress(AttributeError, OSError):
            pidfd = os.pidfd_open(service_pid)  # type: ignore[attr-defined]
        if pidfd is not None:
            select.select([pidfd], [], [])  # readable once the service process has exited
            os._exit(1)
        while True:
            time.sleep(1.0)
            try:
                os.kill(service_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except OSError:
                pass
            if os.getppid() != parent:
                os._exit(1)

    if not _alive(service_pid):
        os._exit(1)
    threading.Thread(target=watch, name="trackplan-lifeline", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _worker_main(conn: Connection, options: WorkerOptions) -> None:
    """A worker process: the initializer, ``("ready", pid)``, then one job at a time until
    the pipe closes or a None arrives. After a ``MemoryError`` it answers ``("memory",
    detail)`` and exits: its heap may be fragmented or a library left half-done."""
    _die_with(options.service_pid)
    with contextlib.suppress(AttributeError, OSError):
        os.nice(WORKER_NICENESS)
    _init_worker(options)
    # The modules, solvers and caches built so far live as long as the process: moved out of
    # the collector's generations, a full collection (one every few plans, set off by the
    # samples' many small objects) no longer walks them; about 7 % of a plan's time.
    gc.freeze()
    _limit_memory(options.memory_limit)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
            if message is None:
                return
            fn, arg, raw = message
            if raw:
                arg = conn.recv_bytes()
        except (EOFError, OSError):  # the parent is gone
            return
        reply: tuple[str, Any] | None
        try:
            reply = ("ok", fn(arg))
        except MemoryError as exc:
            reply, detail = None, str(exc)[:500]
        except Exception as exc:
            reply = ("error", exc)
        arg = None
        if reply is None:
            _send_memory(conn, detail)
            return
        try:
            conn.send(reply)
        except MemoryError:
            _send_memory(conn, "the answer did not fit in memory")
            return
        except Exception as exc:  # the result or the exception did not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))


def _send_memory(conn: Connection, detail: str) -> None:
    with contextlib.suppress(Exception):
        conn.send(("memory", detail))


# -- the parent side --------------------------------------------------------------------------
def _context() -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context("spawn")


class WorkerDied(RuntimeError):
    """The worker's pipe closed: the process died (or was killed) before it answered."""


class JobTimedOut(RuntimeError):
    """The job ran past its compute deadline; its worker has been killed."""


class MemoryBudgetExceeded(RuntimeError):
    """The job needed more than the worker's memory budget; the worker is gone or going."""


class WorkerCrashed(NotReady):
    """A worker process died twice running the same job (it was replaced each time)."""


_PAGE_SIZE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@dataclass(eq=False)
class Worker:
    """One worker process and the parent's end of its pipe; ``ready`` once its
    ``("ready", pid)`` has been read; ``peak_rss`` the largest resident size seen (bytes)."""

    process: multiprocessing.process.BaseProcess
    conn: Connection
    ready: bool = False
    peak_rss: int = 0

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def rss(self) -> int:
        """The process's resident size now, bytes (0 when unknown)."""
        try:
            with open(f"/proc/{self.pid}/statm", encoding="ascii") as f:
                return int(f.read().split()[1]) * _PAGE_SIZE
        except (OSError, ValueError, IndexError):
            return 0

    def wait_ready(self, timeout: float) -> bool:
        """Block until the worker reports ready (True) or dies or takes too long (False)."""
        try:
            if not self.conn.poll(timeout):
                return False
            message = self.conn.recv()
        except (EOFError, OSError):
            return False
        return isinstance(message, tuple) and message[:1] == ("ready",)

    def execute(self, fn, arg, *, raw: bool, timeout: float, memory_limit: int | None) -> Any:
        """Send ``fn(arg)`` and wait for the answer (blocking: call it from a thread), watching
        the deadline and the resident size. Raises :class:`WorkerDied`,
        :class:`JobTimedOut`, :class:`MemoryBudgetExceeded` or the job's own exception."""
        try:
            if raw:
                self.conn.send((fn, None, True))
                self.conn.send_bytes(arg)
            else:
                self.conn.send((fn, arg, False))
            deadline = time.monotonic() + timeout
            while not self.conn.poll(min(POLL_INTERVAL, max(deadline - time.monotonic(), 0))):
                rss = self.rss()
                self.peak_rss = max(self.peak_rss, rss)
                if memory_limit and rss > memory_limit:
                    self.kill()
                    raise MemoryBudgetExceeded(
                        f"worker {self.pid} reached {rss} bytes resident")
                if time.monotonic() >= deadline:
                    self.kill()
                    raise JobTimedOut(f"worker {self.pid} ran past {timeout:g} s")
            status, value = self.conn.recv()
        except (EOFError, OSError) as exc:
            raise WorkerDied(f"worker {self.pid} died") from exc
        if status == "error":
            raise value
        if status == "memory":
            raise MemoryBudgetExceeded(str(value))
        return value

    def kill(self, *, wait: bool = True) -> None:
        """Kill the process and wait for it (bounded), then close the pipe; without ``wait``
        the waiting happens in a thread (the event loop must not wait for the kernel to tear
        down gigabytes)."""
        with contextlib.suppress(Exception):
            self.process.kill()
        if not wait:
            threading.Thread(target=self.kill, daemon=True, name="trackplan-reap").start()
            return
        self.process.join(timeout=5)
        with contextlib.suppress(Exception):
            self.conn.close()


class WorkerPool:
    """The service's worker processes. Use from one event loop:
    ``start()``, ``await warm()``, ``await run(fn, arg)``, ``await drain()``, ``shutdown()``.

    ``generation`` starts at 1 and grows by one each time a worker (or, with :meth:`restart`,
    every worker) is replaced. ``on_event(name)`` (optional) is called with "rejected",
    "queue_timeout", "draining", "deadline", "memory" or "restart" for the metrics.
    """

    def __init__(self, settings: Settings, *, on_event: Callable[[str], None] | None = None
                 ) -> None:
        self.settings = settings
        self.limit = settings.admission_limit
        self.admitted = 0
        self.generation = 0
        self.draining = False
        self._workers: list[Worker] = []
        self._idle: collections.deque[Worker] = collections.deque()
        self._waiters: collections.deque[asyncio.Future] = collections.deque()
        self._threads: ThreadPoolExecutor | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed: asyncio.Event | None = None
        self._start_failures = 0
        self._broken = False
        self._on_event = on_event or (lambda name: None)

    # lifecycle
    def start(self) -> None:
        """Start ``settings.workers`` processes (each runs its initializer at once); call it
        from the event loop that will use the pool."""
        self._loop = asyncio.get_running_loop()
        self._changed = asyncio.Event()
        self._threads = ThreadPoolExecutor(max_workers=self.settings.workers + 1,
                                           thread_name_prefix="trackplan-pool")
        self._workers = [self._spawn() for _ in range(self.settings.workers)]
        self.generation += 1

    def _spawn(self) -> Worker:
        ctx = _context()
        parent_end, child_end = ctx.Pipe(duplex=True)
        options = WorkerOptions.of(self.settings)
        process = ctx.Process(target=_worker_main, args=(child_end, options),
                              name="trackplan-worker", daemon=True)
        process.start()
        child_end.close()  # the child holds it now; its death must close the pipe for us
        worker = Worker(process, parent_end)
        threading.Thread(target=self._watch_start, args=(worker,), daemon=True,
                         name="trackplan-pool-start").start()
        return worker

    def _watch_start(self, worker: Worker) -> None:
        ready = worker.wait_ready(START_TIMEOUT)
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        callback = self._on_ready if ready else self._on_start_failed
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(callback, worker)

    def _on_ready(self, worker: Worker) -> None:
        if worker not in self._workers:
            return  # replaced or shut down while it started
        worker.ready = True
        self._start_failures = 0
        self._release(worker)
        self._notify()

    def _on_start_failed(self, worker: Worker) -> None:
        if worker not in self._workers:
            return
        self._start_failures += 1
        if self._start_failures > MAX_START_FAILURES:
            log.error("worker processes keep dying while they start; giving up on one slot")
            worker.kill(wait=False)
            self._broken = True
            self._notify()
            return
        self.replace(worker, "it died, or hung, while starting")

    def _notify(self) -> None:
        if self._changed is not None:
            self._changed.set()
            self._changed = asyncio.Event()

    async def warm(self) -> list[int]:
        """Wait until every worker has run its initializer (the warm-up); their pids. Raises
        :class:`WorkerDied` when workers keep dying while they start."""
        while True:
            if self._broken:
                raise WorkerDied("worker processes keep dying while they start")
            if self._workers and all(w.ready for w in self._workers):
                return [w.pid for w in self._workers if w.pid is not None]
            changed = self._changed
            assert changed is not None, "start() first"
            await changed.wait()

    def pids(self) -> list[int]:
        """Current worker process ids (for tests and logs)."""
        return [w.pid for w in self._workers if w.pid is not None and w.process.is_alive()]

    def replace(self, worker: Worker, reason: str) -> None:
        """Kill ``worker`` (if it is still one of ours) and put a new process in its place; the
        new one takes jobs once it is ready."""
        if worker not in self._workers:
            return
        log.warning("replacing worker process %s (%s)", worker.pid, reason)
        self._on_event("restart")
        worker.kill(wait=False)
        if worker in self._idle:
            self._idle.remove(worker)
        self._workers[self._workers.index(worker)] = self._spawn()
        self.generation += 1

    def restart(self, reason: str) -> None:
        """Replace every worker (e.g. after a failed warm-up), counting one generation."""
        log.warning("replacing the worker pool (%s)", reason)
        self._on_event("restart")
        for worker in self._workers:
            worker.kill(wait=False)
        self._idle.clear()
        self._start_failures, self._broken = 0, False
        self._workers = [self._spawn() for _ in range(self.settings.workers)]
        self.generation += 1

    def shutdown(self, *, force: bool = False) -> None:
        """Stop the workers: ask them to exit and wait (after :meth:`drain`, nothing is
        running), or with ``force`` kill them (jobs that outlived the drain)."""
        workers, self._workers, self._idle = self._workers, [], collections.deque()
        for worker in workers:
            if force or not worker.ready:
                worker.kill()
                continue
            try:
                worker.conn.send(None)
            except OSError:
                pass
            worker.process.join(timeout=10)
            if worker.process.is_alive():
                worker.kill()
            else:
                worker.conn.close()
        if self._threads is not None:
            self._threads.shutdown(wait=False, cancel_futures=True)
            self._threads = None

    def begin_drain(self) -> None:
        """Stop taking jobs: those waiting for a worker and every new one get
        :class:`~trackplan.app.errors.NotReady` (503) at once; running jobs go on."""
        if self.draining:
            return
        self.draining = True
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_exception(self._draining_error())

    def _draining_error(self) -> NotReady:
        self._on_event("draining")
        return NotReady(retry_after=self.settings.retry_after,
                        message="the service is draining (shutting down); the job was not "
                        "started: retry, another instance will take it")

    async def drain(self, timeout: float) -> bool:
        """:meth:`begin_drain`, then wait up to ``timeout`` s until no admitted job is left;
        True if none is."""
        self.begin_drain()
        deadline = time.monotonic() + timeout
        while self.admitted > 0 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return self.admitted == 0

    # idle workers (event loop only)
    async def _acquire(self) -> Worker:
        while True:
            if self.draining:
                raise self._draining_error()
            if self._idle:
                return self._idle.popleft()
            waiter = asyncio.get_running_loop().create_future()
            self._waiters.append(waiter)
            try:
                worker = await waiter
            except asyncio.CancelledError:
                if waiter.done() and not waiter.cancelled() and waiter.exception() is None:
                    self._release(waiter.result())  # handed over just as we gave up
                raise
            if worker in self._workers:
                return worker

    def _release(self, worker: Worker) -> None:
        if worker not in self._workers:
            return
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(worker)
                return
        self._idle.append(worker)

    async def _call(self, worker: Worker, fn, arg, raw: bool) -> Any:
        """``fn(arg)`` on ``worker``, awaited without blocking the loop. If the caller gives
        up (cancellation), the worker is given back, or replaced, once it has answered."""
        assert self._threads is not None, "start() first"
        loop = asyncio.get_running_loop()
        future = self._threads.submit(
            worker.execute, fn, arg, raw=raw, timeout=self.settings.request_timeout,
            memory_limit=self.settings.worker_memory_limit)
        try:
            return await asyncio.wrap_future(future)
        except asyncio.CancelledError:
            future.add_done_callback(
                lambda f: loop.call_soon_threadsafe(self._after_abandoned, worker, f))
            raise

    def _after_abandoned(self, worker: Worker, future) -> None:
        if worker not in self._workers:
            return
        exc = None if future.cancelled() else future.exception()
        if isinstance(exc, WorkerDied | JobTimedOut | MemoryBudgetExceeded) or future.cancelled():
            self.replace(worker, f"an abandoned job ended with {type(exc).__name__}")
        else:
            self._release(worker)

    # jobs
    @contextlib.asynccontextmanager
    async def admission(self) -> AsyncIterator[None]:
        """Hold one of the ``settings.admission_limit`` places while the block runs (reading
        a body, then :meth:`execute`). Raises :class:`~trackplan.app.errors.Overloaded` at
        once when all are taken, :class:`~trackplan.app.errors.NotReady` while draining."""
        if self.draining:
            raise self._draining_error()
        if self.admitted >= self.limit:
            self._on_event("rejected")
            raise Overloaded(
                retry_after=self.settings.retry_after,
                message=f"{self.admitted} jobs are already admitted (TRACKPLAN_QUEUE_LIMIT = "
                f"{self.limit}); retry after {self.settings.retry_after} s",
            )
        self.admitted += 1
        try:
            yield
        finally:
            self.admitted -= 1

    async def run(self, fn, arg=None, *, raw: bool = False) -> Any:
        """Run ``fn(arg)`` in a worker under admission control, the queue timeout, the compute
        deadline and the memory budget; see :meth:`execute`."""
        async with self.admission():
            return await self.execute(fn, arg, raw=raw)

    async def execute(self, fn, arg=None, *, raw: bool = False) -> Any:
        """Run ``fn(arg)`` (``arg`` sent as raw bytes with ``raw``) in the next ready worker;
        call it inside :meth:`admission`.

        Raises :class:`~trackplan.app.errors.Overloaded` when no worker became free within
        ``settings.queue_timeout`` (nothing was started), :class:`~trackplan.app.errors.NotReady`
        while draining, :class:`~trackplan.app.errors.RequestDeadline` past
        ``settings.request_timeout`` of compute, :class:`~trackplan.app.errors.ResourceExhausted`
        past the memory budget and :class:`WorkerCrashed` when a worker died twice under this
        job; otherwise ``fn``'s result or its own exception.
        """
        s = self.settings
        crashes = 0
        tenant = current_tenant()
        if tenant:  # the job runs in the worker in the request's tenant's scope
            fn = functools.partial(as_tenant, tenant, fn)
        while True:
            try:
                async with asyncio.timeout(s.queue_timeout):
                    worker = await self._acquire()
            except TimeoutError:
                self._on_event("queue_timeout")
                raise Overloaded(
                    retry_after=s.retry_after,
                    message=f"no worker became free within {s.queue_timeout:g} s "
                    f"(TRACKPLAN_QUEUE_TIMEOUT); the job was not started: retry after "
                    f"{s.retry_after} s") from None
            try:
                result = await self._call(worker, fn, arg, raw)
            except JobTimedOut:
                self._on_event("deadline")
                self.replace(worker, f"a job ran past {s.request_timeout:g} s")
                raise RequestDeadline(s.request_timeout) from None
            except MemoryBudgetExceeded as exc:
                self._on_event("memory")
                self.replace(worker, f"a job exceeded the memory budget: {exc}")
                raise ResourceExhausted(s.worker_memory_limit) from None
            except WorkerDied:
                limit = s.worker_memory_limit
                self.replace(worker, "a worker process died")
                if limit and worker.peak_rss >= NEAR_BUDGET * limit:
                    self._on_event("memory")
                    raise ResourceExhausted(limit) from None
                crashes += 1
                if crashes > 1:
                    raise WorkerCrashed(
                        retry_after=s.retry_after,
                        message="a worker process died while running this request",
                    ) from None
                continue
            except Exception:
                self._release(worker)  # the job's own exception: the worker answered
                raise
            self._release(worker)
            return result
