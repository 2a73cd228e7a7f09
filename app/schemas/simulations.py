"""``POST /v1/simulations``: the request (a trajectory or a built-in reference, the robot, the
gains, disturbances) and the response (samples and tracking metrics)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator
from pydantic_core import PydanticCustomError

from trackplan.app.schemas.common import (
    MAX_SIM_DURATION,
    MAX_SIM_STEPS,
    MAX_TRAJECTORY_SAMPLES,
    RATE_BOUND,
    Angle,
    Coord,
    RequestModel,
    ResponseModel,
    example_config,
)
from trackplan.app.schemas.examples import (
    SAMPLE_EXAMPLE,
    SIM_METRICS_EXAMPLE,
    SIM_SAMPLE_EXAMPLE,
    SIMULATION_REQUEST_EXAMPLE,
)


class SampleIn(RequestModel):
    """A reference sample, as returned by /v1/plans; ``kappa`` and ``s`` may be omitted."""

    model_config = example_config(
        {"t": 0.0, "x": 0.1, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0})

    t: float = Field(..., ge=-1e7, le=1e7, description="s, strictly increasing")
    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle = Field(..., description="rad")
    v: float = Field(..., ge=-RATE_BOUND, le=RATE_BOUND, description="m/s")
    omega: float = Field(..., ge=-RATE_BOUND, le=RATE_BOUND, description="rad/s")
    kappa: float | None = Field(None, ge=-1e6, le=1e6,
                                description="1/m; null: omega / v")
    s: float | None = Field(None, ge=-1e9, le=1e9,
                            description="m; null: accumulated from x, y")
    motion: Literal["forward", "reverse", "turn", "stop"] | None = Field(
        None, description="as a plan's samples say; informative only: the simulator derives "
        "each sample's motion from v and omega (docs/api.md, SimulationRequest)")


class TrajectoryIn(RequestModel):
    """A reference trajectory to track (as in a PlanResponse)."""

    model_config = example_config(
        {"samples": [SAMPLE_EXAMPLE, {**SAMPLE_EXAMPLE, "t": 0.1, "x": 0.2, "s": 0.1}]}
    )

    samples: list[SampleIn] = Field(..., min_length=2, max_length=MAX_TRAJECTORY_SAMPLES,
                                    description="at least 2, t strictly increasing")

    @field_validator("samples")
    @classmethod
    def _increasing(cls, samples: list[SampleIn]) -> list[SampleIn]:
        for i in range(1, len(samples)):
            if not samples[i].t > samples[i - 1].t:
                raise PydanticCustomError(
                    "t_not_increasing",
                    "t = {t} does not increase (previous t = {prev})",
                    {"field": f"trajectory.samples[{i}].t", "t": samples[i].t,
                     "prev": samples[i - 1].t})
        return samples


class InitialPoseIn(RequestModel):
    """The robot's pose when the simulation starts."""

    model_config = example_config({"x": -2.0, "y": -1.0, "theta": 3.56})

    x: Coord = Field(..., description="m")
    y: Coord = Field(..., description="m")
    theta: Angle = Field(..., description="rad")


class SimRobotIn(RequestModel):
    """The simulated robot's limits; the wheel fields add a differential-drive model, a_max and
    alpha_max limit how fast its commands change (none by default)."""

    model_config = example_config({"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0})

    v_min: float = Field(..., ge=0, le=RATE_BOUND, description="m/s, >= 0")
    v_max: float = Field(..., gt=0, le=RATE_BOUND, description="m/s, >= v_min")
    omega_max: float = Field(..., gt=0, le=RATE_BOUND, description="rad/s")
    # >= 0.1 mm: a subnormal width would make the wheel conversion divide by zero
    wheel_radius: float | None = Field(None, ge=1e-4, le=100, description="m")
    track_width: float | None = Field(None, ge=1e-4, le=100, description="m, wheel to wheel")
    wheel_speed_max: float | None = Field(None, gt=0, le=1e5,
                                          description="rad/s per wheel; needs the two above")
    a_max: float | None = Field(
        None, gt=0, le=RATE_BOUND,
        description="m/s^2, how fast the commanded v may change (consecutive commands differ "
        "by at most a_max times the time between them); null or omitted: no limit (the "
        "paper's robot, as in its Test 1)")
    alpha_max: float | None = Field(
        None, gt=0, le=RATE_BOUND,
        description="rad/s^2, how fast the commanded omega may change; null or omitted: no "
        "limit")

    @field_validator("v_max")
    @classmethod
    def _v_order(cls, value: float, info: ValidationInfo) -> float:
        v_min = info.data.get("v_min")
        if v_min is not None and value < v_min:
            raise PydanticCustomError("v_order", "v_max ({v_max}) must be >= v_min ({v_min})",
                                      {"v_max": value, "v_min": v_min})
        return value

    @model_validator(mode="after")
    def _wheels(self) -> SimRobotIn:
        if self.wheel_speed_max is not None and (
            self.wheel_radius is None or self.track_width is None
        ):
            raise PydanticCustomError(
                "wheels_incomplete",
                "wheel_speed_max needs robot.wheel_radius and robot.track_width",
                {"field": "robot.wheel_speed_max"})
        return self


class ControllerIn(RequestModel):
    """Gains of the bounded tracking law (docs/paper.md, eq. (11))."""

    model_config = example_config({"c1": 0.5, "c2": 10.0, "c3": 5.0})

    c1: float = Field(0.5, gt=0, le=1e4, description="m/s, bounds the speed correction")
    c2: float = Field(10.0, gt=0, le=1e4, description="1/m, lateral error gain")
    c3: float = Field(5.0, gt=0, le=1e4, description="rad/s, bounds the turn-rate correction")


class DisturbanceIn(RequestModel):
    """Seeded, reproducible disturbances (all off by default)."""

    model_config = example_config({"position_noise": 0.01, "heading_noise": 0.0, "seed": 0})

    position_noise: float = Field(0.0, ge=0, le=100, description="m, std of position noise")
    heading_noise: float = Field(0.0, ge=0, le=100, description="rad, std of heading noise")
    wheel_slip: float = Field(0.0, ge=0, lt=1, description="fraction of commanded motion lost")
    control_period: float | None = Field(
        None, gt=0, le=100, description="s, commands held between updates; null: every step")
    terrain_amplitude: float = Field(0.0, ge=0, le=100,
                                     description="m, bound of the rough-terrain perturbation")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="random seed")



class SimulationRequest(RequestModel):
    """Replay ``trajectory`` (or a built-in ``reference``) with the tracking controller."""

    model_config = example_config(SIMULATION_REQUEST_EXAMPLE)

    trajectory: TrajectoryIn | None = Field(None, description="a trajectory to track")
    reference: Literal["paper_test1", "paper_test2"] | None = Field(
        None, description="a built-in reference: the paper's figure-eight or N-shape")
    initial_pose: InitialPoseIn | None = Field(None, description="null: the reference's start")
    robot: SimRobotIn = Field(..., description="limits the commands are saturated to")
    controller: ControllerIn = Field(default_factory=ControllerIn, description="gains")
    dt: float = Field(0.01, gt=0, le=1, description="s, integration step")
    duration: float | None = Field(None, gt=0, le=MAX_SIM_DURATION,
                                   description="s; null: the reference's duration")
    output_dt: float | None = Field(None, gt=0, le=MAX_SIM_DURATION,
                                    description="s, spacing of returned samples; null: every step")
    disturbance: DisturbanceIn = Field(default_factory=DisturbanceIn,
                                       description="seeded disturbances; none by default")

    @model_validator(mode="after")
    def _one_reference(self) -> SimulationRequest:
        if (self.trajectory is None) == (self.reference is None):
            both = self.trajectory is not None
            raise PydanticCustomError(
                "reference_choice",
                "give exactly one of trajectory or reference ({what})",
                {"field": "reference" if both else "trajectory",
                 "what": "both were given" if both else "neither was given"})
        if self.duration is not None and self.duration / self.dt > MAX_SIM_STEPS:
            raise PydanticCustomError(
                "too_many_steps",
                "duration / dt = {steps:.0f} steps exceeds the limit of {limit}",
                {"field": "duration", "steps": self.duration / self.dt, "limit": MAX_SIM_STEPS})
        return self


class SimSample(ResponseModel):
    """One simulation step: the robot's state and command, the reference, the error."""

    model_config = example_config(SIM_SAMPLE_EXAMPLE)

    t: float = Field(..., description="s")
    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    theta: float = Field(..., description="rad")
    v: float = Field(..., description="m/s, commanded")
    omega: float = Field(..., description="rad/s, commanded")
    x_ref: float = Field(..., description="m")
    y_ref: float = Field(..., description="m")
    theta_ref: float = Field(..., description="rad")
    error: float = Field(..., description="m, position error")


class SimMetricsOut(ResponseModel):
    """How well the robot tracked."""

    model_config = example_config(SIM_METRICS_EXAMPLE)

    rms_error: float = Field(..., description="m")
    max_error: float = Field(..., description="m")
    final_error: float = Field(..., description="m")
    settling_time: float | None = Field(
        ..., description="s, first time after which the error stays below 0.05 m; null: never")
    saturation_fraction: float = Field(..., description="fraction of steps with a saturated "
                                       "command")
    bound_violations: int = Field(..., description="steps whose command left the limits (0)")


class SimulationResponse(ResponseModel):
    """The simulated run."""

    model_config = example_config(
        {"samples": [SIM_SAMPLE_EXAMPLE], "metrics": SIM_METRICS_EXAMPLE, "warnings": []}
    )

    samples: list[SimSample]
    metrics: SimMetricsOut
    warnings: list[str] = Field(default_factory=list)
