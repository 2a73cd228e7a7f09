"""The browser viewer and the map image it draws on.

- ``GET /`` redirects (relative ``Location``) to ``/viewer``.
- ``GET /viewer`` is the page; ``GET /viewer/assets/{name}`` its script and style. They are
  files of this package (``app/viewer/``, shipped as package data): nothing the page uses comes
  from another host.
- ``GET /v1/maps/{map_id}/image`` is a stored map as a PNG, one pixel per cell, TOP row first
  (the ROS map_server image convention), in nav2's grey levels: free 254, occupied 0, unknown
  205. With ``?radius=`` (m) the image is RGB and also shows the planner's own inflation of the
  map for that robot radius (:func:`trackplan.planner.costmap.inflate_grid`, the costmap a plan
  with that radius and these band settings searches): lethal cells (blocked, or closer than the
  radius to an obstacle or the map edge) that are not obstacles themselves are tinted red, the
  cost band out to ``inflation_radius`` orange, fading with the cost. ``inflation_radius``,
  ``cost_scaling`` and ``unknown_is_free`` mean what they mean in ``PlanRequest.options``
  (docs/api.md).

Decoding, inflating and encoding run in a thread, off the event loop, at most two at a time;
the encoded images are kept in a small per-process LRU (16 images, 64 MiB). Maps are
content-addressed, so an image is cacheable: the ETag names the map and the query.
"""

from __future__ import annotations

import hashlib
import io
import threading
from pathlib import Path as FilePath
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse

from trackplan.app.caches import LRU
from trackplan.app.deps import StoreDep
from trackplan.app.errors import MapNotFound
from trackplan.planner.errors import InvalidInput

router = APIRouter()

#: The viewer's static files (package data of trackplan.app).
VIEWER_DIR = FilePath(__file__).resolve().parent.parent / "viewer"
_ASSETS = {
    "viewer.js": "text/javascript; charset=utf-8",
    "viewer.css": "text/css; charset=utf-8",
}
# The page and its files are read from the package on each request (a few kB): a page served
# by an upgraded install is never stale, and no-cache keeps browsers asking (a 304 is cheap).
_PAGE_HEADERS = {"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}
# nav2 map_saver's grey levels (free, occupied, unknown).
FREE_GREY, OCCUPIED_GREY, UNKNOWN_GREY = 254, 0, 205
LETHAL_RGB = (232, 96, 96)
BAND_RGB = (255, 170, 60)
BAND_ALPHA = 0.55  # at cost 1 (the band's inner edge); fades with the cost outwards
# Encoded images by (map_id, query): maps are content-addressed, so an entry never goes stale
# (a deleted map is caught by the store lookup before the cache is asked).
_IMAGES = LRU(16, max_bytes=64 * 2**20, getsizeof=len)
_RENDERS = threading.BoundedSemaphore(2)

@router.get("/", include_in_schema=False)
async def root() -> RedirectResponse:
    # Relative, so it stays right behind a proxy that mounts the service under a prefix.
    return RedirectResponse("viewer", status_code=307)


def _file_response(name: str, media_type: str, request: Request) -> Response:
    path = VIEWER_DIR / name
    body = path.read_bytes()
    etag = f'"{path.stat().st_mtime_ns:x}-{len(body):x}"'
    headers = {**_PAGE_HEADERS, "ETag": etag}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    return Response(body, media_type=media_type, headers=headers)


@router.get("/viewer", include_in_schema=False)
async def viewer_page(request: Request) -> Response:
    return _file_response("index.html", "text/html; charset=utf-8", request)


@router.get("/viewer/assets/{name}", include_in_schema=False)
async def viewer_asset(name: str, request: Request) -> Response:
    media_type = _ASSETS.get(name)
    if media_type is None:  # only the listed files: no path ever reaches the file system
        from starlette.exceptions import HTTPException

        raise HTTPException(404, f"no viewer asset named {name!r}")
    return _file_response(name, media_type, request)


def map_png(occupied: np.ndarray, unknown: np.ndarray, costmap=None) -> bytes:
    """The PNG of a grid (arrays with row 0 = lowest y): top row first, nav2 grey levels; RGB
    with the inflation tints when ``costmap`` (a :class:`~trackplan.planner.costmap.Costmap` of
    the same shape) is given."""
    from PIL import Image

    occ = occupied[::-1]
    unk = unknown[::-1]
    grey = np.full(occ.shape, FREE_GREY, dtype=np.uint8)
    grey[unk] = UNKNOWN_GREY
    grey[occ] = OCCUPIED_GREY
    if costmap is None:
        image = Image.fromarray(grey, mode="L")
    else:
        # uint8 throughout (3 bytes per cell); only the band's cells are blended in floats.
        rgb = np.repeat(grey[:, :, None], 3, axis=2)
        lethal = costmap.lethal[::-1] & ~occ & ~unk
        rgb[lethal] = LETHAL_RGB
        cost = costmap.cost[::-1]
        band = cost > 0
        alpha = (BAND_ALPHA * cost[band].astype(np.float32))[:, None]
        blended = rgb[band] * (1 - alpha) + np.asarray(BAND_RGB, np.float32) * alpha
        rgb[band] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
        image = Image.fromarray(rgb, mode="RGB")
    out = io.BytesIO()
    image.save(out, format="PNG", compress_level=3)
    return out.getvalue()


def _render(store, map_id: str, radius: float | None, inflation_radius: float | None,
            cost_scaling: float, unknown_is_free: bool) -> bytes:
    key = (map_id, radius, inflation_radius, cost_scaling, unknown_is_free)
    grid = store.load(map_id)  # raises MapNotFound, also for a map deleted since it was cached
    cached = _IMAGES.get(key)
    if cached is not None:
        return cached
    # A site map's inflation holds about 14 bytes per cell while it is built: a few renders
    # at a time, the rest wait in their threadpool threads.
    with _RENDERS:
        costmap = None
        if radius is not None:
            from trackplan.planner.costmap import inflate_grid

            costmap = inflate_grid(grid, radius, unknown_is_free=unknown_is_free,
                                   inflation_radius=inflation_radius, cost_scaling=cost_scaling)
        png = map_png(np.asarray(grid.occupied), np.asarray(grid.unknown), costmap)
    _IMAGES.put(key, png)
    return png


def _not_found(map_id: str) -> MapNotFound:
    exc = MapNotFound(map_id, f"map_id: no stored map has map_id {map_id!r}")
    exc.field = "map_id"  # the path parameter, not a body field
    return exc


@router.get(
    "/v1/maps/{map_id}/image",
    tags=["maps"],
    summary="A stored map as a PNG (one pixel per cell, top row first)",
    description=(
        "nav2's grey levels: free 254, occupied 0, unknown 205 (8-bit grey). With `radius` "
        "(m) an RGB image that also shows the planner's inflation for that robot radius: "
        "lethal cells tinted red, the cost band out to `inflation_radius` orange, fading with "
        "the cost (`inflation_radius`, `cost_scaling`, `unknown_is_free` as in "
        "PlanRequest.options)."
    ),
    response_class=Response,
    responses={200: {"content": {"image/png": {"schema": {"type": "string",
                                                          "format": "binary"}}},
                     "description": "the map image"}},
)
async def map_image(
    map_id: Annotated[str, Path(min_length=1, max_length=200,
                                description="id from POST /v1/maps")],
    store: StoreDep,
    request: Request,
    radius: Annotated[float | None, Query(ge=0, le=1e3, description=(
        "m: show the inflation for this robot radius (null: the plain map)"))] = None,
    inflation_radius: Annotated[float | None, Query(ge=0, le=1e3, description=(
        "m, outer edge of the cost band (null: radius + 0.5 m); needs radius"))] = None,
    cost_scaling: Annotated[float, Query(gt=0, le=1e3, description="1/m, the band's decay")]
    = 3.0,
    unknown_is_free: Annotated[bool, Query(description="treat unknown cells as free")] = False,
) -> Response:
    if radius is None:
        if inflation_radius is not None:
            raise InvalidInput("inflation_radius: needs radius (the band lies beyond it)",
                               field="inflation_radius")
        etag = f'"{map_id}:plain"'
    else:
        query = f"{radius!r}|{inflation_radius!r}|{cost_scaling!r}|{unknown_is_free}"
        etag = f'"{map_id}:{hashlib.sha256(query.encode()).hexdigest()[:16]}"'
    try:
        if request.headers.get("if-none-match") == etag:
            await run_in_threadpool(store.info, map_id)  # still stored?
            return Response(status_code=304, headers={"ETag": etag})
        png = await run_in_threadpool(_render, store, map_id, radius, inflation_radius,
                                      cost_scaling, unknown_is_free)
    except MapNotFound:
        raise _not_found(map_id) from None
    return Response(png, media_type="image/png",
                    headers={"ETag": etag, "Cache-Control": "no-cache"})
