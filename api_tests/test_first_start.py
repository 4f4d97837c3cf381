"""The first start on a fresh install: the server answers at once on the scipy path while the
compiled path compiles in a child process, then switches. Also: two servers on one host with only
``--port`` different (viser takes a free loopback port), and ``serve --help`` lists every setting.

The fresh install is a server subprocess whose numba cache directory (``NUMBA_CACHE_DIR``) is an
empty temporary folder, so the compiled path really compiles. Nothing waits on a clock: every wait
is for a state, with a generous ceiling.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from server.cli import build_parser
from server.settings import Settings

from .conftest import free_port

ROOT = Path(__file__).resolve().parent.parent
SIM = {"scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 1.0}}


@contextlib.contextmanager
def _serve(tmp: Path, port: int, **env: str) -> Iterator[tuple[subprocess.Popen[bytes], str, float]]:
    """``apu-servo serve --port <port>``; yields the process, its URL and when it was started."""
    log = open(tmp / f"server-{port}.log", "w")  # noqa: SIM115 (open for the process's life)
    full = {
        **os.environ,
        "APU_SERVO_DATA_DIR": str(tmp / f"data-{port}"),
        "APU_SERVO_JOB_WORKERS": "1",
        "PYTHONPATH": str(ROOT),
        **env,
    }
    full.pop("APU_SERVO_VISER_PORT", None)
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--log-level", "warning"],
        cwd=ROOT,
        env=full,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        yield proc, f"http://127.0.0.1:{port}", t0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _wait_health(proc: subprocess.Popen[bytes], url: str, log: Path, ceiling: float = 120) -> dict:
    deadline = time.monotonic() + ceiling
    while True:
        with contextlib.suppress(httpx.HTTPError):
            r = httpx.get(url + "/api/health", timeout=5)
            if r.status_code == 200:
                return r.json()
        if proc.poll() is not None or time.monotonic() > deadline:
            pytest.fail(f"the server did not answer:\n{log.read_text()[-3000:]}")
        time.sleep(0.1)


def test_fresh_install_answers_on_the_scipy_path_then_switches(tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    port = free_port()
    with _serve(tmp_path, port, NUMBA_CACHE_DIR=str(cache)) as (proc, url, t0):
        log = tmp_path / f"server-{port}.log"
        health = _wait_health(proc, url, log)
        assert health["solver_path"] == "scipy", "the server waited for the compile before answering"
        r = httpx.post(url + "/api/simulate", json=SIM, timeout=60)
        first = time.monotonic() - t0
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["solver_path"] == "scipy"
        assert body["scenario"]["solver"]["method"] == "LSODA"
        print(f"first simulation answered {first:.1f} s after the start (scipy path)")
        # the compile holds no lock in the server: health and the scipy path answer meanwhile
        answered = 0
        deadline = time.monotonic() + 900  # a compile from scratch on a loaded machine
        while True:
            h = httpx.get(url + "/api/health", timeout=10).json()
            if h["solver_path"] == "compiled":
                break
            answered += 1
            assert time.monotonic() < deadline, f"the compiled path never came:\n{log.read_text()[-3000:]}"
            time.sleep(0.5)
        print(f"compiled path ready {time.monotonic() - t0:.1f} s after the start; {answered} health checks")
        r = httpx.post(url + "/api/simulate", json=SIM, timeout=60)
        assert r.status_code == 200 and r.json()["solver_path"] == "compiled"
        assert r.json()["scenario"]["solver"]["method"] == "Rodas4"
        # the child filled the cache dir we gave it, and the log says it compiled
        assert any(cache.rglob("*.nbi")), "numba's cache in NUMBA_CACHE_DIR stayed empty"
        assert "compiled the model's fast path" in log.read_text(), log.read_text()[-3000:]


def test_two_servers_on_one_host_with_only_the_port_different(tmp_path: Path) -> None:
    a, b = free_port(), free_port()
    with _serve(tmp_path, a) as (pa, ua, _), _serve(tmp_path, b) as (pb, ub, _):
        for proc, url, port in ((pa, ua, a), (pb, ub, b)):
            _wait_health(proc, url, tmp_path / f"server-{port}.log")
            page = httpx.get(url + "/viser/", timeout=10)
            assert page.status_code == 200
        assert pa.poll() is None and pb.poll() is None, "one of the two servers exited"


def test_serve_help_lists_every_setting(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--help"])
    out = capsys.readouterr().out
    readme = (ROOT / "README.md").read_text()
    for name in Settings.model_fields:
        env = f"APU_SERVO_{name.upper()}"
        assert env in out, f"serve --help does not list {env}"
        assert env in readme, f"the README does not list {env}"
    assert Settings.model_fields["viser_port"].default == 0


def test_t_end_errors_quote_the_range_the_server_allows(client) -> None:
    top = client.app.state.settings.max_t_end
    for t_end in (0, "0 s", 120, 5000):
        r = client.post("/api/simulate", json={"scenario": {"kind": "feedforward_step", "t_end": t_end}})
        assert r.status_code == 422
        item = r.json()["detail"][0]
        assert item["loc"] == ["body", "scenario", "t_end"]
        assert f"0.001 .. {top:g} s" in item["msg"], item["msg"]
        assert "3600" not in item["msg"]
        assert item["ctx"]["maximum"] == top


def test_docs_and_redoc_are_served_offline(client) -> None:
    for path in ("/docs", "/redoc"):
        html = client.get(path).text
        assert "cdn.jsdelivr.net" not in html and "unpkg.com" not in html, f"{path} loads from a CDN"
        for src in [x.split('"')[0] for x in html.split('src="')[1:]] + [
            x.split('"')[0] for x in html.split('href="')[1:]
        ]:
            if src.startswith("/"):
                assert client.get(src).status_code == 200, f"{path}: {src} is not served"
