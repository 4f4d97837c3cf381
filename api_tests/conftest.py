"""Fixtures of the API tests: an app on a tmp data dir (viser off), served by uvicorn on a free
loopback port in a thread, or as a subprocess for the restart test."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from server.app import create_app
from server.serving import uvicorn_config
from server.settings import Settings

# starlette's TestClient sends "Host: testserver": the tests' servers answer it too (the loopback
# names are the default; test_hardening_exposure checks that a foreign Host is refused)
os.environ.setdefault("APU_SERVO_ALLOWED_HOSTS", json.dumps(["127.0.0.1", "localhost", "testserver"]))

ROOT = Path(__file__).resolve().parent.parent


def make_settings(tmp: Path, **kw: Any) -> Settings:
    return Settings(viser=False, data_dir=tmp, job_workers=1, **kw)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


@pytest.fixture
def compiled() -> None:
    """The compiled path is loaded in this process: a test that compares two answers gets both
    from one path (a fresh server answers on the scipy path while it compiles, ``server.warmup``)."""
    from server import warmup

    warmup.start()
    assert warmup.wait(600), "the compiled path did not load"


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


class ThreadServer:
    """The app served in a thread as ``apu-servo serve`` serves it (``server.serving``: the same
    protocol and connection limits, from the app's settings), on a free loopback port."""

    def __init__(self, app: Any) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.server = uvicorn.Server(uvicorn_config(app.state.settings, app, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> ThreadServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.server.should_exit = True
        self.thread.join(30)
        self.sock.close()


@pytest.fixture
def live_server(settings: Settings) -> Iterator[ThreadServer]:
    with ThreadServer(create_app(settings)) as srv:
        yield srv


def free_port() -> int:
    """A free loopback port (the one helper of the API and browser tests)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ProcessServer:
    """``apu-servo serve`` as a subprocess (so that a test can kill it)."""

    def __init__(self, data_dir: Path, port: int | None = None, **env: str) -> None:
        self.port = port or free_port()
        self.env = {
            **os.environ,
            "APU_SERVO_VISER": "false",
            "APU_SERVO_DATA_DIR": str(data_dir),
            "APU_SERVO_JOB_WORKERS": "1",
            **env,
        }
        self.log = data_dir / f"server-{self.port}.log"
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> ProcessServer:
        cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port)]
        cmd += ["--log-level", "warning"]
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(cmd, cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {self.log.read_text()[-2000:]}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + "/api/health", timeout=2).status_code == 200:
                    return self
            time.sleep(0.2)
        raise RuntimeError("server did not answer /api/health")

    def children(self) -> list[int]:
        """PIDs of the server's child processes (its job workers), read from /proc."""
        assert self.proc is not None
        out: list[int] = []
        todo = [self.proc.pid]
        while todo:
            pid = todo.pop()
            for task in Path(f"/proc/{pid}/task").glob("*"):
                with contextlib.suppress(OSError):
                    kids = [int(x) for x in (task / "children").read_text().split()]
                    out += kids
                    todo += kids
        return sorted(set(out))

    def kill(self) -> None:
        """SIGKILL the server (no clean shutdown), then its workers, each by its PID."""
        assert self.proc is not None
        kids = self.children()
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)
        for pid in kids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            kids = self.children()
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
            for pid in kids:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


def parse_sse(lines: Iterator[str]) -> Iterator[dict[str, Any]]:
    """Events as a browser's EventSource dispatches them (WHATWG: event, data lines, id, comments)."""
    event, data, last_id = "", [], None
    for raw in lines:
        line = raw.rstrip("\r")
        if line == "":
            if data:
                yield {"event": event or "message", "data": "\n".join(data), "id": last_id}
            event, data = "", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if field == "event":
            event = value
        elif field == "data":
            data.append(value)
        elif field == "id":
            last_id = value


def sse_events(lines: Iterator[str]) -> list[dict[str, Any]]:
    out = []
    for ev in parse_sse(lines):
        out.append({**ev, "json": json.loads(ev["data"])})
        if ev["event"] in ("end", "error"):
            break
    return out
