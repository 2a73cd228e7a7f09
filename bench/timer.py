"""The benches' wall-clock timer: the median of repeated calls."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_ms(fn: Callable[[], object], runs: int, *, warm_up: bool = False) -> float:
    """Median wall time (ms) of ``runs`` calls of ``fn``, after one untimed call with
    ``warm_up`` (caches, compiled code)."""
    if warm_up:
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)
