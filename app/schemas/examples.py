"""The OpenAPI examples (shown in /docs): plain JSON values of docs/api.md's documents.

The request examples plan and simulate as they are (tests/app post every /docs example).
"""

from __future__ import annotations

import json
from importlib import resources

# Examples of the response models. The plan response is the real answer to
# PLAN_REQUEST_EXAMPLE (trimmed), written by ``python -m trackplan.app.schemas.make_examples``
# into plan_response_example.json beside this module; tests/app/test_examples.py fails when
# it is stale. Reading it plans nothing.
SAMPLE_EXAMPLE = {"t": 0.0, "x": 0.1, "y": 0.1, "theta": 0.0, "v": 1.0, "omega": 0.0,
                   "kappa": 0.0, "s": 0.0, "motion": "forward"}
LIMITS_EXAMPLE = {"v_min": 0.1, "v_max": 1.0, "omega_max": 0.785, "a_max": 0.5,
                   "alpha_max": 1.0, "jerk_max": None, "wheel_radius": None, "track_width": None,
                   "wheel_speed_max": None, "start_speed": 0.0, "end_speed": 0.0}
PEAKS_EXAMPLE = {"a": 0.5, "alpha": 0.8, "jerk": 4.2, "wheel_speed": None}


def _plan_response_example() -> dict:
    try:
        text = resources.files(__package__).joinpath("plan_response_example.json").read_text(
            encoding="utf-8")
    except FileNotFoundError:  # before the first make_examples run
        return {
            "trajectory": {"samples": [SAMPLE_EXAMPLE]},
            "path": {"grid": [[0.1, 0.1]], "smoothed": [[0.1, 0.1]]},
            "key_points": [{"x": 0.3, "y": 0.05, "status": "passed", "deviation": 0.0,
                            "arrival": 0.2, "departure": 0.2}],
            "report": {"length": 0.0, "duration": 0.0, "max_abs_kappa": 0.0, "kappa_max": 7.85,
                       "timing": {"method": "nlp", "status": "Solve_Succeeded",
                                  "iterations": 1, "points": 2, "solve_time": 0.0,
                                  "closed_form_duration": 0.0, "nlp_duration": 0.0,
                                  "max_relative_dt_deviation": 0.0},
                       "stage_times": {"total": 0.0}, "warnings": [],
                       "limits": LIMITS_EXAMPLE, "peaks": PEAKS_EXAMPLE},
        }
    return json.loads(text)


PLAN_RESPONSE_EXAMPLE: dict = _plan_response_example()
REPORT_EXAMPLE: dict = PLAN_RESPONSE_EXAMPLE["report"]
TIMING_EXAMPLE: dict = REPORT_EXAMPLE["timing"]
PLAN_ID_EXAMPLE = "9c1d7e0b5a3f42d8b6e4a2c0f1e3d5b7a9c8e6f4d2b0a1c3e5f7d9b8a6c4e2f0"
SIM_SAMPLE_EXAMPLE = {"t": 0.0, "x": -2.0, "y": -1.0, "theta": 3.56, "v": 0.5, "omega": -5.0,
                       "x_ref": 0.0, "y_ref": 0.0, "theta_ref": 0.0, "error": 2.236}
SIM_METRICS_EXAMPLE = {"rms_error": 0.0, "max_error": 0.0, "final_error": 0.0,
                        "settling_time": 10.2, "saturation_fraction": 0.01, "bound_violations": 0}

#: A real map_id (sha256 hex, 64 characters): the content address of grid_map_example().
MAP_ID_EXAMPLE = "1fa3b6158cd5efca89c19d4be2c933d5acb76c1c138e48ffd04bacaf17ce56f8"

MAP_INFO_EXAMPLE: dict = {
    "map_id": MAP_ID_EXAMPLE, "name": "wall", "rows": 16, "cols": 40, "resolution": 0.1,
    "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "created_at": "2026-01-01T12:00:00Z",
}

PLAN_INFO_EXAMPLE: dict = {
    "plan_id": PLAN_ID_EXAMPLE, "map_id": MAP_ID_EXAMPLE, "planner_version": "0.2.0",
    "length": 3.42, "duration": 4.85, "created_at": "2026-01-01T12:00:00Z",
}

ROBOT_EXAMPLE = {"radius": 0.1, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785,
                  "a_max": None, "alpha_max": None}


def grid_map_example() -> dict:
    # 40 x 16 cells of 0.1 m: a wall from the floor to y = 1 m at x = 1.8 .. 2.2 m.
    rows = ["." * 40 for _ in range(6)] + ["." * 18 + "####" + "." * 18 for _ in range(10)]
    return {"resolution": 0.1, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "rows": rows}


#: A request that plans: over the wall through a key point. Used as the /docs example.
PLAN_REQUEST_EXAMPLE: dict = {
    "map": grid_map_example(),
    "start": {"x": 0.5, "y": 0.5, "theta": None},
    "goal": {"x": 3.5, "y": 0.5, "theta": None},
    "key_points": [{"x": 2.0, "y": 1.3}],
    "robot": dict(ROBOT_EXAMPLE),
    "options": {"timing": "nlp", "sample_dt": 0.05},
}

#: The paper's Test 1, used as the /docs example.
SIMULATION_REQUEST_EXAMPLE: dict = {
    "reference": "paper_test1",
    "initial_pose": {"x": -2.0, "y": -1.0, "theta": 3.56},
    "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0},
    "controller": {"c1": 0.5, "c2": 10.0, "c3": 5.0},
    "dt": 0.01, "duration": 60.0, "output_dt": 0.1,
    "disturbance": {"position_noise": 0.0, "heading_noise": 0.0, "seed": 0},
}
