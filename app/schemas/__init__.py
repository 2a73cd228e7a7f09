"""The JSON contract of docs/api.md as pydantic models, and the converters to and from the
library.

One module per resource: :mod:`.maps` (the map forms, ``MapInfo``), :mod:`.plans`
(``PlanRequest``, ``PlanResponse``), :mod:`.simulations` (``SimulationRequest``,
``SimulationResponse``); :mod:`.common` holds the request and response bases, the bounds and
the problem document, :mod:`.examples` the /docs examples and :mod:`.convert` the converters
between wire models and library objects. Every public name is re-exported here, so call sites
write ``schemas.PlanRequest``.
"""

from trackplan.app.schemas.common import (
    ANGLE_BOUND,
    COORD_BOUND,
    DEFAULT_MAX_CELLS,
    MAX_KEY_POINTS,
    MAX_SAMPLES,
    MAX_SIM_DURATION,
    MAX_SIM_STEPS,
    MAX_TRAJECTORY_SAMPLES,
    RATE_BOUND,
    Angle,
    Coord,
    ProblemDocument,
    RequestModel,
    ResponseModel,
    ValidationErrorItem,
    example_config,
)
from trackplan.app.schemas.convert import (
    ResponseBuildError,
    output_indices,
    plan_response,
    reference_trajectory,
    simulation_args,
    simulation_response,
    to_grid,
    to_problem,
    to_trajectory,
)
from trackplan.app.schemas.examples import (
    MAP_ID_EXAMPLE,
    MAP_INFO_EXAMPLE,
    PLAN_REQUEST_EXAMPLE,
    PLAN_RESPONSE_EXAMPLE,
    SIMULATION_REQUEST_EXAMPLE,
    grid_map_example,
)
from trackplan.app.schemas.maps import (
    InlineMapSpec,
    MapInfo,
    MapList,
    MapRef,
    MapSpec,
    Origin,
    OriginOut,
    PngMap,
    Row,
    RowsMap,
)
from trackplan.app.schemas.plan_store import PlanInfo, PlanList
from trackplan.app.schemas.plans import (
    RESPONSE_FIELDS,
    GoalIn,
    KeyPointOut,
    LimitsOut,
    OptionsIn,
    PathOut,
    PeaksOut,
    PlanRequest,
    PlanResponse,
    PointIn,
    PoseIn,
    ReportOut,
    RobotIn,
    Sample,
    StartIn,
    TimingOut,
    TrajectoryOut,
)
from trackplan.app.schemas.simulations import (
    ControllerIn,
    DisturbanceIn,
    InitialPoseIn,
    SampleIn,
    SimMetricsOut,
    SimRobotIn,
    SimSample,
    SimulationRequest,
    SimulationResponse,
    TrajectoryIn,
)

__all__ = [
    "ANGLE_BOUND", "COORD_BOUND", "DEFAULT_MAX_CELLS", "MAP_ID_EXAMPLE", "MAP_INFO_EXAMPLE",
    "MAX_KEY_POINTS",
    "MAX_SAMPLES", "MAX_SIM_DURATION", "MAX_SIM_STEPS", "MAX_TRAJECTORY_SAMPLES",
    "PLAN_REQUEST_EXAMPLE", "PLAN_RESPONSE_EXAMPLE", "RATE_BOUND", "SIMULATION_REQUEST_EXAMPLE",
    "Angle", "ControllerIn", "Coord", "DisturbanceIn", "InitialPoseIn", "InlineMapSpec",
    "KeyPointOut", "LimitsOut", "MapInfo", "MapList", "MapRef", "MapSpec", "OptionsIn", "Origin",
    "OriginOut", "PathOut", "PeaksOut", "PlanRequest",
    "GoalIn", "PlanInfo", "PlanList", "PlanResponse", "PngMap", "PointIn", "PoseIn",
    "ProblemDocument", "StartIn",
    "RESPONSE_FIELDS", "ReportOut",
    "RequestModel", "ResponseBuildError", "ResponseModel", "RobotIn", "Row", "RowsMap",
    "Sample", "SampleIn", "SimMetricsOut", "SimRobotIn", "SimSample", "SimulationRequest",
    "SimulationResponse", "TimingOut", "TrajectoryIn", "TrajectoryOut", "ValidationErrorItem",
    "example_config", "grid_map_example", "output_indices", "plan_response",
    "reference_trajectory", "simulation_args", "simulation_response", "to_grid", "to_problem",
    "to_trajectory",
]
