"""A trajectory's samples as CSV text (RFC 4180: a header line, CRLF line ends).

Columns ``t, x, y, theta, v, omega, kappa, s`` (:data:`CSV_COLUMNS`); when the samples carry
their ``motion`` (``forward``, ``reverse``, ``turn``, ``stop``), pass it and it becomes the
last column. Numbers are written with Python's shortest round-trip repr, so reading the file
back gives the same floats.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

CSV_COLUMNS = ("t", "x", "y", "theta", "v", "omega", "kappa", "s")


def trajectory_csv(trajectory: Trajectory, motion: Sequence[str] | None = None) -> str:
    """The samples of ``trajectory`` as CSV; ``motion`` (one label per sample) adds the
    ``motion`` column."""
    columns = [np.asarray(getattr(trajectory, name), dtype=float).tolist()
               for name in CSV_COLUMNS]
    header = list(CSV_COLUMNS)
    if motion is not None:
        if len(motion) != len(trajectory):
            raise InvalidInput(f"motion has {len(motion)} labels for {len(trajectory)} samples",
                               field="motion")
        header.append("motion")
    lines = [",".join(header)]
    for i, row in enumerate(zip(*columns, strict=True)):
        cells = [repr(value) for value in row]
        if motion is not None:
            cells.append(str(motion[i]))
        lines.append(",".join(cells))
    return "\r\n".join(lines) + "\r\n"
