"""Tenants: optional API keys that keep one provider's sites apart.

With ``TRACKPLAN_API_KEYS_FILE`` set, every request to a path under ``/v1`` needs
``Authorization: Bearer <key>`` naming a key of that file: without one, or with a key the file
does not hold, the answer is 401 ``unauthorized`` (with ``WWW-Authenticate: Bearer``), before
the route is even looked up. The key's tenant then scopes the store: maps and plans are rows
of that tenant (:meth:`trackplan.app.store.MapStore.scoped`), listings show only its own, the
same map content uploaded by two tenants is two resources (the same content-addressed id
under each), and a map or plan that exists only under another tenant answers 403
``forbidden``. Health (``/livez``, ``/readyz``), ``/metrics``, the docs and the viewer's page
stay open. Without the file nothing changes: every row belongs to the tenant ``''``.

The file (a mounted Secret, say) holds one key per line with its tenant name::

    # tenant  key
    site-a    3f9c0e0b8a6d4c1e9f2b7a5d
    site-b    Zm9vYmFyYmF6cXV4cXV1eA==

Blank lines and lines starting with ``#`` are skipped; a tenant name is 1-64 of
``A-Z a-z 0-9 . _ -`` (starting with a letter or digit), a key 16-512 of the token68
characters (``A-Z a-z 0-9 - . _ ~ + / =``); a tenant may have several keys (rotation), a key
belongs to one tenant. A malformed line stops the start with an error naming the file and the
line number (never the key). Keys are compared in constant time: the SHA-256 of the presented
key against the SHA-256 of every key, each with :func:`hmac.compare_digest`, all of them every
time.

The tenant travels with a job to the worker process (:func:`as_tenant` wraps the job), where
:func:`current_tenant` scopes the worker's store the same way.
"""

from __future__ import annotations

import contextvars
import hashlib
import hmac
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from trackplan.app.errors import PROBLEM_MEDIA_TYPE, Unauthorized, problem_for, problem_headers
from trackplan.app.settings import SettingsError

_TENANT: contextvars.ContextVar[str] = contextvars.ContextVar("trackplan_tenant", default="")
TENANT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
KEY_RE = re.compile(r"^[A-Za-z0-9._~+/=-]{16,512}$")
#: Paths that need a key (when keys are configured): the API.
PROTECTED_PREFIX = "/v1"


def current_tenant() -> str:
    """The tenant of the request (or job) being served; ``''`` without API keys."""
    return _TENANT.get()


def as_tenant(tenant: str, fn: Callable[[Any], Any], arg: Any) -> Any:
    """``fn(arg)`` with :func:`current_tenant` = ``tenant`` (what a worker runs)."""
    token = _TENANT.set(tenant)
    try:
        return fn(arg)
    finally:
        _TENANT.reset(token)


@dataclass(frozen=True)
class KeyRing:
    """The keys of an API keys file: SHA-256 digests with their tenants."""

    entries: tuple[tuple[bytes, str], ...]

    @property
    def tenants(self) -> set[str]:
        return {tenant for _, tenant in self.entries}

    def tenant_for(self, key: str) -> str | None:
        """The tenant of ``key``, or None; compares against every key in constant time."""
        given = hashlib.sha256(key.encode("utf-8", "surrogateescape")).digest()
        found: str | None = None
        for digest, tenant in self.entries:
            if hmac.compare_digest(given, digest) and found is None:
                found = tenant
        return found


def load_keys(path: str | Path) -> KeyRing:
    """Read an API keys file (see the module docstring); raises
    :class:`~trackplan.app.settings.SettingsError` naming the file and the bad line."""
    where = f"TRACKPLAN_API_KEYS_FILE {path}"
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SettingsError(f"{where}: cannot read it ({type(exc).__name__}: "
                            f"{getattr(exc, 'strerror', None) or exc})") from None
    entries: dict[bytes, str] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 2:
            raise SettingsError(f"{where}, line {number}: expected '<tenant> <key>' (two "
                                f"fields separated by blanks), found {len(fields)} fields")
        tenant, key = fields
        if not TENANT_RE.match(tenant):
            raise SettingsError(f"{where}, line {number}: the tenant name must be 1-64 of "
                                "A-Z a-z 0-9 . _ - starting with a letter or digit")
        if not KEY_RE.match(key):
            raise SettingsError(f"{where}, line {number}: the key must be 16-512 of "
                                "A-Z a-z 0-9 - . _ ~ + / =")
        digest = hashlib.sha256(key.encode()).digest()
        if digest in entries:
            raise SettingsError(f"{where}, line {number}: this key is already listed "
                                "(a key belongs to one tenant)")
        entries[digest] = tenant
    if not entries:
        raise SettingsError(f"{where}: no keys (with the file set, every /v1 request needs "
                            "one; unset the variable to run without keys)")
    return KeyRing(tuple(entries.items()))


def _bearer(scope: Scope) -> str | None:
    for name, value in scope.get("headers", ()):
        if name.lower() == b"authorization":
            scheme, _, token = value.decode("latin-1").strip().partition(" ")
            if scheme.lower() == "bearer" and token.strip():
                return token.strip()
            return None
    return None


class TenantAuth:
    """The API key check, as a pure ASGI middleware (see the module docstring)."""

    def __init__(self, app: ASGIApp, *, keys: KeyRing) -> None:
        self.app = app
        self.keys = keys

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        if not (path == PROTECTED_PREFIX or path.startswith(PROTECTED_PREFIX + "/")):
            await self.app(scope, receive, send)
            return
        key = _bearer(scope)
        tenant = self.keys.tenant_for(key) if key is not None else None
        if tenant is None:
            exc = Unauthorized(None if key is None else
                               "the API key is not valid: send Authorization: Bearer <key> "
                               "with a key of this service")
            status, body = problem_for(exc)
            await JSONResponse(body, status_code=status, headers=problem_headers(exc),
                               media_type=PROBLEM_MEDIA_TYPE)(scope, receive, send)
            return
        scope.setdefault("state", {})["tenant"] = tenant
        token = _TENANT.set(tenant)
        try:
            await self.app(scope, receive, send)
        finally:
            _TENANT.reset(token)
