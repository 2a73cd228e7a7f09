"""Time along the path: the paper's closed form (docs/paper.md, eq. (8)) and the CasADi NLP.

The stage takes a :class:`TimingPath` (the path at N + 1 nodes) and one :class:`TimingLimits`
and returns a :class:`SpeedProfile` with a report (:func:`assign_time`). Its rooms:

- ``path.py``: :class:`TimingPath`, the geometric path at the nodes (s, theta, kappa,
  dkappa/ds, chords) and at constraint points inside every segment;
- ``limits.py``: :class:`TimingLimits`, the speed, turn-rate, acceleration, jerk and wheel
  limits and the boundary speeds;
- ``closed_form.py``: segment times by eq. (8) and by arc length over speed;
- ``profile.py``: node speeds and what follows from them (segment times, accelerations,
  alpha at the constraint points, jerks, peaks), the forward-backward profile,
  :class:`SpeedProfile`;
- ``constraints.py``: the node speed bounds that keep the speed limit between the nodes, and
  the check of a solution against every limit;
- ``reach.py``: the reachability pass (controllable sets, forward greedy; numba), every
  node's interval over the feasible profiles and the rows a node box implies;
- ``active.py``: with alpha_max, the NLP over the nodes the reachability pass may have placed
  wrong (packed into one short chain, certified by KKT at the others);
- ``nlp.py``: the NLP in CasADi / IPOPT and its per-process solver cache;
- ``assign.py``: :func:`assign_time`, which runs them in order.

Discretisation (shared by both methods, so they can be compared exactly):

- the path is given at N + 1 nodes with arc length ``s`` (strictly increasing); segment i
  joins node i and i + 1, ``ds_i = s[i+1] - s[i]``;
- speeds live at the nodes, ``b_i = v_i^2``; between nodes the acceleration is constant,
  ``a_i = (b_{i+1} - b_i) / (2 ds_i)``, so the segment time is ``dt_i = 2 ds_i / (v_i + v_{i+1})``;
- every limit holds at the segment's constraint points too, with b linear between the nodes:
  the speed limit (docs/paper.md, step 5, and the wheels) through a box bound per node
  (:mod:`.constraints`), alpha_max as rows of the NLP, linear in (b_i, b_{i+1}).

Under speed and a_max limits alone, :func:`forward_backward` is the NLP's exact optimum (the
pointwise largest feasible b, and the time decreases in every b_i): it is the independent
oracle in the tests, the NLP's warm start, and the fallback when IPOPT fails. With alpha_max
the reachability pass (:func:`reachable_profile`) takes those three roles, feasible and near
optimal.
"""

from trackplan.planner.timing.assign import assign_time
from trackplan.planner.timing.closed_form import arc_segment_times, closed_form_segment_times
from trackplan.planner.timing.constraints import (
    CONSTRAINT_RTOL,
    SpeedBounds,
    constraint_violations,
    point_speed_limits,
    segment_box_factors,
    speed_bounds,
)
from trackplan.planner.timing.limits import TimingLimits
from trackplan.planner.timing.nlp import (
    IPOPT_OPTIONS,
    SOLVER_CACHE_SIZE,
    NlpResult,
    clear_solver_cache,
    solve_nlp,
    solver_builds,
)
from trackplan.planner.timing.path import (
    INTERIOR_FRACTIONS,
    POINTS_PER_SEGMENT,
    ArcLengthCurve,
    TimingPath,
    constraint_fractions,
)
from trackplan.planner.timing.profile import (
    SpeedProfile,
    angular_accelerations,
    forward_backward,
    forward_backward_multipliers,
    node_segment_times,
    point_angular_accelerations,
    profile_peaks,
    segment_accelerations,
    segment_jerks,
    speed_lower_bounds,
)
from trackplan.planner.timing.reach import PairRows, pair_rows, reachable_profile

__all__ = [
    "CONSTRAINT_RTOL",
    "IPOPT_OPTIONS",
    "SOLVER_CACHE_SIZE",
    "INTERIOR_FRACTIONS",
    "POINTS_PER_SEGMENT",
    "ArcLengthCurve",
    "NlpResult",
    "PairRows",
    "SpeedBounds",
    "SpeedProfile",
    "TimingLimits",
    "TimingPath",
    "angular_accelerations",
    "arc_segment_times",
    "assign_time",
    "clear_solver_cache",
    "closed_form_segment_times",
    "constraint_fractions",
    "constraint_violations",
    "point_speed_limits",
    "segment_box_factors",
    "forward_backward",
    "forward_backward_multipliers",
    "node_segment_times",
    "pair_rows",
    "point_angular_accelerations",
    "profile_peaks",
    "reachable_profile",
    "segment_accelerations",
    "segment_jerks",
    "solve_nlp",
    "solver_builds",
    "speed_bounds",
    "speed_lower_bounds",
]
