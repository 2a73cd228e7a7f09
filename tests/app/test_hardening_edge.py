"""Hostile input against a real server on loopback: every request gets its defined answer
(a result or a problem document naming the field) within bounds on time, answer size and the
server's memory, and the service stays live meanwhile. Guards against a freeze, generous for
a noisy 2-core machine, not benchmarks.

Covered: map YAML that expands ("billion laughs" aliases), huge integers and deep nesting in
map YAML, the ROS upload's resolution and origin bounds, echoed values cut short, image
errors without heap addresses, one answer for unparsable bodies on every route (and the
OpenAPI document saying so), 415 naming the accepted types, a relative trailing-slash
redirect, bounded /metrics labels, the simulation answer's sample limit, paged map lists and
the store quota (507 store-full).
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.app.test_server import Server
from trackplan.app.schemas import ANGLE_BOUND, COORD_BOUND, MAX_SAMPLES
from trackplan.app.schemas.maps import RowsMap
from trackplan.app.store import MapStore
from trackplan.planner.maps import (
    MAX_ORIGIN_XY,
    MAX_ORIGIN_YAW,
    MAX_RESOLUTION,
    OccupancyGrid,
)

pytestmark = pytest.mark.slow  # real server processes

PROBLEMS = "https://trackplan.dev/problems/"
SMALL_ANSWER = 64 * 1024  # bytes: any refusal here is a short document
FAST = 3.0  # s: a refusal comes before any expensive work
MEMORY_GROWTH = 300 * 2**20  # bytes of peak RSS the main process may gain under an attack


# -- helpers ----------------------------------------------------------------------------------
def png(rows: int = 10, cols: int = 10) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((rows, cols), 254, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def upload(c: httpx.Client, yaml_text: bytes | str, image: bytes | None = None,
           name: str = "m.yaml") -> httpx.Response:
    files = {"yaml": (name, yaml_text, "application/x-yaml"),
             "image": ("m.png", image if image is not None else png(), "image/png")}
    return c.post("/v1/maps", files=files)


def slug(r: httpx.Response) -> str:
    return r.json()["type"].removeprefix(PROBLEMS)


def peak_rss(pid: int) -> int:
    """The process's peak resident set (VmHWM), bytes."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM")


class LivenessProbe:
    """Polls /livez every 0.2 s from a thread (bounded: stops when told or after 120 s) and
    keeps the slowest answer; a frozen event loop shows as a slow or missing answer."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.worst = 0.0
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        end = time.monotonic() + 120
        with httpx.Client(base_url=self.url, timeout=5) as c:
            while not self._stop.is_set() and time.monotonic() < end:
                t0 = time.monotonic()
                try:
                    ok = c.get("/livez").status_code == 200
                except httpx.TransportError:
                    ok = False
                self.worst = max(self.worst, time.monotonic() - t0)
                self.failures += not ok
                self._stop.wait(0.2)

    def __enter__(self) -> LivenessProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def laughs(levels: int = 9) -> bytes:
    """The classic alias bomb: ``levels`` lists of 9 references to the one before."""
    text = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    names = "abcdefghijklmnopqrstuvwxyz"
    for i in range(1, levels):
        prev, cur = names[i - 1], names[i]
        text += f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]\n"
    return text.encode()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("edge")
    s = Server(tmp, tmp / "maps.db", TRACKPLAN_WARMUP="0").start()
    yield s
    s.stop()


@pytest.fixture()
def c(served: Server):
    with httpx.Client(base_url=served.url, timeout=60) as client:
        yield client


# -- map YAML ---------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["origin", "resolution", "mode", "negate"])
def test_billion_laughs_is_refused_small_and_fast(served: Server, c: httpx.Client,
                                                  key: str) -> None:
    others = {"origin": "[0, 0, 0]", "resolution": "0.05"}
    others.pop(key, None)
    text = laughs(9) + "".join(f"{k}: {v}\n" for k, v in others.items()).encode() \
        + f"{key}: *i\n".encode()
    assert len(text) < 512
    before = peak_rss(served.proc.pid)
    with LivenessProbe(served.url) as probe:
        t0 = time.monotonic()
        r = upload(c, text)
        elapsed = time.monotonic() - t0
        time.sleep(0.5)
    grown = peak_rss(served.proc.pid) - before
    print(f"billion laughs via {key}: {r.status_code} {len(r.content)} B in {elapsed:.3f} s, "
          f"peak RSS +{grown / 2**20:.1f} MiB, slowest /livez {probe.worst:.3f} s")
    assert r.status_code == 422, r.text
    assert slug(r) == "map-invalid"
    assert r.json()["field"].startswith("yaml")
    assert "alias" in r.json()["detail"] or "anchor" in r.json()["detail"]
    assert len(r.content) < SMALL_ANSWER and elapsed < FAST
    assert grown < MEMORY_GROWTH
    assert probe.failures == 0 and probe.worst < 2.0


@pytest.mark.parametrize(("key", "line"), [
    ("resolution", "resolution: " + "7" * 310),
    ("origin", "origin: [0, 0, " + "9" * 310 + "]"),
    ("occupied_thresh", "occupied_thresh: " + "1" * 320),
    ("resolution", "resolution: " + "7" * 5000),
    ("origin", "origin: [0, " + "1" * 5000 + ", 0]"),
    ("negate", "negate: " + "1" * 5000),
    ("origin", "origin: " + "[" * 5000 + "]" * 5000),
    ("mode", "mode: " + "[" * 3000 + "]" * 3000),
    ("free_thresh", "free_thresh: " + "{a: " * 500 + "1" + "}" * 500),
])
def test_huge_integers_and_deep_nesting_name_the_key(c: httpx.Client, key: str,
                                                     line: str) -> None:
    base = {"resolution": "0.05", "origin": "[0, 0, 0]"}
    base.pop(key, None)
    text = "".join(f"{k}: {v}\n" for k, v in base.items()) + line + "\n"
    t0 = time.monotonic()
    r = upload(c, text)
    elapsed = time.monotonic() - t0
    assert r.status_code == 422, r.text
    assert slug(r) == "map-invalid" and r.json()["field"] == f"yaml.{key}", r.text
    assert len(r.content) < 2048 and elapsed < FAST


@pytest.mark.parametrize(("yaml_text", "field"), [
    ("resolution: 1.0e+300\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: 1001\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: 0\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: -0.05\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: .inf\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: true\norigin: [0, 0, 0]\n", "yaml.resolution"),
    ("resolution: 0.05\norigin: [1.0e+7, 0, 0]\n", "yaml.origin"),
    ("resolution: 0.05\norigin: [0, -1.0e+300, 0]\n", "yaml.origin"),
    ("resolution: 0.05\norigin: [0, 0, 1.0e+5]\n", "yaml.origin"),
    ("resolution: 0.05\norigin: [0, .nan, 0]\n", "yaml.origin"),
    ("resolution: 0.05\norigin: [0, 0]\n", "yaml.origin"),
    ("resolution: 0.05\norigin: {x: 0}\n", "yaml.origin"),
    ("resolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 2\n", "yaml.occupied_thresh"),
    ("resolution: 0.05\norigin: [0, 0, 0]\nnegate: 0.5\n", "yaml.negate"),
    ("resolution: 0.05\norigin: [0, 0, 0]\nmode: [trinary]\n", "yaml.mode"),
])
def test_ros_upload_bounds_are_the_json_forms(c: httpx.Client, yaml_text: str,
                                              field: str) -> None:
    r = upload(c, yaml_text)
    assert r.status_code == 422, r.text
    assert slug(r) == "map-invalid" and r.json()["field"] == field


def test_the_bounds_agree_and_the_edges_are_accepted(c: httpx.Client) -> None:
    json_max = next(m.le for m in RowsMap.model_fields["resolution"].metadata
                    if getattr(m, "le", None) is not None)
    assert (MAX_RESOLUTION, MAX_ORIGIN_XY, MAX_ORIGIN_YAW) == (json_max, COORD_BOUND,
                                                               ANGLE_BOUND)
    r = upload(c, "resolution: 1000\norigin: [-1.0e+6, 1.0e+6, -1.0e+4]\n")
    assert r.status_code == 201, r.text
    r = c.post("/v1/maps", json={"resolution": 1e300, "rows": ["..."]})
    assert r.status_code == 422 and r.json()["field"] == "resolution"
    # YAML 1.2 numbers (map_server's reader) that PyYAML alone would read as text.
    r = upload(c, "resolution: 5e-2\norigin: [1e1, -2E0, 0]\n")
    assert r.status_code == 201, r.text
    assert r.json()["resolution"] == 0.05 and r.json()["origin"]["x"] == 10.0


def test_a_map_stored_before_the_bounds_is_refused_by_name(served: Server,
                                                          c: httpx.Client) -> None:
    # As an older version stored it: written straight into the server's store file.
    legacy = OccupancyGrid(np.zeros((10, 10), bool), 1.0e300)
    store = MapStore(served.env["TRACKPLAN_DB"])
    try:
        map_id = store.put(legacy, "legacy").map_id
    finally:
        store.close()
    r = c.post("/v1/plans", json={
        "map": {"map_id": map_id}, "start": {"x": 1e300, "y": 1e300},
        "goal": {"x": 5e300, "y": 5e300},
        "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}})
    assert r.status_code == 422, r.text
    # The coordinates are out of the schema's range first; in range, the map is named.
    r = c.post("/v1/plans", json={
        "map": {"map_id": map_id}, "start": {"x": 0.0, "y": 0.0}, "goal": {"x": 1.0, "y": 1.0},
        "robot": {"radius": 0.0, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}})
    assert r.status_code == 422, r.text
    assert slug(r) == "map-invalid" and r.json()["field"] == "map.map_id"


def test_messages_echo_at_most_a_few_hundred_characters(c: httpx.Client) -> None:
    r = upload(c, "resolution: 0.05\norigin: [0, 0, 0]\nmode: " + "x" * 1000 + "\n")
    assert r.status_code == 422 and r.json()["field"] == "yaml.mode"
    assert len(r.json()["detail"]) < 500
    r = upload(c, "resolution: 0.05\norigin: [0, 0, 0]\n", name="n" * 300 + ".yaml")
    assert r.status_code == 422  # the name from the file stem is too long
    r = upload(c, "resolution: 0.05\norigin: [" + ", ".join(["1"] * 2000) + "]\n")
    assert r.status_code == 422 and len(r.json()["detail"]) < 500
    r = c.post("/v1/plans", content=b"{}", headers={"content-type": "text/" + "x" * 5000})
    assert r.status_code == 415 and len(r.json()["detail"]) < 400
    r = c.get("/v1/maps/" + "z" * 200)
    assert r.status_code == 404 and len(r.json()["detail"]) < 400


def test_image_errors_name_the_part_not_a_heap_address(c: httpx.Client) -> None:
    for image in (b"garbage", b"\x89PNG\r\n\x1a\n" + bytes(40), b"P5\n10 10\n255\n" + bytes(20)):
        r = upload(c, "resolution: 0.05\norigin: [0, 0, 0]\n", image=image)
        assert r.status_code == 422 and r.json()["field"] == "image", r.text
        detail = r.json()["detail"]
        assert "0x" not in detail and "BytesIO" not in detail and "m.png" in detail, detail


# -- bodies, content types, redirects ---------------------------------------------------------
UNPARSABLE = [
    b'{"a": "\xff\xfe"}',  # JSON that is not UTF-8
    b"[" * 100_000 + b"]" * 100_000,  # nested past the parser's recursion limit
    b'{"a": ' + b"7" * 5000 + b"}",  # an integer past the digit limit
    b'{"a": ',  # plain malformed JSON
]


@pytest.mark.parametrize("path", ["/v1/plans", "/v1/simulations", "/v1/maps"])
def test_unparsable_bodies_get_one_answer_on_every_route(c: httpx.Client, path: str) -> None:
    for body in UNPARSABLE:
        r = c.post(path, content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422, (body[:10], r.text)
        assert slug(r) == "invalid-request" and r.json()["field"] == "body", r.text
        assert r.headers["content-type"].startswith("application/problem+json")


def test_malformed_multipart_is_the_same_answer(c: httpx.Client) -> None:
    for ct in ("multipart/form-data", "multipart/form-data; boundary=x"):
        r = c.post("/v1/maps", content=b"--y\r\nnonsense", headers={"content-type": ct})
        assert r.status_code == 422, r.text
        assert slug(r) in ("invalid-request", "map-invalid")


def test_openapi_says_what_the_server_answers(c: httpx.Client) -> None:
    doc = c.get("/openapi.json").json()
    for path, item in doc["paths"].items():
        for method, op in item.items():
            if "requestBody" not in op:
                continue
            assert "400" not in op["responses"], (path, method)
            assert "422" in op["responses"] and "415" in op["responses"], (path, method)
    assert "507" in doc["paths"]["/v1/maps"]["post"]["responses"]
    params = {p["name"] for p in doc["paths"]["/v1/maps"]["get"]["parameters"]}
    assert {"limit", "cursor"} <= params


@pytest.mark.parametrize("path", ["/v1/plans", "/v1/simulations", "/v1/maps"])
def test_a_text_body_is_415_naming_the_accepted_types(c: httpx.Client, path: str) -> None:
    for ct in ("text/plain", "application/x-www-form-urlencoded"):
        r = c.post(path, content=b'{"a": 1}', headers={"content-type": ct})
        assert r.status_code == 415, r.text
        detail = r.json()["detail"]
        assert "application/json" in detail and "dictionary" not in detail
        if path == "/v1/maps":
            assert "multipart/form-data" in detail


def test_trailing_slash_redirect_is_relative(c: httpx.Client) -> None:
    r = c.get("/v1/maps/?limit=1", headers={"host": "evil.example"}, follow_redirects=False)
    assert r.status_code == 307
    assert r.headers["location"] == "/v1/maps?limit=1"
    r = c.get("/v1/maps/", follow_redirects=True)
    assert r.status_code == 200 and "maps" in r.json()
    assert c.get("/nothing/here/").status_code == 404


def test_metrics_labels_stay_bounded(c: httpx.Client) -> None:
    def series() -> int:
        return sum(1 for line in c.get("/metrics").text.splitlines()
                   if line.startswith("trackplan_http_requests_total{"))

    for i in range(3):  # every label set this test produces exists once
        c.request(f"FOO{i}", "/v1/maps")
        c.request(f"BAR{i}", f"/made/up/{i}")
        c.get(f"/made/up/{i}")
    series()
    before = series()
    for i in range(200):
        c.request(f"FOO{i}", "/v1/maps")
        c.request(f"BAR{i}", f"/made/up/{i}")
        c.get(f"/made/up/path/{i}")
    text = c.get("/metrics").text
    assert "FOO" not in text and "BAR" not in text and "/made/up" not in text
    assert series() == before


# -- what one answer may cost -----------------------------------------------------------------
SIM = {"reference": "paper_test1", "robot": {"v_min": 0.5, "v_max": 1.5, "omega_max": 5.0}}


def test_a_simulation_answer_past_the_sample_limit_is_refused_before_simulating(
        served: Server, c: httpx.Client) -> None:
    before = peak_rss(served.proc.pid)
    t0 = time.monotonic()
    r = c.post("/v1/simulations", json={**SIM, "dt": 0.0036, "duration": 3600.0})
    elapsed = time.monotonic() - t0
    print(f"dt 0.0036 s for 3600 s: {r.status_code} {len(r.content)} B in {elapsed:.3f} s")
    assert r.status_code == 422 and slug(r) == "invalid-request", r.text
    body = r.json()
    assert body["field"] == "output_dt" and str(MAX_SAMPLES) in body["detail"]
    assert "duration" in body["detail"] and "dt" in body["detail"]
    assert len(r.content) < SMALL_ANSWER and elapsed < FAST
    assert peak_rss(served.proc.pid) - before < MEMORY_GROWTH
    # output_dt past the limit too, and a null duration (the reference's 60 s) over a fine dt.
    r = c.post("/v1/simulations", json={**SIM, "dt": 0.0036, "duration": 3600.0,
                                        "output_dt": 0.01})
    assert r.status_code == 422 and r.json()["field"] == "output_dt"
    r = c.post("/v1/simulations", json={**SIM, "dt": 0.0002})
    assert r.status_code == 422 and r.json()["field"] == "output_dt", r.text
    # The advice works: the same run thinned is answered, never silently cut.
    r = c.post("/v1/simulations", json={**SIM, "dt": 0.0002, "output_dt": 0.05}, timeout=120)
    assert r.status_code == 200, r.text
    assert 1199 <= len(r.json()["samples"]) <= 1202


def test_map_lists_are_paged(c: httpx.Client) -> None:
    ids = set()
    for i in range(5):
        r = c.post("/v1/maps", json={"resolution": 0.1, "rows": ["." * (3 + i), "@" * (3 + i)]})
        assert r.status_code == 201, r.text
        ids.add(r.json()["map_id"])
    everything = c.get("/v1/maps").json()
    assert everything["next_cursor"] is None and ids <= {m["map_id"] for m in everything["maps"]}
    seen: list[str] = []
    cursor = None
    for _ in range(100):  # bounded walk
        params = {"limit": 2} | ({"cursor": cursor} if cursor else {})
        page = c.get("/v1/maps", params=params).json()
        assert len(page["maps"]) <= 2
        seen += [m["map_id"] for m in page["maps"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == [m["map_id"] for m in everything["maps"]]  # same order, no gap, no repeat
    for bad in ({"limit": 0}, {"limit": 1001}, {"limit": "x"}, {"cursor": "not-a-cursor"},
                {"cursor": "W10"}):
        r = c.get("/v1/maps", params=bad)
        assert r.status_code == 422 and slug(r) == "invalid-request", (bad, r.text)


def noise_map(seed: int) -> dict:
    """A 100 x 100 map of random cells: its packed blob barely compresses (about 1.3 kB)."""
    rng = np.random.default_rng(seed)
    cells = rng.random((100, 100)) < 0.5
    return {"resolution": 0.1, "rows": ["".join("@" if v else "." for v in row)
                                        for row in cells]}


def test_the_store_quota_refuses_new_maps_with_507(tmp_path: Path) -> None:
    # About 1.3 kB per noise map: the quota holds three, not four.
    # Uploads are stored by the workers under admission: let all eight in at once.
    s = Server(tmp_path, tmp_path / "quota.db", TRACKPLAN_WARMUP="0",
               TRACKPLAN_STORE_MAX_BYTES="4600", TRACKPLAN_QUEUE_LIMIT="16").start()
    try:
        with httpx.Client(base_url=s.url, timeout=60) as c:
            results: list[httpx.Response] = []

            def post(seed: int) -> None:
                with httpx.Client(base_url=s.url, timeout=60) as own:
                    results.append(own.post("/v1/maps", json=noise_map(seed)))

            threads = [threading.Thread(target=post, args=(seed,)) for seed in range(8)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=60)
            codes = sorted(r.status_code for r in results)
            assert codes == [201] * 3 + [507] * 5, codes  # checked atomically with the insert
            full = next(r for r in results if r.status_code == 507)
            assert slug(full) == "store-full"
            assert full.json()["limit"] == 4600 and full.json()["used"] <= 4600
            assert "TRACKPLAN_STORE_MAX_BYTES" in full.json()["detail"]
            stored = [r.json()["map_id"] for r in results if r.status_code == 201]
            # Re-uploading a stored map is never refused; a new one is.
            again = [c.post("/v1/maps", json=noise_map(seed)) for seed in range(8)]
            assert sorted(r.json()["map_id"] for r in again if r.status_code == 201) == sorted(
                stored)
            # Deleting makes room.
            assert c.delete(f"/v1/maps/{stored[0]}").status_code == 204
            newcomer = next(r for r in again if r.status_code == 507)
            seed = again.index(newcomer)
            assert c.post("/v1/maps", json=noise_map(seed)).status_code == 201
    finally:
        s.stop()
