"""Shared test fixtures: where the test data lives.

Two places: ``tests/data/`` holds the project's own small maps (made by
``tests/data/generate.py``), so a clone alone runs the core suite; ``../shared/data`` beside the
repository holds the large public reference maps (nav2, AWS, the MovingAI benchmark), which
only a development checkout has. Tests that need the latter take the ``shared_data`` fixture and
skip, saying so, when it is absent. ``TRACKPLAN_SHARED_DATA`` points elsewhere (an empty
value or a missing folder runs the suite as a clone alone would).
"""

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed sequence of examples (reproducible, a failure names
# its example); local runs draw new ones each time and so keep exploring.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

#: The project's own test maps (committed).
PROJECT_DATA = Path(__file__).resolve().parent / "data"

_DEFAULT_SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SHARED_DATA = Path(os.environ.get("TRACKPLAN_SHARED_DATA", str(_DEFAULT_SHARED)) or "/nonexistent")

SHARED_DATA_ABSENT = (
    f"needs the reference maps in ../shared/data ({SHARED_DATA}), which is absent "
    "(a clone alone has only tests/data)"
)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """A run that collects no test fails (exit 1) instead of pytest's exit 5, which a wrapper
    could mistake for "nothing to do": CI must never pass on an empty selection."""
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None:
            reporter.write_line("no tests were collected: failing the run (exit 1, not 5)")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the repository; tests using it skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(SHARED_DATA_ABSENT)
    return SHARED_DATA


@pytest.fixture(scope="session")
def project_data() -> Path:
    """``tests/data``: the project's own small maps, always present."""
    return PROJECT_DATA


@pytest.fixture(scope="session")
def aisle(project_data):
    """tests/data's straight aisle map (an OccupancyGrid), for the footprint tests."""
    from trackplan.planner.maps import OccupancyGrid

    return OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / "aisle.yaml")


@pytest.fixture(scope="session")
def bend(project_data):
    """tests/data's bend map (an OccupancyGrid), for the footprint tests."""
    from trackplan.planner.maps import OccupancyGrid

    return OccupancyGrid.from_ros_yaml(project_data / "rosmaps" / "bend.yaml")


@pytest.fixture(scope="session")
def pg_server():
    """A real PostgreSQL server for the session (tests/pgserver.py: initdb + pg_ctl, as the
    ``postgres`` user under root); tests using it skip, saying why, where none can start."""
    from tests import pgserver

    try:
        server = pgserver.start()
    except pgserver.Unavailable as exc:
        pytest.skip(f"no PostgreSQL server for the tests: {exc}")
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def store_db(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty store location for each backend: an SQLite file path, or the URL of a
    new database on the session's PostgreSQL server (the same test runs against both)."""
    if request.param == "sqlite":
        return str(tmp_path / "store.db")
    return request.getfixturevalue("pg_server").database()
