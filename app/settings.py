"""Deployment settings, read once from ``TRACKPLAN_*`` environment variables.

:class:`Settings` is a ``pydantic_settings.BaseSettings``: the prefix, "empty means unset",
number and boolean parsing (1/0, true/false, yes/no, on/off) and the range checks are
pydantic's. :func:`get_settings` reads the environment the first time it is called and caches
the result; everything else receives a :class:`Settings` value (``create_app(settings)``), so
tests build their own (``Settings(workers=1)``, or ``Settings.from_env(mapping)``, which reads
only ``mapping``). A malformed value stops the start with a :class:`SettingsError` that names
the variable, the value and what was expected.

============================================  =================  ===============================
variable                                      default            meaning
============================================  =================  ===============================
``TRACKPLAN_DB``                              ``trackplan.db``   the store: an SQLite file, or a
                                                                 ``postgresql://`` URL
``TRACKPLAN_DB_POOL_SIZE``                    4                  PostgreSQL connections per
                                                                 process (service, each worker)
``TRACKPLAN_API_KEYS_FILE``                   (none)             file of ``<tenant> <key>``
                                                                 lines: /v1 needs a Bearer key
``TRACKPLAN_WORKERS``                         core count         worker processes (>= 1)
``TRACKPLAN_QUEUE_LIMIT``                     4 x workers        jobs admitted at once (running
                                                                 + waiting); past it 503
``TRACKPLAN_RETRY_AFTER``                     1                  s, the 503's Retry-After
``TRACKPLAN_REQUEST_TIMEOUT``                 30                 s, compute budget per job (from
                                                                 the moment a worker starts it)
``TRACKPLAN_QUEUE_TIMEOUT``                   10                 s, longest wait for a free
                                                                 worker; past it 503
``TRACKPLAN_WORKER_MEMORY``                   see below          bytes per worker process; past
                                                                 it 422 resource-exhausted
``TRACKPLAN_MAX_BODY_BYTES``                  33554432 (32 MiB)  request body limit -> 413
``TRACKPLAN_MAX_CELLS``                       25000000           map cell limit -> 413
``TRACKPLAN_LOG_LEVEL``                       ``INFO``           DEBUG, INFO, WARNING, ERROR
``TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT``       35                 s, drain time on SIGTERM
``TRACKPLAN_COSTMAP_CACHE``                   16                 inflated costmaps per worker
``TRACKPLAN_COSTMAP_CACHE_BYTES``             worker memory / 4  bytes of those costmaps
``TRACKPLAN_MAP_CACHE``                       16                 decoded grids per worker
``TRACKPLAN_MAP_CACHE_BYTES``                 worker memory / 8  bytes of those grids
``TRACKPLAN_WARMUP``                          ``1``              warm solvers in each new worker
``TRACKPLAN_STORE_MAX_BYTES``                 1073741824 (1 GiB) stored map data quota -> 507
``TRACKPLAN_PLAN_RETENTION``                  10000              stored plans kept (oldest
                                                                 evicted first)
============================================  =================  ===============================

The graceful-shutdown default is a little longer than the request timeout so that a request
running when SIGTERM arrives can still finish (jobs still waiting for a worker are answered 503
at once); ``docker-compose.yml``'s ``stop_grace_period`` is longer again.

Sizes (``TRACKPLAN_WORKER_MEMORY`` and the ``*_BYTES`` variables) are bytes, or a number with a
unit: ``kB``, ``MB``, ``GB``, ``TB`` are powers of 1000, ``K``/``KiB``, ``M``/``MiB``,
``G``/``GiB``, ``T``/``TiB`` powers of 1024 (``600MB``, ``2GiB``, ``1.5G``).

The worker memory budget defaults to what fits ``TRACKPLAN_WORKERS`` workers on the machine:
(memory - 1 GiB for the service process and the system) x 0.9 / workers, at least 512 MiB,
where memory is the smaller of the host's RAM and the container's cgroup limit. 0 turns the
budget off; a value set explicitly must be at least 256 MiB. The two byte bounds of the
caches default to a quarter (costmaps) and an eighth (grids) of the budget; together they may
take at most half of it, so that a worker's caches never crowd out its jobs. Both bounds of a
cache apply: an entry is evicted when either the count or the bytes would be exceeded. The
service process itself keeps no decoded grids (maps are decoded, stored and planned on in the
workers).
"""

from __future__ import annotations

import contextvars
import functools
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

ENV_PREFIX = "TRACKPLAN_"
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
LogLevel = Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"]

# Set by Settings.from_env(mapping) for the duration of one construction: the variables to
# read instead of os.environ (a test's or docker-compose's environment block).
_EXPLICIT_ENV: contextvars.ContextVar[Mapping[str, str] | None] = contextvars.ContextVar(
    "trackplan_settings_env", default=None)


class SettingsError(ValueError):
    """An environment variable holds a value trackplan cannot use; the message names it."""


def _default_workers() -> int:
    # The cores this process may run on (a container's cpuset), not the host's count.
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "k": 2**10, "kib": 2**10, "m": 2**20, "mib": 2**20, "g": 2**30, "gib": 2**30,
          "t": 2**40, "tib": 2**40}
_SIZE_RE = re.compile(r"^([0-9][0-9_]*(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)$")

GIB = 2**30
#: Kept for the service process and the system when the worker budget is derived.
RESERVED_MEMORY = GIB
#: The least derived worker budget (a warmed worker alone holds about 300 MB).
MIN_WORKER_MEMORY = 512 * 2**20
#: The least budget one may set (below it no job could run).
MIN_EXPLICIT_WORKER_MEMORY = 256 * 2**20


def byte_size(raw: str) -> int:
    """``raw`` as a number of bytes: a whole number, or a number with a unit (``600MB``,
    ``2GiB``, ``1.5G``; kB/MB/GB/TB are powers of 1000, K/M/G/T with or without iB powers of
    1024); raises ValueError otherwise."""
    match = _SIZE_RE.match(raw.strip())
    unit = _UNITS.get(match.group(2).lower()) if match else None
    if match is None or unit is None:
        raise ValueError(f"expected a size in bytes such as 600MB or 2GiB, got {raw!r}")
    value = float(match.group(1).replace("_", "")) * unit
    if not value.is_integer() and unit == 1:
        raise ValueError(f"expected a whole number of bytes, got {raw!r}")
    return int(value)


@functools.lru_cache(maxsize=1)
def memory_available() -> int:
    """Bytes of memory this process tree may use: the host's RAM, or the container's cgroup
    limit when that is smaller (read once)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # not on a POSIX system
        total = 8 * GIB
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text(encoding="ascii").strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return int(total)


def default_worker_memory(workers: int, available: int | None = None) -> int:
    """The derived ``TRACKPLAN_WORKER_MEMORY``: (memory - 1 GiB) x 0.9 / workers, at least
    512 MiB."""
    memory = memory_available() if available is None else available
    share = (memory - RESERVED_MEMORY) * 0.9 / max(1, workers)
    return max(MIN_WORKER_MEMORY, int(share))


def whole_number(raw: str) -> int:
    """``raw`` as an int, also written as ``25e6`` or ``25_000_000``; raises ValueError for a
    fraction or anything else."""
    try:
        return int(raw)
    except ValueError:
        try:
            number = float(raw.replace("_", ""))
        except ValueError:
            raise ValueError(f"expected a whole number, got {raw!r}") from None
        if not number.is_integer():
            raise ValueError(f"expected a whole number, got {raw!r}") from None
        return int(number)


class _MappingSource(PydanticBaseSettingsSource):
    """The ``TRACKPLAN_*`` entries of an explicit mapping, as pydantic-settings' environment
    source reads them from ``os.environ`` (prefix stripped, case-insensitive, empty = unset)."""

    def __init__(self, settings_cls: type[BaseSettings], environ: Mapping[str, str]) -> None:
        super().__init__(settings_cls)
        self.environ = {k.upper(): v for k, v in environ.items()}

    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:
        value = self.environ.get(ENV_PREFIX + field_name.upper())
        return value, field_name, False

    def __call__(self) -> dict[str, Any]:
        values = {}
        for name, info in self.settings_cls.model_fields.items():
            value, key, _ = self.get_field_value(info, name)
            if value is not None and str(value).strip() != "":
                values[key] = value
        return values


class _NonBlank(PydanticBaseSettingsSource):
    """Another source's values without the blank ones: a variable of only spaces is unset,
    like an empty one (``env_ignore_empty`` only drops the empty string)."""

    def __init__(self, settings_cls: type[BaseSettings],
                 source: PydanticBaseSettingsSource) -> None:
        super().__init__(settings_cls)
        self.source = source

    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:
        return self.source.get_field_value(field, field_name)

    def __call__(self) -> dict[str, Any]:
        return {key: value for key, value in self.source().items()
                if not (isinstance(value, str) and value.strip() == "")}


_WHOLE_NUMBER_FIELDS = frozenset({"workers", "queue_limit", "retry_after", "max_body_bytes",
                                  "max_cells", "costmap_cache", "map_cache",
                                  "store_max_bytes", "plan_retention", "db_pool_size"})
_SIZE_FIELDS = frozenset({"worker_memory", "costmap_cache_bytes", "map_cache_bytes"})


class Settings(BaseSettings):
    """The service's configuration. Times in s, sizes in bytes or cells.

    ``queue_limit`` of None means ``4 * workers``; read the effective value from
    :attr:`admission_limit`. Field ``x`` is read from ``TRACKPLAN_X``.
    """

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, env_ignore_empty=True, case_sensitive=False, frozen=True,
        allow_inf_nan=False, extra="forbid",
    )

    db: str = Field("trackplan.db", min_length=1,
                    description="the store: an SQLite file, or a postgresql:// URL")
    db_pool_size: int = Field(4, ge=1, le=100,
                              description="PostgreSQL connections per process (the service "
                                          "process and each worker)")
    api_keys_file: str | None = Field(
        None, min_length=1,
        description="file of API keys, one '<tenant> <key>' a line; when set every /v1 "
                    "request needs Authorization: Bearer <key> and data is kept per tenant")
    workers: int = Field(default_factory=_default_workers, ge=1, description="worker processes")
    queue_limit: int | None = Field(None, ge=1, description="jobs admitted at once")
    retry_after: int = Field(1, ge=0, description="s, the 503's Retry-After")
    request_timeout: float = Field(30.0, gt=0, description="s, compute budget per job")
    queue_timeout: float = Field(10.0, gt=0, description="s, longest wait for a free worker")
    worker_memory: int | None = Field(None, ge=0, description="bytes per worker (0: no budget)")
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024, description="request body limit")
    max_cells: int = Field(25_000_000, ge=1, description="map cell limit")
    log_level: LogLevel = "INFO"
    graceful_shutdown_timeout: float = Field(35.0, ge=0, description="s, drain time")
    costmap_cache: int = Field(16, ge=0, description="inflated costmaps per process")
    costmap_cache_bytes: int | None = Field(None, ge=0, description="bytes of those costmaps")
    map_cache: int = Field(16, ge=0, description="decoded grids per process")
    map_cache_bytes: int | None = Field(None, ge=0, description="bytes of those grids")
    warmup: bool = Field(True, description="warm solvers in each new worker")
    store_max_bytes: int = Field(
        1024**3, ge=1024, le=2**62,
        description="bytes of map data the store may hold (the packed grids); past it a new "
                    "map is refused with 507 store-full")
    plan_retention: int = Field(
        10_000, ge=1, le=10**9,
        description="stored plans kept; past it the oldest are evicted (their plan_id then "
                    "answers 404 plan-not-found)")

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise SettingsError(_message(exc)) from None
        if self.worker_memory and self.worker_memory < MIN_EXPLICIT_WORKER_MEMORY:
            raise SettingsError(
                f"TRACKPLAN_WORKER_MEMORY has an invalid value {self.worker_memory}: at least "
                f"{MIN_EXPLICIT_WORKER_MEMORY} bytes (a warmed worker alone holds about 300 MB), "
                "or 0 for no budget")
        budget = self.worker_memory_limit
        caches = self.map_cache_limit + self.costmap_cache_limit
        if budget is not None and caches > budget // 2:
            raise SettingsError(
                f"TRACKPLAN_MAP_CACHE_BYTES ({self.map_cache_limit}) + "
                f"TRACKPLAN_COSTMAP_CACHE_BYTES ({self.costmap_cache_limit}) = {caches} bytes is "
                f"more than half of TRACKPLAN_WORKER_MEMORY ({budget} bytes): the caches would "
                "crowd out the jobs; lower them or raise the budget")

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # Keyword arguments win over the environment; no .env or secrets files are read.
        explicit = _EXPLICIT_ENV.get()
        if explicit is not None:
            return (init_settings, _MappingSource(settings_cls, explicit))
        return (init_settings, _NonBlank(settings_cls, env_settings))

    @field_validator("*", mode="before")
    @classmethod
    def _from_text(cls, value: Any, info: ValidationInfo) -> Any:
        """Variables arrive as text: strip it; counts may be written ``25e6`` or
        ``25_000_000`` (whole numbers only); log levels in any case."""
        if not isinstance(value, str):
            return value
        text = value.strip()
        if info.field_name in _WHOLE_NUMBER_FIELDS:
            return whole_number(text)
        if info.field_name in _SIZE_FIELDS:
            return byte_size(text)
        if info.field_name == "log_level":
            return text.upper()
        return text

    @property
    def admission_limit(self) -> int:
        """Jobs admitted at once (running in a worker or waiting for one)."""
        return self.queue_limit if self.queue_limit is not None else 4 * self.workers

    @property
    def worker_memory_limit(self) -> int | None:
        """Bytes one worker process may hold (None: no budget)."""
        if self.worker_memory is None:
            return default_worker_memory(self.workers)
        return self.worker_memory or None

    @property
    def map_cache_limit(self) -> int:
        """Bytes of decoded grids one worker keeps."""
        if self.map_cache_bytes is not None:
            return self.map_cache_bytes
        return (self.worker_memory or default_worker_memory(self.workers)) // 8

    @property
    def costmap_cache_limit(self) -> int:
        """Bytes of inflated costmaps one worker keeps."""
        if self.costmap_cache_bytes is not None:
            return self.costmap_cache_bytes
        return (self.worker_memory or default_worker_memory(self.workers)) // 4

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> Settings:
        """Read the ``TRACKPLAN_*`` variables of ``environ`` (default ``os.environ``)."""
        if environ is None:
            return cls()
        token = _EXPLICIT_ENV.set(environ)
        try:
            return cls()
        finally:
            _EXPLICIT_ENV.reset(token)


def _message(exc: ValidationError) -> str:
    """The first error of ``exc`` as "TRACKPLAN_X has an invalid value 'v': why"."""
    lines = []
    for err in exc.errors(include_url=False):
        field = str(err["loc"][0]) if err["loc"] else ""
        name = ENV_PREFIX + field.upper() if field else "the settings"
        reason = str(err.get("msg", "")).removeprefix("Value error, ")
        value = err.get("input")
        if field == "db" and isinstance(value, str):  # a URL's password never reaches a log
            from trackplan.app.service import redact_url

            value = redact_url(value)
        lines.append(f"{name} has an invalid value {value!r}: {reason}")
    return "; ".join(lines)


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, read from the environment on the first call only."""
    return Settings.from_env()
