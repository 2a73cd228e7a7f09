"""The timed trajectory: the planner's result and the simulator's input.

A :class:`Trajectory` holds equal-length 1-D arrays sampled in time. ``control`` consumes it
and knows nothing else of ``planner``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackplan.planner.errors import InvalidInput

FIELDS = ("t", "x", "y", "theta", "v", "omega", "kappa", "s")
#: What the robot does at a sample, by code (np.int8 indices; the same names and codes as
#: ``control/motion.py``): driving forward, driving in reverse, turning on the spot, at rest.
MOTIONS = ("forward", "reverse", "turn", "stop")
FORWARD, REVERSE, TURN, STOP = range(4)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A trajectory sampled at times ``t``.

    t: np.ndarray (n,), s, strictly increasing, t[0] = 0 for planned trajectories.
    x, y: np.ndarray (n,), m, world position.
    theta: np.ndarray (n,), rad, heading, continuous (unwrapped).
    v: np.ndarray (n,), m/s, speed along the heading (< 0 driving in reverse).
    omega: np.ndarray (n,), rad/s, turn rate (= kappa * v while driving, docs/paper.md,
        eq. (1)).
    kappa: np.ndarray (n,), 1/m, signed curvature (left turn positive); 0 on turns and stops.
    s: np.ndarray (n,), m, distance travelled from the start (non-decreasing).
    motion: np.ndarray (n,) np.int8 codes into :data:`MOTIONS`, or None (not said; a client's
        trajectory).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    kappa: np.ndarray
    s: np.ndarray
    motion: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = None
        for name in FIELDS:
            arr = np.ascontiguousarray(getattr(self, name), dtype=float)
            if arr.ndim != 1:
                raise InvalidInput(f"trajectory.{name} must be 1-D", field=f"trajectory.{name}")
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise InvalidInput(
                    f"trajectory.{name} has {arr.size} samples, expected {n}",
                    field=f"trajectory.{name}",
                )
            if not np.all(np.isfinite(arr)):
                raise InvalidInput(
                    f"trajectory.{name} contains a non-finite value", field=f"trajectory.{name}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if n is None or n < 2:
            raise InvalidInput("a trajectory needs at least 2 samples", field="trajectory.samples")
        if self.motion is not None:
            codes = np.array(self.motion, dtype=np.int8)
            if codes.shape != (n,) or np.any((codes < 0) | (codes >= len(MOTIONS))):
                raise InvalidInput(f"trajectory.motion must be {n} codes in 0..3",
                                   field="trajectory.motion")
            codes.setflags(write=False)
            object.__setattr__(self, "motion", codes)
        bad = np.flatnonzero(np.diff(self.t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InvalidInput(
                f"trajectory sample {i}: t = {self.t[i]!r} does not increase "
                f"(previous t = {self.t[i - 1]!r})",
                field=f"trajectory.samples[{i}].t",
            )

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        """Total arc length, m."""
        return float(self.s[-1] - self.s[0])

    def __len__(self) -> int:
        return int(self.t.size)


# Samples per response are bounded so a tiny sample_dt cannot exhaust memory.
MAX_SAMPLES = 200_000


def sample_times(duration: float, sample_dt: float) -> np.ndarray:
    """Times 0, dt, 2 dt, ... below ``duration``, plus ``duration`` itself.

    Returns np.ndarray (n,), s, strictly increasing. A last regular sample closer than
    1e-9 s to the end is dropped so ``t`` stays strictly increasing.
    """
    if not (np.isfinite(sample_dt) and sample_dt > 0):
        raise InvalidInput(f"options.sample_dt must be > 0, got {sample_dt!r}",
                           field="options.sample_dt")
    ratio = duration / sample_dt  # float: may be huge (or inf) for a subnormal sample_dt
    if not ratio < MAX_SAMPLES:
        count = ratio
    else:
        count = int(np.floor(ratio)) + 2
    if count > MAX_SAMPLES:
        raise InvalidInput(
            f"options.sample_dt = {sample_dt} s gives {count:.0f} samples over {duration:.3f} s; "
            f"at most {MAX_SAMPLES} are returned, use a larger sample_dt",
            field="options.sample_dt",
        )
    t = np.arange(count - 1, dtype=float) * sample_dt
    t = t[t < duration - 1e-9]
    return np.append(t, duration)


def arc_positions(
    t_nodes: np.ndarray, s_nodes: np.ndarray, v_nodes: np.ndarray, a_seg: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and speed at times ``t`` under constant acceleration between nodes.

    t_nodes, s_nodes, v_nodes: (N+1,) node times (s), arc lengths (m), speeds (m/s).
    a_seg: (N,) m/s^2, the constant acceleration on each segment. t: (n,) query times, s.
    Returns (s, v), each (n,), with s clipped to its segment so rounding cannot step back.
    """
    i = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, t_nodes.size - 2)
    tau = t - t_nodes[i]
    s = s_nodes[i] + v_nodes[i] * tau + 0.5 * a_seg[i] * tau**2
    v = v_nodes[i] + a_seg[i] * tau
    return np.clip(s, s_nodes[i], s_nodes[i + 1]), np.clip(v, 0.0, None)


def time_at_arc(t_nodes: np.ndarray, s_nodes: np.ndarray, v_nodes: np.ndarray,
                a_seg: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The times (s) at which arc lengths ``s`` (m, array) are reached under constant
    acceleration between nodes: the inverse of :func:`arc_positions` (same node arrays)."""
    s = np.clip(np.asarray(s, dtype=float), s_nodes[0], s_nodes[-1])
    i = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, s_nodes.size - 2)
    ds = s - s_nodes[i]
    v0, a = v_nodes[i], a_seg[i]
    # ds = v0 tau + a tau^2 / 2; the root with v0 + a tau >= 0, written without cancellation
    root = np.sqrt(np.maximum(v0**2 + 2.0 * a * ds, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(v0 + root > 0, 2.0 * ds / (v0 + root), 0.0)
    return np.minimum(t_nodes[i] + tau, t_nodes[i + 1])


def arc_chords(theta0: np.ndarray, turn: np.ndarray,
               length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chords (dx, dy), m, of circular arcs that start at heading theta0 (n,) rad and turn by
    ``turn`` (n,) rad over arc length ``length`` (n,) m (arrays broadcast).

    |chord| = L sin(turn / 2) / (turn / 2) (L for a straight segment), along the mean heading
    theta0 + turn / 2.
    """
    half = 0.5 * np.asarray(turn, dtype=float)
    chord = np.asarray(length, dtype=float) * np.sinc(half / np.pi)  # sinc(x) = sin(pi x)/(pi x)
    mean_heading = np.asarray(theta0, dtype=float) + half
    return chord * np.cos(mean_heading), chord * np.sin(mean_heading)


def open_loop_replay(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the trajectory's own (v, omega) from its first pose (docs/paper.md, note 10).

    Each sample interval is driven as an exact circular arc with the interval's mean v and
    omega. Returns (x, y, theta), each (n,): what an ideal unicycle fed these commands does.
    """
    dt = np.diff(traj.t)
    v = 0.5 * (traj.v[1:] + traj.v[:-1])
    w = 0.5 * (traj.omega[1:] + traj.omega[:-1])
    dtheta = w * dt
    theta = traj.theta[0] + np.concatenate([[0.0], np.cumsum(dtheta)])
    dx, dy = arc_chords(theta[:-1], dtheta, v * dt)
    x = traj.x[0] + np.concatenate([[0.0], np.cumsum(dx)])
    y = traj.y[0] + np.concatenate([[0.0], np.cumsum(dy)])
    return x, y, theta


def replay_errors(traj: Trajectory) -> tuple[float, float]:
    """Largest heading error (rad) and position error (m) of :func:`open_loop_replay`."""
    x, y, theta = open_loop_replay(traj)
    return (
        float(np.max(np.abs(theta - traj.theta))),
        float(np.max(np.hypot(x - traj.x, y - traj.y))),
    )
