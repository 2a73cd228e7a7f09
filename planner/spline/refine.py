"""The repair/refine loop: fit, check, adjust the weights, fit again.

Each round solves (S) (:class:`~trackplan.planner.spline.fitter.Fitter`) with the current data
weights and constraints, samples the curve (:func:`~trackplan.planner.spline.checks.check_samples`)
and, where the check fails, changes the weights around the failing span:

- Collision (clearance < radius + margin): the fit follows the grid path more closely there
  (the weights of the sites around the span x10 per round, tapered, the key-point window
  undone). Its last resort, where the curve already interpolates the cells, moves those sites
  off the obstacle along the clearance gradient (at most half a cell), since even an
  interpolating curve dips between cell centres. Otherwise PathCollision with the place, or
  CurvatureInfeasible where the curvature check had to smooth the same span (the curvature
  limit forced the curve wide there).
- Curvature (|kappa| > 0.999 kappa_max; docs/paper.md, step 4 and eq. (2)): the weights around
  the span are lowered, i.e. smoothed more locally (a corner's curvature falls like w^(1/4));
  only the weights change, never lambda, because a jump in bending stiffness puts a curvature
  spike on its soft side. A key point (or else a clamped end heading) in the neighbourhood of a
  violation that does not yield to this for three rounds is given up, one per round, key points
  first (its spur's sites leave the fit and the smoothing it caused is undone); a sharp key
  point is first given a second chance with a tangent. A violation nothing explains and
  smoothing cannot remove raises CurvatureInfeasible.

The state the rounds carry is :class:`Refiner`'s: the sites and their fitter, the
:class:`~trackplan.planner.spline.state.SiteWeights`, the key points'
:class:`~trackplan.planner.spline.state.KeyPointState`, the end tangents, and the bookkeeping of
which constraint was blamed for how many unyielding rounds.
"""

from __future__ import annotations

import math
from typing import NoReturn

import numpy as np

from trackplan.planner.spline.checks import (
    Check,
    check_samples,
    collision_error,
    curvature_error,
    curvature_room_error,
    runs,
)
from trackplan.planner.spline.dead_ends import check_length_left
from trackplan.planner.spline.fitter import Fitter
from trackplan.planner.spline.piecewise import PiecewisePolynomial
from trackplan.planner.spline.sites import Clearance, Sites, leave_out, spur_cut
from trackplan.planner.spline.state import FitSettings, KeyPointState, SiteWeights

__all__ = ["KP_WINDOW_SITES", "MAX_ROUNDS", "Refiner", "unit"]

KP_WINDOW_SITES = 3  # note 7 of docs/paper.md: the adjusted span is 3 l on either side of K
_KP_WINDOW_WEIGHT = 1e-3
_SLOW = 0.8  # |r'(u)| at a key point below which the spline is slowing down there
_PATIENCE = 3  # rounds of unyielding curvature at a key point / heading: give it up
MAX_ROUNDS = 60  # fit-and-check rounds before the last fit is judged as it is
_SOFT_ROUNDS = 3  # rounds spent on clearance margin (not violations)
_W_CAP = 1e6  # data-weight multiplier cap: h_eff down to 0.03 h0, i.e. interpolation
_PEAK_FLOOR = 0.9  # peaks of |kappa| above this fraction of kappa_max are read between samples

# a constraint blamed for a curvature violation: ("kp", key point index) or ("end", "start")
Suspect = tuple[str, int | str]
# per suspect: (its worst |kappa| this round 1/m, the check sample there, distance in u m)
Peaks = dict[Suspect, tuple[float, int, float]]


def unit(heading: float | None) -> np.ndarray | None:
    """The unit vector (2,) of a heading (rad), None for None."""
    return None if heading is None else np.array([math.cos(heading), math.sin(heading)])


def _bump(x: np.ndarray, lo: float, hi: float, taper: float) -> np.ndarray:
    """(n,) 1 on [lo, hi], falling to 0 as cos^2 over ``taper`` on either side, at x (n,)."""
    d = np.clip(np.maximum(lo - x, x - hi) / max(taper, 1e-12), 0.0, 1.0)
    return np.cos(0.5 * np.pi * d) ** 2


def _bump_span(x: np.ndarray, lo: float, hi: float, taper: float) -> slice:
    """The slice of the sorted x (n,) where :func:`_bump` (lo, hi, taper) is above its floor.

    Beyond lo - taper and hi + taper the bump is cos^2(pi / 2) = 3.7e-33, not 0, and every
    update it steers (w * 10^bump, w / f^bump, w^(1 - bump)) leaves w exactly as it was there:
    the updates are made on this slice alone, so that a round costs the span's length, not
    the path's (a slack of 1 % keeps the slice a superset)."""
    t = max(taper, 1e-12)
    i0 = int(np.searchsorted(x, lo - 1.01 * t, side="left"))
    i1 = int(np.searchsorted(x, hi + 1.01 * t, side="right"))
    return slice(i0, i1)


def _clearance_gradient(clearance: Clearance, xy: np.ndarray, h: float) -> np.ndarray:
    """Unit direction (n, 2) of increasing clearance at xy (n, 2), by central differences of
    step h (m)."""
    off = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    c = np.asarray(clearance((xy[:, None, :] + off[None]).reshape(-1, 2)), float).reshape(-1, 4)
    g = np.column_stack((c[:, 0] - c[:, 1], c[:, 2] - c[:, 3]))
    norm = np.hypot(g[:, 0], g[:, 1])
    return np.where(norm[:, None] > 0, g / np.where(norm > 0, norm, 1.0)[:, None], 0.0)


class Refiner:
    """The fit-and-check rounds on ``sites`` until the curve passes (:meth:`run`).

    ``dirs`` the unit end tangents {"start": (2,) or None, "goal": ...}, ``headings`` the end
    headings (rad or None, for the messages); warnings are appended to ``warnings``. After
    :meth:`run`: ``c`` the coefficients (n, 2) m on ``fitter.t``, ``check`` their check,
    ``rounds`` and ``repairs`` the counts, ``sites`` and ``keys`` as they ended up."""

    def __init__(self, cfg: FitSettings, sites: Sites, keys: KeyPointState,
                 dirs: dict[str, np.ndarray | None], headings: dict[str, float | None],
                 warnings: list[str]):
        self.cfg = cfg
        self.sites = sites
        self.fitter = Fitter(sites, cfg.h0)
        self.keys = keys
        self.dirs = dirs
        self.headings = headings
        self.warnings = warnings
        # Local smoothing is steered by the data weights alone (lambda stays h0^4): h_eff =
        # h0 w^-1/4. A jump in lambda would be a jump in bending stiffness, and the bending
        # moment crossing it puts a curvature spike on the soft side; a jump in w does not.
        self.weights = SiteWeights.ones(self.m)
        self.mean_step = max(float(self.u[-1]) / max(self.m - 1, 1), 1e-9)
        # note 7's adjusted span, plus one h
        self.kp_reach = KP_WINDOW_SITES * 1.5 * self.mean_step + cfg.h0
        self.repairs = 0
        self.smoothed = False  # whether the curvature check has smoothed anything locally
        self.soft_rounds = 0
        self.last_peak: dict[Suspect, tuple[float, float]] = {}
        self.strikes: dict[Suspect, int] = {}
        self.c: np.ndarray | None = None
        self.check: Check | None = None
        self.fitted: tuple[object, ...] = ()
        self.rounds = 0

    @property
    def m(self) -> int:
        """The number of sites."""
        return self.fitter.m

    @property
    def u(self) -> np.ndarray:
        """(m,) the sites' chord parameter, m."""
        return self.sites.u

    # -- the loop ----------------------------------------------------------------------------

    def run(self) -> None:
        """Fit and check until the curve passes; raise PathCollision or CurvatureInfeasible
        where it cannot."""
        if self.keys.pinned.any():
            self.keys.spare = self._curve_tangents(self._solve(with_tangents=False))
        for rounds in range(1, MAX_ROUNDS + 1):
            self.rounds = rounds
            if self._round():
                return
        if self._constraints() != self.fitted:
            # The last round gave a constraint up (a key point, its spur's sites, a heading)
            # or gave a key point a tangent: the coefficients are those of the constraints
            # before, on the sites before. Fit and check what the constraints now are once
            # more, so that the path and its report describe one curve.
            self._fit_and_check()
        self._final_check()

    def _constraints(self) -> tuple[object, ...]:
        """What the fit is constrained by, to tell whether a round changed it: the fitter (its
        sites), the pinned key points, which have a tangent, which end is clamped."""
        keys = self.keys
        return (self.fitter, tuple(keys.pinned.tolist()),
                tuple(d is None for d in keys.dirs),
                self.dirs["start"] is None, self.dirs["goal"] is None)

    def _solve(self, with_tangents: bool = True) -> np.ndarray:
        """Coefficients (n, 2) m of (S) with the current weights and constraints."""
        w = self.weights.w_mult * self.weights.kp_factor * self._kp_window_factor()
        pinned = self.keys.pinned_sites(self.sites)
        pinned_dirs = ([self.keys.dirs[i] for i in np.flatnonzero(self.keys.pinned)]
                       if with_tangents else None)
        return self.fitter.solve(w, np.ones(self.m - 1), self.dirs["start"], self.dirs["goal"],
                                 pinned, pinned_dirs)

    def _fit_and_check(self) -> Check:
        """Fit (S) with the current weights and constraints and check the curve: ``c``,
        ``check`` and ``fitted`` (what it was constrained by) set."""
        cfg = self.cfg
        self.fitted = self._constraints()
        self.c = self._solve()
        self.check = check_samples(self.fitter.t, self.c, self.u, cfg.step, cfg.clearance,
                                   self.check, 1e-7 * cfg.resolution,
                                   peak_floor=_PEAK_FLOOR * cfg.kappa_max)
        return self.check

    def _round(self) -> bool:
        """One fit, check and repair round; True when the curve passes."""
        cfg = self.cfg
        check = self._fit_and_check()
        strict = check.clear < cfg.radius
        soft = check.clear < cfg.radius + cfg.soft_margin
        curv = np.abs(check.kappa) > cfg.kappa_target
        if not curv.any() and (
            not soft.any() or (not strict.any() and self.soft_rounds >= _SOFT_ROUNDS)
        ):
            return True
        if soft.any() and not strict.any():
            self.soft_rounds += 1
        touched = self._repair_collisions(check, soft, strict)
        round_peak, round_factor = self._smooth_curvature(check, curv, touched)
        self._count_strikes(round_peak, round_factor)
        self._give_up_stalled(check, round_peak)
        return False

    def _final_check(self) -> None:
        """After the last round: raise for what still fails (a margin short of the aim is
        accepted)."""
        check = self.check
        assert check is not None
        strict = check.clear < self.cfg.radius
        if strict.any():
            a, b = min(runs(strict), key=lambda r: check.clear[r[0] : r[1] + 1].min())
            self._fail_collision(check, a, b)
        bad = np.abs(check.kappa) > self.cfg.kappa_max
        if bad.any():
            raise curvature_error(check, int(np.argmax(np.abs(check.kappa))), self.cfg.kappa_max)

    # -- the local smoothing length and the site windows ---------------------------------

    def _site_range(self, ua: float, ub: float, width: float) -> tuple[int, int]:
        """The sites lo:hi with u in [ua - width, ub + width], at least two."""
        u, m = self.u, self.m
        lo = int(np.searchsorted(u, ua - width, side="left"))
        hi = int(np.searchsorted(u, ub + width, side="right"))
        lo, hi = max(lo, 0), min(hi, m)
        if hi <= lo:  # the span lies inside one interval: its two sites
            lo = max(0, min(lo, m - 1) - 1)
            hi = min(m, lo + 2)
        return lo, hi

    def _h_eff(self, ua: float, ub: float) -> float:
        """m: the shortest local smoothing length over the sites of [ua, ub]."""
        s0, s1 = self._site_range(ua, ub, 0.0)
        return self.cfg.h0 * float(np.min(self.weights.w_mult[s0:s1])) ** -0.25

    def _kp_window_factor(self) -> np.ndarray:
        """(m,) the data-weight factor of the key-point windows (docs/paper.md, note 7).

        The start and the goal are exact points too, up to half a cell off the line of the
        cell centres after them: a window three times a key point's lets the curve ease onto
        that line instead of jinking (a short S-bend is a curvature feature at full speed)."""
        m = self.m
        f = np.ones(m)
        f[1 : min(m - 1, 1 + 3 * KP_WINDOW_SITES)] = _KP_WINDOW_WEIGHT
        f[max(1, m - 1 - 3 * KP_WINDOW_SITES) : m - 1] = _KP_WINDOW_WEIGHT
        for i in np.flatnonzero(self.keys.pinned):
            j = self.sites.kp_site[i]
            lo, hi = max(1, j - KP_WINDOW_SITES), min(m - 1, j + KP_WINDOW_SITES + 1)
            f[lo:hi] = _KP_WINDOW_WEIGHT
            f[j] = 1.0
        return f

    def _curve_tangents(self, c: np.ndarray) -> list[np.ndarray | None]:
        """Second-chance tangents (2,) of the key points for the curve c (n, 2) m.

        Through a sharp key point the spline slows down (|r'(u)| well below the chord
        parameter's 1) and its curvature piles up there, more smoothing or not. Such a key
        point gets a second chance before it is given up: a tangent, unit speed along the
        direction the first fit passes it with. None where the curve is not slow there, or
        turns back (speed ~ 0)."""
        _, d1, _ = PiecewisePolynomial(self.fitter.t, c).jet(self.u[self.sites.kp_site])
        speed = np.hypot(d1[:, 0], d1[:, 1])
        return [d1[i] / speed[i] if (pinned and 0.2 < speed[i] < _SLOW) else None
                for i, pinned in enumerate(self.keys.pinned)]

    # -- collision repair --------------------------------------------------------------------

    def _repair_collisions(self, check: Check, soft: np.ndarray,
                           strict: np.ndarray) -> np.ndarray:
        """Follow the grid path more closely (x10 per round) around every span closer than
        the aim; (m,) the sites whose weights this touched."""
        sw = self.weights
        touched = np.zeros(self.m, dtype=bool)
        for a, b in runs(soft):
            ua, ub = check.u[a], check.u[b]
            width = 2.0 * self.mean_step + self._h_eff(ua, ub)
            s0, s1 = self._site_range(ua, ub, width)
            hit = bool(strict[a : b + 1].any())
            capped = bool(np.all(sw.w_mult[s0:s1] >= _W_CAP))
            if hit and capped:
                self._push_sites_off(check, a, b, s0, s1)
                continue
            if capped:
                # within the margin but clear, the cells already interpolated: nothing left
                # to give here, and no repair under way that curvature smoothing must wait for
                continue
            span = _bump_span(self.u, ua - width, ub + width, width)
            bump = _bump(self.u[span], ua - width, ub + width, width)
            sw.w_mult[span] = np.minimum(sw.w_mult[span] * 10.0**bump, _W_CAP)
            # the repair's own span: there the key-point windows are undone, and curvature
            # smoothing waits for the repair to settle (elsewhere it goes on meanwhile)
            sw.kp_factor[span] = 1.0
            touched[span] = True
            if hit:
                sw.guarded[span] |= bump >= 0.5
            self.repairs += int(hit)
        return touched

    def _push_sites_off(self, check: Check, a: int, b: int, s0: int, s1: int) -> None:
        """The last resort for the collision on check samples a..b: sites s0:s1 move off the
        obstacle.

        The curve already interpolates the cells here, and between cell centres it still dips
        (by up to ~res^2 / radius): move those sites off the obstacle, along the clearance
        gradient, by a little more than the dip (at most half a cell in all). Key points,
        start and goal stay."""
        cfg, sites, sw = self.cfg, self.sites, self.weights
        res = cfg.resolution
        deficit = cfg.radius + cfg.soft_margin - float(check.clear[a : b + 1].min())
        idx = np.arange(max(s0, 1), min(s1, self.m - 1))
        idx = idx[~np.isin(idx, sites.kp_site[self.keys.pinned])]
        room = 0.5 * res - sw.moved[idx]
        idx, room = idx[room > 1e-9], room[room > 1e-9]
        if idx.size == 0:
            self._fail_collision(check, a, b)
        step_len = np.minimum(room, min(0.25 * res, 2.0 * deficit))
        g = _clearance_gradient(cfg.clearance, sites.xy[idx], 0.1 * res)
        sites.xy[idx] += g * step_len[:, None]
        sw.moved[idx] += step_len
        self.fitter.p[idx] = sites.xy[idx] - self.fitter.origin
        self.repairs += 1

    def _fail_collision(self, check: Check, a: int, b: int) -> NoReturn:
        """Raise for the unrepairable collision on check samples a..b: CurvatureInfeasible when
        the curvature check had to smooth that span (the limit forced the curve wide),
        PathCollision otherwise."""
        cfg = self.cfg
        ua, ub = check.u[a], check.u[b]
        s0, s1 = self._site_range(ua, ub, 2.0 * self.mean_step + 2.0 * self._h_eff(ua, ub))
        need = float(self.weights.kappa_seen[s0:s1].max(initial=0.0))
        if need > cfg.kappa_max:
            raise curvature_room_error(check, a, b, cfg.radius, cfg.kappa_max, need)
        raise collision_error(check, a, b, cfg.radius, self.repairs,
                              cfg.kappa_max if self.smoothed else None)

    # -- curvature refinement ----------------------------------------------------------------

    def _smooth_curvature(self, check: Check, curv: np.ndarray, touched: np.ndarray
                          ) -> tuple[Peaks, dict[Suspect, float]]:
        """Smooth more around every span over the curvature aim (not where a collision repair
        is under way); the peak each suspect was blamed for, and the smoothing factor used."""
        cfg, sw, u = self.cfg, self.weights, self.u
        round_peak: Peaks = {}
        round_factor: dict[Suspect, float] = {}
        for a, b in runs(curv):
            ua, ub = check.u[a], check.u[b]
            peak = a + int(np.argmax(np.abs(check.kappa[a : b + 1])))
            kpeak = float(abs(check.kappa[peak]))
            hh = self._h_eff(ua, ub)
            factor = float(np.clip(1.1 * (kpeak / cfg.kappa_target) ** 4, 2.0, 8.0))
            width = 2.0 * self.mean_step + 2.0 * hh
            s0, s1 = self._site_range(ua, ub, width)
            sw.kappa_seen[s0:s1] = np.maximum(sw.kappa_seen[s0:s1], kpeak)
            if touched[s0:s1].any():
                continue  # a collision repair is under way here; let it settle first
            blamed = self._suspects(ua, ub)
            for who in blamed:
                gap = max(ua - self._u_of(who), self._u_of(who) - ub, 0.0)
                old = round_peak.get(who)
                if old is None or kpeak > old[0]:
                    round_peak[who] = (kpeak, peak, gap)
                round_factor[who] = factor
            if not blamed and np.all(sw.w_mult[s0:s1] <= cfg.w_floor * 1.0001):
                raise curvature_error(check, peak, cfg.kappa_max)
            near = [w for w in blamed if w[0] == "kp" and round_peak[w][2] <= self.kp_reach]
            if near:  # smooth symmetrically about the key point at the violation
                uk = self._u_of(near[0])
                ua, ub = min(ua, uk), max(ub, uk)
            # taper over a few of the new h, so that the smoother stretch eases into the data
            # (at half strength where a collision repair was needed, so that the smoothing
            # spreads to the neighbours rather than undoing the repair round after round)
            taper = 2.0 * hh * factor**0.25
            span = _bump_span(u, ua - width, ub + width, taper)
            bump = _bump(u[span], ua - width, ub + width, taper)
            bump = bump * np.where(sw.guarded[span], 0.5, 1.0)
            sw.w_mult[span] = np.maximum(sw.w_mult[span] / factor**bump, cfg.w_floor)
            self.smoothed = True
        return round_peak, round_factor

    def _u_of(self, who: Suspect) -> float:
        """m: the chord parameter of a suspect (its key point's site, or its end)."""
        if who[0] == "kp":
            return float(self.u[self.sites.kp_site[who[1]]])
        return float(self.u[0] if who[1] == "start" else self.u[-1])

    def _suspects(self, ua: float, ub: float) -> list[Suspect]:
        """Who could be forcing a curvature violation on [ua, ub]: the pinned key points and
        clamped ends in its neighbourhood, the span plus note 7's adjusted span, widened over
        the stretch that is already smoothed hard (there the curve is the least-bending one
        between its constraints, and any of them may be what holds it)."""
        sw, u, m, reach = self.weights, self.u, self.m, self.kp_reach
        za, zb = ua - reach, ub + reach
        j0, j1 = self._site_range(ua, ub, 0.0)
        if (sw.w_mult[j0:j1] * sw.kp_factor[j0:j1] <= 1e-2).any():
            lo = self._hard_site(j0 - 1, -1, 0)
            hi = self._hard_site(j1, 1, m - 1)
            za, zb = min(za, u[lo] - reach), max(zb, u[hi] + reach)
        pinned = np.flatnonzero(self.keys.pinned)
        uk = u[self.sites.kp_site[pinned]]
        blamed: list[Suspect] = [("kp", int(i)) for i in pinned[(za <= uk) & (uk <= zb)]]
        blamed += [("end", e) for e, ue in (("start", u[0]), ("goal", u[-1]))
                   if self.dirs[e] is not None and za <= ue <= zb]
        return blamed

    def _hard_site(self, j: int, step: int, default: int) -> int:
        """The first site from j on in direction step (+1 or -1) that is not smoothed hard
        (w_mult * kp_factor > 1e-2), default if none: searched in blocks doubling in length,
        so that it costs the distance to that site, not the path's length."""
        sw, m = self.weights, self.m
        block = 64
        while 0 <= j < m:
            a, b = (j, min(m, j + block)) if step > 0 else (max(0, j - block + 1), j + 1)
            hard = np.flatnonzero(sw.w_mult[a:b] * sw.kp_factor[a:b] > 1e-2)
            if hard.size:
                return int(a + (hard[0] if step > 0 else hard[-1]))
            j = b if step > 0 else a - 1
            block *= 2
        return default

    def _count_strikes(self, round_peak: Peaks, round_factor: dict[Suspect, float]) -> None:
        """A strike for every suspect whose peak hardly fell since its last round: a corner's
        peak falls like factor^(-1/4); an eighth of that fall counts as yielding."""
        for who, (kpeak, _, _) in round_peak.items():
            prev = self.last_peak.get(who)
            self.last_peak[who] = (kpeak, round_factor[who])
            if prev is None or kpeak < prev[0] * prev[1] ** (-1.0 / 32.0):
                continue
            self.strikes[who] = self.strikes.get(who, 0) + 1

    # -- giving a constraint up --------------------------------------------------------------

    def _give_up_stalled(self, check: Check, round_peak: Peaks) -> None:
        """Give a key point (or a clamped heading) up when the curvature at it does not yield
        to more smoothing (docs/paper.md, step 4): in three rounds its peak hardly fell.

        One thing per round, a key point before a heading (the heading is where the robot
        stands; a key point is the paper's control point to give up), the worst first; the
        rest get a fresh chance, as the curve changes for all of them."""
        if not any(self.strikes.get(w, 0) >= _PATIENCE for w in round_peak):
            return
        unyielding = [w for w in round_peak if self.strikes.get(w, 0) >= 1]
        who = max(unyielding, key=lambda w: (w[0] == "kp", round_peak[w][0], -round_peak[w][2]))
        kpeak, peak, _ = round_peak[who]
        self.strikes.clear()
        self.last_peak.clear()
        keys = self.keys
        if who[0] == "kp":
            i = int(who[1])
            if keys.spare[i] is not None:
                keys.dirs[i], keys.spare[i] = keys.spare[i], None
            else:
                self._give_up_key_point(i, kpeak)
        else:
            where = f"({check.xy[peak, 0]:.3f}, {check.xy[peak, 1]:.3f})"
            self._free_heading(str(who[1]), kpeak, where)

    def _give_up_key_point(self, i: int, kpeak: float) -> None:
        """Key point i is no longer passed (its curvature |kappa| kpeak 1/m would not yield).

        A key point at the end of a spur is reached by going there and back along two lanes
        closer than a U-turn needs: without the key point the spur is only a cusp to smooth,
        so the spur's sites leave the fit (:func:`~trackplan.planner.spline.sites.spur_cut`).
        The smoothing there starts afresh (a log-space blend back to 1), over the spur and as
        far beyond as its smoothing had spread: the smoothing that the key point's unyielding
        curvature caused must not stay on the turn left after the cut (over-smoothing a
        hairpin pulls its lanes together and tightens it)."""
        cfg, keys, sites, sw, u = self.cfg, self.keys, self.sites, self.weights, self.u
        keys.pinned[i] = False
        keys.dirs[i] = None
        keys.removed_kappa[i] = kpeak
        k = int(sites.kp_site[i])
        lo, hi = spur_cut(sites, k, sites.kp_site[keys.pinned], cfg.clearance,
                          cfg.radius + cfg.soft_margin, cfg.cut_gaps, cfg.step)
        uk = u[sites.kp_site[i]]
        ua, ub = min(uk, u[lo]), max(uk, u[hi])
        r = self.kp_reach + self._h_eff(ua, ub)
        sw.w_mult = sw.w_mult ** (1.0 - _bump(u, ua - r, ub + r, r))
        sw.kappa_seen[(u >= ua - r) & (u <= ub + r)] = 0.0  # that curvature was the point's
        if hi - lo > 1:
            # re-parametrise without them, carrying the local weights over
            self.sites, keep = leave_out(sites, lo, hi, sites.kp_site[keys.pinned])
            check_length_left(self.sites, keys, i, cfg)
            self.fitter = Fitter(self.sites, cfg.h0)
            sw.keep_only(keep)
            self.last_peak.clear()
            self.strikes.clear()

    def _free_heading(self, end: str, kpeak: float, where: str) -> None:
        """The clamped heading at ``end`` ("start" or "goal") is left free, with a warning."""
        self.dirs[end] = None
        heading = self.headings[end]
        self.warnings.append(
            f"{end} heading {heading:.4f} rad cannot be met under kappa_max "
            f"{self.cfg.kappa_max:.4g} 1/m (|kappa| {kpeak:.4g} 1/m near {where}); "
            f"the {end} heading is left free"
        )
