"""The one exception tree of trackplan's libraries (``planner`` and ``control``).

Every failure a user can cause has its own class, and its message names the offending
input (which field, which key point, which leg, which limit). ``app/errors.py`` maps each
class to one RFC 9457 problem type, so add a class here rather than reusing one for a new
kind of failure.

::

    TrackplanError
    ├── InvalidInput (ValueError)          a field is malformed or out of range
    │   ├── MapError                       a map cannot be read (ragged rows, bad image, ...)
    │   │   └── MapTooLarge                the grid exceeds the configured cell limit
    │   └── PointBlocked                   a start / goal / key point is outside or blocked
    │       ├── StartBlocked
    │       ├── GoalBlocked
    │       └── KeyPointBlocked
    │   ├── ZoneInvalid                    a zone of a zone set is malformed or off its map
    │   └── PointInBlockedZone             a start / goal / key point is in a BLOCKED zone
    ├── NoPath                             a leg of the route has no collision-free path
    ├── PathCollision                      the smoothed curve cannot be kept off obstacles
    ├── CurvatureInfeasible                the curvature limit cannot be met
    ├── ZoneViolated                       the smoothed trajectory breaks a zone's rule
    ├── SolverFailed                       the timing NLP failed and no fallback is valid
    └── DeadlineExceeded                   the compute budget ran out (A* expansions, wall time)
"""

from __future__ import annotations

import math
import reprlib

#: Most characters of client input a message repeats (:func:`echo`, :func:`echo_text`).
ECHO_LIMIT = 200


class _BoundedRepr(reprlib.Repr):
    """``reprlib`` with every part bounded, integers included: ``repr`` of an int of more than
    ``sys.get_int_max_str_digits()`` digits raises, and a long one costs quadratic time."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxtuple = self.maxlist = self.maxarray = self.maxdict = 6
        self.maxset = self.maxfrozenset = self.maxdeque = 6
        self.maxstring = self.maxother = limit
        self.maxlong = 40

    def repr_int(self, x: int, level: int) -> str:
        # 133 bits is about 40 decimal digits: beyond it say how long it is, not what it is.
        if x.bit_length() > 133:
            digits = int(x.bit_length() * math.log10(2)) + 1
            return f"<an integer of about {digits} digits>"
        return repr(x)

    def repr_str(self, x: str, level: int) -> str:
        if len(x) <= self.maxstring:
            return repr(x)
        return repr(x[: self.maxstring]) + f"... ({len(x)} characters)"

    def repr_bytes(self, x: bytes, level: int) -> str:
        if len(x) <= self.maxstring:
            return repr(x)
        return repr(x[: self.maxstring]) + f"... ({len(x)} bytes)"


def echo(value: object, limit: int = ECHO_LIMIT) -> str:
    """A bounded ``repr`` of client input for an error message: at most about ``limit``
    characters whatever ``value`` is (nested lists, shared references, huge integers or
    strings); containers are shortened with ``...``. Every message that repeats a value a
    client sent goes through this (or :func:`echo_text`), so no message can grow with the
    input."""
    try:
        text = _BoundedRepr(limit).repr(value)
    except (RecursionError, ValueError, TypeError, MemoryError):
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit + 40 else text[:limit] + "..."


def echo_text(text: object, limit: int = ECHO_LIMIT) -> str:
    """``str(text)`` cut to ``limit`` characters (``...`` marks the cut): for text that is
    already a message, such as a parser's, or a name the client chose."""
    try:
        s = text if isinstance(text, str) else str(text)
    except (ValueError, RecursionError):  # an int past the digit limit, a cyclic object
        s = f"<{type(text).__name__}>"
    return s if len(s) <= limit else s[:limit] + "..."



class TrackplanError(Exception):
    """Base of every error the libraries raise on purpose.

    ``field`` optionally names the offending input in the request's terms (for example
    ``"key_points[2]"`` or ``"robot.v_min"``); the HTTP layer reports it.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):
        # Subclasses take keyword-only arguments, which Exception's default pickling drops;
        # rebuild from the instance dict so errors cross process boundaries intact.
        return (_rebuild, (type(self), self.args, self.__dict__))


def _rebuild(cls: type[TrackplanError], args: tuple, state: dict) -> TrackplanError:
    exc = cls.__new__(cls)
    Exception.__init__(exc, *args)
    exc.__dict__.update(state)
    return exc


class InvalidInput(TrackplanError, ValueError):
    """A field of the problem is malformed or outside its allowed range."""


class MapError(InvalidInput):
    """A map cannot be read: ragged rows, an unknown character, a bad image, a bad YAML key."""


class MapTooLarge(MapError):
    """The map has more cells than the configured limit."""

    def __init__(self, message: str, *, cells: int, limit: int, field: str | None = "map"):
        super().__init__(message, field=field)
        self.cells = cells
        self.limit = limit


class PointBlocked(InvalidInput):
    """A route point lies outside the map or in a blocked (or inflated) cell.

    Attributes: ``x``, ``y`` (world, m); ``nearest_free`` the distance in m to the nearest
    free cell centre, or None when the map has no free cell; ``nearest_free_point`` that
    centre ``(x, y)`` (or None); ``inside`` where the point lies: ``"obstacle"`` (a blocked
    cell of the map), ``"inflation"`` (a free cell within the robot radius of one),
    ``"outside"`` (off the map), or None when not known.
    """

    def __init__(
        self,
        message: str,
        *,
        x: float,
        y: float,
        nearest_free: float | None = None,
        nearest_free_point: tuple[float, float] | None = None,
        inside: str | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message, field=field)
        self.x = x
        self.y = y
        self.nearest_free = nearest_free
        self.nearest_free_point = nearest_free_point
        self.inside = inside


class StartBlocked(PointBlocked):
    """The start lies outside the map or in a blocked cell."""


class GoalBlocked(PointBlocked):
    """The goal lies outside the map or in a blocked cell."""


class KeyPointBlocked(PointBlocked):
    """A key point lies outside the map or in a blocked cell; ``index`` says which."""

    def __init__(self, message: str, *, index: int, **kwargs) -> None:
        kwargs.setdefault("field", f"key_points[{index}]")
        super().__init__(message, **kwargs)
        self.index = index


class NoPath(TrackplanError):
    """No collision-free grid path exists for a leg; ``leg`` is its 0-based index."""

    def __init__(self, message: str, *, leg: int | None = None, field: str | None = None):
        super().__init__(message, field=field)
        self.leg = leg


class PathCollision(TrackplanError):
    """The smoothed path comes closer to an obstacle than the robot radius and cannot be
    repaired; ``x``, ``y`` give where (world, m)."""

    def __init__(self, message: str, *, x: float, y: float, field: str | None = None):
        super().__init__(message, field=field)
        self.x = x
        self.y = y


class CurvatureInfeasible(TrackplanError):
    """The path's curvature cannot be brought under kappa_max = omega_max / v_min."""


class SolverFailed(TrackplanError):
    """The timing NLP failed and the forward-backward fallback violates a constraint."""

    def __init__(self, message: str, *, status: str = "", field: str | None = None):
        super().__init__(message, field=field)
        self.status = status


class DeadlineExceeded(TrackplanError):
    """The request's compute budget (A* expansions or wall time) ran out."""


class ZoneInvalid(InvalidInput):
    """A zone set or one of its zones is malformed (a missing or mistyped field, fewer than
    3 vertices, a self-intersecting polygon, an unknown type) or leaves its map; ``zone_id``
    names the zone (None for the set's own fields), ``field`` the field."""

    def __init__(self, message: str, *, zone_id: str | None = None,
                 field: str | None = None) -> None:
        super().__init__(message, field=field)
        self.zone_id = zone_id


class PointInBlockedZone(InvalidInput):
    """A start, goal or key point lies inside a BLOCKED zone (or within the robot radius of
    one); ``x``, ``y`` (world, m) and ``zone_id`` say where and which."""

    def __init__(self, message: str, *, x: float, y: float, zone_id: str,
                 field: str | None = None) -> None:
        super().__init__(message, field=field)
        self.x = x
        self.y = y
        self.zone_id = zone_id


class ZoneViolated(TrackplanError):
    """The final trajectory breaks a zone's rule (a direction, a speed limit) that the
    search and the timing could not keep after smoothing; ``zone_id`` names the zone."""

    def __init__(self, message: str, *, zone_id: str, field: str | None = None) -> None:
        super().__init__(message, field=field)
        self.zone_id = zone_id
