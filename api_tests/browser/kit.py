"""The browser tier's kit: its constants, the server it drives, and the helpers its modules share.

Debian's ``/usr/bin/chromium`` is driven by Playwright (never a downloaded browser). The server is
``apu-servo serve`` as a subprocess (``SERVE``: the serving module's limits and proxy options, as a
user gets them) on a free loopback port, viser on a free loopback port of its own, a temporary data
directory. The fixtures (conftest) start one of each for the whole tier.

Every wait is for a state of the page, with a generous ceiling; nothing is timed. Where chromium
or Playwright is missing the tier skips with the reason, and under ``CI=true`` it fails instead.
Screenshots go to ``test-artifacts/browser/``.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from ..conftest import free_port

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = ROOT / "test-artifacts" / "browser"
IN_CI = os.environ.get("CI", "").lower() == "true"
CHROME_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# the page's server as `apu-servo serve` runs it (server/serving.py: its limits and proxy options)
SERVE = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1"]
LONG = 120_000  # ms: a generous ceiling for any state of the page (a loaded machine)


def unavailable(why: str) -> None:
    if IN_CI:
        pytest.fail(f"browser tests cannot run under CI=true: {why}")
    pytest.skip(f"browser tests skipped: {why}")


class Server:
    """``apu-servo serve --port <port>`` as a subprocess, which can be stopped and started again on
    the same port and data directory (the restart test). ``env`` adds settings (a token)."""

    def __init__(self, data: Path, env: dict[str, str] | None = None) -> None:
        self.port, self.data, self.extra = free_port(), data, env or {}
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen[bytes] | None = None
        self.starts = 0

    def log(self) -> str:
        return (self.data / f"server-{self.starts}.log").read_text()[-3000:]

    def start(self) -> None:
        self.starts += 1
        log = open(self.data / f"server-{self.starts}.log", "w")  # noqa: SIM115 (the process's life)
        env = {**os.environ, "APU_SERVO_DATA_DIR": str(self.data), "PYTHONPATH": str(ROOT), **self.extra}
        env.pop("APU_SERVO_VISER_PORT", None)  # a free loopback port, as a user's serve gets
        self.proc = subprocess.Popen(
            [*SERVE, "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 180
        health = self.url + "/api/health"
        while True:
            with contextlib.suppress(OSError), urllib.request.urlopen(health, timeout=5) as r:
                if r.status == 200:
                    return
            if self.proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail("the server did not start:\n" + self.log())
            time.sleep(0.2)

    def stop(self) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.proc = None


NO_LOOP = """document.addEventListener("DOMContentLoaded", () => {
  const box = document.querySelector("#loop");
  if (box) box.checked = false;
});"""


def open_page(
    browser: Any,
    url: str,
    width: int = 1400,
    height: int = 900,
    *,
    init_script: str | None = None,
    timeout: int = LONG,
    loop: bool = False,
    **context: Any,
) -> Any:
    """A page in a context of its own at ``width`` x ``height``, at ``url``; its uncaught errors
    collect in ``page.errors``, the requests it makes in ``page.requests``.

    Unless ``loop``, the page's *loop* box starts unticked: each run plays once and the page goes
    quiet. A page that loops its run keeps more than a core busy rendering in software (the plots'
    cursors and the 3D scene at each frame), which the tier's other pages and the suite's other
    worker would wait behind; the tests that need a playing page start playback themselves."""
    ctx = browser.new_context(viewport={"width": width, "height": height}, **context)
    pg = ctx.new_page()
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.requests = []
    pg.on("request", lambda r: pg.requests.append(r.url))
    pg.set_default_timeout(timeout)
    if not loop:
        pg.add_init_script(NO_LOOP)
    if init_script:
        pg.add_init_script(init_script)
    pg.goto(url)
    return pg


def shot(page: Any, name: str) -> Path:
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path


def dismiss_notice(page: Any) -> None:
    """Close viser's notice about software WebGL (headless chromium): it would cover the scene."""
    close = page.frame_locator("#scene").locator(".mantine-Notification-closeButton")
    with contextlib.suppress(Exception):
        for _ in range(close.count()):
            # a DOM click: the notice keeps moving ("not stable") while the scene renders
            close.first.evaluate("b => b.click()")


def scene_pixels(page: Any) -> Any:
    """The scene iframe's pixels as an (h, w, 3) array."""
    import numpy as np
    from PIL import Image

    png = page.locator("#scene").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def scene_drawn(px: Any) -> bool:
    """The plate's orange or the crank's blue shows: the scene drew the mechanism."""
    import numpy as np

    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    orange = (r > 150) & (g > 70) & (g < 160) & (b < 90)
    return int(np.count_nonzero(orange)) > 200


def wait_run(page: Any, n: int) -> None:
    """Until the page has made at least ``n`` runs and none is in flight."""
    page.wait_for_function(f"S.runCount >= {n} && !S.busy")
