"""The browser viewer (``/viewer``) driven in a real headless Chromium against a live
``trackplan serve`` on loopback.

The browser is Debian's ``chromium`` with its ``chromium-driver`` (``.ci/run`` installs both),
driven by selenium from the dev extra with that driver: nothing is downloaded. Without them
the browser tests skip, saying why. Assertions read the page's DOM and data attributes (the
viewer mirrors what it drew there), not pixels. Every console error and every failed or 4xx/5xx
request fails the test, except the ones a step expects (a deliberately blocked goal) and the
404 of a map's zone set when the map has none.

The screenshot goes to the test's tmp_path; with ``TRACKPLAN_UPDATE_SCREENSHOT=1`` it is also
copied to docs/img/viewer.png (the README's picture).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import httpx
import pytest

from tests.app.test_server import Server

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
# Debian's paths by default; TRACKPLAN_CHROMIUM / TRACKPLAN_CHROMEDRIVER point elsewhere.
CHROMIUM = os.environ.get("TRACKPLAN_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = (os.environ.get("TRACKPLAN_CHROMEDRIVER") or shutil.which("chromedriver")
                or "/usr/bin/chromedriver")
ROSMAP = REPO / "tests" / "data" / "rosmaps"
WAIT = 120.0  # s, bounded waits (a cold worker on a busy 2-core machine)
# Chromium as root in a container, and nothing that reaches another host.
CHROMIUM_FLAGS = (
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-dev-shm-usage", "--disable-extensions", "--disable-default-apps",
    "--window-size=1440,960", "--force-device-scale-factor=1",
    # No name resolves but loopback: the page cannot reach another host even by mistake.
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
)


def _browser_missing() -> str | None:
    if not Path(CHROMIUM).is_file():
        return f"no Chromium at {CHROMIUM} (apt-get install chromium chromium-driver; .ci/run does)"
    if not Path(CHROMEDRIVER).is_file():
        return f"no chromedriver at {CHROMEDRIVER} (apt-get install chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    return None


class Page:
    """A Chromium session with its console and network logs checked step by step."""

    def __init__(self, tmp: Path) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        options = webdriver.ChromeOptions()
        options.binary_location = CHROMIUM
        for flag in CHROMIUM_FLAGS:
            options.add_argument(flag)
        profile = tmp / "chromium-profile"
        profile.mkdir()
        options.add_argument(f"--user-data-dir={profile}")
        options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
        self.driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
        self.driver.set_page_load_timeout(60)
        self.driver.set_script_timeout(60)
        self.urls: dict[str, str] = {}  # request id -> URL, from the performance log
        # The browser's own start page (its new-tab page tries a search engine's URL, which
        # fails here) is not the viewer's doing: leave it, then forget its log.
        self.driver.get("about:blank")
        self.driver.get_log("browser")
        self.driver.get_log("performance")

    def problems(self, expected: tuple[str, ...] = ()) -> list[str]:
        """Console errors and failed requests since the last call, except those whose text or
        URL contains one of ``expected``."""
        found = []
        urls = self.urls
        for entry in self.driver.get_log("browser"):
            if entry["level"] in ("SEVERE", "ERROR"):
                found.append(f"console: {entry['message']}")
        for entry in self.driver.get_log("performance"):
            message = json.loads(entry["message"])["message"]
            params = message.get("params", {})
            if message["method"] == "Network.requestWillBeSent":
                urls[params["requestId"]] = params["request"]["url"]
            elif message["method"] == "Network.responseReceived":
                response = params["response"]
                if response["status"] >= 400:
                    found.append(f"HTTP {response['status']} {response['url']}")
            elif message["method"] == "Network.loadingFailed":
                if not params.get("canceled"):
                    url = urls.get(params.get("requestId"), "?")
                    found.append(f"failed request: {params.get('errorText')} {url}")
        # A map without a zone set answers GET /v1/maps/{id}/zones with 404: the page reads
        # that as "no zones" (docs/api.md, Viewer), so those two lines are not failures.
        found = [f for f in found if not ("/zones" in f and "404" in f)]
        return [f for f in found if not any(e in f for e in expected)]

    def wait(self, script: str, what: str, timeout: float = WAIT):
        """Poll ``script`` (a JS expression) until it is truthy; its value."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.driver.execute_script(f"return ({script});")
            if value:
                return value
            time.sleep(0.1)
        status = self.driver.execute_script(
            "return document.getElementById('status').textContent + ' | ' + "
            "document.getElementById('problem').innerText")
        raise AssertionError(f"timed out after {timeout} s waiting for {what}: {status}")

    def attr(self, selector: str, name: str) -> str:
        return self.driver.execute_script(
            "return document.querySelector(arguments[0]).getAttribute(arguments[1]);",
            selector, name)

    def click_world(self, x: float, y: float) -> None:
        """A real mouse click at the map canvas point showing world (x, y)."""
        from selenium.webdriver.common.action_chains import ActionChains

        cx, cy = self.driver.execute_script(
            "return window.trackplanViewer.worldToClient(arguments[0], arguments[1]);", x, y)
        actions = ActionChains(self.driver)
        actions.w3c_actions.pointer_action.move_to_location(int(round(cx)), int(round(cy)))
        actions.w3c_actions.pointer_action.click()
        actions.perform()

    def click(self, element_id: str) -> None:
        self.driver.find_element("id", element_id).click()

    def type(self, element_id: str, text: str) -> None:
        el = self.driver.find_element("id", element_id)
        el.clear()
        el.send_keys(text)

    def close(self) -> None:
        self.driver.quit()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    missing = _browser_missing()
    if missing:
        pytest.skip(f"browser test skipped: {missing}")
    tmp = tmp_path_factory.mktemp("viewer")
    server = Server(tmp, tmp / "maps.db").start()
    try:
        page = Page(tmp)
    except Exception as exc:  # a broken browser install: skip, do not hang or fail the suite
        server.stop()
        pytest.skip(f"browser test skipped: Chromium did not start ({exc.__class__.__name__}: "
                    f"{str(exc).splitlines()[0] if str(exc) else ''})")
    try:
        yield server, page
    finally:
        page.close()
        server.stop()


def test_make_a_plan_by_clicking_play_it_and_replay_it(live, tmp_path: Path) -> None:
    server, page = live
    d = page.driver
    started = time.monotonic()
    d.get(server.url + "/")
    assert d.current_url.rstrip("/").endswith("/viewer"), d.current_url  # GET / leads here
    page.wait("document.body.dataset.ready === 'true'", "the page to start")
    assert page.problems() == []

    # Upload the ROS YAML + PGM pair through the page's own form (multipart POST /v1/maps).
    d.find_element("css selector", "#upload summary").click()  # opens the <details>
    d.find_element("id", "upload-yaml").send_keys(str(ROSMAP / "corridor.yaml"))
    d.find_element("id", "upload-image").send_keys(str(ROSMAP / "corridor.pgm"))
    page.click("upload-btn")
    page.wait("document.getElementById('map-canvas').dataset.mapLoaded === 'true'", "the map")
    assert page.attr("#map-canvas", "data-map-size") == "80x40"
    page.wait("document.getElementById('map-canvas').dataset.inflation === '0.1'",
              "the inflation image for the default radius")

    # A blocked goal first: the problem's title and detail show, and its place is marked.
    page.type("robot-a_max", "0.5")
    page.type("robot-alpha_max", "1.0")
    page.click("tool-start")
    page.click_world(-0.5, -0.2)
    page.click("tool-goal")
    page.click_world(-0.15, 0.4)  # inside the small square obstacle
    page.click("plan-btn")
    page.wait("!document.getElementById('problem').hidden", "the problem box")
    assert page.attr("#problem", "data-type").endswith("/goal-blocked")
    assert d.find_element("id", "problem-title").text == "Goal blocked"
    assert "goal" in d.find_element("id", "problem-detail").text
    assert int(page.attr("#map-canvas", "data-problem-places")) >= 1
    assert page.problems(expected=("/v1/plans",)) == []  # the 422 was expected, nothing else

    # Start, one key point over the wall, goal; Plan.
    page.click("tool-goal")
    page.click_world(2.5, -0.2)
    page.click("tool-key")
    page.click_world(1.0, 1.2)
    assert page.attr("#map-canvas", "data-key-points") == "1"
    page.click("plan-btn")
    page.wait("document.getElementById('map-canvas').dataset.planShown === 'true'", "the plan")
    assert d.find_element("id", "problem").get_attribute("hidden") is not None
    canvas = {k: page.attr("#map-canvas", f"data-{k}") for k in (
        "path-points", "grid-points", "smoothed-points", "key-points", "key-status",
        "footprints", "duration", "plan-render-ms")}
    assert int(canvas["path-points"]) > 20, canvas
    assert int(canvas["grid-points"]) > 10 and int(canvas["smoothed-points"]) > 10, canvas
    assert canvas["key-points"] == "1" and canvas["key-status"] == "passed", canvas
    assert int(canvas["footprints"]) >= 4, canvas
    assert float(canvas["plan-render-ms"]) < 1000, canvas
    rows = d.find_elements("css selector", "#key-table tbody tr")
    assert [r.get_attribute("data-status") for r in rows] == ["passed"]
    assert float(rows[0].get_attribute("data-deviation")) < 0.05
    n = int(canvas["path-points"])
    charts = {c.get_attribute("data-series"): c for c in d.find_elements("css selector", ".chart")}
    assert set(charts) == {"v", "omega", "kappa", "a", "alpha", "error"}
    for name in ("v", "omega", "kappa"):
        assert charts[name].get_attribute("data-drawn") == "true", name
        assert int(charts[name].get_attribute("data-points")) == n, name
    for name in ("a", "alpha"):  # finite differences: one per segment
        assert charts[name].get_attribute("data-drawn") == "true", name
        assert int(charts[name].get_attribute("data-points")) == n - 1, name
    limits = {k: [float(v) for v in charts[k].get_attribute("data-limits").split(",")]
              for k in ("v", "omega", "kappa", "a", "alpha")}
    assert limits["v"] == [0.1, 1.0] and limits["omega"] == [0.785, -0.785]
    assert limits["a"] == [0.5, -0.5] and limits["alpha"] == [1.0, -1.0]
    assert limits["kappa"][0] == pytest.approx(7.85)
    assert charts["error"].get_attribute("data-drawn") == "false"  # until Replay

    # Play: time advances; pause; the scrub control moves to the end.
    duration = float(canvas["duration"])
    assert duration > 1.0
    page.click("play-btn")
    page.wait("parseFloat(document.getElementById('time').dataset.t) > 0.3", "the animation")
    page.click("play-btn")  # pause
    assert page.attr("#play-btn", "data-playing") == "false"
    paused = float(page.attr("#time", "data-t"))
    time.sleep(0.3)
    assert float(page.attr("#time", "data-t")) == paused
    from selenium.webdriver.common.keys import Keys

    d.find_element("id", "scrub").send_keys(Keys.END)
    assert float(page.attr("#time", "data-t")) == pytest.approx(duration, abs=1e-3)

    # Replay with a little position noise: the tracked path and the error chart appear.
    page.type("dist-position_noise", "0.005")
    page.click("replay-btn")
    page.wait("parseInt(document.getElementById('map-canvas').dataset.trackedPoints) > 10",
              "the replay")
    assert charts["error"].get_attribute("data-drawn") == "true"
    assert int(charts["error"].get_attribute("data-points")) > 10
    assert "tracked" in charts["v"].get_attribute("data-lines")
    assert float(page.attr("#sim-metrics", "data-rms")) < 0.1
    d.execute_script("window.trackplanViewer.setTime(arguments[0]);"
                     "document.getElementById('panel').scrollTop = 0;", duration * 0.45)
    time.sleep(0.2)  # a frame

    shot = tmp_path / "viewer.png"
    assert d.save_screenshot(str(shot)) and shot.stat().st_size > 10_000
    if os.environ.get("TRACKPLAN_UPDATE_SCREENSHOT") == "1":
        shutil.copy2(shot, REPO / "docs" / "img" / "viewer.png")
    assert page.problems() == []
    assert time.monotonic() - started < 4 * WAIT


def test_a_5000_sample_trajectory_draws_in_under_a_second(live) -> None:
    """A synthetic plan of 5000 samples (a spiral over the map) drawn by the page's own
    showPlan; its drawing time is what the page measured, and a frame after a zoom is cheap."""
    server, page = live
    d = page.driver
    if d.execute_script("return !window.trackplanViewer || !window.trackplanViewer.state.map"):
        pytest.skip("needs the map of the previous test")
    ms = d.execute_script("""
        const n = 5000, samples = [];
        for (let i = 0; i < n; i++) {
          const t = i * 0.05, a = i / n * 6 * Math.PI, r = 0.2 + 0.6 * i / n;
          samples.push({t, x: 0.8 + r * Math.cos(a), y: 0.5 + 0.5 * r * Math.sin(a),
                        theta: a + Math.PI / 2, v: 0.1 + 0.9 * (0.5 + 0.5 * Math.sin(i / 200)),
                        omega: 0.3 * Math.cos(i / 150), kappa: 0.5, s: i * 0.01});
        }
        const plan = {trajectory: {samples},
                      path: {grid: samples.filter((_, i) => i % 10 === 0).map(s => [s.x, s.y]),
                             smoothed: samples.map(s => [s.x, s.y])},
                      key_points: [], report: {length: 50, duration: (n - 1) * 0.05,
                      kappa_max: 7.85, timing: {}, stage_times: {}, warnings: []}};
        const request = {start: {x: samples[0].x, y: samples[0].y}, goal: {x: 1, y: 1},
                         key_points: [], robot: {radius: 0.1, v_min: 0.1, v_max: 1.0,
                         omega_max: 0.785, a_max: null, alpha_max: null}};
        return window.trackplanViewer.showPlan(plan, request);
    """)
    assert ms < 1000, f"showPlan took {ms:.0f} ms"
    assert page.attr("#map-canvas", "data-path-points") == "5000"
    # The wheel zooms about the cursor and a drag pans; neither places a point, and a frame
    # with the 5000 samples stays cheap.
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    canvas = d.find_element("id", "map-canvas")
    zoom = float(page.attr("#map-canvas", "data-zoom"))
    ActionChains(d).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, -300).perform()
    page.wait(f"parseFloat(document.getElementById('map-canvas').dataset.zoom) > {zoom * 1.2}",
              "the wheel to zoom in")
    before = d.execute_script("return window.trackplanViewer.worldToClient(0.8, 0.5);")
    start = page.attr("#map-canvas", "data-start")
    ActionChains(d).click_and_hold(canvas).move_by_offset(60, 0).move_by_offset(60, 30) \
        .release().perform()
    after = d.execute_script("return window.trackplanViewer.worldToClient(0.8, 0.5);")
    assert after[0] - before[0] == pytest.approx(120, abs=2)
    assert after[1] - before[1] == pytest.approx(30, abs=2)
    assert page.attr("#map-canvas", "data-start") == start  # a drag is not a click
    frames = []
    for _ in range(5):
        d.execute_script("window.trackplanViewer.setTime(Math.random() * 200);")
        time.sleep(0.05)
        frames.append(float(page.attr("#map-canvas", "data-render-ms")))
    assert max(frames) < 250, frames
    assert page.problems() == []


def test_problem_places_come_from_extensions_or_the_detail(live) -> None:
    """Where a problem has a place it is marked: ``x``, ``y`` (and a ``nearest_free`` point),
    else the ``(x, y)`` pairs of its detail; route points it names get a ring."""
    server, page = live
    d = page.driver
    if d.execute_script("return !window.trackplanViewer || !window.trackplanViewer.state.map"):
        pytest.skip("needs the map of the first test")
    places = d.execute_script("""
        const v = window.trackplanViewer, out = [];
        const show = (doc) => { v.showProblem(doc); out.push([
          document.getElementById('map-canvas').dataset.problemPlaces,
          document.getElementById('problem-title').textContent,
          document.getElementById('problem-detail').textContent]); };
        show({type: 'https://trackplan.dev/problems/goal-unreachable', title: 'Goal unreachable',
              status: 422, detail: 'no path from the start at (-0.50, -0.20) to key_points[0] '
              + 'at (1.00, 1.20)', leg: 0, field: 'key_points[0]'});
        show({type: 'https://trackplan.dev/problems/path-collision', title: 'Path collides',
              status: 422, detail: 'the curve hits an obstacle', x: 0.9, y: 0.4});
        show({type: 'https://trackplan.dev/problems/key-point-blocked', title: 'Key point blocked',
              status: 422, detail: 'key_points[0] at (1.00, 1.20) is blocked', x: 1.0, y: 1.2,
              index: 0, nearest_free: {x: 1.1, y: 1.25}});
        // the server's shape: nearest_free the distance, nearest_free_point the point
        show({type: 'https://trackplan.dev/problems/start-blocked', title: 'Start blocked',
              status: 422, detail: 'the start at (1.02, 0.00) is in an obstacle; the nearest '
              + 'free point is (0.88, -0.02), 0.15 m away', field: 'start', x: 1.02, y: 0.0,
              nearest_free: 0.147, nearest_free_point: {x: 0.875, y: -0.025},
              inside: 'obstacle'});
        show({type: 'https://trackplan.dev/problems/invalid-request', title: 'Invalid request',
              status: 422, detail: 'robot.v_min: must be > 0', field: 'robot.v_min'});
        return out;
    """)
    assert [p[0] for p in places] == ["2", "1", "2", "2", "0"], places
    assert places[0][1] == "Goal unreachable" and "(1.00, 1.20)" in places[0][2]
    assert page.problems() == []


def test_a_stored_plan_link_says_clearly_when_the_plan_is_not_there(live) -> None:
    server, page = live
    d = page.driver
    d.get(server.url + "/viewer?plan=no-such-plan")
    page.wait("document.body.dataset.ready === 'true'", "the page to start")
    message = d.find_element("id", "plan-message")
    assert message.get_attribute("data-state") == "error"
    assert "no-such-plan" in message.text or "stored plans" in message.text
    assert "Make a plan on this page" in message.text
    # The two documented reads were tried; their 404s are the only failures.
    assert page.problems(expected=("/v1/plans/no-such-plan", "404")) == []


def _stored_plan(server: Server, form: str) -> tuple[dict, dict]:
    """A real plan stored on the live server (POST /v1/plans) and its request: on the
    corridor ROS map by map_id, or on an inline rows map."""
    with httpx.Client(base_url=server.url, timeout=WAIT) as c:
        if form == "map_id":
            r = c.post("/v1/maps", files={
                "yaml": ("corridor.yaml", (ROSMAP / "corridor.yaml").read_bytes()),
                "image": ("corridor.pgm", (ROSMAP / "corridor.pgm").read_bytes())})
            assert r.status_code == 201, r.text
            request = {"map": {"map_id": r.json()["map_id"]},
                       "start": {"x": -0.5, "y": -0.2, "theta": 0.0},
                       "goal": {"x": 2.5, "y": -0.2, "theta": None},
                       "key_points": [{"x": 1.0, "y": 1.2}]}
        else:
            request = {"map": {"resolution": 0.1, "origin": {"x": -1.0, "y": -0.5},
                               "rows": ["." * 24] * 4 + ["........####............"] * 4
                               + ["." * 24] * 4},
                       "start": {"x": -0.85, "y": -0.35, "theta": None},
                       "goal": {"x": 1.25, "y": -0.35, "theta": None},
                       "key_points": [{"x": 0.0, "y": 0.55}]}
        request["robot"] = {"radius": 0.1, "v_min": 0.1, "v_max": 1.0, "omega_max": 0.785}
        plan = c.post("/v1/plans", json=request)
        assert plan.status_code == 200, plan.text
        plan_id = plan.json()["plan_id"]
        assert c.get(f"/v1/plans/{plan_id}").status_code == 200  # stored on the server
    return plan.json(), request


@pytest.mark.parametrize("form", ["map_id", "inline rows"])
def test_a_stored_plan_opens_by_its_plan_id_plays_and_a_click_plans_again(
        live, form: str, tmp_path: Path) -> None:
    """``/viewer?plan=<id>`` with the id of a plan the live server stored: the page reads
    ``GET /v1/plans/{id}`` and ``/request`` and draws the path, key points and charts; Play
    moves the robot; on a stored map, a new goal clicked on the map plans again."""
    server, page = live
    d = page.driver
    plan, request = _stored_plan(server, form)
    plan_id = plan["plan_id"]
    d.get(f"{server.url}/viewer?plan={plan_id}")
    page.wait("document.getElementById('map-canvas').dataset.planShown === 'true'",
              "the stored plan")
    page.wait("document.getElementById('map-canvas').dataset.zonesLoaded === 'true'"
              if form == "map_id" else "true", "the zones (none)")
    assert page.attr("#plan-message", "data-state") == "ok"
    assert page.attr("#map-canvas", "data-plan-id") == plan_id
    n = len(plan["trajectory"]["samples"])
    canvas = {k: page.attr("#map-canvas", f"data-{k}") for k in (
        "path-points", "grid-points", "smoothed-points", "key-points", "key-status",
        "footprints", "map-size", "duration", "zones")}
    assert canvas["path-points"] == str(n), canvas
    assert canvas["grid-points"] == str(len(plan["path"]["grid"])), canvas
    assert canvas["smoothed-points"] == str(len(plan["path"]["smoothed"])), canvas
    assert canvas["key-points"] == "1" and canvas["key-status"] == "passed", canvas
    assert int(canvas["footprints"]) >= 4, canvas
    assert canvas["map-size"] == ("80x40" if form == "map_id" else "24x12"), canvas
    assert canvas["zones"] == "0", canvas  # the map has no zone set (its GET is a 404)
    samples = plan["trajectory"]["samples"]
    assert float(canvas["duration"]) == pytest.approx(samples[-1]["t"] - samples[0]["t"])
    rows = d.find_elements("css selector", "#key-table tbody tr")
    assert [r.get_attribute("data-status") for r in rows] == ["passed"]
    assert float(rows[0].get_attribute("data-deviation")) == pytest.approx(
        plan["key_points"][0]["deviation"])
    charts = {c.get_attribute("data-series"): c for c in d.find_elements("css selector", ".chart")}
    for name, points in (("v", n), ("omega", n), ("kappa", n), ("a", n - 1), ("alpha", n - 1)):
        assert charts[name].get_attribute("data-drawn") == "true", name
        assert int(charts[name].get_attribute("data-points")) == points, name
    limits = [float(v) for v in charts["v"].get_attribute("data-limits").split(",")]
    assert limits == [request["robot"]["v_min"], request["robot"]["v_max"]]
    assert d.find_element("id", "robot-radius").get_attribute("value") == "0.1"
    theta = request["start"]["theta"]
    assert d.find_element("id", "start-theta").get_attribute("value") == (
        "" if theta is None else "0")

    # Play: the robot moves along the trajectory in time; pause holds it.
    page.click("play-btn")
    page.wait("parseFloat(document.getElementById('time').dataset.t) > 0.3", "the animation")
    page.click("play-btn")
    assert page.attr("#play-btn", "data-playing") == "false"
    assert page.problems() == []
    if form != "map_id":
        return  # Plan sends {"map_id"}: an inline map is shown, not planned on again

    # A new goal by a click on the map, Plan: a new plan, stored under a new plan_id.
    page.click("tool-goal")
    page.click_world(2.5, 0.0)
    page.click("plan-btn")
    page.wait(f"document.getElementById('map-canvas').dataset.planId !== '{plan_id}' && "
              "document.getElementById('map-canvas').dataset.planShown === 'true'",
              "the plan made by clicking")
    again = page.attr("#map-canvas", "data-plan-id")
    assert again and again != plan_id
    assert d.current_url.endswith(f"/viewer?plan={again}")
    with httpx.Client(base_url=server.url, timeout=WAIT) as c:
        asked = c.get(f"/v1/plans/{again}/request")
    assert asked.status_code == 200, asked.text
    goal = asked.json()["goal"]
    assert (goal["x"], goal["y"]) == pytest.approx((2.5, 0.0), abs=0.02)  # a click's precision
    assert int(page.attr("#map-canvas", "data-path-points")) > 20
    shot = tmp_path / "stored-plan.png"
    assert d.save_screenshot(str(shot)) and shot.stat().st_size > 10_000
    assert page.problems() == []


def test_zones_are_drawn_by_type_and_a_map_without_zones_has_none(live) -> None:
    """A stored map without a zone set: GET /v1/maps/{id}/zones answers 404 and nothing is
    drawn. A VDA 5050 zone set given to the page's showZones is drawn one polygon per zone
    with its type and listed; a zone with fewer than 3 vertices is not drawn."""
    server, page = live
    d = page.driver
    plan, request = _stored_plan(server, "map_id")
    map_id = request["map"]["map_id"]
    d.get(f"{server.url}/viewer?map={map_id}")
    page.wait("document.getElementById('map-canvas').dataset.zonesLoaded === 'true'",
              "the zones of the map")
    assert page.attr("#map-canvas", "data-zones") == "0"
    assert "no zones" in d.find_element("id", "zone-info").text
    square = [{"x": 2.0, "y": -0.4}, {"x": 2.9, "y": -0.4}, {"x": 2.9, "y": 0.6},
              {"x": 2.0, "y": 0.6}]
    zone_set = {"mapId": "corridor-1", "zoneSetId": "corridor-zones-1", "zones": [
        {"zoneId": "dock", "zoneType": "SPEED_LIMIT", "maximumSpeed": 0.2, "vertices": square},
        {"zoneId": "pillar", "zoneType": "BLOCKED",
         "vertices": [{"x": 2.6, "y": 1.1}, {"x": 2.9, "y": 1.1}, {"x": 2.75, "y": 1.4}]},
        {"zoneId": "lane", "zoneType": "DIRECTED", "direction": 0.0,
         "directedLimitation": "SOFT", "vertices": [
             {"x": -0.9, "y": -0.45}, {"x": 0.9, "y": -0.45}, {"x": 0.9, "y": -0.05},
             {"x": -0.9, "y": -0.05}]},
        {"zoneId": "gate", "zoneType": "RELEASE", "releaseLossBehavior": "STOP",
         "vertices": [{"x": 0.0, "y": 1.0}, {"x": 0.4, "y": 1.0}, {"x": 0.2, "y": 1.3}]},
        {"zoneId": "sliver", "zoneType": "PENALTY", "penaltyFactor": 0.5,
         "vertices": [{"x": 0.0, "y": 0.0}, {"x": 1.0, "y": 0.0}]},
    ]}
    drawn = d.execute_script("return window.trackplanViewer.showZones(arguments[0]);", zone_set)
    assert drawn == 4
    page.wait("parseFloat(document.getElementById('map-canvas').dataset.renderMs) >= 0",
              "a frame")
    assert page.attr("#map-canvas", "data-zones") == "4"
    assert page.attr("#map-canvas", "data-zone-types") == "SPEED_LIMIT,BLOCKED,DIRECTED,RELEASE"
    assert page.attr("#map-canvas", "data-zone-set") == "corridor-zones-1"
    items = d.find_elements("css selector", "#zone-list li")
    assert [(i.get_attribute("data-zone-id"), i.get_attribute("data-zone-type"),
             i.get_attribute("data-vertices")) for i in items] == [
        ("dock", "SPEED_LIMIT", "4"), ("pillar", "BLOCKED", "3"), ("lane", "DIRECTED", "4"),
        ("gate", "RELEASE", "3")]
    assert "0.2 m/s" in items[0].text
    assert "corridor-zones-1" in d.find_element("id", "zone-info").text
    # Unticking the box hides them from the drawing (the list stays).
    d.find_element("id", "show-zones").click()
    assert d.execute_script("return document.getElementById('show-zones').checked") is False
    d.find_element("id", "show-zones").click()
    assert page.problems() == []


def test_the_zone_set_of_a_stored_map_is_drawn(live) -> None:
    """PUT /v1/maps/{id}/zones on the live server, then /viewer?map=<id>: the page reads the
    set and draws one polygon per zone with its type; deleting the set leaves none."""
    server, page = live
    d = page.driver
    plan, request = _stored_plan(server, "map_id")
    map_id = request["map"]["map_id"]
    zone_set = {"mapId": "corridor-1", "zoneSetId": "corridor-zones-1", "zones": [
        {"zoneId": "dock", "zoneType": "SPEED_LIMIT", "maximumSpeed": 0.2, "vertices": [
            {"x": 2.0, "y": -0.4}, {"x": 2.9, "y": -0.4}, {"x": 2.9, "y": 0.9},
            {"x": 2.0, "y": 0.9}]},
        {"zoneId": "pillar", "zoneType": "BLOCKED", "vertices": [
            {"x": 2.5, "y": 1.1}, {"x": 2.9, "y": 1.1}, {"x": 2.9, "y": 1.4},
            {"x": 2.5, "y": 1.4}]}]}
    with httpx.Client(base_url=server.url, timeout=WAIT) as c:
        put = c.put(f"/v1/maps/{map_id}/zones", json=zone_set)
        assert put.status_code in (200, 201), put.text
        try:
            d.get(f"{server.url}/viewer?map={map_id}")
            page.wait("document.getElementById('map-canvas').dataset.zonesLoaded === 'true'",
                      "the zones of the map")
            assert page.attr("#map-canvas", "data-zones") == "2"
            assert page.attr("#map-canvas", "data-zone-types") == "SPEED_LIMIT,BLOCKED"
            assert page.attr("#map-canvas", "data-zone-set") == "corridor-zones-1"
            items = d.find_elements("css selector", "#zone-list li")
            assert [(i.get_attribute("data-zone-id"), i.get_attribute("data-vertices"))
                    for i in items] == [("dock", "4"), ("pillar", "4")]
            assert page.problems() == []
        finally:
            assert c.delete(f"/v1/maps/{map_id}/zones").status_code == 204
    d.get(f"{server.url}/viewer?map={map_id}")
    page.wait("document.getElementById('map-canvas').dataset.zonesLoaded === 'true'",
              "the zones of the map")
    assert page.attr("#map-canvas", "data-zones") == "0"
    assert page.problems() == []


def test_the_viewer_on_the_aws_warehouse_map(live, shared_data: Path) -> None:
    """The 1536 x 1504 AWS map: it loads, a frame after zooming stays cheap, and a plan made
    through the API is drawn."""
    server, page = live
    folder = shared_data / "rosmaps" / "aws_small_warehouse_002"
    with httpx.Client(base_url=server.url, timeout=120) as c:
        r = c.post("/v1/maps", files={"yaml": ("map.yaml", (folder / "map.yaml").read_bytes()),
                                      "image": ("map.pgm", (folder / "map.pgm").read_bytes())})
        assert r.status_code == 201, r.text
        map_id = r.json()["map_id"]
        image = c.get(f"/v1/maps/{map_id}/image")
        assert image.status_code == 200 and image.headers["content-type"] == "image/png"
    d = page.driver
    d.get(f"{server.url}/viewer?map={map_id}")
    page.wait("document.getElementById('map-canvas').dataset.mapLoaded === 'true'", "the map")
    assert page.attr("#map-canvas", "data-map-size") == "1536x1504"
    page.wait("document.getElementById('map-canvas').dataset.inflation !== 'none'",
              "the inflation image")
    frames = []
    for _ in range(5):
        d.find_element("id", "zoom-in").click()
        time.sleep(0.05)
        frames.append(float(page.attr("#map-canvas", "data-render-ms")))
    assert max(frames) < 250, frames
    assert page.problems() == []
