"""CPU work off the event loop: a pool of worker processes with admission control and an outer
deadline.

Why processes: A* and the CasADi NLP hold the GIL or are not thread-safe, so threads give
neither parallelism nor safety. Each worker process builds its solvers once (the initializer
runs a tiny plan, which also compiles the numba search) and keeps its own map store
connection and costmap cache.

- Start method: ``forkserver`` where available (``spawn`` elsewhere), never ``fork``: the
  service process runs threads (uvicorn, sqlite, the executor's manager), and forking a
  threaded process can copy held locks.
- Admission: at most ``settings.admission_limit`` jobs are admitted at once (running or
  waiting for a worker); the next one raises :class:`app.errors.Overloaded` (503 with
  Retry-After) at once instead of queueing without bound.
- Deadline: the outer guard waits ``settings.request_timeout`` s for a job. Past it the job's
  worker may be stuck in native code that cannot be interrupted, so the whole pool is killed
  and replaced (``ProcessPoolExecutor`` cannot kill one worker without breaking the pool), and
  the request gets :class:`app.errors.RequestDeadline` (problem type deadline-exceeded).
  Other jobs that were in the old pool see ``BrokenProcessPool``; they are resubmitted once
  to the new pool within their own remaining time. A pool that breaks by itself (a worker
  crashed) is replaced the same way and its jobs are retried once; a second crash raises
  :class:`WorkerCrashed`, which the app answers as 503 "unavailable" with Retry-After.
- Results cross the process boundary as :class:`JobResult` (status, JSON body bytes, headers
  and a small report summary for the metrics), never as exceptions: some ``planner.errors``
  classes take required keyword-only arguments and so do not unpickle.
"""

from __future__ import annotations

import asyncio
import json
import logging
import multiprocessing
import os
import signal
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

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


class WorkerCrashed(RuntimeError):
    """A worker process died twice running the same job (the pool was replaced each time)."""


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


def _ping() -> int:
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


def plan_job(request: Any) -> JobResult:
    """Run a validated ``PlanRequest`` in this worker: 200 with the PlanResponse JSON, or the
    problem document of whatever the pipeline raised."""
    from trackplan.app import schemas, service

    try:
        _problem, plan = service.plan_request(
            request, store=_store(), max_cells=_WORKER.get("max_cells", 25_000_000)
        )
        body = schemas.plan_response(plan).model_dump_json().encode()
        return JobResult(status=200, body=body, report=report_summary(plan.report))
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


class WorkerPool:
    """The service's worker processes. Use from one event loop:
    ``start()``, ``await warm()``, ``await run(fn, arg)``, ``await drain()``, ``shutdown()``.

    ``on_event(name)`` (optional) is called with "rejected", "deadline" or "restart" for the
    metrics.
    """

    def __init__(self, settings: Settings, *, on_event=None) -> None:
        self.settings = settings
        self.limit = settings.admission_limit
        self.admitted = 0
        self.generation = 0
        self._executor: ProcessPoolExecutor | None = None
        self._on_event = on_event or (lambda name: None)
        self._idle: asyncio.Event | None = None

    # lifecycle
    def start(self) -> None:
        s = self.settings
        self._executor = ProcessPoolExecutor(
            max_workers=s.workers,
            mp_context=_context(),
            initializer=_init_worker,
            initargs=(s.db, s.map_cache, s.costmap_cache, s.max_cells, s.warmup, s.log_level),
        )
        self.generation += 1

    async def warm(self) -> list[int]:
        """Start every worker now (each runs the initializer's warm-up); their pids."""
        assert self._executor is not None, "start() first"
        loop = asyncio.get_running_loop()
        # Each submit while no worker is idle spawns one more process, up to max_workers.
        futures = [
            loop.run_in_executor(self._executor, _ping) for _ in range(self.settings.workers)
        ]
        return list(await asyncio.gather(*futures))

    def pids(self) -> list[int]:
        """Current worker process ids (for tests and logs)."""
        if self._executor is None:
            return []
        return [p.pid for p in list(getattr(self._executor, "_processes", {}).values())]

    def _replace(self, generation: int, reason: str) -> None:
        """Kill the pool of ``generation`` (if it is still the current one) and start a new one."""
        if generation != self.generation or self._executor is None:
            return
        old = self._executor
        log.warning("replacing the worker pool (%s)", reason)
        self._on_event("restart")
        _kill(old)
        self.start()

    def shutdown(self, *, force: bool = False) -> None:
        """Stop the workers: wait for them (after :meth:`drain`, nothing is running), or with
        ``force`` kill them (jobs that outlived the drain)."""
        if self._executor is not None:
            if force:
                _kill(self._executor)
            else:
                self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    async def drain(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until no admitted job is left; True if none is."""
        deadline = time.monotonic() + timeout
        while self.admitted > 0 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return self.admitted == 0

    # jobs
    async def run(self, fn, arg) -> JobResult:
        """Run ``fn(arg)`` in a worker under admission control and the outer deadline.

        Raises :class:`app.errors.Overloaded` when the admission limit is reached,
        :class:`app.errors.RequestDeadline` past ``settings.request_timeout`` and
        :class:`WorkerCrashed` when a worker died twice under this job.
        """
        from trackplan.app.errors import Overloaded, RequestDeadline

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
                assert self._executor is not None, "the pool is not started"
                generation = self.generation
                try:
                    future: Future = self._executor.submit(fn, arg)
                except (BrokenProcessPool, RuntimeError):
                    # The pool broke (or was shut down by a replacement) before the submit.
                    self._replace(generation, "broken before submit")
                    crashes += 1
                    if crashes > 1:
                        raise WorkerCrashed("the worker pool broke twice") from None
                    continue
                remaining = deadline - time.monotonic()
                try:
                    return await asyncio.wait_for(asyncio.wrap_future(future), max(remaining, 0))
                except TimeoutError:
                    self._on_event("deadline")
                    self._replace(generation, f"a job ran past {timeout:g} s")
                    raise RequestDeadline(timeout) from None
                except BrokenProcessPool:
                    if generation == self.generation:
                        crashes += 1  # this pool broke by itself: a worker died
                        self._replace(generation, "a worker process died")
                    if crashes > 1 or time.monotonic() >= deadline:
                        raise WorkerCrashed(
                            "a worker process died while running this request"
                        ) from None
        finally:
            self.admitted -= 1


def _kill(executor: ProcessPoolExecutor) -> None:
    """Kill an executor's processes and let it go (its futures fail with BrokenProcessPool)."""
    processes = list(getattr(executor, "_processes", {}).values())
    for process in processes:
        try:
            process.kill()
        except Exception:  # pragma: no cover - already gone
            pass
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(timeout=5)
