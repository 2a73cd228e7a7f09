"""The map forms of a request (inline rows, inline image, stored map id) and the map store's
resources (``MapInfo``, ``MapList``)."""

from __future__ import annotations

import base64
import binascii
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationInfo,
    field_validator,
)
from pydantic_core import PydanticCustomError

from trackplan.app.errors import UNION_TAG_PREFIX
from trackplan.app.schemas.common import Angle, Coord, RequestModel, ResponseModel, example_config
from trackplan.app.schemas.examples import MAP_ID_EXAMPLE, MAP_INFO_EXAMPLE

_ROW_CHARS = ".@#OT?"
_ROW_PATTERN = r"^[.@#OT?]+$"


class Origin(RequestModel):
    """World pose of the lower-left corner of the map's lower-left cell (ROS convention)."""

    model_config = example_config({"x": 0.0, "y": 0.0, "yaw": 0.0})

    x: Coord = Field(0.0, description="m")
    y: Coord = Field(0.0, description="m")
    yaw: Angle = Field(0.0, description="rad, counter-clockwise from +x")

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


def _check_row(row: str) -> str:
    if not row:
        raise PydanticCustomError("row_empty", "a map row must not be empty")
    for col, char in enumerate(row):
        if char not in _ROW_CHARS:
            raise PydanticCustomError(
                "row_char",
                "unknown character {char} at column {col}; use '.' free, '@' '#' 'O' 'T' "
                "occupied, '?' unknown",
                {"char": repr(char), "col": col},
            )
    return row


Row = Annotated[
    str,
    AfterValidator(_check_row),
    Field(json_schema_extra={"pattern": _ROW_PATTERN, "minLength": 1}),
]


class RowsMap(RequestModel):
    """An inline map as text rows, TOP row first: '.' free; '@', '#', 'O', 'T' occupied;
    '?' unknown. All rows have the same length."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{
            "resolution": 0.05, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "rows": ["..........", "...@@.....", ".........."],
        }]}
    )

    resolution: float = Field(..., gt=0, le=1e3, description="m per cell")
    origin: Origin = Field(default_factory=Origin, description="world pose of the lower-left "
                           "corner of the lower-left cell")
    rows: list[Row] = Field(..., min_length=1, description="text rows, top row first")
    name: str | None = Field(None, max_length=200,
                             description="a label kept by the map store; ignored when planning")

    @field_validator("rows")
    @classmethod
    def _rectangular(cls, rows: list[str]) -> list[str]:
        width = len(rows[0])
        for i, row in enumerate(rows):
            if len(row) != width:
                raise PydanticCustomError(
                    "rows_ragged",
                    "row {index} has {got} cells but row 0 has {width}: rows must be equally long",
                    {"index": i, "got": len(row), "width": width},
                )
        return rows


class PngMap(RequestModel):
    """An inline image map (PNG, or any format Pillow reads), base64-encoded, read as ROS
    map_server does: p = (255 - v) / 255 (v / 255 when ``negate``); p > occupied_thresh is
    occupied, p < free_thresh free, else unknown (mode "trinary")."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{
            # a 4 x 4 grey-scale PNG: black (occupied) top row, the rest white (free)
            "png_base64": "iVBORw0KGgoAAAANSUhEUgAAAAQAAAAECAAAAACMmsGiAAAAFUlEQVR42mNgYGBgYPzP"
                          "wMDAxAAjAA4zAQVpOPaiAAAAAElFTkSuQmCC",
            "resolution": 0.05, "origin": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        }]}
    )

    png_base64: str = Field(..., min_length=1, description="the image file, base64-encoded")
    resolution: float = Field(..., gt=0, le=1e3, description="m per cell (pixel)")
    origin: Origin = Field(default_factory=Origin, description="world pose of the lower-left "
                           "corner of the lower-left pixel")
    negate: bool = Field(False, description="as in ROS map YAML: white is occupied")
    occupied_thresh: float = Field(0.65, ge=0, le=1, description="occupancy probability above "
                                   "which a pixel is occupied")
    free_thresh: float = Field(0.196, ge=0, le=1, description="occupancy probability below which "
                               "a pixel is free")
    mode: Literal["trinary", "scale", "raw"] = Field("trinary", description="ROS map mode")
    name: str | None = Field(None, max_length=200,
                             description="a label kept by the map store; ignored when planning")

    _png: bytes = PrivateAttr(b"")

    @field_validator("png_base64")
    @classmethod
    def _decodes(cls, value: str) -> str:
        try:
            base64.b64decode(value, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise PydanticCustomError("base64_invalid", "not valid base64: {reason}",
                                      {"reason": str(exc)}) from None
        return value

    @field_validator("free_thresh")
    @classmethod
    def _thresholds(cls, value: float, info: ValidationInfo) -> float:
        occupied = info.data.get("occupied_thresh")
        if occupied is not None and value > occupied:
            raise PydanticCustomError(
                "thresholds", "free_thresh ({free}) must not exceed occupied_thresh ({occ})",
                {"free": value, "occ": occupied},
            )
        return value

    @property
    def png_bytes(self) -> bytes:
        """The decoded image file."""
        if not self._png:
            self._png = base64.b64decode(self.png_base64, validate=True)
        return self._png


class MapRef(RequestModel):
    """A map stored earlier with ``POST /v1/maps``."""

    model_config = example_config({"map_id": MAP_ID_EXAMPLE})

    map_id: str = Field(..., min_length=1, max_length=200, description="id from POST /v1/maps")


_MAP_KEYS = (("rows", "rows"), ("png_base64", "png"), ("map_id", "ref"))
_MAP_FORM_ERROR = (
    "map must have exactly one of the keys 'rows' (inline text rows with resolution and "
    "origin), 'png_base64' (an inline image with resolution and origin) or 'map_id' (a stored map)"
)


def _map_form(value: Any) -> str | None:
    """The discriminator: which of the map forms ``value`` is, by the key it has."""
    if isinstance(value, dict):
        found = [tag for key, tag in _MAP_KEYS if key in value]
        return UNION_TAG_PREFIX + found[0] if len(found) == 1 else None
    for cls, tag in ((RowsMap, "rows"), (PngMap, "png"), (MapRef, "ref")):
        if isinstance(value, cls):
            return UNION_TAG_PREFIX + tag
    return None


MapSpec = Annotated[
    Annotated[RowsMap, Tag(UNION_TAG_PREFIX + "rows")]
    | Annotated[PngMap, Tag(UNION_TAG_PREFIX + "png")]
    | Annotated[MapRef, Tag(UNION_TAG_PREFIX + "ref")],
    Discriminator(_map_form, custom_error_type="map_form", custom_error_message=_MAP_FORM_ERROR),
]
#: The body of ``POST /v1/maps``: the inline forms only.
InlineMapSpec = Annotated[
    Annotated[RowsMap, Tag(UNION_TAG_PREFIX + "rows")]
    | Annotated[PngMap, Tag(UNION_TAG_PREFIX + "png")],
    Discriminator(_map_form, custom_error_type="map_form", custom_error_message=_MAP_FORM_ERROR),
]



class OriginOut(ResponseModel):
    """World pose of a stored map's lower-left corner (m, m, rad)."""

    model_config = example_config({"x": -10.0, "y": -10.0, "yaw": 0.0})

    x: float = Field(..., description="m")
    y: float = Field(..., description="m")
    yaw: float = Field(..., description="rad, counter-clockwise from +x")


class MapInfo(ResponseModel):
    """A stored map's metadata (``POST /v1/maps``, ``GET /v1/maps/{map_id}``)."""

    model_config = example_config(MAP_INFO_EXAMPLE)

    map_id: str = Field(..., description="content address: the same grid, resolution and "
                        "origin give the same id")
    name: str | None = Field(None, description="the label given when storing")
    rows: int = Field(..., description="cells along y")
    cols: int = Field(..., description="cells along x")
    resolution: float = Field(..., description="m per cell")
    origin: OriginOut = Field(..., description="world pose of the lower-left corner")
    created_at: datetime = Field(..., description="when the map was first stored (UTC)")


class MapList(ResponseModel):
    """One page of the stored maps (``GET /v1/maps?limit=&cursor=``), newest first."""

    model_config = example_config({"maps": [MAP_INFO_EXAMPLE], "next_cursor": None})

    maps: list[MapInfo] = Field(default_factory=list, description="newest first")
    next_cursor: str | None = Field(
        None, description="pass as `cursor` for the next page; null: this is the last page")
