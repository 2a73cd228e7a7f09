"""A real PostgreSQL server for the tests: initdb + pg_ctl in a temporary folder, on a free
loopback port, with its socket in that folder.

Debian's ``postgresql`` package (``.ci/run`` installs it) puts the programs in
``/usr/lib/postgresql/<major>/bin``. ``initdb`` refuses to run as root, so under root (CI) the
server runs as the ``postgres`` user the package creates (``runuser -u postgres``), in a
folder handed to that user. :func:`start` raises :class:`Unavailable` with the reason when no
server can start (no binaries, no ``postgres`` user, initdb failing), which the fixture turns
into a skip that says so.

The server trusts loopback connections (any password is accepted, so URLs with a password
exercise the redaction), and runs with ``fsync=off`` for speed: the tests kill trackplan, never
the database server, and a commit acknowledged to trackplan is then on the server either way.
Its ``synchronous_commit`` default is ``off``, so a test can see the map store turn it on for
its own transactions.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from pathlib import Path


class Unavailable(RuntimeError):
    """No PostgreSQL server can be started here (the message says why)."""


def _bindir() -> Path:
    for candidate in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if Path(candidate, "initdb").is_file() and Path(candidate, "pg_ctl").is_file():
            return Path(candidate)
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).parent
    raise Unavailable("no PostgreSQL server programs (initdb, pg_ctl) found: install Debian's "
                      "postgresql package (.ci/run does)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """A running test server; :meth:`database` creates a fresh database and gives its URL."""

    def __init__(self, root: Path, port: int, bindir: Path, user: str | None) -> None:
        self.root = root
        self.port = port
        self.bindir = bindir
        self.user = user  # run the programs as this user (None: as ourselves)

    def _cmd(self, *args: str) -> list[str]:
        return ["runuser", "-u", self.user, "--", *args] if self.user else list(args)

    def url(self, database: str = "postgres", password: str = "secret") -> str:
        return f"postgresql://postgres:{password}@127.0.0.1:{self.port}/{database}"

    def database(self, password: str = "secret") -> str:
        """A new empty database's URL (with a password, which the server ignores)."""
        import psycopg

        name = "t_" + uuid.uuid4().hex[:16]
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name, password)

    def stop(self) -> None:
        subprocess.run(self._cmd(str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"),
                                 "-m", "immediate", "-w", "stop"),
                       capture_output=True, timeout=60, check=False)
        shutil.rmtree(self.root, ignore_errors=True)


def start() -> PostgresServer:
    """Start a server (see the module docstring); raises :class:`Unavailable`."""
    try:
        import psycopg  # noqa: F401
    except ImportError as exc:  # pragma: no cover - a runtime dependency
        raise Unavailable(f"psycopg is not importable: {exc}") from None
    bindir = _bindir()
    user = None
    if os.geteuid() == 0:
        try:
            pw = pwd.getpwnam("postgres")
        except KeyError:
            raise Unavailable("running as root, and initdb refuses root, but there is no "
                              "'postgres' user to run the server as") from None
        if shutil.which("runuser") is None:
            raise Unavailable("running as root without runuser to start the server as "
                              "'postgres'")
        user = "postgres"
    root = Path(tempfile.mkdtemp(prefix="trackplan-pg-"))
    if user:
        os.chown(root, pw.pw_uid, pw.pw_gid)
    os.chmod(root, 0o700)
    server = PostgresServer(root, _free_port(), bindir, user)
    data = root / "data"
    init = subprocess.run(
        server._cmd(str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres",
                    "--no-sync", "-E", "UTF8"),
        capture_output=True, text=True, timeout=120, check=False)
    if init.returncode != 0:
        shutil.rmtree(root, ignore_errors=True)
        raise Unavailable(f"initdb failed: {(init.stderr or init.stdout).strip()[-500:]}")
    options = (f"-p {server.port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off "
               "-c synchronous_commit=off -c full_page_writes=off -c max_connections=200")
    run = subprocess.run(
        server._cmd(str(bindir / "pg_ctl"), "-D", str(data), "-o", options,
                    "-l", str(root / "server.log"), "-w", "-t", "60", "start"),
        capture_output=True, text=True, timeout=120, check=False)
    if run.returncode != 0:
        log = ""
        with contextlib.suppress(OSError):
            log = (root / "server.log").read_text()[-500:]
        server.stop()
        raise Unavailable(f"pg_ctl start failed: {run.stderr.strip()[-300:]} {log}")
    return server
