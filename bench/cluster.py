"""Real processes on loopback for the multi-replica test and bench: ``trackplan serve``
replicas and an nginx in front of them, each started and stopped with bounded waits. Nothing
here is a stand-in: the same binaries a deployment runs. (The PostgreSQL server they share is
tests/pgserver.py's, the one the store tests use.)

- :class:`Replica`: ``trackplan serve`` on a free port with the given ``TRACKPLAN_*``
  environment; ``kill()`` is ``kill -9`` of the server process (its workers follow it, see
  app/workers.py).
- :class:`Nginx`: deploy/nginx.conf rendered for loopback (:func:`render_nginx_conf`): the
  compose service name ``replica:8000`` becomes one ``server`` line per replica with the same
  parameters, the listen address a free loopback port, the logs files in its folder; every
  other directive (timeouts, body limit, ``proxy_next_upstream``, the problem+json error pages)
  is the deployed one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
NGINX_CONF = REPO / "deploy" / "nginx.conf"
START_TIMEOUT = 180.0  # s, bounded wait for a replica's /readyz (cold caches on a busy machine)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(proc: subprocess.Popen, timeout: float) -> None:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)


# -- trackplan replicas -----------------------------------------------------------------------
class Replica:
    """``trackplan serve`` on 127.0.0.1:<free port>; its JSON log lines go to a file."""

    def __init__(self, folder: Path, env: dict[str, str], name: str = "replica") -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.url = f"http://{self.address}"
        self.log = folder / f"{name}-{self.port}.log"
        self.env = {**os.environ, "TRACKPLAN_LOG_LEVEL": "WARNING", **env}
        self.proc: subprocess.Popen | None = None

    def start(self) -> Replica:
        """Start the process; :meth:`wait_ready` waits for ``/readyz``."""
        log = open(self.log, "wb")  # noqa: SIM115 - the server writes to it until it exits
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "trackplan.app.cli", "serve", "--host", "127.0.0.1",
             "--port", str(self.port)],
            cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        return self

    def wait_ready(self, timeout: float = START_TIMEOUT) -> Replica:
        assert self.proc is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the replica exited: {self.log.read_text()[-4000:]}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=2).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"the replica was not ready in {timeout} s: "
                           f"{self.log.read_text()[-4000:]}")

    def kill(self) -> None:
        """``kill -9`` of the server process."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self, timeout: float = 60.0) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            _wait(self.proc, timeout)


def start_replicas(folder: Path, envs: list[dict[str, str]]) -> list[Replica]:
    """Start one replica per environment, all at once, and wait until each is ready."""
    replicas = [Replica(folder, env, name=f"replica{i}").start() for i, env in enumerate(envs)]
    try:
        for r in replicas:
            r.wait_ready()
    except BaseException:
        for r in replicas:
            r.stop()
        raise
    return replicas


# -- nginx --------------------------------------------------------------------------------------
def nginx_bin() -> str | None:
    return shutil.which("nginx") or next(
        (p for p in ("/usr/sbin/nginx", "/usr/local/sbin/nginx") if os.access(p, os.X_OK)), None)


def render_nginx_conf(upstreams: list[str], listen: int, folder: Path) -> str:
    """deploy/nginx.conf for loopback: ``server replica:8000 <params>;`` becomes one line per
    address of ``upstreams`` with the same parameters, ``listen 8080`` becomes
    ``127.0.0.1:<listen>``, the access log and temporary files go to ``folder``."""
    text = NGINX_CONF.read_text()
    server = re.search(r"^(\s*)server replica:8000([^;]*);$", text, re.MULTILINE)
    if server is None or "listen 8080;" not in text or "access_log /dev/stdout" not in text:
        raise RuntimeError("deploy/nginx.conf no longer has the lines render_nginx_conf "
                           "replaces (server replica:8000, listen 8080, access_log)")
    indent, params = server.groups()
    lines = "\n".join(f"{indent}server {a}{params};" for a in upstreams)
    text = text[:server.start()] + lines + text[server.end():]
    text = text.replace("listen 8080;", f"listen 127.0.0.1:{listen};")
    temp = "".join(f"    {kind}_temp_path {folder / kind};\n"
                   for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi"))
    text = text.replace("access_log /dev/stdout", f"access_log {folder / 'access.log'}")
    return text.replace("http {\n", "http {\n" + temp, 1)


class Nginx:
    """nginx with :func:`render_nginx_conf` in front of ``upstreams`` (host:port strings)."""

    def __init__(self, folder: Path, upstreams: list[str]) -> None:
        binary = nginx_bin()
        if binary is None:
            raise RuntimeError("nginx is not installed")
        self.binary = binary
        self.folder = folder / f"nginx-{free_port()}"
        self.folder.mkdir(parents=True)
        (self.folder / "logs").mkdir()
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.conf = self.folder / "nginx.conf"
        self.conf.write_text(render_nginx_conf(upstreams, self.port, self.folder))
        self.proc: subprocess.Popen | None = None

    def _argv(self, *extra: str) -> list[str]:
        return [self.binary, "-p", str(self.folder), "-c", str(self.conf), *extra, "-g",
                f"daemon off; pid {self.folder / 'nginx.pid'}; "
                f"error_log {self.folder / 'error.log'};"]

    def start(self) -> Nginx:
        check = subprocess.run(self._argv("-t"), capture_output=True, text=True, timeout=30)
        if check.returncode != 0:
            raise RuntimeError(f"nginx -t: {check.stderr}")
        self.proc = subprocess.Popen(self._argv(), stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"nginx exited: {(self.folder / 'error.log').read_text()}")
            try:
                httpx.get(f"{self.url}/livez", timeout=2)
                return self
            except httpx.TransportError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError("nginx did not answer in 30 s")

    def access_log(self) -> list[dict]:
        """The JSON access log lines (deploy/nginx.conf's log_format)."""
        path = self.folder / "access.log"
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGQUIT)  # graceful: finish the requests in flight
            _wait(self.proc, 30)
