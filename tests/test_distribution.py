"""The distribution installs one import namespace, ``trackplan``, so it coexists with
python-control (import name ``control``) and with the many projects that own ``app``.

The folders app/, planner/ and control/ are mapped to trackplan.app, ... by pyproject.toml's
``[tool.setuptools]`` packages and package-dir (docs/architecture.md, Layout). The fast checks
read the installed distribution's file list and pyproject.toml; the slow ones build the wheel
and install it beside the real python-control in a scratch environment.
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import shutil
import subprocess
import sys
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCE_FOLDERS = ("app", "planner", "control")  # installed as trackplan.<folder>
CLASHING = {"app", "planner", "control"}  # top-level names that must not be installed
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def _editable_mapping(dist: importlib.metadata.Distribution) -> dict[str, str] | None:
    """The import-name -> folder map of setuptools' editable finder, if this is an editable
    install (its RECORD then lists the finder, not the package files)."""
    for f in dist.files or ():
        if f.name.startswith("__editable___") and f.name.endswith("_finder.py"):
            tree = ast.parse(Path(f.locate()).read_text(encoding="utf-8"))
            for node in tree.body:
                if isinstance(node, ast.AnnAssign | ast.Assign):
                    targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets
                    if any(getattr(t, "id", None) == "MAPPING" for t in targets):
                        return ast.literal_eval(node.value)
    return None


def installed_distribution() -> importlib.metadata.Distribution:
    """The installed trackplan (the one with a RECORD): a source tree's ``trackplan.egg-info``,
    which setuptools leaves beside the code and whose file list is the source list, is not it."""
    for dist in importlib.metadata.distributions(name="trackplan"):
        if dist.read_text("RECORD") is not None:
            return dist
    pytest.fail("trackplan is not installed (pip install -e . or make test)")


def test_installed_files_live_under_trackplan() -> None:
    dist = installed_distribution()
    files = dist.files
    assert files, "the installed trackplan has no RECORD"
    tops = {f.parts[0] for f in files if f.suffix == ".py" and not f.name.startswith("__editable")}
    assert tops <= {"trackplan"}, f"installed .py files outside trackplan/: {sorted(tops)}"
    top_level = (dist.read_text("top_level.txt") or "trackplan").split()
    assert set(top_level) == {"trackplan"}
    mapping = _editable_mapping(dist)
    if mapping is not None:  # editable (make's install): what the finder serves
        assert {name.split(".")[0] for name in mapping} == {"trackplan"}
        assert not CLASHING & set(mapping)
    for name in CLASHING:
        # Whatever the source tree puts on sys.path, the distribution itself owns no such name.
        assert not any(f.parts[0] == name for f in files), name


def test_every_package_folder_is_listed_in_pyproject() -> None:
    """A new subpackage (a folder with __init__.py) cannot be forgotten in ``packages``."""
    listed = set(SETUPTOOLS["packages"])
    found = {"trackplan"}
    for folder in SOURCE_FOLDERS:
        for init in sorted((REPO / folder).rglob("__init__.py")):
            rel = init.parent.relative_to(REPO)
            if "__pycache__" in rel.parts:
                continue
            found.add(".".join(("trackplan", *rel.parts)))
    assert found - listed == set(), (
        "add these to [tool.setuptools] packages in pyproject.toml: "
        f"{sorted(found - listed)}"
    )
    assert listed - found == set(), f"listed but no such folder: {sorted(listed - found)}"
    assert SETUPTOOLS["package-dir"] == {
        "trackplan": "trackplan",
        **{f"trackplan.{folder}": folder for folder in SOURCE_FOLDERS},
    }


def _build_wheel(tmp: Path) -> Path:
    """The wheel of a copy of the source (the build leaves nothing in the worktree)."""
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    for folder in ("trackplan", *SOURCE_FOLDERS):
        shutil.copytree(REPO / folder, src / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    out = tmp / "wheel"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(src)],
        capture_output=True, text=True, timeout=300,
    )
    if proc.returncode != 0:
        if "Could not find a version" in proc.stderr or "No matching distribution" in proc.stderr:
            pytest.skip("building the wheel needs setuptools>=68 from an index, unreachable here")
        pytest.fail(f"pip wheel failed:\n{proc.stderr[-2000:]}")
    (wheel,) = out.glob("trackplan-*.whl")
    return wheel


@pytest.mark.slow
def test_wheel_holds_only_the_trackplan_namespace(tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path)
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"trackplan", f"trackplan-{importlib.metadata.version('trackplan')}.dist-info"}
    for folder in SOURCE_FOLDERS:  # every source module is in the wheel, under the namespace
        for py in (REPO / folder).rglob("*.py"):
            rel = py.relative_to(REPO / folder).as_posix()
            assert f"trackplan/{folder}/{rel}" in names, rel
    for data in (REPO / "app" / "viewer").iterdir():  # the viewer's page, script and style
        assert f"trackplan/app/viewer/{data.name}" in names, data.name
    # the OpenAPI document's plan example (app/schemas/make_examples.py)
    assert "trackplan/app/schemas/plan_response_example.json" in names


@pytest.mark.slow
def test_coexists_with_python_control(tmp_path: Path) -> None:
    """trackplan's wheel and the real python-control in one environment: both import."""
    wheel = _build_wheel(tmp_path)
    env = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env)
    python = env / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    # numpy, scipy, casadi, ... come from this environment (a path entry, so its .pth files,
    # the editable trackplan among them, are not processed); both packages go into the scratch.
    site = Path(importlib.metadata.distribution("numpy").locate_file(""))
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path("
                              "'purelib'))"], capture_output=True, text=True, check=True)
    scratch_site = Path(purelib.stdout.strip())
    scratch_site.mkdir(parents=True, exist_ok=True)
    (scratch_site / "deps-from-trackplan-venv.pth").write_text(f"{site}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
         str(wheel), "control"],
        capture_output=True, text=True, timeout=300,
    )
    if proc.returncode != 0:
        pytest.skip(f"could not install python-control (offline?): {proc.stderr[-300:]}")
    check = (  # noqa: UP031 - the snippet's own braces stay literal
        "import control, trackplan, trackplan.control\n"
        "from trackplan import simulate, plan\n"
        "from trackplan.control.references import paper_test1\n"
        "assert control.__file__.startswith(%r), control.__file__\n"
        "assert hasattr(control, 'tf') and hasattr(control, 'lqr')\n"  # python-control's own
        "assert trackplan.control.__file__.startswith(%r)\n"
        "sys_ = control.tf([1.0], [1.0, 1.0])\n"
        "robot = trackplan.SimRobot(v_min=0.5, v_max=1.5, omega_max=5.0)\n"
        "r = simulate(paper_test1(duration=2.0), robot=robot,\n"
        "             gains=trackplan.Gains(0.5, 10.0, 5.0), dt=0.01)\n"
        "print(trackplan.__version__, control.__version__, r.metrics.bound_violations)\n"
    ) % (str(scratch_site), str(scratch_site))
    run = subprocess.run([str(python), "-c", check], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path, env={**os.environ, "PYTHONPATH": ""})
    assert run.returncode == 0, run.stderr[-3000:]
    ours, theirs, violations = run.stdout.split()
    assert ours == importlib.metadata.version("trackplan")
    assert theirs.split(".")[0].isdigit() and violations == "0"
