"""CPU work off the event loop: a pool of worker processes with admission control and an outer
deadline.

Why processes: A* and the CasADi NLP hold the GIL or are not thread-safe, so threads give
neither parallelism nor safety. Each worker process builds its solvers once (the initializer
runs a tiny plan, which also compiles the numba search) and keeps its own map store
connection and costmap cache.

Why our own pool: a job past its deadline may be stuck in native code that cannot be
interrupted, so the only remedy is to kill the one process running it and start another.
``concurrent.futures.ProcessPoolExecutor`` cannot kill one worker (only by reaching into its
private ``_processes`` and breaking the whole pool); pebble's ``ProcessPool`` can, but offers
no public way to know its workers' pids or to wait until every worker has finished its
initializer, which ``/readyz`` needs. So each worker here is a ``multiprocessing`` process we
own, talking over its own pipe: one job at a time, ``(fn, arg)`` in and ``("ok", result)`` or
``("error", exception)`` out, after one ``("ready", pid)`` when its initializer is done. The
public seam is :class:`WorkerPool`: :meth:`~WorkerPool.run`, :meth:`~WorkerPool.warm`,
:meth:`~WorkerPool.restart` (every worker), :meth:`~WorkerPool.pids`, and ``generation``,
which counts replacements.

- Start method: ``forkserver`` where available (``spawn`` elsewhere), never ``fork``: the
  service process runs threads (uvicorn, sqlite, the pipe readers), and forking a threaded
  process can copy held locks.
- Admission: at most ``settings.admission_limit`` jobs are admitted at once (running or
  waiting for a worker); the next one raises :class:`trackplan.app.errors.Overloaded` (503 with
  Retry-After) at once instead of queueing without bound.
- Deadline: the outer guard waits ``settings.request_timeout`` s for a job, from admission.
  Past it the worker running the job is killed and replaced (the others keep serving), and the
  request gets :class:`~trackplan.app.errors.RequestDeadline` (problem type
  deadline-exceeded). A worker that dies under a job (a crash) is replaced the same way and
  the job is retried once on another worker within its remaining time; a second crash raises
  :class:`WorkerCrashed`, a :class:`~trackplan.app.errors.NotReady`, which the app answers as
  503 "unavailable" with Retry-After.
- Results cross the process boundary as :class:`JobResult` (status, JSON body bytes, headers
  and a small report summary for the metrics), never as exceptions: some ``planner.errors``
  classes take required keyword-only arguments and so do not unpickle.
- Blocking pipe reads run in a small thread pool of the parent (one thread per busy worker),
  never on the event loop.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import multiprocessing
import multiprocessing.process
import os
import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from trackplan.app.errors import NotReady, Overloaded, RequestDeadline

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.app.settings import Settings
    from trackplan.app.store import MapStore

log = logging.getLogger("trackplan.workers")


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


# -- the worker side --------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(db: str, map_cache: int, costmap_cache: int, max_cells: int, warmup: bool,
                 log_level: str) -> None:
    """Initializer of each worker process: its own store connection, then the warm-up."""
    # Ctrl-C reaches the whole process group; the parent decides when workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from trackplan.app.logs import configure_logging
    from trackplan.app.store import MapStore

    configure_logging(log_level)
    _WORKER["store"] = MapStore(db, map_cache=map_cache, costmap_cache=costmap_cache)
    _WORKER["max_cells"] = max_cells
    if warmup:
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
    elapsed = time.perf_counter() - t0
    log.info("worker %d warmed in %.2f s", os.getpid(), elapsed)
    return elapsed


def _ping(_arg: object = None) -> int:
    return os.getpid()


def _store() -> MapStore:
    return _WORKER["store"]


def _problem_result(exc: BaseException) -> JobResult:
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


def plan_job(job: Any) -> JobResult:
    """Run a validated ``PlanRequest`` (or a :class:`~trackplan.app.plan_store.PlanJob`) in
    this worker and store the plan: 200 with the PlanResponse JSON, or the problem document
    of whatever the pipeline raised."""
    from trackplan.app import plan_store, service

    try:
        if not isinstance(job, plan_store.PlanJob):
            job = plan_store.PlanJob(job)
        problem, plan = service.plan_request(
            job.request, store=_store(), max_cells=_WORKER.get("max_cells", 25_000_000)
        )
        body = plan_store.store_plan(job, problem, plan, _store())
        return JobResult(status=200, body=body, report=report_summary(plan.report))
    except Exception as exc:
        return _problem_result(exc)


def export_job(job: Any) -> JobResult:
    """Export a stored plan in this worker (a :class:`~trackplan.app.plan_store.ExportJob`):
    200 with the export's bytes (its media type in ``headers``), or the problem document
    (404 plan-not-found)."""
    from trackplan.app import plan_store

    try:
        body, media_type = plan_store.run_export(job, _store().path)
        return JobResult(status=200, body=body, headers={"Content-Type": media_type})
    except Exception as exc:
        return _problem_result(exc)


def simulate_job(request: Any) -> JobResult:
    """Run a validated ``SimulationRequest`` in this worker."""
    from trackplan.app import schemas, service

    try:
        _reference, result = service.simulate_request(request)
        body = schemas.simulation_response(result).model_dump_json().encode()
        return JobResult(status=200, body=body)
    except Exception as exc:
        return _problem_result(exc)


# -- the parent side --------------------------------------------------------------------------
def _context() -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context("spawn")


def _worker_main(conn: Connection, initargs: tuple) -> None:
    """A worker process: the initializer, ``("ready", pid)``, then one job at a time until
    the pipe closes or a None arrives."""
    _init_worker(*initargs)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if message is None:
            return
        fn, arg = message
        try:
            reply: tuple[str, Any] = ("ok", fn(arg))
        except Exception as exc:
            reply = ("error", exc)
        try:
            conn.send(reply)
        except Exception as exc:  # the result or the exception did not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))


class WorkerDied(RuntimeError):
    """The worker's pipe closed: the process died (or was killed) before it answered."""


class WorkerCrashed(NotReady):
    """A worker process died twice running the same job (it was replaced each time)."""


@dataclass(eq=False)
class Worker:
    """One worker process and the parent's end of its pipe; ``ready`` once its
    ``("ready", pid)`` has been read."""

    process: multiprocessing.process.BaseProcess
    conn: Connection
    ready: bool = False

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def roundtrip(self, fn, arg) -> Any:
        """Wait for the worker's readiness (first use only), send ``fn(arg)`` and wait for the
        answer; blocking, so call it from a thread. Raises :class:`WorkerDied`, or the job's
        own exception."""
        try:
            if not self.ready:
                self.conn.recv()
                self.ready = True
            self.conn.send((fn, arg))
            status, value = self.conn.recv()
        except (EOFError, OSError, BrokenPipeError) as exc:
            raise WorkerDied(f"worker {self.pid} died") from exc
        if status == "error":
            raise value
        return value

    def kill(self) -> None:
        """Kill the process and wait for it (bounded), then close the pipe."""
        try:
            self.process.kill()
        except Exception:  # pragma: no cover - already gone
            pass
        self.process.join(timeout=5)
        self.conn.close()


class WorkerPool:
    """The service's worker processes. Use from one event loop:
    ``start()``, ``await warm()``, ``await run(fn, arg)``, ``await drain()``, ``shutdown()``.

    ``generation`` starts at 1 and grows by one each time a worker (or, with :meth:`restart`,
    every worker) is replaced. ``on_event(name)`` (optional) is called with "rejected",
    "deadline" or "restart" for the metrics.
    """

    def __init__(self, settings: Settings, *, on_event=None) -> None:
        self.settings = settings
        self.limit = settings.admission_limit
        self.admitted = 0
        self.generation = 0
        self._workers: list[Worker] = []
        self._idle: collections.deque[Worker] = collections.deque()
        self._waiters: collections.deque[asyncio.Future] = collections.deque()
        self._threads: ThreadPoolExecutor | None = None
        self._on_event = on_event or (lambda name: None)

    # lifecycle
    def start(self) -> None:
        """Start ``settings.workers`` processes (each runs its initializer at once)."""
        self._threads = ThreadPoolExecutor(max_workers=self.settings.workers + 1,
                                           thread_name_prefix="trackplan-pool")
        self._workers = [self._spawn() for _ in range(self.settings.workers)]
        self._idle = collections.deque(self._workers)
        self.generation += 1

    def _spawn(self) -> Worker:
        s = self.settings
        initargs = (s.db, s.map_cache, s.costmap_cache, s.max_cells, s.warmup, s.log_level)
        ctx = _context()
        parent_end, child_end = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_worker_main, args=(child_end, initargs),
                              name="trackplan-worker", daemon=True)
        process.start()
        child_end.close()  # the child holds it now; its death must close the pipe for us
        return Worker(process, parent_end)

    async def warm(self) -> list[int]:
        """Wait until every worker has run its initializer (the warm-up); their pids. Raises
        :class:`WorkerDied` if one died on the way."""
        taken = [await self._acquire() for _ in range(len(self._workers))]
        answers = await asyncio.gather(*(self._call(w, _ping) for w in taken),
                                       return_exceptions=True)
        for worker, answer in zip(taken, answers, strict=True):
            if isinstance(answer, WorkerDied):
                self.replace(worker, "it died during its warm-up")
            else:
                self._release(worker)
        failed = [a for a in answers if isinstance(a, BaseException)]
        if failed:
            raise failed[0]
        return list(answers)

    def pids(self) -> list[int]:
        """Current worker process ids (for tests and logs)."""
        return [w.pid for w in self._workers if w.pid is not None and w.process.is_alive()]

    def replace(self, worker: Worker, reason: str) -> None:
        """Kill ``worker`` (if it is still one of ours) and put a new process in its place."""
        if worker not in self._workers:
            return
        log.warning("replacing worker process %s (%s)", worker.pid, reason)
        self._on_event("restart")
        worker.kill()
        fresh = self._spawn()
        self._workers[self._workers.index(worker)] = fresh
        if worker in self._idle:
            self._idle.remove(worker)
        self.generation += 1
        self._release(fresh)

    def restart(self, reason: str) -> None:
        """Replace every worker (e.g. after a failed warm-up), counting one generation."""
        log.warning("replacing the worker pool (%s)", reason)
        self._on_event("restart")
        for worker in self._workers:
            worker.kill()
        self._workers = [self._spawn() for _ in range(self.settings.workers)]
        self._idle = collections.deque(self._workers)
        self.generation += 1
        self._wake_waiters()

    def shutdown(self, *, force: bool = False) -> None:
        """Stop the workers: ask them to exit and wait (after :meth:`drain`, nothing is
        running), or with ``force`` kill them (jobs that outlived the drain)."""
        for worker in self._workers:
            if force:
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
        self._workers, self._idle = [], collections.deque()
        if self._threads is not None:
            self._threads.shutdown(wait=False, cancel_futures=True)
            self._threads = None

    async def drain(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until no admitted job is left; True if none is."""
        deadline = time.monotonic() + timeout
        while self.admitted > 0 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return self.admitted == 0

    # idle workers (event loop only)
    async def _acquire(self) -> Worker:
        while True:
            if self._idle:
                return self._idle.popleft()
            waiter = asyncio.get_running_loop().create_future()
            self._waiters.append(waiter)
            try:
                worker = await waiter
            except asyncio.CancelledError:
                if waiter.done() and not waiter.cancelled():
                    self._release(waiter.result())  # handed over just as we gave up
                raise
            if worker is not None and worker in self._workers:
                return worker

    def _release(self, worker: Worker) -> None:
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(worker)
                return
        self._idle.append(worker)

    def _wake_waiters(self) -> None:
        # After restart() the idle deque is full again: hand workers to those waiting.
        while self._waiters and self._idle:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(self._idle.popleft())

    async def _call(self, worker: Worker, fn, arg=None) -> Any:
        """``fn(arg)`` on ``worker``, awaited without blocking the loop. If the caller gives
        up (cancellation, deadline), the worker is given back once it has answered."""
        assert self._threads is not None, "start() first"
        loop = asyncio.get_running_loop()
        future = self._threads.submit(worker.roundtrip, fn, arg)
        try:
            return await asyncio.wrap_future(future)
        except asyncio.CancelledError:
            future.add_done_callback(
                lambda f: loop.call_soon_threadsafe(self._after_abandoned, worker, f))
            raise

    def _after_abandoned(self, worker: Worker, future) -> None:
        if worker not in self._workers:
            return  # already replaced (the deadline killed it)
        if isinstance(future.exception(), WorkerDied):
            self.replace(worker, "a worker process died")
        else:
            self._release(worker)

    # jobs
    async def run(self, fn, arg) -> Any:
        """Run ``fn(arg)`` in a worker under admission control and the outer deadline.

        Raises :class:`trackplan.app.errors.Overloaded` when the admission limit is reached,
        :class:`trackplan.app.errors.RequestDeadline` past ``settings.request_timeout`` and
        :class:`WorkerCrashed` when a worker died twice under this job.
        """
        if self.admitted >= self.limit:
            self._on_event("rejected")
            raise Overloaded(
                retry_after=self.settings.retry_after,
                message=f"{self.admitted} jobs are already admitted (TRACKPLAN_QUEUE_LIMIT = "
                f"{self.limit}); retry after {self.settings.retry_after} s",
            )
        self.admitted += 1
        timeout = self.settings.request_timeout
        deadline = time.monotonic() + timeout
        crashes = 0
        try:
            while True:
                worker: Worker | None = None
                try:
                    async with asyncio.timeout(max(deadline - time.monotonic(), 0)):
                        worker = await self._acquire()
                        result = await self._call(worker, fn, arg)
                except TimeoutError:
                    self._on_event("deadline")
                    if worker is not None:  # it is stuck in this job: kill it
                        self.replace(worker, f"a job ran past {timeout:g} s")
                    raise RequestDeadline(timeout) from None
                except WorkerDied:
                    crashes += 1
                    assert worker is not None
                    self.replace(worker, "a worker process died")
                    if crashes > 1 or time.monotonic() >= deadline:
                        raise WorkerCrashed(
                            retry_after=self.settings.retry_after,
                            message="a worker process died while running this request",
                        ) from None
                    continue
                except BaseException:
                    # The job's own exception: the worker answered and is fine.
                    if worker is not None and isinstance(sys.exc_info()[1], Exception):
                        self._release(worker)
                    raise
                self._release(worker)
                return result
        finally:
            self.admitted -= 1
