"""The paper's bounded tracking controller: error (10), law (11), saturation, gain check.

Heading convention (docs/paper.md, note 9): every heading here is continuous and unwrapped, and
theta_e = theta_r - theta is formed from the unwrapped values, never wrapped to (-pi, pi].
The law uses sin(theta_e / 2), which has period 4 pi, so wrapping would change the command:
a robot that has turned a full extra circle relative to the reference is driven to unwind it,
which is the paper's reading of heading continuity.

Law (11) needs v_r >= v_min > 0. Along the other motions of a reference (``control/motion.py``)
the command comes from documented variants (docs/paper.md, "Tracking turns in place, stops and
reverse legs"): on a reverse leg, law (11) in the mirrored frame (theta + pi, v -> -v); on a
turn in place or a stop, v = 0 and omega = omega_r + c3 sin(theta_e / 2), the heading part of
(11) with v_r = 0. Optional acceleration limits then move the command from the previous one
towards the saturated target as far as a_max and alpha_max allow (:func:`rate_limit_scalar`).

The public functions are vectorised numpy (scalars work too). The simulator's compiled loop
uses the scalar twins :func:`law_scalar`, :func:`saturate_scalar`, :func:`command_scalar` and
:func:`rate_limit_scalar`; the tests check that the twins agree.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from trackplan.control.motion import FORWARD, REVERSE, TURN, sample_motion
from trackplan.planner.errors import InvalidInput

if TYPE_CHECKING:  # pragma: no cover - typing only
    from trackplan.planner.trajectory import Trajectory


def is_real(value) -> bool:
    """A finite real number (numpy scalars included, bool excluded)."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
            and math.isfinite(value))


def _check(name: str, value: float, ok: bool, rule: str) -> None:
    if not (is_real(value) and ok):
        raise InvalidInput(f"{name} must be finite and {rule}, got {value!r}", field=name)


@dataclass(frozen=True)
class Gains:
    """The positive gains c1 (m/s), c2 (1/m) and c3 (rad/s) of law (11); defaults are the
    paper's Test 1 values."""

    c1: float = 0.5
    c2: float = 10.0
    c3: float = 5.0

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "c3"):
            value = getattr(self, name)
            _check(f"controller.{name}", value, is_real(value) and value > 0, "> 0")


@dataclass(frozen=True)
class SimRobot:
    """The simulated robot's limits.

    v_min, v_max: m/s, 0 <= v_min <= v_max, v_max > 0. omega_max: rad/s > 0.
    wheel_radius, track_width: m, optional geometry (both needed for wheel limits and for
    per-wheel slip). wheel_speed_max: rad/s, optional limit on each wheel's angular speed;
    it needs wheel_radius and track_width, and wheel_radius * wheel_speed_max >= v_min
    (otherwise the robot cannot drive at v_min at all).
    a_max: m/s^2, alpha_max: rad/s^2, optional limits on how fast the commanded v and omega
    change (None: unlimited, the paper's robot). Consecutive commands then differ by at most
    a_max and alpha_max times the time between them.
    """

    v_min: float
    v_max: float
    omega_max: float
    wheel_radius: float | None = None
    track_width: float | None = None
    wheel_speed_max: float | None = None
    a_max: float | None = None
    alpha_max: float | None = None

    def __post_init__(self) -> None:
        _check("robot.v_min", self.v_min, self.v_min >= 0, ">= 0")
        _check("robot.v_max", self.v_max, self.v_max >= self.v_min and self.v_max > 0,
               f"> 0 and >= v_min ({self.v_min})")
        _check("robot.omega_max", self.omega_max, self.omega_max > 0, "> 0")
        for name in ("wheel_radius", "track_width", "wheel_speed_max", "a_max", "alpha_max"):
            value = getattr(self, name)
            if value is not None:
                _check(f"robot.{name}", value, value > 0, "> 0 or null")
        if self.wheel_speed_max is not None:
            if self.wheel_radius is None or self.track_width is None:
                raise InvalidInput(
                    "robot.wheel_speed_max needs robot.wheel_radius and robot.track_width",
                    field="robot.wheel_speed_max",
                )
            if self.wheel_radius * self.wheel_speed_max < self.v_min:
                raise InvalidInput(
                    f"robot.wheel_speed_max = {self.wheel_speed_max!r} rad/s cannot reach "
                    f"v_min = {self.v_min!r} m/s with wheel_radius = {self.wheel_radius!r} m",
                    field="robot.wheel_speed_max",
                )

    @property
    def wheel_ground_speed_max(self) -> float:
        """Largest ground speed of a wheel, m/s (inf without a wheel limit)."""
        if self.wheel_speed_max is None or self.wheel_radius is None:
            return math.inf  # __post_init__ allows no wheel_speed_max without a wheel_radius
        return self.wheel_radius * self.wheel_speed_max

    @property
    def accel_limits(self) -> tuple[float, float]:
        """(a_max m/s^2, alpha_max rad/s^2), inf where unlimited."""
        a = math.inf if self.a_max is None else float(self.a_max)
        alpha = math.inf if self.alpha_max is None else float(self.alpha_max)
        return a, alpha

    @property
    def half_track(self) -> float:
        """Half the track width, m (0 when unknown)."""
        return 0.5 * self.track_width if self.track_width is not None else 0.0


def tracking_error(pose, ref):
    """Eq. (10): the reference pose in the robot's frame.

    pose = (x, y, theta), ref = (x_r, y_r, theta_r): scalars or equal-shape arrays, m and rad,
    headings unwrapped. Returns (x_e, y_e, theta_e): along-track and cross-track error (m) and
    theta_e = theta_r - theta (rad, not wrapped).
    """
    x, y, theta = (np.asarray(p, dtype=float) for p in pose)
    x_r, y_r, theta_r = (np.asarray(p, dtype=float) for p in ref)
    dx, dy = x_r - x, y_r - y
    c, s = np.cos(theta), np.sin(theta)
    return _scalar_or_array(c * dx + s * dy, -s * dx + c * dy, theta_r - theta)


def _scalar_or_array(*arrays):
    """Plain floats for 0-d results, arrays otherwise."""
    return tuple(float(a) if np.ndim(a) == 0 else a for a in arrays)


def control_law(x_e, y_e, theta_e, v_r, omega_r, gains: Gains):
    """Eq. (11), the bounded law of Yu, Liu and Feng (2015), before saturation.

    v     = v_r + c1 x_e / S
    omega = omega_r + c2 v_r (y_e cos(theta_e/2) - x_e sin(theta_e/2)) / S + c3 sin(theta_e/2)
    with S = sqrt(1 + x_e^2 + y_e^2). Scalars or arrays; returns (v m/s, omega rad/s).
    """
    x_e, y_e, theta_e = (np.asarray(a, dtype=float) for a in (x_e, y_e, theta_e))
    S = np.sqrt(1.0 + x_e * x_e + y_e * y_e)
    sh, ch = np.sin(0.5 * theta_e), np.cos(0.5 * theta_e)
    v = v_r + gains.c1 * x_e / S
    omega = omega_r + gains.c2 * v_r * (y_e * ch - x_e * sh) / S + gains.c3 * sh
    return _scalar_or_array(v, omega)


def speed_floor(robot: SimRobot, v_r):
    """Lower bound of the commanded speed, m/s: v_min, or v_r where v_r < v_min (on a
    reference's start and stop ramps, docs/api.md, SimulationRequest)."""
    return np.minimum(robot.v_min, v_r)


def motion_floor(robot: SimRobot, v_r, motion):
    """The lower bound of |v| per motion code (``control/motion.py``), m/s: min(v_min, v_r)
    forward, min(v_min, -v_r) in reverse (the mirrored frame's forward floor), 0 on turns and
    stops (v = 0 allowed). Arrays broadcast."""
    v_r = np.asarray(v_r, dtype=float)
    motion = np.asarray(motion)
    forward = np.minimum(robot.v_min, v_r)
    reverse = np.minimum(robot.v_min, -v_r)
    out = np.where(motion == REVERSE, reverse, np.where(motion == FORWARD, forward, 0.0))
    return float(out) if out.ndim == 0 else out


def motion_command(motion, pose, ref, v_r, omega_r, gains: Gains, robot: SimRobot):
    """The saturated command for one motion code (scalars or equal-shape arrays).

    forward: law (11), saturated (:func:`saturate`). reverse: law (11) in the mirrored frame,
    headings + pi and v_r -> -v_r, saturated there, v mirrored back (-v). turn, stop: v = 0,
    omega = omega_r + c3 sin(theta_e / 2), saturated. pose = (x, y, theta), ref = (x_r, y_r,
    theta_r). Returns (v, omega, saturated). The acceleration limits are not applied here
    (they need the previous command: :func:`rate_limit_scalar`).
    """
    motion = np.asarray(motion)
    x, y, th = (np.asarray(p, dtype=float) for p in pose)
    x_r, y_r, th_r = (np.asarray(p, dtype=float) for p in ref)
    v_r = np.asarray(v_r, dtype=float)
    omega_r = np.asarray(omega_r, dtype=float)
    rev = motion == REVERSE
    flip = np.where(rev, math.pi, 0.0)
    vr_m = np.where(rev, -v_r, v_r)
    x_e, y_e, th_e = tracking_error((x, y, th + flip), (x_r, y_r, th_r + flip))
    v, w = control_law(x_e, y_e, th_e, vr_m, omega_r, gains)
    rest = (motion != FORWARD) & ~rev
    v = np.where(rest, 0.0, v)
    w = np.where(rest, omega_r + gains.c3 * np.sin(0.5 * (th_r - th)), w)
    lo = np.where(rest, 0.0, speed_floor(robot, vr_m))
    vs, ws, sat = saturate(v, w, robot, lo)
    vs = np.where(rev, -np.asarray(vs), vs)
    if np.ndim(vs) == 0:
        return float(vs), float(ws), bool(sat)
    return vs, ws, sat


def saturate(v, omega, robot: SimRobot, v_r):
    """Saturate commands to the robot's limits; returns (v, omega, saturated).

    v is clipped to [min(v_min, v_r), v_max] and omega to [-omega_max, omega_max]. With a
    wheel-speed limit the faster wheel is then brought to its limit by scaling v and omega
    together (the curvature omega / v is kept) as long as v stays above its lower bound;
    below that v stays at the bound and only |omega| is reduced. ``saturated`` is True where
    the output differs from the input. Scalars or arrays (broadcast).
    """
    v_in = np.asarray(v, dtype=float)
    w_in = np.asarray(omega, dtype=float)
    lo = speed_floor(robot, np.asarray(v_r, dtype=float))
    vs = np.clip(v_in, lo, robot.v_max)
    ws = np.clip(w_in, -robot.omega_max, robot.omega_max)
    if robot.wheel_speed_max is not None:
        lin, half_b = robot.wheel_ground_speed_max, robot.half_track
        fast = np.abs(vs) + np.abs(ws) * half_b
        over = fast > lin
        k = np.where(over, lin / np.where(over, fast, 1.0), 1.0)
        vk, wk = vs * k, ws * k
        keep = vk >= lo
        w_at_floor = np.sign(ws) * np.maximum(lin - np.abs(lo), 0.0) / half_b
        vs = np.where(keep, vk, lo)
        ws = np.where(keep, wk, w_at_floor)
    saturated = (np.abs(vs - v_in) > 1e-12) | (np.abs(ws - w_in) > 1e-12)
    if np.ndim(saturated) == 0:
        return float(vs), float(ws), bool(saturated)
    return vs, ws, saturated


@njit(cache=True)
def law_scalar(x, y, theta, x_r, y_r, theta_r, v_r, omega_r, c1, c2, c3):
    """Eqs. (10) and (11) for one pose (scalars); returns (v, omega) before saturation."""
    dx = x_r - x
    dy = y_r - y
    c = math.cos(theta)
    s = math.sin(theta)
    x_e = c * dx + s * dy
    y_e = -s * dx + c * dy
    half = 0.5 * (theta_r - theta)
    sh = math.sin(half)
    ch = math.cos(half)
    S = math.sqrt(1.0 + x_e * x_e + y_e * y_e)
    v = v_r + c1 * x_e / S
    omega = omega_r + c2 * v_r * (y_e * ch - x_e * sh) / S + c3 * sh
    return v, omega


@njit(cache=True)
def saturate_scalar(v, omega, lo, v_max, omega_max, half_b, wheel_lin_max):
    """:func:`saturate` for scalars; wheel_lin_max = inf disables the wheel limit.

    Returns (v, omega, saturated)."""
    vs = min(max(v, lo), v_max)
    ws = min(max(omega, -omega_max), omega_max)
    fast = abs(vs) + abs(ws) * half_b
    if fast > wheel_lin_max:
        k = wheel_lin_max / fast
        if vs * k >= lo:
            vs = vs * k
            ws = ws * k
        else:
            vs = lo
            mag = max(wheel_lin_max - abs(lo), 0.0) / half_b
            ws = mag if ws > 0 else (-mag if ws < 0 else 0.0)
    sat = abs(vs - v) > 1e-12 or abs(ws - omega) > 1e-12
    return vs, ws, sat


@njit(cache=True)
def command_scalar(motion, x, y, theta, x_r, y_r, theta_r, v_r, omega_r, lo, c1, c2, c3,
                   v_max, omega_max, half_b, wheel_lin_max):
    """:func:`motion_command` for scalars; lo is the motion's floor (:func:`motion_floor`).

    Returns (v, omega, saturated). The forward branch is exactly law (11) followed by
    :func:`saturate_scalar`, as before motions existed.
    """
    if motion == FORWARD:
        v, w = law_scalar(x, y, theta, x_r, y_r, theta_r, v_r, omega_r, c1, c2, c3)
        return saturate_scalar(v, w, lo, v_max, omega_max, half_b, wheel_lin_max)
    if motion == REVERSE:
        v, w = law_scalar(x, y, theta + math.pi, x_r, y_r, theta_r + math.pi, -v_r, omega_r,
                          c1, c2, c3)
        vs, ws, sat = saturate_scalar(v, w, lo, v_max, omega_max, half_b, wheel_lin_max)
        return -vs, ws, sat
    w = omega_r + c3 * math.sin(0.5 * (theta_r - theta))
    return saturate_scalar(0.0, w, 0.0, v_max, omega_max, half_b, wheel_lin_max)


@njit(cache=True)
def rate_limit_scalar(v, omega, v_prev, omega_prev, dt, a_max, alpha_max):
    """Move from the previous command (v_prev, omega_prev) towards (v, omega) as far as the
    acceleration limits allow over dt s (inf: unlimited).

    The step is scaled as a whole (v and omega by the same fraction), so the result lies on
    the segment between the two commands and stays inside every convex limit both satisfy
    (speed, turn rate, wheel speeds). Returns (v, omega, limited)."""
    dv = v - v_prev
    dw = omega - omega_prev
    f = 1.0
    if abs(dv) > a_max * dt:
        f = a_max * dt / abs(dv)
    if abs(dw) > alpha_max * dt:
        f = min(f, alpha_max * dt / abs(dw))
    if f >= 1.0:
        return v, omega, False
    return v_prev + f * dv, omega_prev + f * dw, True


def gains_within_limits(reference: Trajectory, gains: Gains, robot: SimRobot) -> tuple[bool, str]:
    """Whether law (11) stays inside the robot's limits by itself along ``reference``.

    docs/paper.md, note 8: the law keeps v in (v_r - c1, v_r + c1) and |omega| below
    |omega_r| + c2 |v_r| + c3 whatever the error, so these bounds, taken over the reference's
    samples, are compared with [min(v_min, v_r), v_max], omega_max and (if given) the wheel
    limit. Reverse samples count with |v_r| (the law runs mirrored there); samples at rest
    (turns, stops) command v = 0 and only the omega bound |omega_r| + c3 applies. Returns
    (ok, message); the message says which bound is exceeded and by how much, or that the gains
    fit. When not ok the simulator's saturation does the bounding instead.
    """
    speed = np.abs(np.asarray(reference.v, dtype=float))
    w_r = np.asarray(reference.omega, dtype=float)
    driving = sample_motion(reference) < TURN
    v_hi = np.where(driving, speed + gains.c1, 0.0)
    v_lo = speed - gains.c1
    w_hi = np.abs(w_r) + gains.c2 * speed + gains.c3
    problems = []
    if v_hi.max() > robot.v_max:
        problems.append(
            f"v_r + c1 reaches {v_hi.max():.4g} m/s > v_max = {robot.v_max:.4g} m/s"
        )
    floor = speed_floor(robot, speed)
    low = driving & (v_lo < floor)
    if np.any(low):
        i = int(np.argmin(np.where(driving, v_lo - floor, np.inf)))
        problems.append(
            f"v_r - c1 falls to {v_lo[i]:.4g} m/s < the lower speed bound "
            f"{floor[i]:.4g} m/s"
        )
    if w_hi.max() > robot.omega_max:
        problems.append(
            f"|omega_r| + c2 v_r + c3 reaches {w_hi.max():.4g} rad/s > omega_max = "
            f"{robot.omega_max:.4g} rad/s"
        )
    if robot.wheel_speed_max is not None:
        wheel = (np.abs(v_hi) + w_hi * robot.half_track) / robot.wheel_radius
        if wheel.max() > robot.wheel_speed_max:
            problems.append(
                f"the wheel speed can reach {wheel.max():.4g} rad/s > wheel_speed_max = "
                f"{robot.wheel_speed_max:.4g} rad/s"
            )
    if problems:
        return False, (
            f"gains c1={gains.c1:g}, c2={gains.c2:g}, c3={gains.c3:g} do not keep the law "
            "inside the robot's limits by themselves (docs/paper.md, note 8): "
            + "; ".join(problems)
            + "; the commands are saturated instead"
        )
    return True, (
        f"gains c1={gains.c1:g}, c2={gains.c2:g}, c3={gains.c3:g} keep the law inside the "
        "robot's limits along this reference"
    )
