"""The viewer's routes in-process: ``GET /`` -> ``/viewer``, the page and its files (all from
this package, nothing from another host), and ``GET /v1/maps/{map_id}/image`` (docs/api.md,
Viewer). The page itself is driven in a real browser by tests/app/test_viewer.py."""

from __future__ import annotations

import fnmatch
import importlib.resources
import io
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from trackplan.app.main import create_app
from trackplan.app.routes.viewer import VIEWER_DIR
from trackplan.app.settings import Settings
from trackplan.planner.costmap import inflate_grid
from trackplan.planner.maps import OccupancyGrid

REPO = Path(__file__).resolve().parents[2]
ROWS = ["..........", "..@@......", "..@@...??.", ".........."]  # top row first


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    db = tmp_path_factory.mktemp("viewer") / "maps.db"
    settings = Settings(db=str(db), workers=1, warmup=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="module")
def map_id(client: TestClient) -> str:
    r = client.post("/v1/maps", json={"resolution": 0.1, "origin": {"x": -1.0, "y": 2.0,
                                                                     "yaw": 0.0},
                                      "rows": ROWS, "name": "viewer-test"})
    assert r.status_code == 201, r.text
    return r.json()["map_id"]


def png(response) -> Image.Image:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    return Image.open(io.BytesIO(response.content))


def test_root_redirects_relatively_to_the_viewer(client: TestClient) -> None:
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "viewer"
    assert client.get("/").url.path == "/viewer"


def test_the_page_and_its_files_come_from_this_service(client: TestClient) -> None:
    r = client.get("/viewer")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    html = r.text
    refs = re.findall(r"(?:src|href)=\"([^\"]+)\"", html)
    assert {"viewer/assets/viewer.js", "viewer/assets/viewer.css", "data:,"} <= set(refs)
    for ref in refs:
        if ref.startswith("data:"):
            continue
        asset = client.get("/" + ref)  # relative to /viewer, i.e. to the root
        assert asset.status_code == 200 and len(asset.content) > 1000, ref
    for name in ("index.html", "viewer.js", "viewer.css"):
        text = (VIEWER_DIR / name).read_text(encoding="utf-8")
        assert not re.search(r"https?://|url\(\s*['\"]?//", text), name  # no other host
    assert client.get("/viewer/assets/../main.py").status_code == 404
    assert client.get("/viewer/assets/index.html").status_code == 404  # only the listed files
    # The page's files are revalidated (an upgrade is never shadowed by a stale cache).
    etag = r.headers["etag"]
    assert client.get("/viewer", headers={"if-none-match": etag}).status_code == 304


def test_the_viewer_files_ship_as_package_data() -> None:
    """pyproject's package-data covers every file of app/viewer/, and the installed package
    has them (the wheel's contents are checked in tests/test_distribution.py)."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = pyproject["tool"]["setuptools"]["package-data"]["trackplan.app"]
    files = sorted(p.name for p in (REPO / "app" / "viewer").iterdir())
    assert files == ["index.html", "viewer.css", "viewer.js"]
    for name in files:
        assert any(fnmatch.fnmatch(f"viewer/{name}", p) for p in patterns), name
        installed = importlib.resources.files("trackplan.app") / "viewer" / name
        assert installed.is_file(), name


def test_map_image_is_one_grey_pixel_per_cell_top_row_first(client: TestClient,
                                                             map_id: str) -> None:
    image = png(client.get(f"/v1/maps/{map_id}/image"))
    assert image.mode == "L" and image.size == (10, 4)
    grey = {".": 254, "@": 0, "?": 205}
    expected = np.array([[grey[ch] for ch in row] for row in ROWS], dtype=np.uint8)
    assert np.array_equal(np.asarray(image), expected)


def test_map_image_with_a_radius_tints_the_planners_own_inflation(client: TestClient,
                                                                   map_id: str) -> None:
    radius = 0.1
    r = client.get(f"/v1/maps/{map_id}/image", params={"radius": radius})
    image = np.asarray(png(r).convert("RGB"))
    assert image.shape == (4, 10, 3)
    costmap = inflate_grid(OccupancyGrid.from_rows(ROWS, resolution=0.1,
                                                   origin=(-1.0, 2.0, 0.0)), radius)
    lethal = costmap.lethal[::-1]
    occupied = np.array([[ch == "@" for ch in row] for row in ROWS])
    unknown = np.array([[ch == "?" for ch in row] for row in ROWS])
    tinted = lethal & ~occupied & ~unknown
    assert tinted.any()
    assert (image[tinted] == (232, 96, 96)).all()  # lethal: red
    assert (image[occupied] == 0).all()
    band = (costmap.cost[::-1] > 0)
    if band.any():  # the band is orange-ish: red above blue
        assert (image[band][:, 0] > image[band][:, 2]).all()
    assert r.headers["etag"] != client.get(f"/v1/maps/{map_id}/image").headers["etag"]


def test_map_image_problems(client: TestClient, map_id: str) -> None:
    r = client.get("/v1/maps/not-a-map/image")
    assert r.status_code == 404
    body = r.json()
    assert body["type"].endswith("/map-not-found") and body["field"] == "map_id"
    for params, field in (({"radius": -1}, "radius"), ({"radius": "wide"}, "radius"),
                          ({"inflation_radius": 1.0}, "inflation_radius"),
                          ({"radius": 0.5, "inflation_radius": 0.1}, "inflation_radius"),
                          ({"radius": 0.1, "cost_scaling": 0}, "cost_scaling")):
        r = client.get(f"/v1/maps/{map_id}/image", params=params)
        assert r.status_code == 422, (params, r.text)
        assert r.json()["type"].endswith("/invalid-request")
        assert field in r.json()["field"], (params, r.json())


def test_map_image_is_revalidated_by_etag(client: TestClient, map_id: str) -> None:
    r = client.get(f"/v1/maps/{map_id}/image", params={"radius": 0.1})
    again = client.get(f"/v1/maps/{map_id}/image", params={"radius": 0.1},
                       headers={"if-none-match": r.headers["etag"]})
    assert again.status_code == 304 and again.content == b""


def test_openapi_documents_the_image_not_the_page(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    image = paths["/v1/maps/{map_id}/image"]["get"]
    assert "image/png" in image["responses"]["200"]["content"]
    assert {p["name"] for p in image["parameters"]} >= {"map_id", "radius", "inflation_radius"}
    assert "/viewer" not in paths and "/" not in paths
