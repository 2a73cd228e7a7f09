"""Paged lists (``GET /v1/maps``, ``GET /v1/plans``): the ``limit`` and ``cursor`` query, and
the opaque cursor.

A store's ``page(limit, after)`` returns the page's records (newest first) and the key
``(created_at, id)`` of its last one when more follow; :func:`read_page` runs it off the event
loop and turns that key into the answer's ``next_cursor``.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Query
from starlette.concurrency import run_in_threadpool

from trackplan.planner.errors import InvalidInput, echo

#: Entries per page: the default and the most a client may ask for.
LIST_LIMIT_DEFAULT = 100
LIST_LIMIT_MAX = 1000


def encode_cursor(key: tuple[str, str]) -> str:
    """The opaque ``next_cursor`` of a page's last key ``(created_at, id)``."""
    raw = json.dumps(list(key), separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[str, str]:
    """Inverse of :func:`encode_cursor`; raises InvalidInput naming ``cursor``."""
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        created, key = json.loads(raw)
        if not (isinstance(created, str) and isinstance(key, str)):
            raise ValueError("not two strings")
    except (ValueError, TypeError, RecursionError, binascii.Error):
        raise InvalidInput(f"cursor: {echo(cursor, 100)} is not a cursor this service gave "
                           "(pass next_cursor from the previous page as it is)",
                           field="cursor") from None
    return created, key


@dataclass(frozen=True)
class PageQuery:
    """A list request: at most ``limit`` entries after the key ``after`` (None: the first
    page)."""

    limit: int
    after: tuple[str, str] | None


def page_query(
    limit: Annotated[int, Query(ge=1, le=LIST_LIMIT_MAX,
                                description="most entries in the page")] = LIST_LIMIT_DEFAULT,
    cursor: Annotated[str | None, Query(max_length=1000, description="next_cursor of the "
                                        "previous page; omit for the first page")] = None,
) -> PageQuery:
    """The ``limit`` and ``cursor`` query parameters of a list route."""
    return PageQuery(limit, decode_cursor(cursor) if cursor is not None else None)


PageDep = Annotated[PageQuery, Depends(page_query)]


async def read_page(page: Callable[[int, Any], tuple[list, Any]],
                    query: PageQuery) -> tuple[list, str | None]:
    """The records of one page of ``page(limit, after)`` and the answer's ``next_cursor``."""
    records, last = await run_in_threadpool(page, query.limit, query.after)
    return records, encode_cursor(last) if last is not None else None
