"""planner.maps: loaders on the real ROS and MovingAI maps, built image cases, conversions,
and every error path."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from trackplan.planner.errors import InvalidInput, MapError, MapTooLarge
from trackplan.planner.maps import DEFAULT_MAX_CELLS, OccupancyGrid, movingai_cell

ROS_MAPS = {
    # folder/yaml: (rows, cols, resolution, origin, header has '#' comment lines)
    "nav2_depot/depot.yaml": (307, 604, 0.05, (0.0, 0.0, 0.0), False),
    "nav2_warehouse/warehouse.yaml": (1674, 1006, 0.03, (-15.1, -25.0, 0.0), True),
    "aws_small_warehouse_002/map.yaml": (1504, 1536, 0.02, (-10.0, -20.24, 0.0), True),
}


def parse_pgm_p5(data: bytes) -> np.ndarray:
    """Independent oracle: a minimal P5 reader (tokens, '#' comments to end of line)."""
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < 4:
        if data[i : i + 1] == b"#":
            i = data.index(b"\n", i) + 1
        elif data[i : i + 1].isspace():
            i += 1
        else:
            j = i
            while not data[j : j + 1].isspace() and data[j : j + 1] != b"#":
                j += 1
            tokens.append(data[i:j])
            i = j
    assert tokens[0] == b"P5" and int(tokens[3]) == 255
    w, h = int(tokens[1]), int(tokens[2])
    i += 1  # the single whitespace byte after maxval
    return np.frombuffer(data[i : i + w * h], dtype=np.uint8).reshape(h, w)


def png_bytes(arr: np.ndarray, mode: str | None = None) -> bytes:
    buf = io.BytesIO()
    img = Image.fromarray(arr, mode=mode) if mode else Image.fromarray(arr)
    img.save(buf, format="PNG")
    return buf.getvalue()


def write_yaml(path: Path, **keys) -> Path:
    lines = []
    for k, v in keys.items():
        lines.append(f"{k}: {v}")
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------- ROS maps
@pytest.mark.parametrize("name", sorted(ROS_MAPS))
def test_ros_map_matches_nav2_formula_on_raw_pixels(shared_data, name):
    rows, cols, res, origin, has_comment = ROS_MAPS[name]
    path = shared_data / "rosmaps" / name
    grid = OccupancyGrid.from_ros_yaml(path)
    assert grid.shape == (rows, cols)
    assert grid.resolution == pytest.approx(res, abs=1e-12)
    assert grid.origin == pytest.approx(origin, abs=1e-12)
    doc = yaml.safe_load(path.read_text())
    data = (path.parent / doc["image"]).read_bytes()
    # The PGM comment lines the loader must skip (two of the three headers carry them).
    assert (b"\n#" in data[:200]) == has_comment
    raw = parse_pgm_p5(data)
    p = (255.0 - raw) / 255.0
    occ = p > doc["occupied_thresh"]
    free = p < doc["free_thresh"]
    # Image row 0 is the top: the grid's last row.
    np.testing.assert_array_equal(grid.occupied, occ[::-1])
    np.testing.assert_array_equal(grid.unknown, (~occ & ~free)[::-1])


def cell_at(grid: OccupancyGrid, x: float, y: float) -> tuple[int, int]:
    ((r, c),) = grid.world_to_cell([[x, y]])
    assert grid.in_bounds([[r, c]])[0]
    return int(r), int(c)


@pytest.mark.parametrize(
    "name, x, y, expect",
    [
        # Points picked by reading the images (pixel centres), state read off the pixel value.
        ("nav2_depot/depot.yaml", 20.625, 6.175, "occupied"),  # pixel (183, 412) = 0
        ("nav2_depot/depot.yaml", 9.125, 15.025, "free"),  # 254
        ("nav2_depot/depot.yaml", 17.875, 3.575, "free"),  # 205 grey, free_thresh 0.25
        ("nav2_depot/depot.yaml", 0.025, 15.325, "free"),  # top-left pixel, 205
        ("nav2_warehouse/warehouse.yaml", 9.695, 4.265, "occupied"),  # pixel (698, 826)
        ("nav2_warehouse/warehouse.yaml", -8.845, -22.375, "free"),  # 254
        ("nav2_warehouse/warehouse.yaml", -10.615, -19.765, "free"),  # 255
        ("nav2_warehouse/warehouse.yaml", -1.225, -20.635, "unknown"),  # 205, free_thresh 0.1
        ("aws_small_warehouse_002/map.yaml", -3.870, -3.510, "occupied"),  # pixel (667, 306)
        ("aws_small_warehouse_002/map.yaml", 5.250, -7.270, "free"),  # 254
        ("aws_small_warehouse_002/map.yaml", -5.850, 1.290, "unknown"),  # 205, free 0.196
        ("aws_small_warehouse_002/map.yaml", -9.99, -20.23, "unknown"),  # lower-left corner
    ],
)
def test_ros_map_known_points(shared_data, name, x, y, expect):
    grid = OccupancyGrid.from_ros_yaml(shared_data / "rosmaps" / name)
    r, c = cell_at(grid, x, y)
    state = "occupied" if grid.occupied[r, c] else "unknown" if grid.unknown[r, c] else "free"
    assert state == expect
    assert grid.blocked()[r, c] == (expect != "free")
    assert grid.blocked(unknown_is_free=True)[r, c] == (expect == "occupied")


# The project's own ROS map (tests/data/rosmaps, made by tests/data/generate.py): 80 x 40
# pixels at 0.05 m, origin (-1.0, -0.5); a grey patch (205) that free_thresh 0.25 reads as free
# and 0.196 as unknown.
@pytest.mark.parametrize("name", ["corridor.yaml", "corridor_unknown.yaml"])
def test_projects_ros_map_matches_nav2_formula_on_raw_pixels(project_data, name):
    path = project_data / "rosmaps" / name
    grid = OccupancyGrid.from_ros_yaml(path)
    assert grid.shape == (40, 80)
    assert grid.resolution == pytest.approx(0.05, abs=1e-12)
    assert grid.origin == pytest.approx((-1.0, -0.5, 0.0), abs=1e-12)
    doc = yaml.safe_load(path.read_text())
    data = (path.parent / doc["image"]).read_bytes()
    assert b"\n#" in data[:200]  # a comment line the loader must skip
    raw = parse_pgm_p5(data)
    assert set(np.unique(raw)) == {0, 205, 254}
    p = (255.0 - raw) / 255.0
    occ = p > doc["occupied_thresh"]
    free = p < doc["free_thresh"]
    np.testing.assert_array_equal(grid.occupied, occ[::-1])
    np.testing.assert_array_equal(grid.unknown, (~occ & ~free)[::-1])
    assert grid.unknown.any() == (name == "corridor_unknown.yaml")


@pytest.mark.parametrize(
    "name, x, y, expect",
    [
        # world (x, y) of pixel (row, col) = (-1.0 + 0.05 (col + 0.5), -0.5 + 0.05 (39.5 - row))
        ("corridor.yaml", -0.975, -0.475, "occupied"),  # pixel (39, 0), lower-left corner
        ("corridor.yaml", 1.025, 0.025, "occupied"),  # (29, 40), the splitting wall
        ("corridor.yaml", 1.025, 1.275, "free"),  # (4, 40), the gap above the wall
        ("corridor.yaml", 0.375, 0.025, "free"),  # (29, 27), open floor
        ("corridor.yaml", 1.875, -0.175, "free"),  # (33, 57), grey, free_thresh 0.25
        ("corridor_unknown.yaml", 1.875, -0.175, "unknown"),  # the same, free_thresh 0.196
        ("corridor.yaml", -0.175, 0.425, "occupied"),  # (21, 16), the pillar
    ],
)
def test_projects_ros_map_known_points(project_data, name, x, y, expect):
    grid = OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / name)
    r, c = cell_at(grid, x, y)
    state = "occupied" if grid.occupied[r, c] else "unknown" if grid.unknown[r, c] else "free"
    assert state == expect
    assert grid.blocked()[r, c] == (expect != "free")
    assert grid.blocked(unknown_is_free=True)[r, c] == (expect == "occupied")


def test_projects_ros_map_corner_cell_is_lower_left(project_data):
    grid = OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / "corridor.yaml")
    np.testing.assert_allclose(grid.cell_to_world([[0, 0]])[0], [-0.975, -0.475], atol=1e-12)
    np.testing.assert_allclose(
        grid.cell_to_world([[39, 79]])[0], [-1.0 + 4.0 - 0.025, -0.5 + 2.0 - 0.025], atol=1e-9
    )


def test_ros_map_corner_cell_is_lower_left(shared_data):
    grid = OccupancyGrid.from_ros_yaml(shared_data / "rosmaps" / "nav2_warehouse/warehouse.yaml")
    centre = grid.cell_to_world([[0, 0]])[0]
    np.testing.assert_allclose(centre, [-15.1 + 0.015, -25.0 + 0.015], atol=1e-12)
    top_right = grid.cell_to_world([[grid.rows - 1, grid.cols - 1]])[0]
    np.testing.assert_allclose(
        top_right, [-15.1 + 0.03 * 1006 - 0.015, -25.0 + 0.03 * 1674 - 0.015], atol=1e-9
    )


# ------------------------------------------------------------- built images
def test_image_rows_are_flipped_once():
    img = np.full((3, 2), 254, np.uint8)
    img[0, 1] = 0  # top-right pixel
    grid = OccupancyGrid.from_image(png_bytes(img), resolution=1.0)
    expected = np.zeros((3, 2), bool)
    expected[2, 1] = True  # highest row index = highest y
    np.testing.assert_array_equal(grid.occupied, expected)
    ((r, c),) = grid.world_to_cell([[1.5, 2.5]])
    assert grid.occupied[r, c]


def trinary_oracle(values, negate, occ_t, free_t):
    """nav2 trinary on single grey values, written out scalar by scalar."""
    out = []
    for v in values:
        p = v / 255.0 if negate else (255.0 - v) / 255.0
        out.append("occupied" if p > occ_t else "free" if p < free_t else "unknown")
    return out


def states(grid: OccupancyGrid) -> list[str]:
    occ, unk = grid.occupied[0], grid.unknown[0]
    return ["occupied" if o else "unknown" if u else "free" for o, u in zip(occ, unk, strict=True)]


VALUES = [0, 1, 50, 89, 90, 100, 128, 165, 166, 204, 205, 206, 230, 254, 255]


@pytest.mark.parametrize("negate", [False, True])
@pytest.mark.parametrize("thresholds", [(0.65, 0.196), (0.65, 0.25), (0.9, 0.1), (0.5, 0.5)])
def test_trinary_negate_matches_oracle(negate, thresholds):
    occ_t, free_t = thresholds
    img = np.array([VALUES], np.uint8)
    grid = OccupancyGrid.from_image(
        png_bytes(img), 0.1, negate=negate, occupied_thresh=occ_t, free_thresh=free_t
    )
    assert states(grid) == trinary_oracle(VALUES, negate, occ_t, free_t)


def test_negate_inverts_black_and_white():
    img = np.array([[0, 255]], np.uint8)
    plain = OccupancyGrid.from_image(png_bytes(img), 1.0)
    neg = OccupancyGrid.from_image(png_bytes(img), 1.0, negate=True)
    assert states(plain) == ["occupied", "free"]
    assert states(neg) == ["free", "occupied"]


def test_scale_mode_alpha_is_unknown_and_greys_are_free():
    grey = np.array([[0, 30, 128, 200, 254, 0, 254]], np.uint8)
    alpha = np.array([[255, 255, 255, 255, 255, 0, 30]], np.uint8)
    data = png_bytes(np.dstack([grey, alpha]), "LA")
    grid = OccupancyGrid.from_image(data, 0.05, mode="scale")
    # p = 1, 0.88, 0.498, 0.216, 0.004; then two translucent pixels.
    assert states(grid) == ["occupied", "occupied", "free", "free", "free", "unknown", "unknown"]
    # The same image in trinary mode: in-between greys are unknown, and alpha is averaged in
    # as a fourth channel, so a fully transparent black pixel (0,0,0,0) reads as p = 1.
    tri = OccupancyGrid.from_image(data, 0.05)
    p = 1 - (3 * grey[0].astype(float) + alpha[0]) / (4 * 255)
    expect = ["occupied" if q > 0.65 else "free" if q < 0.196 else "unknown" for q in p]
    assert expect[5] == "occupied" and expect[6] == "unknown"
    assert states(tri) == expect


def test_scale_mode_without_alpha():
    img = np.array([VALUES], np.uint8)
    grid = OccupancyGrid.from_image(png_bytes(img), 0.05, mode="scale")
    expect = ["occupied" if (255 - v) / 255 > 0.65 else "free" for v in VALUES]
    assert states(grid) == expect


def test_raw_mode_is_an_occupancy_percentage():
    values = [0, 50, 65, 66, 99, 100, 101, 205, 255]
    img = np.array([values], np.uint8)
    grid = OccupancyGrid.from_image(png_bytes(img), 0.05, mode="raw")
    expect = ["unknown" if v > 100 else "occupied" if v / 100 > 0.65 else "free" for v in values]
    assert states(grid) == expect
    # nav2 ignores negate in raw mode.
    neg = OccupancyGrid.from_image(png_bytes(img), 0.05, mode="raw", negate=True)
    assert states(neg) == expect


def test_rgb_channels_are_averaged():
    rgb = np.array([[[255, 0, 0], [0, 0, 0], [254, 254, 254], [120, 60, 0]]], np.uint8)
    grid = OccupancyGrid.from_image(png_bytes(rgb), 1.0)
    mean = rgb.astype(float).mean(axis=2)[0]
    assert states(grid) == trinary_oracle(mean, False, 0.65, 0.196)


def test_sixteen_bit_png():
    img = np.array([[0, 30000, 50000, 65535]], np.uint16)
    grid = OccupancyGrid.from_image(png_bytes(img), 1.0)
    p = 1 - img[0] / 65535
    expect = ["occupied" if q > 0.65 else "free" if q < 0.196 else "unknown" for q in p]
    assert states(grid) == expect


def test_palette_png():
    img = Image.fromarray(np.array([[0, 1, 2]], np.uint8), mode="P")
    img.putpalette([0, 0, 0, 205, 205, 205, 254, 254, 254] + [0] * (256 * 3 - 9))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    grid = OccupancyGrid.from_image(buf.getvalue(), 1.0)
    assert states(grid) == ["occupied", "unknown", "free"]


def test_yaml_with_png_and_p2_pgm(tmp_path):
    img = np.array([[0, 205, 254], [254, 254, 0]], np.uint8)
    (tmp_path / "m.png").write_bytes(png_bytes(img))
    # An ASCII P2 PGM with comment lines in the header and between pixel rows.
    (tmp_path / "m2.pgm").write_text(
        "P2\n# a comment\n3 2\n# another one\n255\n0 205 254\n# mid-data\n254 254 0\n"
    )
    common = dict(
        resolution=0.5, origin="[1.0, -2.0, 0.0]", negate=0, occupied_thresh=0.65, free_thresh=0.196
    )
    for image in ("m.png", "m2.pgm"):
        grid = OccupancyGrid.from_ros_yaml(
            write_yaml(tmp_path / f"{image}.yaml", image=image, **common)
        )
        np.testing.assert_array_equal(grid.occupied, (img == 0)[::-1])
        np.testing.assert_array_equal(grid.unknown, (img == 205)[::-1])
        assert grid.origin == (1.0, -2.0, 0.0)
        assert grid.resolution == 0.5


def test_yaml_image_path_relative_to_yaml_and_absolute(tmp_path, monkeypatch):
    sub = tmp_path / "maps"
    sub.mkdir()
    (sub / "m.png").write_bytes(png_bytes(np.array([[0, 254]], np.uint8)))
    y = write_yaml(sub / "m.yaml", image="m.png", resolution=1, origin="[0, 0, 0]")
    monkeypatch.chdir(tmp_path)  # the image is NOT in the working directory
    assert states(OccupancyGrid.from_ros_yaml(y)) == ["occupied", "free"]
    y2 = write_yaml(
        tmp_path / "abs.yaml",
        image=str(sub / "m.png"),
        resolution=1,
        origin="[0, 0, 0]",
        mode="trinary",
        negate="true",
    )
    assert states(OccupancyGrid.from_ros_yaml(y2)) == ["free", "occupied"]


def test_yaml_yaw_is_kept(tmp_path):
    (tmp_path / "m.png").write_bytes(png_bytes(np.array([[254, 254]], np.uint8)))
    y = write_yaml(tmp_path / "m.yaml", image="m.png", resolution=0.1, origin="[1, 2, 0.5]")
    assert OccupancyGrid.from_ros_yaml(y).origin == (1.0, 2.0, 0.5)


# ---------------------------------------------------------------- from_rows
def test_from_rows_top_row_first():
    grid = OccupancyGrid.from_rows(["..@#", "?.OT", "...."], 0.25, (1.0, 2.0, 0.0))
    assert grid.shape == (3, 4)
    np.testing.assert_array_equal(grid.occupied, [[0, 0, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1]])
    np.testing.assert_array_equal(grid.unknown, [[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]])
    # "@" is in the top row, third column: x = 1 + 2.5 * 0.25, y = 2 + 2.5 * 0.25.
    ((r, c),) = grid.world_to_cell([[1.0 + 2.5 * 0.25, 2.0 + 2.5 * 0.25]])
    assert (r, c) == (2, 2) and grid.occupied[r, c]


# -------------------------------------------------------------- from_movingai
MOVINGAI = {
    "random-32-32-10": (32, 32),
    "maze-32-32-2": (32, 32),
    "room-64-64-8": (64, 64),
    "warehouse-10-20-10-2-1": (63, 161),
    "den312d": (81, 65),
    "lak303d": (194, 194),
    "Berlin_1_256": (256, 256),
    "brc202d": (481, 530),
}


@pytest.mark.parametrize("name", sorted(MOVINGAI))
def test_movingai_maps(shared_data, name):
    path = shared_data / "movingai" / f"{name}.map"
    grid = OccupancyGrid.from_movingai(path)
    assert grid.shape == MOVINGAI[name]
    assert grid.resolution == 1.0 and not grid.unknown.any()
    lines = path.read_text().splitlines()
    body = lines[lines.index("map") + 1 :][: grid.rows]
    chars = np.array([list(line) for line in body])
    np.testing.assert_array_equal(grid.occupied, np.isin(chars, list("@OTW"))[::-1])
    # A known blocked char: the first one in the file, addressed the way scenarios do.
    y, x = map(int, np.argwhere(np.isin(chars, list("@OTW")))[0])
    r, c = movingai_cell(x, y, grid.rows)
    assert grid.occupied[r, c]


def test_projects_movingai_map(project_data):
    """tests/data's map holds every MovingAI character; its scenario's ends are free."""
    base = project_data / "movingai" / "tiny-32-24"
    grid = OccupancyGrid.from_movingai(base.with_suffix(".map"))
    assert grid.shape == (24, 32) and grid.resolution == 1.0 and not grid.unknown.any()
    lines = base.with_suffix(".map").read_text().splitlines()
    chars = np.array([list(line) for line in lines[4:]])
    assert set(np.unique(chars)) == set(".GS@OTW")
    np.testing.assert_array_equal(grid.occupied, np.isin(chars, list("@OTW"))[::-1])
    rows = base.with_name("tiny-32-24-random-1.scen").read_text().splitlines()[1:]
    for line in rows:
        f = line.split("\t")
        for x, y in ((f[4], f[5]), (f[6], f[7])):
            r, c = movingai_cell(int(x), int(y), grid.rows)
            assert not grid.occupied[r, c]


def test_movingai_scenario_points_are_free(shared_data):
    base = shared_data / "movingai" / "den312d"
    grid = OccupancyGrid.from_movingai(base.with_suffix(".map"))
    rows = base.with_name("den312d-random-1.scen").read_text().splitlines()[1:]
    for line in rows[::50]:
        f = line.split("\t")
        for x, y in ((f[4], f[5]), (f[6], f[7])):
            r, c = movingai_cell(int(x), int(y), grid.rows)
            assert not grid.occupied[r, c]


def test_movingai_swamp_and_tree_chars(tmp_path):
    p = tmp_path / "t.map"
    p.write_text("type octile\nheight 2\nwidth 4\nmap\n.GST\n@OW.\n")
    grid = OccupancyGrid.from_movingai(p, resolution=0.5)
    np.testing.assert_array_equal(grid.occupied, [[1, 1, 1, 0], [0, 0, 0, 1]])
    assert movingai_cell(3, 0, 2) == (1, 3)


# ------------------------------------------------------------- conversions
poses = st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-math.pi, math.pi))


@settings(max_examples=60, deadline=None)
@given(
    origin=poses,
    res=st.floats(0.01, 2.0),
    cells=st.lists(st.tuples(st.integers(-5, 300), st.integers(-5, 300)), min_size=1, max_size=20),
)
def test_cell_world_round_trip(origin, res, cells):
    grid = OccupancyGrid(np.zeros((10, 20), bool), res, origin)
    rc = np.array(cells)
    xy = grid.cell_to_world(rc)
    np.testing.assert_array_equal(grid.world_to_cell(xy), rc)
    # Independent geometry: the centre sits at origin + R(yaw) [(c + 1/2) res, (r + 1/2) res].
    ox, oy, yaw = origin
    u, v = (rc[:, 1] + 0.5) * res, (rc[:, 0] + 0.5) * res
    np.testing.assert_allclose(xy[:, 0], ox + math.cos(yaw) * u - math.sin(yaw) * v, atol=1e-9)
    np.testing.assert_allclose(xy[:, 1], oy + math.sin(yaw) * u + math.cos(yaw) * v, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    origin=poses,
    res=st.floats(0.01, 2.0),
    pts=st.lists(st.tuples(st.floats(-150, 150), st.floats(-150, 150)), min_size=1, max_size=20),
)
def test_world_point_lies_in_its_cell(origin, res, pts):
    grid = OccupancyGrid(np.zeros((4, 4), bool), res, origin)
    xy = np.array(pts)
    cells = grid.world_to_cell(xy)
    assert cells.dtype == np.int64 and cells.shape == xy.shape
    centres = grid.cell_to_world(cells)
    # The point is within half a cell of its cell's centre along each grid axis.
    ox, oy, yaw = origin
    d = xy - centres
    along = d[:, 0] * math.cos(yaw) + d[:, 1] * math.sin(yaw)
    across = -d[:, 0] * math.sin(yaw) + d[:, 1] * math.cos(yaw)
    assert np.all(np.abs(along) <= 0.5 * res * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(across) <= 0.5 * res * (1 + 1e-9) + 1e-9)


def test_yaw_quarter_turn_maps_columns_to_y():
    grid = OccupancyGrid(np.zeros((2, 3), bool), 1.0, (10.0, 0.0, math.pi / 2))
    # Columns run along +y, rows along -x.
    np.testing.assert_allclose(grid.cell_to_world([[0, 2]]), [[9.5, 2.5]], atol=1e-12)
    np.testing.assert_array_equal(grid.world_to_cell([[9.5, 2.5], [8.2, 0.1]]), [[0, 2], [1, 0]])


def test_in_bounds():
    grid = OccupancyGrid(np.zeros((2, 3), bool), 1.0)
    cells = np.array([[0, 0], [1, 2], [2, 0], [0, 3], [-1, 0], [0, -1]])
    np.testing.assert_array_equal(grid.in_bounds(cells), [1, 1, 0, 0, 0, 0])


def test_content_hash_tracks_every_field():
    occ = np.zeros((3, 4), bool)
    occ[1, 2] = True
    base = OccupancyGrid(occ, 0.05, (0.0, 0.0, 0.0))
    same = OccupancyGrid(occ.copy(), 0.05, (-0.0, 0.0, 0.0))
    assert base.content_hash() == same.content_hash()
    assert len(base.content_hash()) == 64
    flipped = occ.copy()
    flipped[0, 0] = True
    unknown = np.zeros((3, 4), bool)
    unknown[2, 3] = True
    variants = [
        OccupancyGrid(flipped, 0.05),
        OccupancyGrid(occ, 0.050000001),
        OccupancyGrid(occ, 0.05, (0.0, 0.0, 1e-9)),
        OccupancyGrid(occ, 0.05, (0.0, 1.0, 0.0)),
        OccupancyGrid(occ, 0.05, unknown=unknown),
        OccupancyGrid(occ.reshape(4, 3), 0.05),
    ]
    hashes = {v.content_hash() for v in variants} | {base.content_hash()}
    assert len(hashes) == len(variants) + 1


def test_arrays_are_read_only_and_int_masks_accepted():
    src = np.array([[0, 1], [1, 0]], np.uint8)
    grid = OccupancyGrid(src, 1.0)
    assert grid.occupied.dtype == bool and grid.unknown.dtype == bool
    with pytest.raises(ValueError):
        grid.occupied[0, 0] = True
    blocked = grid.blocked()
    blocked[0, 0] = True  # a fresh array, the grid is untouched
    assert not grid.occupied[0, 0]


# -------------------------------------------------------------------- errors
def raises(exc, *needles):
    """pytest.raises whose message must contain every needle."""

    class _Ctx:
        def __enter__(self):
            self.ctx = pytest.raises(exc)
            self.info = self.ctx.__enter__()
            return self.info

        def __exit__(self, *a):
            suppressed = self.ctx.__exit__(*a)
            msg = str(self.info.value)
            for n in needles:
                assert n in msg, f"{n!r} not in {msg!r}"
            return suppressed

    return _Ctx()


def test_ragged_rows_named():
    with raises(MapError, "row 2", "has 3 cells", "row 0 has 4") as info:
        OccupancyGrid.from_rows(["....", "....", "...", "...."], 1.0)
    assert info.value.field == "map.rows[2]"


def test_unknown_char_named():
    with raises(MapError, "row 1", "column 2", "'x'"):
        OccupancyGrid.from_rows(["....", "..x."], 1.0)
    with raises(MapError, "row 0", "column 1", "'é'"):
        OccupancyGrid.from_rows([".é"], 1.0)


@pytest.mark.parametrize("res", [0, -0.05, float("nan"), float("inf"), "abc"])
def test_bad_resolution_named(res):
    with raises(MapError, "resolution", repr(res)):
        OccupancyGrid.from_rows(["."], res)
    with raises(MapError, "resolution"):
        OccupancyGrid(np.zeros((1, 1), bool), res)
    with raises(MapError, "resolution"):
        OccupancyGrid.from_image(png_bytes(np.zeros((1, 1), np.uint8)), res)


def test_bad_resolution_in_yaml(tmp_path):
    (tmp_path / "m.png").write_bytes(png_bytes(np.zeros((1, 1), np.uint8)))
    y = write_yaml(tmp_path / "m.yaml", image="m.png", resolution=-1, origin="[0, 0, 0]")
    with raises(MapError, "resolution", "-1"):
        OccupancyGrid.from_ros_yaml(y)


def test_empty_and_non_string_rows():
    with raises(MapError, "empty"):
        OccupancyGrid.from_rows([], 1.0)
    with raises(MapError, "row 0", "empty"):
        OccupancyGrid.from_rows([""], 1.0)
    with raises(MapError, "row 1", "int"):
        OccupancyGrid.from_rows([".", 3], 1.0)
    with raises(MapError, "list of strings"):
        OccupancyGrid.from_rows("....", 1.0)


def test_bad_origin_and_arrays():
    with raises(MapError, "origin", "3 entries"):
        OccupancyGrid(np.zeros((1, 1), bool), 1.0, (0.0, 0.0))
    with raises(MapError, "origin", "finite"):
        OccupancyGrid(np.zeros((1, 1), bool), 1.0, (0.0, float("nan"), 0.0))
    with raises(MapError, "occupied", "2-D"):
        OccupancyGrid(np.zeros(3, bool), 1.0)
    with raises(MapError, "occupied", "empty"):
        OccupancyGrid(np.zeros((0, 3), bool), 1.0)
    with raises(MapError, "occupied", "float"):
        OccupancyGrid(np.zeros((2, 2)), 1.0)
    with raises(MapError, "occupied", "0 and 1"):
        OccupancyGrid(np.full((2, 2), 2), 1.0)
    with raises(MapError, "unknown", "(2, 3)", "(2, 2)"):
        OccupancyGrid(np.zeros((2, 2), bool), 1.0, unknown=np.zeros((2, 3), bool))


def test_non_finite_world_point():
    grid = OccupancyGrid(np.zeros((1, 1), bool), 1.0)
    with raises(InvalidInput, "non-finite"):
        grid.world_to_cell([[0.0, float("nan")]])
    with raises(InvalidInput, "shape"):
        grid.world_to_cell(np.zeros((2, 3)))


def test_missing_image_named(tmp_path):
    y = write_yaml(tmp_path / "m.yaml", image="nothere.pgm", resolution=0.05, origin="[0,0,0]")
    with raises(MapError, str(tmp_path / "nothere.pgm")) as info:
        OccupancyGrid.from_ros_yaml(y)
    assert info.value.field == "image"


def test_unreadable_image_named(tmp_path):
    (tmp_path / "bad.pgm").write_bytes(b"this is not an image at all")
    y = write_yaml(tmp_path / "m.yaml", image="bad.pgm", resolution=0.05, origin="[0,0,0]")
    with raises(MapError, str(tmp_path / "bad.pgm"), "cannot read"):
        OccupancyGrid.from_ros_yaml(y)
    with raises(MapError, "the map image", "cannot read"):
        OccupancyGrid.from_image(b"\x89PNG garbage", 1.0)
    # A valid header with the pixel data cut short.
    (tmp_path / "short.pgm").write_bytes(b"P5\n10 10\n255\n" + bytes(20))
    y = write_yaml(tmp_path / "s.yaml", image="short.pgm", resolution=0.05, origin="[0,0,0]")
    with raises(MapError, str(tmp_path / "short.pgm")):
        OccupancyGrid.from_ros_yaml(y)


def test_missing_yaml_file_named(tmp_path):
    with raises(MapError, str(tmp_path / "none.yaml")):
        OccupancyGrid.from_ros_yaml(tmp_path / "none.yaml")


@pytest.mark.parametrize("key", ["image", "resolution", "origin"])
def test_missing_yaml_key_named(tmp_path, key):
    keys = dict(image="m.png", resolution=0.05, origin="[0, 0, 0]")
    del keys[key]
    y = write_yaml(tmp_path / "m.yaml", **keys)
    with raises(MapError, f"'{key}'", "missing") as info:
        OccupancyGrid.from_ros_yaml(y)
    assert info.value.field == key


def test_bad_yaml_documents(tmp_path):
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with raises(MapError, "mapping"):
        OccupancyGrid.from_ros_yaml(tmp_path / "list.yaml")
    (tmp_path / "syntax.yaml").write_text("image: [unclosed\n")
    with raises(MapError, "not valid YAML", "syntax.yaml"):
        OccupancyGrid.from_ros_yaml(tmp_path / "syntax.yaml")
    (tmp_path / "m.png").write_bytes(png_bytes(np.zeros((1, 1), np.uint8)))
    y = write_yaml(tmp_path / "o.yaml", image="m.png", resolution=1, origin="[0, 0]")
    with raises(MapError, "origin", "[x, y, yaw]"):
        OccupancyGrid.from_ros_yaml(y)
    y = write_yaml(tmp_path / "n.yaml", image="m.png", resolution=1, origin="[0, 0, 0]", negate=2)
    with raises(MapError, "negate", "2"):
        OccupancyGrid.from_ros_yaml(y)


def test_unsupported_mode_named(tmp_path):
    (tmp_path / "m.png").write_bytes(png_bytes(np.zeros((1, 1), np.uint8)))
    y = write_yaml(
        tmp_path / "m.yaml", image="m.png", resolution=1, origin="[0, 0, 0]", mode="fuzzy"
    )
    with raises(MapError, "'fuzzy'", "trinary") as info:
        OccupancyGrid.from_ros_yaml(y)
    assert info.value.field == "mode"


@pytest.mark.parametrize(
    "occ, free, needle",
    [
        (1.5, 0.1, "occupied_thresh"),
        (0.65, -0.1, "free_thresh"),
        (0.3, 0.6, "must not exceed"),
        ("x", 0.1, "occupied_thresh"),
        (0.65, float("nan"), "free_thresh"),
    ],
)
def test_bad_thresholds_named(occ, free, needle):
    with raises(MapError, needle):
        OccupancyGrid.from_image(
            png_bytes(np.zeros((1, 1), np.uint8)), 1.0, occupied_thresh=occ, free_thresh=free
        )


def test_too_large_before_decoding():
    # A header claiming 100000 x 100000 pixels with no data: the limit must fire before any
    # decode (a decode would fail as truncated, or allocate 10 GB).
    header = b"P5\n100000 100000\n255\n"
    with raises(MapTooLarge, "100000 x 100000", "10,000,000,000", "25,000,000") as info:
        OccupancyGrid.from_image(header, 1.0)
    assert info.value.cells == 10**10 and info.value.limit == DEFAULT_MAX_CELLS


def test_too_large_configurable(tmp_path):
    with raises(MapTooLarge, "3 x 4", "12", "limit of 10"):
        OccupancyGrid.from_rows(["...."] * 3, 1.0, max_cells=10)
    assert OccupancyGrid.from_rows(["...."] * 3, 1.0, max_cells=12).shape == (3, 4)
    p = tmp_path / "big.map"
    p.write_text("type octile\nheight 5000\nwidth 6000\nmap\n")
    with raises(MapTooLarge, "5000 x 6000", str(p)):
        OccupancyGrid.from_movingai(p)
    (tmp_path / "m.png").write_bytes(png_bytes(np.zeros((4, 5), np.uint8)))
    y = write_yaml(tmp_path / "m.yaml", image="m.png", resolution=1, origin="[0, 0, 0]")
    with raises(MapTooLarge, "4 x 5"):
        OccupancyGrid.from_ros_yaml(y, max_cells=19)


def test_movingai_errors_named(tmp_path):
    p = tmp_path / "a.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n..\n")
    with raises(MapError, "row 1", "has 2 cells", "width is 3"):
        OccupancyGrid.from_movingai(p)
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n")
    with raises(MapError, "row 1", "column 1", "'x'"):
        OccupancyGrid.from_movingai(p)
    p.write_text("type octile\nheight 3\nwidth 3\nmap\n...\n...\n")
    with raises(MapError, "height 3", "2 map rows"):
        OccupancyGrid.from_movingai(p)
    p.write_text("type octile\nwidth 3\nmap\n...\n")
    with raises(MapError, "'height'"):
        OccupancyGrid.from_movingai(p)
    p.write_text("type octile\nheight two\nwidth 3\nmap\n...\n")
    with raises(MapError, "height", "'two'"):
        OccupancyGrid.from_movingai(p)
    p.write_text("type octile\nheight 1\nwidth 3\n...\n")
    with raises(MapError, "'map' line"):
        OccupancyGrid.from_movingai(p)
    with raises(MapError, str(tmp_path / "missing.map")):
        OccupancyGrid.from_movingai(tmp_path / "missing.map")


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 8).flatmap(
        lambda w: st.lists(
            st.text(alphabet=".@#OT?", min_size=w, max_size=w), min_size=1, max_size=8
        )
    )
)
def test_from_rows_matches_per_char_oracle(rows):
    grid = OccupancyGrid.from_rows(rows, 0.1)
    for i, row in enumerate(rows):
        r = len(rows) - 1 - i  # text row i from the top
        for c, ch in enumerate(row):
            assert grid.occupied[r, c] == (ch in "@#OT")
            assert grid.unknown[r, c] == (ch == "?")
