"""Batches of plans: one admitted request, its items planned by the workers (docs/api.md,
Batches).

The route holds ONE admission of the pool (:meth:`~trackplan.app.workers.WorkerPool.admission`)
for the whole batch, reads the body and hands it to a worker (:func:`split_job`), which reads
the envelope (:class:`~trackplan.app.schemas.batch.BatchEnvelope`: ``plans``, 1 to 64 items)
and gives back each item as its own JSON text; the service process never parses the body.
An invalid envelope is the batch's answer (422 naming ``plans`` or ``body``). Each item then
runs as a single ``POST /v1/plans`` body does (:func:`trackplan.app.workers.plan_job`: validated
in the worker, planned, stored under its ``plan_id``), with the same queue timeout, compute
deadline and memory budget per item. The items queue among themselves: at most
``settings.workers`` of them wait for or hold a worker at once, so a batch never puts more
than that many jobs into the pool's queue ahead of another client's request. Whatever one
item raises (a problem, the queue timeout, the deadline, a crash) is that item's result.

Memory of the service process: the items' answers are held until the batch is answered; at
most :data:`ANSWER_LIMIT` bytes of plans in all. An item whose plan would take the batch past
it is answered 422 ``resource-exhausted`` naming its ``plan_id`` (it is stored: ``GET
/v1/plans/{plan_id}`` reads it).
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
from collections.abc import Callable
from typing import Any

from trackplan.app import workers
from trackplan.app.errors import ResourceExhausted

log = logging.getLogger("trackplan.batch")

#: Bytes of plan JSON one batch answer may hold (64 MiB); past it the item says where its
#: stored plan is instead.
ANSWER_LIMIT = 64 * 2**20


def split_job(body: bytes | bytearray) -> workers.JobResult | list[bytes]:
    """Read a batch body in a worker: each item's JSON (compact, as parsed), or the problem
    of an envelope that is not ``{"plans": [1 to 64 values]}``."""
    from trackplan.app.schemas.batch import BatchEnvelope

    try:
        envelope = BatchEnvelope.model_validate_json(body)
        # Each item as its own JSON text, so that the worker planning it validates it exactly
        # as it validates a single body (JSON-mode strictness, the same error documents).
        return [json.dumps(item, ensure_ascii=False, separators=(",", ":")).encode()
                for item in envelope.plans]
    except MemoryError:
        raise
    except Exception as exc:
        return workers.problem_result(exc)


def _item(result: workers.JobResult) -> bytes:
    if result.ok:
        return b'{"status":200,"plan":' + result.body + b"}"
    return b'{"status":' + str(result.status).encode() + b',"problem":' + result.body + b"}"


def _too_big(result: workers.JobResult, held: int) -> workers.JobResult:
    found = re.match(rb'\{"plan_id":"([0-9a-f]+)"', bytes(result.body[:100]))
    plan_id = found.group(1).decode() if found else None
    exc = ResourceExhausted(ANSWER_LIMIT, (
        f"the batch's answer would hold more than {ANSWER_LIMIT} bytes of plans with this one "
        f"({len(result.body)} bytes after {held}); it is stored: GET /v1/plans/{plan_id} "
        "reads it (or ask for fewer fields with options.include, or fewer plans per batch)"))
    doc = workers.problem_result(exc)
    body = json.loads(doc.body)
    body["plan_id"] = plan_id
    return workers.JobResult(status=doc.status, body=json.dumps(body).encode(),
                             problem_type=doc.problem_type)


async def run_items(pool: workers.WorkerPool, items: list[bytes],
                    observe: Callable[[workers.JobResult], Any] | None = None) -> bytes:
    """Plan ``items`` (each a PlanRequest's JSON) in ``pool``, at most ``workers`` at a time,
    inside the caller's admission; the BatchResponse JSON, results in order."""
    slots = asyncio.Semaphore(max(1, pool.settings.workers))
    held = 0

    async def one(item: bytes) -> workers.JobResult:
        nonlocal held
        async with slots:
            try:
                result = await pool.execute(workers.plan_job, item, raw=True)
            except Exception as exc:  # queue timeout, deadline, memory, crash, draining
                result = workers.problem_result(exc)
        if observe is not None:
            observe(result)
        if result.ok:
            if held + len(result.body) > ANSWER_LIMIT:
                return _too_big(result, held)
            held += len(result.body)
        return result

    results = await asyncio.gather(*(one(item) for item in items))
    return b'{"results":[' + b",".join(_item(r) for r in results) + b"]}"
