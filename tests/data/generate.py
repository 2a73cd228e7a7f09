"""Writes the project's own test maps in this folder (run: ``python tests/data/generate.py``).

The files are committed; this script documents how they were made and remakes them exactly
(fixed seeds, no network). Nothing here imports trackplan: the stored optimal lengths come from
an independent oracle, scipy's Dijkstra on the 8-connected graph without corner cutting.

- ``rosmaps/corridor.pgm`` with ``corridor.yaml`` and ``corridor_unknown.yaml``: a 4 m x 2 m
  room in ROS map_server format (P5 PGM with a ``#`` comment line, 0 occupied, 254 free,
  205 unknown), 0.05 m cells, origin (-1.0, -0.5, 0). A wall splits the room with a gap at
  the top; a grey patch reads as free with ``free_thresh: 0.25`` (as nav2's depot map does)
  and as unknown with ``free_thresh: 0.196``.
- ``rosmaps/aisle.pgm`` with ``aisle.yaml``: two 2.9 m x 3.8 m rooms joined by a 2 m long,
  1.0 m wide aisle (0.05 m cells, origin (0, 0, 0)): a 1.2 m x 0.8 m robot fits through it
  lengthwise, the disc around it (radius 0.72 m) does not.
- ``rosmaps/bend.pgm`` with ``bend.yaml``: a 1.0 m wide corridor with a right-angled bend
  (0.05 m cells, origin (0, 0, 0)), which a disc of 0.4 m passes but a 2.0 m x 0.8 m robot,
  driving forward, cannot turn through.
- ``movingai/tiny-32-24.map`` with ``tiny-32-24-random-1.scen``: a 32 x 24 MovingAI map with
  every blocked (``@ O T W``) and free (``. G S``) character, and 40 scenario rows with their
  optimal lengths.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

HERE = Path(__file__).resolve().parent

# ---------------------------------------------------------------- the ROS map
CORRIDOR_W, CORRIDOR_H = 80, 40  # pixels (cols, rows)
CORRIDOR_RESOLUTION = 0.05
CORRIDOR_ORIGIN = (-1.0, -0.5, 0.0)


def corridor_pixels() -> np.ndarray:
    """uint8 (40, 80), image row 0 at the TOP: walls 0, floor 254, a grey patch 205."""
    img = np.full((CORRIDOR_H, CORRIDOR_W), 254, dtype=np.uint8)
    img[0, :] = img[-1, :] = img[:, 0] = img[:, -1] = 0  # outer walls
    img[12:, 40] = 0  # the splitting wall; the gap is image rows 1-11 (0.55 m at the top)
    img[30:37, 55:66] = 205  # grey, unobserved floor
    img[20:24, 15:19] = 0  # a pillar
    return img


def write_corridor() -> None:
    folder = HERE / "rosmaps"
    folder.mkdir(exist_ok=True)
    header = (
        f"P5\n# CREATOR: tests/data/generate.py {CORRIDOR_RESOLUTION:.3f} m/pix\n"
        f"{CORRIDOR_W} {CORRIDOR_H}\n255\n"
    ).encode()
    (folder / "corridor.pgm").write_bytes(header + corridor_pixels().tobytes())
    origin = "[" + ", ".join(f"{v}" for v in CORRIDOR_ORIGIN) + "]"
    for name, free_thresh in (("corridor.yaml", 0.25), ("corridor_unknown.yaml", 0.196)):
        (folder / name).write_text(
            "image: corridor.pgm\n"
            "mode: trinary\n"
            f"resolution: {CORRIDOR_RESOLUTION}\n"
            f"origin: {origin}\n"
            "negate: 0\n"
            "occupied_thresh: 0.65\n"
            f"free_thresh: {free_thresh}\n"
        )


# ------------------------------------------------- the footprint maps (aisle, bend)
FOOTPRINT_RESOLUTION = 0.05


def carve(size: tuple[float, float], rooms: list[tuple[float, float, float, float]]) -> np.ndarray:
    """uint8 image (row 0 at the TOP) of a ``size`` (width, height) m map, 0 (occupied)
    except the free (254) rectangles ``rooms`` (x0, y0, x1, y1 in m, cell edges)."""
    res = FOOTPRINT_RESOLUTION
    cols, rows = round(size[0] / res), round(size[1] / res)
    img = np.zeros((rows, cols), dtype=np.uint8)
    for x0, y0, x1, y1 in rooms:
        c0, c1 = round(x0 / res), round(x1 / res)
        r0, r1 = round(y0 / res), round(y1 / res)  # rows from the bottom
        img[rows - r1:rows - r0, c0:c1] = 254
    return img


AISLE_MAP = ((8.0, 4.0), [(0.1, 0.1, 3.0, 3.9), (5.0, 0.1, 7.9, 3.9), (3.0, 1.5, 5.0, 2.5)])
BEND_MAP = ((5.0, 6.5), [(0.3, 0.5, 4.5, 1.5), (3.5, 0.5, 4.5, 6.2)])


def write_footprint_maps() -> None:
    folder = HERE / "rosmaps"
    folder.mkdir(exist_ok=True)
    for name, (size, rooms) in (("aisle", AISLE_MAP), ("bend", BEND_MAP)):
        img = carve(size, rooms)
        header = (f"P5\n# CREATOR: tests/data/generate.py {FOOTPRINT_RESOLUTION:.3f} m/pix\n"
                  f"{img.shape[1]} {img.shape[0]}\n255\n").encode()
        (folder / f"{name}.pgm").write_bytes(header + img.tobytes())
        (folder / f"{name}.yaml").write_text(
            f"image: {name}.pgm\n"
            "mode: trinary\n"
            f"resolution: {FOOTPRINT_RESOLUTION}\n"
            "origin: [0.0, 0.0, 0.0]\n"
            "negate: 0\n"
            "occupied_thresh: 0.65\n"
            "free_thresh: 0.25\n"
        )


# ------------------------------------------------------------ the MovingAI map
TINY_W, TINY_H = 32, 24
BLOCKED_CHARS = "@OTW"
FREE_CHARS = ".GS"


def tiny_rows(rng: np.random.Generator) -> list[str]:
    """24 rows of 32 characters, the file's first row at the TOP."""
    blocked = rng.random((TINY_H, TINY_W)) < 0.22
    blocked[10, 3:29] = True  # a long wall with one gap, so some routes detour
    blocked[10, 16] = False
    rows = []
    for r in range(TINY_H):
        chars = []
        for c in range(TINY_W):
            pool = BLOCKED_CHARS if blocked[r, c] else FREE_CHARS
            weights = (0.7, 0.1, 0.1, 0.1) if blocked[r, c] else (0.8, 0.1, 0.1)
            chars.append(rng.choice(list(pool), p=weights))
        rows.append("".join(chars))
    return rows


def octile_distances(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Dijkstra lengths from ``start`` (row, col) on ``free`` (bool, any row order): 8
    neighbours, 1 straight, sqrt(2) diagonal only when both orthogonal neighbours are free."""
    h, w = free.shape
    src, dst, weight = [], [], []
    for r in range(h):
        for c in range(w):
            if not free[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w):
                        continue
                    if not free[rr, cc]:
                        continue
                    if dr and dc and not (free[r, cc] and free[rr, c]):
                        continue  # no corner cutting
                    src.append(r * w + c)
                    dst.append(rr * w + cc)
                    weight.append(math.sqrt(2.0) if dr and dc else 1.0)
    graph = scipy.sparse.csr_matrix((weight, (src, dst)), shape=(h * w, h * w))
    dist = scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=start[0] * w + start[1])
    return dist.reshape(h, w)


def write_tiny() -> None:
    folder = HERE / "movingai"
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(20261215)
    rows = tiny_rows(rng)
    name = f"tiny-{TINY_W}-{TINY_H}"
    (folder / f"{name}.map").write_text(
        f"type octile\nheight {TINY_H}\nwidth {TINY_W}\nmap\n" + "\n".join(rows) + "\n"
    )
    free = np.array([[ch in FREE_CHARS for ch in row] for row in rows])  # file row = y
    cells = np.argwhere(free)
    lines = ["version 1"]
    while len(lines) < 41:
        (sy, sx), (gy, gx) = cells[rng.integers(len(cells), size=2)]
        length = octile_distances(free, (int(sy), int(sx)))[gy, gx]
        if not np.isfinite(length):
            continue  # another component: the benchmark lists reachable pairs only
        bucket = int(length // 4)
        lines.append(
            f"{bucket}\t{name}.map\t{TINY_W}\t{TINY_H}\t{sx}\t{sy}\t{gx}\t{gy}\t{length:.8f}"
        )
    (folder / f"{name}-random-1.scen").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    write_corridor()
    write_footprint_maps()
    write_tiny()
