"""Replay a trajectory with the bounded tracking controller on a simulated unicycle.

``simulate(reference, robot=..., ...)`` runs the closed loop at a fixed step ``dt``:

1. the reference is interpolated at the simulation times (:func:`reference_at`): cubic Hermite
   on x, y, theta using their derivatives v cos theta, v sin theta and omega (so the samples are
   met exactly and the interpolant is fourth-order accurate between them), and v, omega are
   the interpolated curve's own unicycle velocities (consistent with its positions);
2. at each control instant t_i the error (10) of the pose at t_i and law (11) give the
   command, saturated to the robot's limits (``control.tracking``) and held until the next
   control instant t_j; the law's feedforward (v_r, omega_r) is the reference's at the middle
   of that interval, (t_i + t_j) / 2 (the sampled-data reading of the continuous law: without
   error the robot then follows the reference to O(dt^3) per step instead of lagging by dt/2).
   The law follows what the reference does over that interval (``control.motion``, derived
   from its v and omega): forward, law (11); reverse, law (11) in the mirrored frame; turn in
   place or stop, v = 0 and omega = omega_r + c3 sin(theta_e / 2) (docs/paper.md, "Tracking
   turns in place, stops and reverse legs"). With the robot's optional a_max / alpha_max the
   command then moves from the previous one (the first from the reference's first v, omega)
   towards the saturated target as far as the limits allow over the time between them;
3. the robot moves along the exact arc of the command (``control.unicycle``), with the
   disturbances below applied to the true pose.

Time: the simulation starts at the reference's first sample time, at the reference's first
pose unless ``initial_pose`` is given, and runs ``duration`` s (default: the reference's
duration). Beyond the reference's end the reference holds its final pose with v_r = omega_r = 0;
the speed's lower bound then follows v_r down to 0 (docs/api.md, SimulationRequest), so the
robot can stop there instead of being pushed on by v_min, and law (11) reduces to aligning the
heading and closing the along-track error. A warning says when that happens.

Disturbances (:class:`Disturbance`), drawn from ``numpy.random.default_rng`` streams spawned
from ``seed``, one stream per kind, so a seed reproduces a run exactly and switching one kind on
does not change another's realisation:
- position_noise, heading_noise: independent Gaussian kicks of that standard deviation added to
  the true x, y (m) and theta (rad) after every step (process noise: the robot is pushed);
- wheel_slip = s: each step each wheel delivers a fraction (1 - u) of its commanded ground
  speed, u uniform in [0, s], independently per wheel (with ``track_width``; without it, v and
  omega are each reduced by their own such fraction);
- control_period: the command is recomputed every round(control_period / dt) steps and held
  in between (zero-order hold);
- terrain_amplitude = A (Test 2's "rough terrain, maximum fluctuation up to 0.5 m"): the
  terrain displaces the true position by D(sigma), a random field over sigma, the distance
  the robot has driven (m): D = A tanh(|u|) u / |u|, where each component of u(sigma) is a
  sum of 8 sinusoids with random wavelengths in [10, 40] m and random phases, shifted so
  u(0) = 0 and scaled to unit variance. So |D| < A always (the "maximum fluctuation"), D
  starts at 0 (zero initial error, as in Test 2), it is smooth, and it accrues with distance
  rather than time: bumps push the robot as it drives over them (at A = 0.5 m the push
  |dD/dsigma| is typically 0.3 m per metre driven and stayed below 0.47 over 200 seeds), and
  a robot creeping through a slow corner is not thrown about faster than it moves. The
  heading is not displaced (heading_noise does that).

Metrics (:class:`SimMetrics`, docs/api.md, SimulationResponse): position error |p_r - p| per
sample, its rms, max and final value, the settling time (first time after which the error stays
below 0.05 m), the fraction of samples whose command was saturated, and bound violations
(samples whose commanded v or omega lies outside the limits of their motion, checked
independently of the saturation step: |v| in [v_floor, v_max] with the motion's sign while
driving, v = 0 allowed on turns and stops, |omega| <= omega_max, the wheel limit, and the
acceleration limits between consecutive commands; 0 unless the reference accelerates faster
than the robot can, which a warning then says).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from trackplan.control.motion import FORWARD, MOTIONS, REVERSE, motion_at
from trackplan.control.tracking import (
    Gains,
    SimRobot,
    command_scalar,
    gains_within_limits,
    is_real,
    motion_floor,
    rate_limit_scalar,
)
from trackplan.control.unicycle import arc_step
from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

__all__ = [
    "MOTIONS",
    "Disturbance",
    "Gains",
    "SETTLING_THRESHOLD",
    "SimMetrics",
    "SimResult",
    "SimRobot",
    "reference_at",
    "simulate",
    "terrain_displacement",
    "terrain_modes",
]

SETTLING_THRESHOLD = 0.05  # m (docs/api.md, SimulationResponse.metrics.settling_time)
MAX_STEPS = 2_000_000  # guards memory: 2e6 samples of 10 float arrays is 160 MB
TERRAIN_SINUSOIDS = 8
TERRAIN_WAVELENGTHS = (10.0, 40.0)  # m
# Slack of the independent bound check, relative to the limit (saturation is exact to ~1 ulp).
BOUND_RTOL = 1e-9


@dataclass(frozen=True)
class Disturbance:
    """Disturbances of a run (see the module docstring for their models).

    position_noise: m, std of the Gaussian kick to x and y per step.
    heading_noise: rad, std of the Gaussian kick to theta per step.
    wheel_slip: fraction in [0, 1), the largest loss of a wheel's ground speed per step.
    control_period: s or None (every step), zero-order hold of the commands; >= dt.
    terrain_amplitude: m, bound of the rough-terrain position displacement.
    seed: int >= 0, seeds every random stream.
    """

    position_noise: float = 0.0
    heading_noise: float = 0.0
    wheel_slip: float = 0.0
    control_period: float | None = None
    terrain_amplitude: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        rules = {
            "position_noise": (lambda x: x >= 0, ">= 0"),
            "heading_noise": (lambda x: x >= 0, ">= 0"),
            "wheel_slip": (lambda x: 0 <= x < 1, "in [0, 1)"),
            "terrain_amplitude": (lambda x: x >= 0, ">= 0"),
            "control_period": (lambda x: x > 0, "> 0 or null"),
        }
        for name, (ok, rule) in rules.items():
            value = getattr(self, name)
            if name == "control_period" and value is None:
                continue
            if not (is_real(value) and ok(value)):
                raise InvalidInput(f"disturbance.{name} must be finite and {rule}, got {value!r}",
                                   field=f"disturbance.{name}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) \
                or self.seed < 0:
            raise InvalidInput(
                f"disturbance.seed must be an integer >= 0, got {self.seed!r}",
                field="disturbance.seed",
            )


@dataclass(frozen=True, eq=False)
class SimMetrics:
    """How well the robot tracked.

    rms_error, max_error, final_error: m, of the position error over the samples.
    settling_time: s from the start, first time after which the error stays below 0.05 m;
        None if the final error is not below it.
    saturation_fraction: fraction of samples whose command was changed by saturation.
    bound_violations: samples whose commanded v or omega (or wheel speed) is outside the limits.
    """

    rms_error: float
    max_error: float
    final_error: float
    settling_time: float | None
    saturation_fraction: float
    bound_violations: int


@dataclass(frozen=True, eq=False)
class SimResult:
    """The time series of a run; every array is (n,), one entry per sample.

    t: s. x, y: m, theta: rad (continuous), the robot's true pose.
    v: m/s, omega: rad/s, the COMMANDED (saturated) velocities held from t[i] to t[i+1]
        (with wheel slip the robot's actual velocities are lower).
    x_ref, y_ref: m, theta_ref: rad, the reference at t. error: m, the position error.
    v_ref: m/s, omega_ref: rad/s, the law's feedforward for the command of sample i (the
        reference's velocities at the middle of the interval the command is held over).
    saturated: bool, whether sample i's command was saturated (or held back by an
        acceleration limit).
    motion: np.int8, the motion code the command of sample i was computed for (an index into
        ``control.motion.MOTIONS``: forward, reverse, turn, stop).
    metrics: the summary; warnings: human-readable notes (gain check, held reference, ...).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    x_ref: np.ndarray
    y_ref: np.ndarray
    theta_ref: np.ndarray
    error: np.ndarray
    saturated: np.ndarray
    v_ref: np.ndarray
    omega_ref: np.ndarray
    metrics: SimMetrics
    warnings: tuple[str, ...]
    motion: np.ndarray


def reference_at(reference: Trajectory, t: np.ndarray):
    """The reference at times ``t`` (s, array): (x, y, theta, v, omega), each like ``t``.

    x, y, theta: cubic Hermite interpolants through the samples with the slopes eq. (9)
    gives there, (v cos theta, v sin theta, omega). v, omega: the interpolated curve's own
    unicycle velocities, v = x' cos theta + y' sin theta and omega = theta' (eq. 9 read
    backwards). They equal the samples' v and omega at the samples, and over each interval
    they integrate to the samples' own displacement and turn, so the feedforward stays
    consistent with the positions even where a sampled trajectory's speed changes between
    samples (a planner's trajectory accelerates piecewise between its nodes, and linear
    interpolation of v would disagree with its positions by millimetres per interval).
    Before the first sample the first is used; after the last, the final pose is held with
    v = omega = 0.
    """
    tr = reference.t
    t = np.asarray(t, dtype=float)
    k = np.clip(np.searchsorted(tr, t, side="right") - 1, 0, tr.size - 2)
    h = tr[k + 1] - tr[k]
    u = np.clip((t - tr[k]) / h, 0.0, 1.0)
    u2, u3 = u * u, u * u * u
    # Hermite basis for values and for slopes per second (the slope terms carry h), and its
    # time derivative
    basis = (2 * u3 - 3 * u2 + 1, h * (u3 - 2 * u2 + u), -2 * u3 + 3 * u2, h * (u3 - u2))
    dbasis = ((6 * u2 - 6 * u) / h, 3 * u2 - 4 * u + 1, (6 * u - 6 * u2) / h, 3 * u2 - 2 * u)

    def hermite(p: np.ndarray, dp: np.ndarray, b) -> np.ndarray:
        return b[0] * p[k] + b[1] * dp[k] + b[2] * p[k + 1] + b[3] * dp[k + 1]

    v, th, w = reference.v, reference.theta, reference.omega
    vx, vy = v * np.cos(th), v * np.sin(th)
    x = hermite(reference.x, vx, basis)
    y = hermite(reference.y, vy, basis)
    theta = hermite(th, w, basis)
    v_r = hermite(reference.x, vx, dbasis) * np.cos(theta) \
        + hermite(reference.y, vy, dbasis) * np.sin(theta)
    w_r = hermite(th, w, dbasis)
    after = t > tr[-1]
    v_r = np.where(after, 0.0, v_r)
    w_r = np.where(after, 0.0, w_r)
    return x, y, theta, v_r, w_r


def terrain_modes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random wavenumbers (rad/m) and phases (rad) of the terrain field, each (2, K)."""
    lo, hi = TERRAIN_WAVELENGTHS
    wavelength = rng.uniform(lo, hi, size=(2, TERRAIN_SINUSOIDS))
    phase = rng.uniform(0.0, 2 * np.pi, size=(2, TERRAIN_SINUSOIDS))
    return 2 * np.pi / wavelength, phase


@njit(cache=True)
def _terrain_at(sigma, wavenumber, phase, amplitude):
    """D(sigma) of the module docstring for one distance sigma (m); returns (dx, dy)."""
    k = wavenumber.shape[1]
    norm = 1.0 / math.sqrt(k)
    ux = 0.0
    uy = 0.0
    # sin(k s + p) - sin(p) has variance 1 (1/2 + 1/2) over random p; 1/sqrt(K) makes the
    # sum unit-variance
    for j in range(k):
        ux += math.sin(wavenumber[0, j] * sigma + phase[0, j]) - math.sin(phase[0, j])
        uy += math.sin(wavenumber[1, j] * sigma + phase[1, j]) - math.sin(phase[1, j])
    ux *= norm
    uy *= norm
    r = math.hypot(ux, uy)
    if r == 0.0:
        return 0.0, 0.0
    scale = amplitude * math.tanh(r) / r
    return scale * ux, scale * uy


def terrain_displacement(sigma: np.ndarray, amplitude: float, wavenumber: np.ndarray,
                         phase: np.ndarray) -> np.ndarray:
    """The terrain displacement D (m) at driven distances ``sigma`` (m, (n,)): (n, 2),
    |D| < amplitude, D(0) = 0 (see the module docstring; modes from :func:`terrain_modes`).

    Vectorised twin of the simulator's compiled per-step evaluation."""
    sigma = np.asarray(sigma, dtype=float)
    arg = wavenumber[:, :, None] * sigma[None, None, :] + phase[:, :, None]
    u = (np.sin(arg) - np.sin(phase)[:, :, None]).sum(axis=1).T / math.sqrt(phase.shape[1])
    r = np.hypot(u[:, 0], u[:, 1])
    safe = np.where(r > 0, r, 1.0)
    return amplitude * u * np.where(r > 0, np.tanh(r) / safe, 0.0)[:, None]


def disturbance_streams(seed: int) -> list[np.random.Generator]:
    """The independent random streams of a run: position noise, heading noise, wheel slip,
    terrain, and one spare, in that order."""
    return np.random.default_rng(seed).spawn(5)


@njit(cache=True)
def _closed_loop(dts, xr, yr, thr, vr, wr, lo, mode, x0, y0, th0, c1, c2, c3, v_max, omega_max,
                 half_b, wheel_lin_max, a_max, alpha_max, v_start, w_start, hold,
                 slip_a, slip_b, slip_wheels, kick_x, kick_y, kick_th, terrain_amp,
                 wavenumber, phase):
    """The step loop: n = dts.size steps, n + 1 samples. mode: the motion code of each
    command (``control/motion.py``); lo its speed floor. a_max / alpha_max (inf: none) limit
    the change between consecutive commands, starting from (v_start, w_start). slip_a/slip_b
    are the retained fractions of the right/left wheel (or of v/omega when slip_wheels is
    False); kick_* are the noise added after each step; the terrain displacement follows the
    driven distance."""
    n = dts.size
    x = np.empty(n + 1)
    y = np.empty(n + 1)
    th = np.empty(n + 1)
    v_out = np.empty(n + 1)
    w_out = np.empty(n + 1)
    sat_out = np.empty(n + 1, dtype=np.bool_)
    x[0] = x0
    y[0] = y0
    th[0] = th0
    vc = v_start
    wc = w_start
    sat = False
    sigma = 0.0
    d_x = 0.0
    d_y = 0.0
    limited = a_max < math.inf or alpha_max < math.inf
    since = 0.0  # s since the last command
    for i in range(n + 1):
        if i % hold == 0:
            v, w, sat = command_scalar(mode[i], x[i], y[i], th[i], xr[i], yr[i], thr[i], vr[i],
                                       wr[i], lo[i], c1, c2, c3, v_max, omega_max, half_b,
                                       wheel_lin_max)
            if limited:
                # the first command is held over the first interval like every other
                span = since if i > 0 else dts[0] * min(hold, n)
                v, w, clipped = rate_limit_scalar(v, w, vc, wc, span, a_max, alpha_max)
                sat = sat or clipped
            vc = v
            wc = w
            since = 0.0
        v_out[i] = vc
        w_out[i] = wc
        sat_out[i] = sat
        if i == n:
            break
        since += dts[i]
        if slip_wheels:
            right = (vc + wc * half_b) * slip_a[i]
            left = (vc - wc * half_b) * slip_b[i]
            ve = 0.5 * (right + left)
            we = (right - left) / (2.0 * half_b)
        else:
            ve = vc * slip_a[i]
            we = wc * slip_b[i]
        xn, yn, thn = arc_step(x[i], y[i], th[i], ve, we, dts[i])
        if terrain_amp > 0.0:
            sigma += abs(ve) * dts[i]
            dx_new, dy_new = _terrain_at(sigma, wavenumber, phase, terrain_amp)
            xn += dx_new - d_x
            yn += dy_new - d_y
            d_x = dx_new
            d_y = dy_new
        x[i + 1] = xn + kick_x[i]
        y[i + 1] = yn + kick_y[i]
        th[i + 1] = thn + kick_th[i]
    return x, y, th, v_out, w_out, sat_out


def _positive(name: str, value) -> float:
    if not is_real(value) or value <= 0:
        raise InvalidInput(f"{name} must be finite and > 0, got {value!r}", field=name)
    return float(value)


def simulate(
    reference: Trajectory,
    *,
    robot: SimRobot,
    gains: Gains = Gains(),
    dt: float = 0.01,
    duration: float | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    disturbance: Disturbance = Disturbance(),
) -> SimResult:
    """Track ``reference`` with law (11) on a unicycle with ``robot``'s limits.

    dt: s, the integration step (and the control step unless disturbance.control_period).
    duration: s, default the reference's duration. initial_pose: (x m, y m, theta rad),
    default the reference's first pose; theta is taken as an unwrapped heading (docs/paper.md,
    note 9), so 3.56 and 3.56 - 2 pi are different starting conditions for the law.
    Raises InvalidInput naming the field for a bad dt, duration, initial_pose or
    control_period.
    """
    dt = _positive("dt", dt)
    duration = reference.duration if duration is None else _positive("duration", duration)
    n = int(math.ceil(duration / dt - 1e-9))
    if n > MAX_STEPS:
        raise InvalidInput(
            f"duration / dt = {duration / dt:.0f} steps exceeds the limit of {MAX_STEPS}",
            field="duration",
        )
    warnings: list[str] = []
    t0 = float(reference.t[0])
    times = t0 + dt * np.arange(n + 1)
    times[-1] = t0 + duration  # the last step may be shorter than dt
    dts = np.diff(times)

    if initial_pose is None:
        pose0 = (float(reference.x[0]), float(reference.y[0]), float(reference.theta[0]))
    else:
        if not isinstance(initial_pose, tuple | list | np.ndarray) or len(initial_pose) != 3:
            raise InvalidInput("initial_pose must be (x, y, theta)", field="initial_pose")
        for name, value in zip(("x", "y", "theta"), initial_pose, strict=True):
            if not is_real(value):
                raise InvalidInput(
                    f"initial_pose.{name} must be a finite number, got {value!r}",
                    field=f"initial_pose.{name}",
                )
        pose0 = (float(initial_pose[0]), float(initial_pose[1]), float(initial_pose[2]))

    hold = 1
    if disturbance.control_period is not None:
        if disturbance.control_period < dt * (1 - 1e-9):
            raise InvalidInput(
                f"disturbance.control_period = {disturbance.control_period!r} s is shorter "
                f"than dt = {dt!r} s",
                field="disturbance.control_period",
            )
        hold = max(1, int(round(disturbance.control_period / dt)))
        if abs(hold * dt - disturbance.control_period) > 1e-9 * disturbance.control_period:
            warnings.append(
                f"control_period {disturbance.control_period:g} s is not a multiple of dt; "
                f"the command is held for {hold} steps ({hold * dt:g} s)"
            )

    ok, message = gains_within_limits(reference, gains, robot)
    if not ok:
        warnings.append(message)
    if times[-1] > reference.t[-1] + 1e-9:
        warnings.append(
            f"the simulation ({duration:g} s) outlasts the reference ({reference.duration:g} s):"
            f" after t = {reference.t[-1]:g} s the reference holds its final pose with v_r = "
            "omega_r = 0"
        )

    xr, yr, thr, _, _ = reference_at(reference, times)
    # Feedforward at the middle of each hold interval: the command is held over
    # [t_i, t_i + hold dt], and the arc of the interval's mid-time velocities reproduces the
    # reference to O(dt^3) per step, where the start-time values would lag it by dt / 2
    # (a lag the weak along-track gain c1 corrects only slowly).
    ends = times[np.minimum(np.arange(n + 1) + hold, n)]
    mid = 0.5 * (times + ends)
    _, _, _, vr, wr = reference_at(reference, mid)
    # what the reference does over each command's interval: forward, reverse, turn or stop
    mode = motion_at(reference, mid)
    lo = motion_floor(robot, vr, mode)
    warnings.extend(acceleration_warnings(reference, robot))

    d = disturbance
    streams = disturbance_streams(d.seed)
    ones = np.ones(n)
    kick_x = np.zeros(n)
    kick_y = np.zeros(n)
    kick_th = np.zeros(n)
    if d.position_noise > 0:
        kick = streams[0].normal(0.0, d.position_noise, size=(n, 2))
        kick_x += kick[:, 0]
        kick_y += kick[:, 1]
    if d.heading_noise > 0:
        kick_th += streams[1].normal(0.0, d.heading_noise, size=n)
    slip_wheels = robot.track_width is not None
    slip_a, slip_b = ones, ones
    if d.wheel_slip > 0:
        slip = 1.0 - streams[2].uniform(0.0, d.wheel_slip, size=(n, 2))
        slip_a, slip_b = slip[:, 0].copy(), slip[:, 1].copy()
        if not slip_wheels:
            warnings.append(
                "wheel_slip without robot.track_width: v and omega are each reduced by their "
                "own random fraction instead of per wheel"
            )
    wavenumber, phase = terrain_modes(streams[3])

    a_max, alpha_max = robot.accel_limits
    x, y, th, v, w, sat = _closed_loop(
        dts, xr, yr, thr, vr, wr, lo, mode, pose0[0], pose0[1], pose0[2],
        float(gains.c1), float(gains.c2), float(gains.c3),
        float(robot.v_max), float(robot.omega_max), float(robot.half_track),
        float(robot.wheel_ground_speed_max), a_max, alpha_max,
        float(reference.v[0]), float(reference.omega[0]), hold, slip_a, slip_b, slip_wheels,
        kick_x, kick_y, kick_th, float(d.terrain_amplitude), wavenumber, phase,
    )

    error = np.hypot(xr - x, yr - y)
    # The bound of a held command is the one at the instant it was computed.
    computed = (np.arange(n + 1) // hold) * hold
    lo_cmd = lo[computed]
    mode_cmd = mode[computed]
    metrics = SimMetrics(
        rms_error=float(np.sqrt(np.mean(error * error))),
        max_error=float(error.max()),
        final_error=float(error[-1]),
        settling_time=_settling_time(times - t0, error),
        saturation_fraction=float(np.mean(sat)),
        bound_violations=count_bound_violations(v, w, robot, lo_cmd, motion=mode_cmd,
                                                t=times, hold=hold),
    )
    arrays = dict(t=times, x=x, y=y, theta=th, v=v, omega=w, x_ref=xr, y_ref=yr,
                  theta_ref=thr, v_ref=vr, omega_ref=wr, error=error, saturated=sat,
                  motion=mode_cmd.astype(np.int8))
    for arr in arrays.values():
        arr.setflags(write=False)
    return SimResult(**arrays, metrics=metrics, warnings=tuple(warnings))


def acceleration_warnings(reference: Trajectory, robot: SimRobot) -> list[str]:
    """Notes when the reference itself changes v or omega faster than the robot's a_max or
    alpha_max allow between samples (the robot then lags it: no real robot could follow)."""
    out = []
    dt = np.diff(reference.t)
    for name, values, limit, unit in (("a_max", reference.v, robot.a_max, "m/s^2"),
                                      ("alpha_max", reference.omega, robot.alpha_max,
                                       "rad/s^2")):
        if limit is None:
            continue
        rate = np.abs(np.diff(values)) / dt
        i = int(np.argmax(rate))
        if rate[i] > limit * (1 + 1e-6):
            out.append(
                f"the reference changes {'v' if name == 'a_max' else 'omega'} at up to "
                f"{rate[i]:.4g} {unit} (near t = {reference.t[i]:.4g} s) > {name} = "
                f"{limit:.4g} {unit}: the robot's commands are held to the limit and it lags"
            )
    return out


def _settling_time(t: np.ndarray, error: np.ndarray) -> float | None:
    """First time after which error stays below the threshold (None if it ends above)."""
    above = np.flatnonzero(error >= SETTLING_THRESHOLD)
    if above.size == 0:
        return float(t[0])
    last = int(above[-1])
    if last == error.size - 1:
        return None
    return float(t[last + 1])


def count_bound_violations(v: np.ndarray, omega: np.ndarray, robot: SimRobot,
                           v_floor: np.ndarray, *, motion: np.ndarray | None = None,
                           t: np.ndarray | None = None, hold: int = 1) -> int:
    """Samples whose commanded (v, omega) break the robot's limits for their motion, with a
    relative slack of 1e-9.

    The speed set follows the motion code of each sample (``control/motion.py``; without
    ``motion`` every sample is forward): forward [v_floor, v_max]; reverse [-v_max,
    -v_floor]; turn and stop |v| <= v_max (v = 0 allowed; with an acceleration limit v may
    still be ramping to 0). Everywhere |omega| <= omega_max and the wheel-speed limit. With
    ``t`` (s, the sample times) and the robot's a_max / alpha_max, a command computed every
    ``hold`` samples must also differ from the previous one by at most a_max (alpha_max)
    times the time between them.
    """
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    motion = np.full(v.shape, FORWARD) if motion is None else np.asarray(motion)
    tol_v = BOUND_RTOL * max(robot.v_max, 1.0)
    forward = (v < v_floor - tol_v) | (v > robot.v_max + tol_v)
    reverse = (v > -v_floor + tol_v) | (v < -robot.v_max - tol_v)
    rest = np.abs(v) > robot.v_max + tol_v
    bad = np.where(motion == FORWARD, forward, np.where(motion == REVERSE, reverse, rest))
    bad |= np.abs(omega) > robot.omega_max * (1 + BOUND_RTOL)
    if t is not None and v.size > 1:
        a_max, alpha_max = robot.accel_limits
        at = np.arange(0, v.size, hold)
        span = np.diff(np.asarray(t, dtype=float)[at])
        jump = np.zeros(v.size, dtype=bool)
        jump[at[1:]] = (np.abs(np.diff(v[at])) > a_max * span * (1 + BOUND_RTOL) + 1e-12) \
            | (np.abs(np.diff(omega[at])) > alpha_max * span * (1 + BOUND_RTOL) + 1e-12)
        bad |= jump
    if robot.wheel_speed_max is not None:
        fast = (np.abs(v) + np.abs(omega) * robot.half_track) / robot.wheel_radius
        bad |= fast > robot.wheel_speed_max * (1 + BOUND_RTOL)
    return int(np.count_nonzero(bad))
