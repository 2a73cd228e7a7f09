"""The README's curl walkthrough works as written: its ``sh`` blocks marked
``<!-- walkthrough -->`` run, in order and in one shell, against a real ``trackplan serve`` on
loopback (the port substituted for 8000), from a folder that sees the repository's
``tests/data``; what the README says they print is what they print."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.app.test_server import Server

pytestmark = pytest.mark.slow  # a real server process

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
MARK = "<!-- walkthrough"


def walkthrough_blocks(text: str) -> list[str]:
    return re.findall(r"<!-- walkthrough(?! output)[^>]*-->\n```sh\n(.*?)```", text, flags=re.S)


def walkthrough_outputs(text: str) -> list[str]:
    return re.findall(r"<!-- walkthrough output[^>]*-->\n```json\n(.*?)```", text, flags=re.S)


def close(readme: object, got: object, where: str = "") -> list[str]:
    """Differences between a document the README shows and the one the server gave: the same
    keys and strings, numbers to 3 decimals."""
    if isinstance(readme, dict) and isinstance(got, dict):
        out = [f"{where}.{k}: not in the answer" for k in readme.keys() - got.keys()]
        out += [f"{where}.{k}: not in the README" for k in got.keys() - readme.keys()]
        return out + [d for k in readme.keys() & got.keys()
                      for d in close(readme[k], got[k], f"{where}.{k}")]
    if isinstance(readme, float | int) and isinstance(got, float | int):
        return [] if math.isclose(readme, got, abs_tol=1e-3) else [f"{where}: {readme} != {got}"]
    return [] if readme == got else [f"{where}: {readme!r} != {got!r}"]


def test_the_walkthrough_is_there() -> None:
    text = README.read_text(encoding="utf-8")
    blocks = walkthrough_blocks(text)
    assert len(blocks) >= 4
    joined = "\n".join(blocks)
    for needle in ("-F yaml=@tests/data/rosmaps/", "/v1/maps", '"map_id": "', "/v1/plans",
                   "/v1/simulations", "/viewer"):
        assert needle in joined, needle
    assert "127.0.0.1:8000" in joined and "localhost" not in joined


def run_blocks(tmp_path: Path, blocks: list[str], timeout: float
               ) -> tuple[Path, subprocess.CompletedProcess, int]:
    """The README's shell blocks in order, as one ``bash -e`` script in a fresh folder (with
    the repository's tests/ beside it) against a live server on its own port: (the folder,
    the finished script, which exited 0, the port)."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "tests").symlink_to(REPO / "tests", target_is_directory=True)
    server = Server(tmp_path, tmp_path / "maps.db").start()
    try:
        script = "set -euo pipefail\n" + "\n".join(
            block.replace("127.0.0.1:8000", f"127.0.0.1:{server.port}") for block in blocks)
        done = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True,
                              timeout=timeout)
    finally:
        assert server.stop(), server.log.read_text()
    assert done.returncode == 0, done.stdout + done.stderr
    return work, done, server.port


def test_the_walkthrough_runs_against_a_live_server(tmp_path: Path) -> None:
    if shutil.which("curl") is None or shutil.which("python3") is None:
        pytest.skip("the walkthrough needs curl and python3 on PATH")
    text = README.read_text(encoding="utf-8")
    work, done, port = run_blocks(tmp_path, walkthrough_blocks(text), timeout=120)
    lines = done.stdout.splitlines()

    map_id = lines[0]
    assert re.fullmatch(r"[0-9a-f]{64}", map_id), done.stdout
    info = json.loads((work / "map.json").read_text())
    assert (info["name"], info["rows"], info["cols"]) == ("corridor", 40, 80)

    # "It prints `3.62 m in 9.51 s`"
    said = re.search(r"It prints `([^`]+)`", text)
    assert said and said.group(1) in lines, (said and said.group(1), done.stdout)
    plan = json.loads((work / "plan.json").read_text())
    assert plan["key_points"][0]["status"] == "passed"
    assert plan["report"]["warnings"] == []

    metrics = json.loads((work / "run.json").read_text())["metrics"]
    assert metrics["bound_violations"] == 0
    assert metrics["max_error"] < 5e-5  # "about 0.02 mm"
    assert f"open http://127.0.0.1:{port}/viewer?map={map_id}" in lines

    problem = json.loads(lines[-1])
    (shown,) = walkthrough_outputs(text)
    diffs = close(json.loads(shown), problem)
    assert not diffs, diffs


FLEET_MARK = re.compile(r"<!-- fleet walkthrough -->\n```sh\n(.*?)```", flags=re.S)
FLEET_OUTPUT = re.compile(r"<!-- fleet walkthrough output -->\n```text\n(.*?)```", flags=re.S)


def test_the_fleet_walkthrough_runs_against_a_live_server(tmp_path: Path) -> None:
    """The fleet section: a ROS map, a batch of three plans (one bad), the first plan's VDA
    5050 order; it prints what the README shows, and the order is valid by the official
    schema where ../shared/data has it."""
    if shutil.which("curl") is None or shutil.which("python3") is None:
        pytest.skip("the walkthrough needs curl and python3 on PATH")
    text = README.read_text(encoding="utf-8")
    blocks = FLEET_MARK.findall(text)
    assert len(blocks) >= 4
    joined = "\n".join(blocks)
    for needle in ("-F yaml=@tests/data/rosmaps/", "/zones", "/v1/plans/batch",
                   "/vda5050?version="):
        assert needle in joined, needle
    (shown,) = FLEET_OUTPUT.findall(text)
    work, done, _ = run_blocks(tmp_path, blocks, timeout=180)
    assert done.stdout.splitlines() == shown.splitlines(), done.stdout

    results = json.loads((work / "batch.json").read_text())["results"]
    order = json.loads((work / "order.json").read_text())
    assert order["orderId"] == results[0]["plan"]["plan_id"]
    samples = results[0]["plan"]["trajectory"]["samples"]
    goal = order["nodes"][-1]["nodePosition"]
    assert (goal["x"], goal["y"]) == pytest.approx((samples[-1]["x"], samples[-1]["y"]),
                                                   abs=1e-6)
    schema_file = REPO.parent / "shared" / "data" / "vda5050" / "order.schema.v2.1.0.json"
    if schema_file.is_file():
        jsonschema = pytest.importorskip("jsonschema")
        jsonschema.validate(order, json.loads(schema_file.read_text()))
