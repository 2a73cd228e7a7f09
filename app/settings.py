"""Deployment settings, read once from ``TRACKPLAN_*`` environment variables.

:func:`get_settings` reads the environment the first time it is called and caches the result;
everything else receives a :class:`Settings` value (``create_app(settings)``), so tests build
their own without touching ``os.environ``. A malformed value stops the start with a
:class:`SettingsError` that names the variable, the value and what was expected.

============================================  =================  ===============================
variable                                      default            meaning
============================================  =================  ===============================
``TRACKPLAN_DB``                              ``trackplan.db``   SQLite file of the map store
``TRACKPLAN_WORKERS``                         core count         worker processes (>= 1)
``TRACKPLAN_QUEUE_LIMIT``                     4 x workers        jobs admitted at once (running
                                                                 + waiting); past it 503
``TRACKPLAN_RETRY_AFTER``                     1                  s, the 503's Retry-After
``TRACKPLAN_REQUEST_TIMEOUT``                 30                 s, outer guard per job
``TRACKPLAN_MAX_BODY_BYTES``                  33554432 (32 MiB)  request body limit -> 413
``TRACKPLAN_MAX_CELLS``                       25000000           map cell limit -> 413
``TRACKPLAN_LOG_LEVEL``                       ``INFO``           DEBUG, INFO, WARNING, ERROR
``TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT``       35                 s, drain time on SIGTERM
``TRACKPLAN_COSTMAP_CACHE``                   16                 inflated costmaps per worker
``TRACKPLAN_MAP_CACHE``                       16                 decoded grids per process
``TRACKPLAN_WARMUP``                          ``1``              warm solvers in each new worker
============================================  =================  ===============================

The graceful-shutdown default is a little longer than the request timeout so that a request
admitted just before SIGTERM can still finish; ``docker-compose.yml``'s ``stop_grace_period``
is longer again.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


class SettingsError(ValueError):
    """An environment variable holds a value trackplan cannot use; the message names it."""


def _default_workers() -> int:
    # The cores this process may run on (a container's cpuset), not the host's count.
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Settings:
    """The service's configuration. Times in s, sizes in bytes or cells.

    ``queue_limit`` of None means ``4 * workers``; read the effective value from
    :attr:`admission_limit`.
    """

    db: str = "trackplan.db"
    workers: int = field(default_factory=_default_workers)
    queue_limit: int | None = None
    retry_after: int = 1
    request_timeout: float = 30.0
    max_body_bytes: int = 32 * 1024 * 1024
    max_cells: int = 25_000_000
    log_level: str = "INFO"
    graceful_shutdown_timeout: float = 35.0
    costmap_cache: int = 16
    map_cache: int = 16
    warmup: bool = True

    def __post_init__(self) -> None:
        checks = [
            ("TRACKPLAN_WORKERS", self.workers, self.workers >= 1, "an integer >= 1"),
            (
                "TRACKPLAN_QUEUE_LIMIT",
                self.queue_limit,
                self.queue_limit is None or self.queue_limit >= 1,
                "an integer >= 1",
            ),
            ("TRACKPLAN_RETRY_AFTER", self.retry_after, self.retry_after >= 0, "an integer >= 0"),
            (
                "TRACKPLAN_REQUEST_TIMEOUT",
                self.request_timeout,
                self.request_timeout > 0,
                "a number of seconds > 0",
            ),
            (
                "TRACKPLAN_MAX_BODY_BYTES",
                self.max_body_bytes,
                self.max_body_bytes >= 1024,
                "an integer >= 1024",
            ),
            ("TRACKPLAN_MAX_CELLS", self.max_cells, self.max_cells >= 1, "an integer >= 1"),
            (
                "TRACKPLAN_LOG_LEVEL",
                self.log_level,
                self.log_level in LOG_LEVELS,
                "one of " + ", ".join(LOG_LEVELS),
            ),
            (
                "TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT",
                self.graceful_shutdown_timeout,
                self.graceful_shutdown_timeout >= 0,
                "a number of seconds >= 0",
            ),
            (
                "TRACKPLAN_COSTMAP_CACHE",
                self.costmap_cache,
                self.costmap_cache >= 0,
                "an integer >= 0",
            ),
            ("TRACKPLAN_MAP_CACHE", self.map_cache, self.map_cache >= 0, "an integer >= 0"),
            ("TRACKPLAN_DB", self.db, bool(self.db), "a file path"),
        ]
        for name, value, ok, rule in checks:
            if not ok:
                raise SettingsError(f"{name} must be {rule}, got {value!r}")

    @property
    def admission_limit(self) -> int:
        """Jobs admitted at once (running in a worker or waiting for one)."""
        return self.queue_limit if self.queue_limit is not None else 4 * self.workers

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> Settings:
        """Read the ``TRACKPLAN_*`` variables of ``environ`` (default ``os.environ``)."""
        env = os.environ if environ is None else environ
        values: dict[str, object] = {}
        for attr, name, parse in _VARIABLES:
            raw = env.get(name)
            if raw is None or raw.strip() == "":
                continue
            try:
                values[attr] = parse(raw.strip())
            except ValueError as exc:
                raise SettingsError(f"{name} has an invalid value {raw!r}: {exc}") from None
        return cls(**values)


def _int(raw: str) -> int:
    try:
        return int(raw)
    except ValueError:
        # Allow "25e6" and "25_000_000" for the cell limit and friends, but only whole numbers.
        number = float(raw.replace("_", ""))
        if not number.is_integer():
            raise ValueError(f"expected a whole number, got {raw!r}") from None
        return int(number)


def _float(raw: str) -> float:
    value = float(raw)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError("expected a finite number")
    return value


def _bool(raw: str) -> bool:
    lowered = raw.lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected 1/0, true/false, yes/no or on/off")


_VARIABLES: tuple[tuple[str, str, Callable[[str], object]], ...] = (
    ("db", "TRACKPLAN_DB", str),
    ("workers", "TRACKPLAN_WORKERS", _int),
    ("queue_limit", "TRACKPLAN_QUEUE_LIMIT", _int),
    ("retry_after", "TRACKPLAN_RETRY_AFTER", _int),
    ("request_timeout", "TRACKPLAN_REQUEST_TIMEOUT", _float),
    ("max_body_bytes", "TRACKPLAN_MAX_BODY_BYTES", _int),
    ("max_cells", "TRACKPLAN_MAX_CELLS", _int),
    ("log_level", "TRACKPLAN_LOG_LEVEL", str.upper),
    ("graceful_shutdown_timeout", "TRACKPLAN_GRACEFUL_SHUTDOWN_TIMEOUT", _float),
    ("costmap_cache", "TRACKPLAN_COSTMAP_CACHE", _int),
    ("map_cache", "TRACKPLAN_MAP_CACHE", _int),
    ("warmup", "TRACKPLAN_WARMUP", _bool),
)


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, read from the environment on the first call only."""
    return Settings.from_env()
