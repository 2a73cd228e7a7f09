"""Maps: the occupancy grid every stage works on, and its loaders.

:class:`OccupancyGrid` is a boolean array indexed ``[row, col]`` with row 0 at the LOWEST y
(the ROS ``nav_msgs/OccupancyGrid`` convention), a resolution (m per cell) and the world pose
``origin = (x, y, yaw)`` of the lower-left corner of cell ``[0, 0]``. Text and images are
written top row first, so the loaders flip rows exactly once; nothing else in the code thinks
about image order.

Loaders:

- :meth:`OccupancyGrid.from_ros_yaml` -- ROS map_server / nav2 YAML + PGM (P5, P2) or PNG.
- :meth:`OccupancyGrid.from_image` -- the same image semantics on in-memory bytes.
- :meth:`OccupancyGrid.from_movingai` -- MovingAI ``.map`` benchmark files.
- :meth:`OccupancyGrid.from_rows` -- inline text rows (``.`` free, ``@ # O T`` blocked,
  ``?`` unknown).

Every bad input raises :class:`~trackplan.planner.errors.MapError` (or
:class:`~trackplan.planner.errors.MapTooLarge`)
with a message naming the problem; sizes are checked against the cell limit before the big
arrays are allocated.
"""

from __future__ import annotations

import hashlib
import io
import math
import re
import struct
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from trackplan.planner.errors import InvalidInput, MapError, MapTooLarge, echo, echo_text

DEFAULT_MAX_CELLS = 25_000_000
"""Largest grid (rows * cols) the loaders accept unless told otherwise."""

MapMode = Literal["trinary", "scale", "raw"]
MAP_MODES: tuple[str, ...] = ("trinary", "scale", "raw")

# Inline rows (docs/api.md, PlanRequest.map.rows).
ROW_FREE = frozenset(".")
ROW_BLOCKED = frozenset("@#OT")
ROW_UNKNOWN = frozenset("?")
# MovingAI .map terrain (../shared/data/README.md): S (swamp) and G are passable.
MOVINGAI_FREE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2-D occupancy grid in the world.

    occupied: np.ndarray bool, shape (rows, cols); row 0 is the lowest y, column 0 the lowest x
        (in the grid's own frame, rotated by ``origin[2]``).
    resolution: m per cell (square cells), finite and > 0.
    origin: (x m, y m, yaw rad), the world pose of the lower-left corner of cell [0, 0].
    unknown: np.ndarray bool, shape (rows, cols), cells nobody has observed; ``None`` becomes an
        all-False array. Unknown cells are blocked unless ``blocked(unknown_is_free=True)``.

    The arrays are stored as read-only views; integer arrays holding only 0 and 1 are accepted
    and converted to bool.
    """

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unknown: np.ndarray | None = None

    def __post_init__(self) -> None:
        occupied = _bool_grid(self.occupied, "occupied")
        if self.unknown is None:
            unknown = np.zeros(occupied.shape, dtype=bool)
        else:
            unknown = _bool_grid(self.unknown, "unknown")
            if unknown.shape != occupied.shape:
                raise MapError(
                    f"unknown has shape {unknown.shape} but occupied has shape {occupied.shape}",
                    field="unknown",
                )
        unknown = unknown.view()
        unknown.flags.writeable = False
        object.__setattr__(self, "occupied", occupied)
        object.__setattr__(self, "unknown", unknown)
        object.__setattr__(self, "resolution", _check_resolution(self.resolution))
        object.__setattr__(self, "origin", _check_origin(self.origin))

    # ----------------------------------------------------------------- shape
    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def cols(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) in m along the grid's own x and y axes."""
        return (self.cols * self.resolution, self.rows * self.resolution)

    def blocked(self, unknown_is_free: bool = False) -> np.ndarray:
        """bool (rows, cols): cells the robot may not occupy, a fresh array.

        Occupied cells, plus unknown cells unless ``unknown_is_free``.
        """
        if unknown_is_free:
            return self.occupied.copy()
        return self.occupied | self.unknown

    # ----------------------------------------------------- world <-> cell
    def world_to_local(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world x, y in m -> (n, 2) float (u, v) in cells in the grid frame.

        u runs along the columns and v along the rows, measured from the lower-left corner of
        cell [0, 0]: cell (row, col) covers u in [col, col + 1), v in [row, row + 1).
        """
        pts = _points(xy, "xy")
        ox, oy, yaw = self.origin
        dx = pts[:, 0] - ox
        dy = pts[:, 1] - oy
        c, s = math.cos(yaw), math.sin(yaw)
        # Rotate by -yaw into the grid frame, then scale to cells.
        u = (c * dx + s * dy) / self.resolution
        v = (-s * dx + c * dy) / self.resolution
        return np.stack([u, v], axis=1)

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world x, y in m -> (n, 2) int64 (row, col) of the containing cells.

        Cells are half-open: a point on the border between two cells belongs to the upper /
        right one. The result may lie outside the grid (see :meth:`in_bounds`). A single point
        of shape (2,) gives shape (1, 2). Non-finite coordinates raise InvalidInput.
        """
        uv = self.world_to_local(xy)
        # Bound before the int cast so points far outside cannot overflow int64.
        uv = np.clip(np.floor(uv), -(2.0**52), 2.0**52)
        return np.stack([uv[:, 1], uv[:, 0]], axis=1).astype(np.int64)

    def cell_to_world(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) (row, col) -> (n, 2) float world x, y in m of the cell CENTRES.

        Accepts cells outside the grid (they are extrapolated); (2,) gives (1, 2).
        """
        rc = _points(cells, "cells")
        ox, oy, yaw = self.origin
        u = (rc[:, 1] + 0.5) * self.resolution
        v = (rc[:, 0] + 0.5) * self.resolution
        c, s = math.cos(yaw), math.sin(yaw)
        return np.stack([ox + c * u - s * v, oy + s * u + c * v], axis=1)

    def in_bounds(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) (row, col) -> (n,) bool: the cell lies inside the grid."""
        rc = np.asarray(cells)
        rc = rc.reshape(-1, 2) if rc.size else rc.reshape(0, 2)
        return (rc[:, 0] >= 0) & (rc[:, 0] < self.rows) & (rc[:, 1] >= 0) & (rc[:, 1] < self.cols)

    # -------------------------------------------------------------- identity
    def content_hash(self) -> str:
        """sha256 hex digest of shape, occupied, unknown, resolution and origin.

        Two grids with equal content (bit for bit, floats exactly) have equal hashes; this is
        the map store's content address and the costmap cache key.
        """
        h = hashlib.sha256()
        ox, oy, yaw = self.origin
        header = "trackplan-grid-v1|{}x{}|{}|{}|{}|{}".format(
            self.rows,
            self.cols,
            # + 0.0 folds -0.0 into 0.0 so the two hash alike.
            *(float(v + 0.0).hex() for v in (self.resolution, ox, oy, yaw)),
        )
        h.update(header.encode())
        h.update(np.packbits(np.ascontiguousarray(self.occupied), axis=None).tobytes())
        h.update(b"|unknown|")
        h.update(np.packbits(np.ascontiguousarray(self.unknown), axis=None).tobytes())
        return h.hexdigest()

    # --------------------------------------------------------------- loaders
    @classmethod
    def from_ros_yaml(
        cls, path: str | Path, *, max_cells: int = DEFAULT_MAX_CELLS
    ) -> OccupancyGrid:
        """Load a ROS map_server / nav2 map: a YAML file naming a PGM or PNG image.

        Keys: ``image`` (relative to the YAML file's folder unless absolute), ``resolution``
        (m/pixel), ``origin`` ([x, y, yaw]) are required; ``negate`` (0/1 or bool, default 0),
        ``occupied_thresh`` (default 0.65), ``free_thresh`` (default 0.196) and ``mode``
        (``trinary`` default, ``scale``, ``raw``) are optional. The YAML is read by
        :func:`parse_ros_yaml` (bounds, no aliases). Pixel semantics: see
        :func:`classify_pixels`.
        """
        path = Path(path)
        where = echo(str(path))
        try:
            if path.stat().st_size > MAX_YAML_BYTES:
                raise MapError(
                    f"map YAML {where} is larger than {MAX_YAML_BYTES} bytes", field="map"
                )
            text = path.read_bytes()
        except OSError as exc:
            raise MapError(
                f"cannot read map YAML {where}: {exc.strerror or type(exc).__name__}",
                field="map",
            ) from exc
        keys = parse_ros_yaml(text, source=f"map YAML {where}", require_image=True)
        assert keys.image is not None  # require_image
        image_path = Path(keys.image)
        if not image_path.is_absolute():
            image_path = path.parent / image_path
        try:
            data = image_path.read_bytes()
        except OSError as exc:
            raise MapError(
                f"cannot read the map image {echo(str(image_path))} named by {where}: "
                f"{exc.strerror or type(exc).__name__}",
                field="image",
            ) from exc
        return cls.from_ros_keys(
            data, keys, max_cells=max_cells, source=echo_text(str(image_path), 400)
        )

    @classmethod
    def from_ros_upload(
        cls,
        yaml_data: bytes | str,
        image_data: bytes,
        *,
        max_cells: int = DEFAULT_MAX_CELLS,
        yaml_name: str = "yaml",
        image_name: str = "image",
        field_prefix: str = "yaml.",
    ) -> OccupancyGrid:
        """A ROS map_server map sent as its two files' contents: the YAML's keys
        (:func:`parse_ros_yaml`; its ``image`` key is ignored in favour of ``image_data``)
        applied to the image. A pure function of its arguments (bytes in, grid or
        :class:`MapError` out), so it can run in any process. ``yaml_name`` and
        ``image_name`` name the parts in messages; ``field_prefix`` prefixes the YAML keys'
        ``field`` (``yaml.origin``)."""
        keys = parse_ros_yaml(
            yaml_data, source=f"yaml {echo_text(yaml_name, 100)}", field_prefix=field_prefix
        )
        return cls.from_ros_keys(
            image_data, keys, max_cells=max_cells, source=f"image {echo_text(image_name, 100)}"
        )

    @classmethod
    def from_ros_keys(
        cls,
        image_data: bytes,
        keys: RosMapKeys,
        *,
        max_cells: int = DEFAULT_MAX_CELLS,
        source: str = "the map image",
    ) -> OccupancyGrid:
        """The grid of an encoded image read with a map YAML's validated keys."""
        return cls.from_image(
            image_data,
            resolution=keys.resolution,
            origin=keys.origin,
            negate=keys.negate,
            occupied_thresh=keys.occupied_thresh,
            free_thresh=keys.free_thresh,
            mode=keys.mode,
            max_cells=max_cells,
            source=source,
        )

    @classmethod
    def from_image(
        cls,
        png_bytes: bytes,
        resolution: float,
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        negate: bool = False,
        occupied_thresh: float = 0.65,
        free_thresh: float = 0.196,
        *,
        mode: str = "trinary",
        max_cells: int = DEFAULT_MAX_CELLS,
        source: str = "the map image",
    ) -> OccupancyGrid:
        """Build a grid from an encoded image (PNG, PGM P5/P2, anything Pillow reads).

        The image's top row is the map's highest y. ``source`` names the image in error
        messages (the loaders pass its path). Pixel semantics: see :func:`classify_pixels`.
        """
        if not isinstance(png_bytes, bytes | bytearray | memoryview):
            raise MapError(
                f"{source}: expected image bytes, got {type(png_bytes).__name__}", field="image"
            )
        if mode not in MAP_MODES:
            raise MapError(
                f"unsupported map mode {echo(mode)}: use one of {', '.join(MAP_MODES)}",
                field="mode",
            )
        occupied_thresh, free_thresh = _check_thresholds(occupied_thresh, free_thresh)
        resolution = _check_resolution(resolution)
        origin = _check_origin(origin)
        data = bytes(png_bytes)
        declared = _declared_size(data)
        if declared is not None:
            _check_cells(declared[1], declared[0], max_cells, source)
        with warnings.catch_warnings():
            # We apply our own cell limit before decoding; Pillow's bomb warning is redundant.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            try:
                img = Image.open(io.BytesIO(data))
            except Image.DecompressionBombError as exc:
                raise MapTooLarge(
                    f"{source} is too large to decode: {_image_reason(exc)}", cells=-1,
                    limit=max_cells,
                ) from exc
            except UnidentifiedImageError as exc:
                # Pillow's message names its file object (a heap address), never the part.
                raise MapError(
                    f"cannot read {source}: not a PNG or PGM image Pillow can decode",
                    field="image",
                ) from exc
            except (OSError, ValueError, SyntaxError) as exc:
                raise MapError(
                    f"cannot read {source}: not a PNG or PGM image Pillow can decode "
                    f"({_image_reason(exc)})",
                    field="image",
                ) from exc
            width, height = img.size
            _check_cells(height, width, max_cells, source)
            try:
                img.load()
                pixels, alpha, maxval = _pixel_channels(img, source)
            except MapError:
                raise
            except (OSError, ValueError, SyntaxError, EOFError) as exc:
                raise MapError(
                    f"cannot read {source}: the image data is damaged or truncated "
                    f"({_image_reason(exc)})",
                    field="image",
                ) from exc
        occupied, unknown = classify_pixels(
            pixels,
            alpha,
            maxval,
            negate=bool(negate),
            occupied_thresh=occupied_thresh,
            free_thresh=free_thresh,
            mode=mode,
        )
        # Image row 0 is the top (highest y); the grid's row 0 is the lowest y.
        return cls(
            occupied=np.ascontiguousarray(occupied[::-1]),
            resolution=resolution,
            origin=origin,
            unknown=np.ascontiguousarray(unknown[::-1]),
        )

    @classmethod
    def from_movingai(
        cls,
        path: str | Path,
        *,
        resolution: float = 1.0,
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> OccupancyGrid:
        """Load a MovingAI ``.map`` file (``type octile``, ``height H``, ``width W``, ``map``,
        then H rows of W characters; ``. G S`` passable, ``@ O T W`` blocked).

        The file's first row is the TOP; a scenario's (x, y) is (column, file row), see
        :func:`movingai_cell`. ``resolution`` defaults to 1 m per cell so lengths in metres
        equal the benchmark's lengths in cells.
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="ascii", errors="strict")
        except (OSError, UnicodeDecodeError) as exc:
            raise MapError(f"cannot read MovingAI map {str(path)!r}: {exc}", field="map") from exc
        lines = text.splitlines()
        header: dict[str, str] = {}
        i = 0
        while i < len(lines):
            line = lines[i].strip()
            i += 1
            if not line:
                continue
            if line == "map":
                break
            key, _, value = line.partition(" ")
            header[key] = value.strip()
        else:
            raise MapError(f"MovingAI map {str(path)!r} has no 'map' line", field="map")
        dims = {}
        for key in ("height", "width"):
            try:
                dims[key] = int(header[key])
            except KeyError:
                raise MapError(
                    f"MovingAI map {str(path)!r} is missing the header line {key!r}", field="map"
                ) from None
            except ValueError:
                raise MapError(
                    f"MovingAI map {str(path)!r}: {key} {echo(header[key])} is not an integer",
                    field="map",
                ) from None
            if dims[key] <= 0:
                raise MapError(
                    f"MovingAI map {str(path)!r}: {key} must be positive, got {echo(dims[key])}",
                    field="map",
                )
        height, width = dims["height"], dims["width"]
        if header.get("type", "octile") != "octile":
            raise MapError(
                f"MovingAI map {str(path)!r}: unsupported type {echo(header['type'])} "
                "(want octile)",
                field="map",
            )
        _check_cells(height, width, max_cells, f"MovingAI map {str(path)!r}")
        rows = [ln.rstrip("\r\n") for ln in lines[i:]]
        while rows and not rows[-1].strip():
            rows.pop()
        if len(rows) != height:
            raise MapError(
                f"MovingAI map {str(path)!r}: header says height {height} but there are "
                f"{len(rows)} map rows",
                field="map",
            )
        blocked = _parse_rows(
            rows,
            MOVINGAI_FREE,
            MOVINGAI_BLOCKED,
            frozenset(),
            f"MovingAI map {str(path)!r}",
            width=width,
        )[0]
        return cls(
            occupied=np.ascontiguousarray(blocked[::-1]),
            resolution=resolution,
            origin=_check_origin(origin),
        )

    @classmethod
    def from_rows(
        cls,
        rows: Sequence[str],
        resolution: float,
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        *,
        max_cells: int = DEFAULT_MAX_CELLS,
    ) -> OccupancyGrid:
        """Build a grid from text rows, TOP row first: ``.`` free; ``@ # O T`` occupied;
        ``?`` unknown (docs/api.md, PlanRequest.map.rows)."""
        if isinstance(rows, str) or not isinstance(rows, Sequence):
            raise MapError(
                f"map rows must be a list of strings, got {type(rows).__name__}", field="map.rows"
            )
        if len(rows) == 0:
            raise MapError("map rows are empty: give at least one row", field="map.rows")
        for i, row in enumerate(rows):
            if not isinstance(row, str):
                raise MapError(
                    f"map row {i} must be a string, got {type(row).__name__}",
                    field=f"map.rows[{i}]",
                )
        resolution = _check_resolution(resolution)
        origin = _check_origin(origin)
        _check_cells(len(rows), len(rows[0]), max_cells, "the map rows")
        occupied, unknown = _parse_rows(rows, ROW_FREE, ROW_BLOCKED, ROW_UNKNOWN, "map", width=None)
        return cls(
            occupied=np.ascontiguousarray(occupied[::-1]),
            resolution=resolution,
            origin=origin,
            unknown=np.ascontiguousarray(unknown[::-1]),
        )


# ------------------------------------------------------------------- map YAML
#: Bounds of a map's resolution and origin, the same as the JSON forms' (docs/api.md): a
#: resolution of 1e300 m per cell is a valid float but no map; everything downstream (the
#: spline fitter, the costmap) computes in metres and would overflow.
MAX_RESOLUTION = 1e3
MAX_ORIGIN_XY = 1e6
MAX_ORIGIN_YAW = 1e4
#: Limits on a map YAML before it is parsed: its size, the nesting of its values, the length
#: of any one scalar and the count of values (map_server files are a few hundred bytes, two
#: levels deep, some twenty values); refusing at the first value past a limit also stops
#: the (pure Python) scanner early.
MAX_YAML_BYTES = 64 * 1024
MAX_YAML_DEPTH = 8
MAX_YAML_SCALAR = 1024
MAX_YAML_NODES = 1000
#: The keys map_server reads; any other key is ignored (never even constructed).
ROS_YAML_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh",
                 "mode")


@dataclass(frozen=True)
class RosMapKeys:
    """The map_server keys of a map YAML, validated (:func:`parse_ros_yaml`).

    image: the image file named (None when it was not asked for or absent); resolution: m per
    pixel in (0, MAX_RESOLUTION]; origin: (x m, y m, yaw rad), finite, |x|, |y| <=
    MAX_ORIGIN_XY, |yaw| <= MAX_ORIGIN_YAW; negate: bool; occupied_thresh, free_thresh: in
    [0, 1], free <= occupied; mode: one of :data:`MAP_MODES`.
    """

    image: str | None
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"


class _MapYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses anchors and aliases, deep nesting and long scalars
    while it composes the node graph, i.e. before any value is constructed or repeated: a
    nine-level alias chain of 370 bytes stands for 10^9 list entries, and whoever walks or
    prints the result expands it. A map_server YAML needs neither. A refusal names the
    top-level key whose value it is in."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self._key: str | None = None

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth == 2:
                # A value of the top-level mapping is composed with its key node as index.
                self._key = index.value if isinstance(index, yaml.ScalarNode) else None
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent):
                raise self._refuse("uses an alias (*name); anchors and aliases are not "
                                   "accepted in a map YAML", event)
            if getattr(event, "anchor", None) is not None:
                raise self._refuse("defines an anchor (&name); anchors and aliases are not "
                                   "accepted in a map YAML", event)
            self._nodes += 1
            if self._nodes > MAX_YAML_NODES:
                raise self._refuse(f"has more than {MAX_YAML_NODES} values", event)
            if self._depth > MAX_YAML_DEPTH:
                raise self._refuse(f"nests values more than {MAX_YAML_DEPTH} levels deep",
                                   event)
            if isinstance(event, yaml.ScalarEvent) and len(event.value) > MAX_YAML_SCALAR:
                raise self._refuse(f"has a value of {len(event.value)} characters (at most "
                                   f"{MAX_YAML_SCALAR})", event)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def _refuse(self, reason: str, event: Any) -> _YamlRefused:
        return _YamlRefused(reason, event.start_mark, self._key if self._depth >= 2 else None)


class _YamlRefused(Exception):
    """The composer met something a map YAML may not contain (the message says what);
    ``key`` is the top-level key it is under (None: the document itself, or a key)."""

    def __init__(self, reason: str, mark: Any, key: str | None) -> None:
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        super().__init__(reason + where)
        self.reason = reason + where
        self.key = key


def parse_ros_yaml(
    data: bytes | str,
    *,
    source: str = "map YAML",
    field_prefix: str = "",
    require_image: bool = False,
) -> RosMapKeys:
    """A map_server / nav2 map YAML's text -> its validated keys; raises :class:`MapError`
    naming the key (``field`` is ``field_prefix + key``, or the prefix without its dot, else
    ``"map"``, for the document as a whole).

    The one reader of map YAML (the ROS upload of ``POST /v1/maps`` and
    :meth:`OccupancyGrid.from_ros_yaml`): a pure function of its arguments. Before anything is
    constructed it refuses texts over :data:`MAX_YAML_BYTES`, anchors and aliases, nesting
    deeper than :data:`MAX_YAML_DEPTH`, scalars longer than :data:`MAX_YAML_SCALAR` and more
    than :data:`MAX_YAML_NODES` values; only
    the keys of :data:`ROS_YAML_KEYS` are constructed, each with its type checked before
    anything is formatted, and every value a message repeats is cut by :func:`echo`.
    ``image`` is read only with ``require_image``. ``source`` names the text in messages.
    """
    doc_field = field_prefix.rstrip(".") or "map"

    def fail(message: str, key: str | None = None) -> MapError:
        return MapError(f"{source}: {message}",
                        field=doc_field if key is None else field_prefix + key)

    loader = _MapYamlLoader(_yaml_text(data, fail))
    try:
        root = loader.get_single_node()
        if root is None or not isinstance(root, yaml.MappingNode):
            kind = "nothing" if root is None else _node_kind(root)
            raise fail(f"must be a mapping of map_server keys, got {kind}")
        nodes: dict[str, Any] = {}
        for key_node, value_node in root.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise fail("the top-level keys must be plain names, got "
                           f"{_node_kind(key_node)} as a key")
            if key_node.value == "<<":
                raise fail("merge keys (<<) are not accepted in a map YAML")
            nodes[key_node.value] = value_node
    except _YamlRefused as exc:
        if exc.key is None:
            raise fail(exc.reason) from None
        key = echo_text(exc.key, 100)
        raise fail(f"{field_prefix}{key} {exc.reason}", key) from None
    except yaml.YAMLError as exc:
        raise fail(f"not valid YAML: {echo_text(exc, 300)}") from None
    except RecursionError:
        raise fail(f"nests values more than {MAX_YAML_DEPTH} levels deep") from None
    finally:
        loader.dispose()

    def value(key: str, default: Any = _MISSING) -> Any:
        node = nodes.get(key)
        if node is None:
            if default is _MISSING:
                raise fail(f"missing the required key {key!r}", key)
            return default
        try:
            return loader.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError, RecursionError, TypeError) as exc:
            raise fail(f"{field_prefix}{key} cannot be read: {echo_text(exc, 200)}", key) from None

    for key in ("resolution", "origin") + (("image",) if require_image else ()):
        if key not in nodes:
            raise fail(f"missing the required key {key!r}", key)

    return _ros_keys(value, fail, field_prefix, require_image)


def _yaml_text(data: bytes | str, fail: Callable[..., MapError]) -> str:
    """The YAML's text, refused past MAX_YAML_BYTES or when it is not UTF-8."""
    if isinstance(data, bytes | bytearray | memoryview):
        if len(data) > MAX_YAML_BYTES:
            raise fail(f"the YAML is {len(data)} bytes, more than the limit of {MAX_YAML_BYTES}")
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise fail(f"not UTF-8 text (byte {exc.start})") from None
    elif isinstance(data, str):
        text = data
    else:
        raise fail(f"expected the YAML text, got {type(data).__name__}")
    if len(text) > MAX_YAML_BYTES:
        raise fail(f"the YAML is {len(text)} characters, more than the limit of "
                   f"{MAX_YAML_BYTES}")
    return text


def _ros_keys(value: Callable[..., Any], fail: Callable[..., MapError], field_prefix: str,
              require_image: bool) -> RosMapKeys:
    """The map_server keys read by ``value(key[, default])``, each checked by type and range
    before anything repeats it (``fail(message, key)`` builds the error)."""
    image = None
    if require_image:
        image = value("image")
        if not isinstance(image, str) or not image:
            raise fail(f"{field_prefix}image must be a file name, got {echo(image)}", "image")

    resolution = _yaml_number(value("resolution"), field_prefix + "resolution", fail,
                              "resolution", "a number of m per cell")
    if not 0.0 < resolution <= MAX_RESOLUTION:
        raise fail(f"{field_prefix}resolution must be > 0 and <= {MAX_RESOLUTION:g} m per cell, "
                   f"got {echo(resolution)}", "resolution")

    origin = value("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise fail(f"{field_prefix}origin must be [x, y, yaw], got {echo(origin)}", "origin")
    xyz = tuple(_yaml_number(v, f"{field_prefix}origin[{i}]", fail, "origin", "a number")
                for i, v in enumerate(origin))
    for i, (v, bound) in enumerate(zip(xyz, (MAX_ORIGIN_XY, MAX_ORIGIN_XY, MAX_ORIGIN_YAW),
                                       strict=True)):
        if abs(v) > bound:
            raise fail(f"{field_prefix}origin[{i}] must be within +-{bound:g} "
                       f"({'m' if i < 2 else 'rad'}), got {echo(v)}", "origin")

    negate = value("negate", 0)
    if isinstance(negate, bool) or (type(negate) is int and negate in (0, 1)):
        negate_flag = bool(negate)
    else:
        raise fail(f"{field_prefix}negate must be 0, 1, true or false, got {echo(negate)}",
                   "negate")

    thresholds = []
    for key, default in (("occupied_thresh", 0.65), ("free_thresh", 0.196)):
        v = _yaml_number(value(key, default), field_prefix + key, fail, key, "a number in [0, 1]")
        if not 0.0 <= v <= 1.0:
            raise fail(f"{field_prefix}{key} must be a number in [0, 1], got {echo(v)}", key)
        thresholds.append(v)
    occupied_thresh, free_thresh = thresholds
    if free_thresh > occupied_thresh:
        raise fail(f"{field_prefix}free_thresh {free_thresh:g} must not exceed "
                   f"{field_prefix}occupied_thresh {occupied_thresh:g}", "free_thresh")

    mode = value("mode", "trinary")
    if not isinstance(mode, str) or mode not in MAP_MODES:
        raise fail(f"unsupported map mode {echo(mode)} ({field_prefix}mode): use one of "
                   f"{', '.join(MAP_MODES)}", "mode")
    return RosMapKeys(image=image, resolution=resolution, origin=xyz,  # type: ignore[arg-type]
                      negate=negate_flag, occupied_thresh=occupied_thresh,
                      free_thresh=free_thresh, mode=mode)


_MISSING = object()


def check_map_bounds(grid: OccupancyGrid, *, field: str = "map") -> None:
    """Raise :class:`MapError` naming ``field`` when ``grid``'s resolution or origin is outside
    the bounds every map form applies (:data:`MAX_RESOLUTION`, :data:`MAX_ORIGIN_XY`,
    :data:`MAX_ORIGIN_YAW`): for grids that did not come through a loader, such as maps stored
    before the ROS upload applied them."""
    x, y, yaw = grid.origin
    if not (grid.resolution <= MAX_RESOLUTION and abs(x) <= MAX_ORIGIN_XY
            and abs(y) <= MAX_ORIGIN_XY and abs(yaw) <= MAX_ORIGIN_YAW):
        raise MapError(
            f"{field}: the map's resolution {echo(grid.resolution)} m or origin "
            f"{echo(grid.origin)} is outside the bounds (resolution <= {MAX_RESOLUTION:g} m, "
            f"|x|, |y| <= {MAX_ORIGIN_XY:g} m, |yaw| <= {MAX_ORIGIN_YAW:g} rad); store it again "
            "with corrected values",
            field=field,
        )


def _node_kind(node: Any) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return "a single value"


# A number as YAML 1.2 (and so map_server's yaml-cpp) writes it; PyYAML's YAML 1.1 reads
# "1e-3" or "5E2" (no dot) as text, and those are numbers in a map YAML.
_YAML12_NUMBER = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _yaml_number(value: Any, name: str, fail: Any, key: str, what: str) -> float:
    """A YAML int or float (or text that YAML 1.2 reads as a number; not a bool or a list)
    as a finite float; the checks come before anything formats the value."""
    given = value
    if isinstance(value, str) and _YAML12_NUMBER.fullmatch(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(f"{name} must be {what}, got {_kind(value)} {echo(value)}", key)
    try:
        number = float(value)
    except OverflowError:
        raise fail(f"{name} must be {what}, got {echo(value)}, too large for a float",
                   key) from None
    if not math.isfinite(number):
        raise fail(f"{name} must be finite, got {echo(given)}", key)
    return number


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "text"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    if value is None:
        return "null"
    return f"a {type(value).__name__}"


# -------------------------------------------------------------------- helpers
def movingai_cell(x: int, y: int, height: int) -> tuple[int, int]:
    """A MovingAI scenario's (x, y) -> the grid's (row, col).

    MovingAI's x is the column and y the file row counted from the TOP; the grid's row 0 is
    the bottom, so row = height - 1 - y.
    """
    return (int(height) - 1 - int(y), int(x))


def classify_pixels(
    pixels: np.ndarray,
    alpha: np.ndarray | None,
    maxval: int,
    *,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
    mode: str,
) -> tuple[np.ndarray, np.ndarray]:
    """nav2 map_server pixel semantics -> (occupied, unknown), bool arrays of ``pixels``' shape.

    pixels: integer array (h, w) or (h, w, 3), intensities in [0, maxval] (grey, or RGB whose
        channels are averaged); alpha: (h, w) in [0, maxval] (maxval = opaque) or None.
    shade = mean channel / maxval; p = 1 - shade, or shade when ``negate``.

    - trinary: p > occupied_thresh -> occupied; p < free_thresh -> free; else unknown. As in
      nav2, an alpha channel is averaged in with the colour channels.
    - scale: any pixel that is not fully opaque -> unknown; p > occupied_thresh -> occupied;
      every other pixel is free. nav2 turns the in-between p into a graded cost 1..99, which
      nav2's static costmap layer (trinary_costmap: true, its default) reads as free again;
      a boolean grid keeps that default reading.
    - raw: the pixel value v = round(shade * 255) is an occupancy percentage (nav2: 0..100,
      anything above is unknown; ``negate`` is ignored as in nav2). v > 100 -> unknown;
      v / 100 > occupied_thresh -> occupied; else free.
    """
    wide = np.int64 if maxval > 255 else np.int32
    if pixels.ndim == 3:
        channel_sum = pixels.sum(axis=2, dtype=wide)
        count = pixels.shape[2]
    else:
        channel_sum = pixels
        count = 1
    if mode == "trinary" and alpha is not None:
        # nav2 averages (r, g, b, alpha) in trinary mode; a grey pixel has r = g = b.
        channel_sum = channel_sum.astype(wide) * (3 // count) + alpha
        count = 4
    levels = np.arange(count * maxval + 1, dtype=np.float64)
    # Classify via lookup tables over every possible channel sum: exact, and no float image.
    shade = levels / (count * float(maxval))
    occ = shade if negate else 1.0 - shade
    if mode == "raw":
        value = np.rint(shade * 255.0)
        unknown_lut = value > 100
        occupied_lut = ~unknown_lut & (value / 100.0 > occupied_thresh)
    else:
        occupied_lut = occ > occupied_thresh
        if mode == "trinary":
            unknown_lut = ~occupied_lut & ~(occ < free_thresh)
        else:
            unknown_lut = np.zeros_like(occupied_lut)
    idx = np.asarray(channel_sum)
    occupied = occupied_lut[idx]
    unknown = unknown_lut[idx]
    if mode == "scale" and alpha is not None:
        transparent = alpha != maxval
        unknown |= transparent
        occupied &= ~transparent
    return occupied, unknown


def _declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or PNM header without decoding anything, else None.

    Lets the cell limit fire with the real numbers before Pillow's own (larger) bomb limit.
    """
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if len(data) >= 2 and data[:1] == b"P" and data[1:2] in b"123456":
        tokens: list[bytes] = []
        i, n = 2, min(len(data), 4096)
        while len(tokens) < 2 and i < n:
            ch = data[i : i + 1]
            if ch == b"#":
                j = data.find(b"\n", i)
                i = n if j < 0 else j + 1
            elif ch.isspace():
                i += 1
            else:
                j = i
                while j < n and not data[j : j + 1].isspace() and data[j : j + 1] != b"#":
                    j += 1
                tokens.append(data[i:j])
                i = j
        if len(tokens) == 2 and all(t.isdigit() for t in tokens):
            return int(tokens[0]), int(tokens[1])
    return None


def _pixel_channels(img: Image.Image, source: str) -> tuple[np.ndarray, np.ndarray | None, int]:
    """A decoded Pillow image -> (pixels, alpha, maxval) for :func:`classify_pixels`.

    pixels: (h, w) grey, or (h, w, 3) RGB; alpha: (h, w) or None; maxval 255 or 65535.
    """
    mode = img.mode
    if mode in ("1", "L"):
        return np.asarray(img.convert("L")), None, 255
    if mode in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
        arr = np.asarray(img)
        if arr.size and (arr.min() < 0 or arr.max() > 65535):
            raise MapError(f"{source}: 32-bit pixel values outside 0..65535", field="image")
        return arr.astype(np.int32 if arr.dtype.itemsize >= 4 else np.uint16), None, 65535
    if mode in ("LA", "La"):
        arr = np.asarray(img.convert("LA"))
        return arr[..., 0], arr[..., 1], 255
    if mode == "P":
        img = img.convert("RGBA" if "transparency" in img.info else "RGB")
        mode = img.mode
    if mode in ("PA", "RGBa", "RGBA"):
        arr = np.asarray(img.convert("RGBA"))
        return arr[..., :3], arr[..., 3], 255
    if mode in ("RGB", "RGBX", "CMYK", "YCbCr", "LAB", "HSV"):
        arr = np.asarray(img.convert("RGB"))
        return arr, None, 255
    raise MapError(
        f"{source}: unsupported image mode {echo(mode)} (use 8- or 16-bit grey, RGB, or RGBA)",
        field="image",
    )


def _parse_rows(
    rows: Sequence[str],
    free: frozenset[str],
    blocked: frozenset[str],
    unknown: frozenset[str],
    what: str,
    *,
    width: int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Text rows (top first, as written) -> (blocked, unknown) bool arrays, top row first."""
    expected = len(rows[0]) if width is None else width
    if expected == 0:
        raise MapError(f"{what} row 0 is empty: rows need at least one cell", field="map.rows")
    for i, row in enumerate(rows):
        if len(row) != expected:
            raise MapError(
                f"{what} row {i} has {len(row)} cells but "
                + ("row 0 has" if width is None else "the header width is")
                + f" {expected}: rows must all have the same length",
                field=f"map.rows[{i}]" if width is None else "map",
            )
    try:
        text = "".join(rows).encode("ascii")
    except UnicodeEncodeError:
        text = None
    allowed = free | blocked | unknown
    if text is not None:
        codes = np.frombuffer(text, dtype=np.uint8).reshape(len(rows), expected)
        lut_ok = np.zeros(256, dtype=bool)
        lut_blocked = np.zeros(256, dtype=bool)
        lut_unknown = np.zeros(256, dtype=bool)
        for ch in allowed:
            lut_ok[ord(ch)] = True
        for ch in blocked:
            lut_blocked[ord(ch)] = True
        for ch in unknown:
            lut_unknown[ord(ch)] = True
        bad = ~lut_ok[codes]
        if not bad.any():
            return lut_blocked[codes], lut_unknown[codes]
        r, c = np.argwhere(bad)[0]
    else:
        r, c = next(
            (i, j) for i, row in enumerate(rows) for j, ch in enumerate(row) if ch not in allowed
        )
    ch = rows[r][c]
    legend = "".join(sorted(allowed))
    raise MapError(
        f"{what} row {r}, column {c}: unknown character {echo(ch)} (allowed: {legend!r})",
        field=f"map.rows[{r}]" if width is None else "map",
    )


_HEAP_ADDRESS = re.compile(r"<[^<>]*? at 0x[0-9a-fA-F]+>")


def _image_reason(exc: BaseException) -> str:
    """Pillow's reason, without the repr of its file object (a heap address) and cut short."""
    return echo_text(_HEAP_ADDRESS.sub("the image data", str(exc)), 200)


def _bool_grid(arr: object, name: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim != 2:
        raise MapError(f"{name} must be a 2-D array, got {a.ndim} dimension(s)", field=name)
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise MapError(f"{name} must not be empty, got shape {a.shape}", field=name)
    if a.dtype != np.bool_:
        if not np.issubdtype(a.dtype, np.integer):
            raise MapError(f"{name} must be a bool array, got dtype {a.dtype}", field=name)
        if ((a != 0) & (a != 1)).any():
            raise MapError(f"{name} must hold only 0 and 1 (or bool), got other values", field=name)
        a = a.astype(bool)
    a = a.view()
    a.flags.writeable = False
    return a


def _check_resolution(resolution: object) -> float:
    try:
        res = float(resolution)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MapError(
            f"resolution must be a number of m per cell, got {echo(resolution)}",
            field="resolution",
        ) from None
    except OverflowError:
        raise MapError(
            f"resolution must be finite and > 0, got {echo(resolution)}", field="resolution"
        ) from None
    if isinstance(resolution, bool) or not math.isfinite(res) or res <= 0:
        raise MapError(
            f"resolution must be finite and > 0, got {echo(resolution)}", field="resolution"
        )
    return res


def _check_origin(origin: Any) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in origin)
    except (TypeError, ValueError, OverflowError):
        raise MapError(
            f"origin must be (x, y, yaw) numbers, got {echo(origin)}", field="origin"
        ) from None
    if len(values) != 3:
        raise MapError(
            f"origin must have 3 entries (x, y, yaw), got {len(values)}: {echo(origin)}",
            field="origin",
        )
    if not all(math.isfinite(v) for v in values):
        raise MapError(f"origin must be finite, got {echo(origin)}", field="origin")
    return values  # type: ignore[return-value]


def _check_thresholds(occupied_thresh: object, free_thresh: object) -> tuple[float, float]:
    out = []
    for name, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        try:
            v = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            raise MapError(
                f"{name} must be a number in [0, 1], got {echo(value)}", field=name
            ) from None
        if isinstance(value, bool) or not (0.0 <= v <= 1.0):
            raise MapError(f"{name} must be a number in [0, 1], got {echo(value)}", field=name)
        out.append(v)
    occ, free = out
    if free > occ:
        raise MapError(
            f"free_thresh {echo(free_thresh)} must not exceed occupied_thresh "
            f"{echo(occupied_thresh)}",
            field="free_thresh",
        )
    return occ, free


def _check_cells(rows: int, cols: int, max_cells: int, what: str) -> None:
    cells = int(rows) * int(cols)
    if cells > max_cells:
        raise MapTooLarge(
            f"{what} has {echo(rows)} x {echo(cols)} = {_count(cells)} cells, above the limit of "
            f"{max_cells:,}",
            cells=cells,
            limit=int(max_cells),
        )


def _count(n: int) -> str:
    """``n`` with thousands separators, or its bounded echo when it is astronomically large."""
    return f"{n:,}" if n.bit_length() <= 133 else echo(n)


def _points(arr: object, name: str) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 2:
        a = a.reshape(1, 2)
    elif a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InvalidInput(f"{name} must have shape (n, 2), got {a.shape}", field=name)
    if not np.isfinite(a).all():
        raise InvalidInput(f"{name} contains a non-finite coordinate (nan or inf)", field=name)
    return a
