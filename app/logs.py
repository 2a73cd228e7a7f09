"""JSON logs: one object per line on stderr.

Every record carries ``ts`` (ISO 8601 UTC), ``level``, ``logger`` and ``message``; the fields
passed as ``extra=`` (``request_id``, ``method``, ``route``, ``path``, ``status``,
``duration_ms``, ...) are added as they are. The service's access log is one such line per
request, written by ``app.main``'s middleware (uvicorn's own access log is switched off so
each request is logged once).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime

# Attributes every LogRecord has; anything else on a record came in through ``extra=``.
_STANDARD = set(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {"message", "asctime"}


class JsonFormatter(logging.Formatter):
    """Formats a record as one JSON object (no newlines inside)."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, object] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds")
            .replace("+00:00", "Z"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for key, value in record.__dict__.items():
            if key not in _STANDARD and not key.startswith("_"):
                entry[key] = value
        if record.exc_info:
            entry["exc_info"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure_logging(level: str = "INFO") -> None:
    """Send the ``trackplan`` loggers to stderr as JSON at ``level`` (idempotent)."""
    logger = logging.getLogger("trackplan")
    logger.setLevel(level.upper())
    logger.propagate = False
    if not any(getattr(h, "_trackplan", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(JsonFormatter())
        handler._trackplan = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
