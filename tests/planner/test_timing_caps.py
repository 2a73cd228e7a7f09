"""The per-node speed cap of the timing path (TimingPath.v_cap): every method honours it, and
on a straight line with a_max the result is the analytic time-optimal profile (the pointwise
least of v_max, the ramps from and to rest and the ramps into and out of the capped
stretch)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trackplan.planner.errors import InvalidInput
from trackplan.planner.timing import TimingLimits, TimingPath, assign_time

V_MAX, A_MAX, CAP = 1.0, 0.5, 0.3


def straight(length: float = 12.0, n: int = 500) -> tuple[TimingPath, np.ndarray]:
    s = np.linspace(0.0, length, n + 1)
    cap = np.where((s >= 5.0) & (s <= 7.0), CAP, np.inf)
    return TimingPath.from_arcs(s, np.zeros_like(s)), cap


def analytic(s: np.ndarray, cap: np.ndarray, length: float) -> np.ndarray:
    """sqrt(min(v_max^2, 2 a s, 2 a (L - s), cap^2 + 2 a |s - capped stretch|))."""
    capped = s[np.isfinite(cap)]
    gap = np.maximum(np.maximum(capped[0] - s, s - capped[-1]), 0.0)
    b = np.minimum.reduce([np.full_like(s, V_MAX**2), 2 * A_MAX * s, 2 * A_MAX * (length - s),
                           CAP**2 + 2 * A_MAX * gap])
    return np.sqrt(b)


@pytest.mark.parametrize("method", ["nlp", "closed_form"])
@pytest.mark.parametrize("alpha_max", [None, 1.0])
def test_cap_is_honoured_and_optimal(method, alpha_max):
    path, cap = straight()
    limits = TimingLimits(v_min=0.1, v_max=V_MAX, omega_max=1.0, a_max=A_MAX,
                          alpha_max=alpha_max, start_speed=0.0, end_speed=0.0)
    capped = replace(path, v_cap=cap)
    profile, report, _ = assign_time(capped, limits, method=method)
    inside = np.isfinite(cap)
    assert np.max(profile.v[inside]) <= CAP * (1 + 1e-6)
    want = analytic(path.s, cap, float(path.s[-1]))
    np.testing.assert_allclose(profile.v, want, rtol=2e-3, atol=2e-3)
    free, _, _ = assign_time(path, limits, method=method)
    assert float(profile.t[-1]) > float(free.t[-1]) + 1.0


def test_cap_below_v_min_is_refused():
    path, cap = straight()
    limits = TimingLimits(v_min=0.35, v_max=V_MAX, omega_max=1.0, a_max=A_MAX,
                          start_speed=0.0, end_speed=0.0)
    with pytest.raises(InvalidInput) as err:
        assign_time(replace(path, v_cap=cap), limits)
    assert err.value.field == "v_cap"


def test_bad_caps_are_refused():
    path, cap = straight()
    for bad in (cap[:-1], np.where(np.isfinite(cap), 0.0, np.inf), np.full_like(cap, np.nan)):
        with pytest.raises(InvalidInput) as err:
            replace(path, v_cap=bad)
        assert err.value.field == "v_cap"
