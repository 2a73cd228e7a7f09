"""Prometheus metrics of one service process.

Each app gets its own :class:`Metrics` (its own ``CollectorRegistry``), so several apps in one
process (tests) do not collide. Planning happens in worker processes, but the numbers are
recorded here, in the parent, from the report summary each job returns
(:class:`trackplan.app.workers.JobResult`), so ``/metrics`` needs no multi-process collector.

Names (all prefixed ``trackplan_``):

- ``http_requests_total{method,route,status}``, ``http_request_duration_seconds{method,route,
  status}`` (histogram); ``route`` is the path template (``/v1/maps/{map_id}``), or
  ``unmatched`` for paths no route serves; ``method`` is one of :data:`HTTP_METHODS`, or
  ``other`` for any other name a client made up, so the label sets stay bounded.
- ``http_requests_in_progress``, ``jobs_in_flight`` (admitted to the worker pool).
- ``rejected_total{reason}``: ``overloaded`` (503, admission limit), ``queue_timeout`` (503,
  no worker became free in time), ``draining`` (503 after SIGTERM) and ``payload_too_large``
  (413).
- ``deadline_exceeded_total``, ``resource_exhausted_total`` (jobs past the worker memory
  budget), ``worker_restarts_total``.
- ``plan_stage_seconds{stage}`` (histogram of ``report.stage_times``, including ``total``).
- ``ipopt_iterations`` (histogram), ``timing_status_total{method,status}``.
- ``plan_outcomes_total{outcome}``: ``ok`` or the problem type's last path segment.
"""

from __future__ import annotations

from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)

#: The methods that get their own ``method`` label value; any other is counted as ``other``.
HTTP_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS"})
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)
ITERATION_BUCKETS = (0, 5, 10, 20, 50, 100, 200, 500, 1000, 3000)


class Metrics:
    """The collectors of one app and the helpers that feed them."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry()
        self.requests = Counter(
            "trackplan_http_requests", "HTTP requests answered",
            ["method", "route", "status"], registry=r,
        )
        self.latency = Histogram(
            "trackplan_http_request_duration_seconds", "HTTP request latency, s",
            ["method", "route", "status"], buckets=LATENCY_BUCKETS, registry=r,
        )
        self.in_progress = Gauge(
            "trackplan_http_requests_in_progress", "HTTP requests being handled", registry=r
        )
        self.jobs_in_flight = Gauge(
            "trackplan_jobs_in_flight", "jobs admitted to the worker pool (running or waiting)",
            registry=r,
        )
        self.rejected = Counter(
            "trackplan_rejected", "requests refused before any work", ["reason"], registry=r
        )
        self.deadline_exceeded = Counter(
            "trackplan_deadline_exceeded", "jobs stopped by the outer deadline", registry=r
        )
        self.resource_exhausted = Counter(
            "trackplan_resource_exhausted", "jobs stopped by the worker memory budget",
            registry=r,
        )
        self.worker_restarts = Counter(
            "trackplan_worker_restarts", "worker pool replacements", registry=r
        )
        self.stage_seconds = Histogram(
            "trackplan_plan_stage_seconds", "wall time per pipeline stage, s", ["stage"],
            buckets=LATENCY_BUCKETS, registry=r,
        )
        self.ipopt_iterations = Histogram(
            "trackplan_ipopt_iterations", "IPOPT iterations per NLP timing solve",
            buckets=ITERATION_BUCKETS, registry=r,
        )
        self.timing_status = Counter(
            "trackplan_timing_status", "timing solves by method and solver status",
            ["method", "status"], registry=r,
        )
        self.plan_outcomes = Counter(
            "trackplan_plan_outcomes", "plan requests by outcome", ["outcome"], registry=r
        )

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        labels = (method if method in HTTP_METHODS else "other", route, str(status))
        self.requests.labels(*labels).inc()
        self.latency.labels(*labels).observe(seconds)

    def observe_plan(self, report: dict[str, Any] | None, problem_type: str | None) -> None:
        """Record one plan job: its report summary on success, its problem type otherwise."""
        if report is None:
            outcome = (problem_type or "about:blank").rstrip("/").rsplit("/", 1)[-1]
            self.plan_outcomes.labels(outcome or "unknown").inc()
            return
        self.plan_outcomes.labels("ok").inc()
        for stage, seconds in report.get("stage_times", {}).items():
            self.stage_seconds.labels(stage).observe(seconds)
        method = report.get("timing_method", "")
        self.timing_status.labels(method, report.get("timing_status", "")).inc()
        if method == "nlp":
            self.ipopt_iterations.observe(report.get("iterations", 0))

    def event(self, name: str) -> None:
        """Worker-pool events: "rejected", "queue_timeout", "draining", "deadline", "memory",
        "restart"."""
        if name == "rejected":
            self.rejected.labels("overloaded").inc()
        elif name in ("queue_timeout", "draining"):
            self.rejected.labels(name).inc()
        elif name == "deadline":
            self.deadline_exceeded.inc()
        elif name == "memory":
            self.resource_exhausted.inc()
        elif name == "restart":
            self.worker_restarts.inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)
