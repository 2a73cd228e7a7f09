"""What the robot is doing along a reference: driving forward, in reverse, turning on the spot,
or standing still, derived from the reference's own (v, omega).

The simulator needs it because the paper's law (11) assumes v_r >= v_min > 0; the laws for the
other motions are in ``control/tracking.py`` (docs/paper.md, "Tracking turns in place, stops
and reverse legs"). Deriving it, rather than reading a field, lets any trajectory be replayed:

- a sample is at rest when |v| <= REST_SPEED; at rest it is ``turn`` when |omega| >
  REST_TURN_RATE, else ``stop``; otherwise ``forward`` (v > 0) or ``reverse`` (v < 0);
- a sample interval is at rest when both its ends are; a resting interval is ``turn`` when
  its heading changes or either end turns, else ``stop``; a driving interval is ``reverse``
  when its mean speed is negative, else ``forward`` (so the ramps out of and into rest belong
  to the leg they start or end).

Codes are small ints (np.int8), indices into :data:`MOTIONS`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.trajectory import Trajectory

FORWARD, REVERSE, TURN, STOP = 0, 1, 2, 3
MOTIONS = ("forward", "reverse", "turn", "stop")
"""Motion names by code (the names a planned sample's ``motion`` uses)."""

REST_SPEED = 1e-9  # m/s: |v| at or below this is at rest (planned rest is exactly 0)
REST_TURN_RATE = 1e-9  # rad/s


def sample_motion(reference: Trajectory) -> np.ndarray:
    """The motion code of each sample, (n,) np.int8 (see the module docstring)."""
    v = np.asarray(reference.v, dtype=float)
    w = np.asarray(reference.omega, dtype=float)
    rest = np.abs(v) <= REST_SPEED
    out = np.where(v > 0, FORWARD, REVERSE)
    out = np.where(rest, np.where(np.abs(w) > REST_TURN_RATE, TURN, STOP), out)
    return out.astype(np.int8)


def interval_motion(reference: Trajectory) -> np.ndarray:
    """The motion code of each sample interval [t_i, t_i+1], (n - 1,) np.int8."""
    v = np.asarray(reference.v, dtype=float)
    w = np.asarray(reference.omega, dtype=float)
    th = np.asarray(reference.theta, dtype=float)
    rest = (np.abs(v[:-1]) <= REST_SPEED) & (np.abs(v[1:]) <= REST_SPEED)
    turning = (th[1:] != th[:-1]) | (np.abs(w[:-1]) > REST_TURN_RATE) \
        | (np.abs(w[1:]) > REST_TURN_RATE)
    out = np.where(v[:-1] + v[1:] < 0, REVERSE, FORWARD)
    out = np.where(rest, np.where(turning, TURN, STOP), out)
    return out.astype(np.int8)


def motion_at(reference: Trajectory, t: np.ndarray) -> np.ndarray:
    """The motion code at times ``t`` (s, array): the code of the interval holding each time.

    Before the first sample the first interval's code; after the last sample ``FORWARD``: the
    simulator then holds the final pose with v_r = omega_r = 0 under law (11) as it always
    has (docs/api.md, SimulationRequest).
    """
    tr = np.asarray(reference.t, dtype=float)
    codes = interval_motion(reference)
    t = np.asarray(t, dtype=float)
    k = np.clip(np.searchsorted(tr, t, side="right") - 1, 0, tr.size - 2)
    return np.where(t > tr[-1], FORWARD, codes[k]).astype(np.int8)
