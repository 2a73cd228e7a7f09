"""One bounded LRU for the service's per-process caches (decoded grids, inflated costmaps).

:class:`LRU` wraps ``cachetools.LRUCache`` with a lock (the map store is used from the
threadpool) and the two bounds a cache of arrays needs: at most ``max_entries`` entries and,
when ``max_bytes`` is given, at most that many bytes as :func:`nbytes` counts them. A bound of
0 disables the cache; a value larger than ``max_bytes`` on its own is simply not kept.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Hashable
from typing import Any

import cachetools
import numpy as np


def nbytes(value: Any) -> int:
    """Bytes held by ``value``'s numpy arrays (its own, or its dataclass fields', one level
    deep); at least 1, so every entry counts."""
    if isinstance(value, np.ndarray):
        return max(1, int(value.nbytes))
    total = 0
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            field_value = getattr(value, f.name, None)
            if isinstance(field_value, np.ndarray):
                total += int(field_value.nbytes)
    return max(1, total)


class _CountedLRU(cachetools.LRUCache):
    """An LRUCache bounded by its ``getsizeof`` total and also by an entry count."""

    def __init__(self, maxsize: int, max_entries: int,
                 getsizeof: Callable[[Any], int] | None = None) -> None:
        super().__init__(maxsize, getsizeof=getsizeof)
        self.max_entries = max_entries

    def __setitem__(self, key: Any, value: Any) -> None:
        # Evict least recently used entries first, so the new one fits the count too.
        while key not in self and len(self) >= self.max_entries:
            self.popitem()
        super().__setitem__(key, value)


class LRU:
    """A thread-safe LRU mapping of at most ``max_entries`` entries and, with ``max_bytes``,
    at most that many bytes (``getsizeof``, default :func:`nbytes`)."""

    def __init__(self, max_entries: int, *, max_bytes: int | None = None,
                 getsizeof: Callable[[Any], int] = nbytes) -> None:
        self.max_entries = max(0, int(max_entries))
        self.max_bytes = max_bytes
        if max_bytes is None:
            self._cache: cachetools.LRUCache = cachetools.LRUCache(max(1, self.max_entries))
        else:
            self._cache = _CountedLRU(max(1, int(max_bytes)), max(1, self.max_entries),
                                      getsizeof=getsizeof)
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.max_entries > 0 and (self.max_bytes is None or self.max_bytes > 0)

    def get(self, key: Hashable) -> Any:
        """The value of ``key`` (now the most recently used), or None."""
        with self._lock:
            return self._cache.get(key)

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` under ``key``, evicting the least recently used entries."""
        if not self.enabled:
            return
        with self._lock:
            try:
                self._cache[key] = value
            except ValueError:  # larger than max_bytes by itself: not kept
                pass

    def drop(self, predicate: Callable[[Any], bool]) -> None:
        """Forget every entry whose key satisfies ``predicate``."""
        with self._lock:
            for key in [k for k in self._cache if predicate(k)]:
                del self._cache[key]

    @property
    def currsize(self) -> int:
        """The cache's current size: entries, or bytes when bounded by bytes."""
        return int(self._cache.currsize)

    def __len__(self) -> int:
        return len(self._cache)
