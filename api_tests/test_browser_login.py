"""The dashboard with a token set (``APU_SERVO_API_TOKEN``), in headless Chromium.

The page shell loads, the first API answer is a 401 and the login form shows; a wrong token is
refused in the form; the right one sets the login cookie and the page reloads and works: a run
fills the plots, the 3D scene connects through the viser relay, a live session streams, and the
Studies tab runs one of the paper's sweeps (a job) without a 401. Nothing waits on a clock: every
wait is for a state of the page, with a generous ceiling.

Skips where chromium or Playwright is missing, and fails instead under ``CI=true``.
"""

from __future__ import annotations

import os
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from .test_browser_dashboard import ARTIFACTS, CHROME_ARGS, CHROMIUM, SERVE, _free_port, _unavailable

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parent.parent
TOKEN = "a-token-for-the-browser-test"


@pytest.fixture(scope="module")
def guarded_url(tmp_path_factory: pytest.TempPathFactory):
    """uvicorn serving create_app with a token on 127.0.0.1, viser on a free loopback port."""
    if not CHROMIUM.exists():
        _unavailable(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    port = _free_port()
    data = tmp_path_factory.mktemp("data")
    env = {
        **os.environ,
        "APU_SERVO_DATA_DIR": str(data),
        "APU_SERVO_VISER_PORT": str(_free_port()),
        "APU_SERVO_VISER": "true",
        "APU_SERVO_JOB_WORKERS": "1",
        "APU_SERVO_API_TOKEN": TOKEN,
        "PYTHONPATH": str(ROOT),
    }
    cmd = [*SERVE, "--port", str(port), "--log-level", "warning"]
    log = open(data / "server.log", "w")  # noqa: SIM115 (kept open for the process's life)
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(url + "/api/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                log.flush()
                pytest.fail("the server did not start:\n" + (data / "server.log").read_text()[-3000:])
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_the_page_logs_in_and_then_works(guarded_url: str) -> None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("the playwright package is not installed (pip install playwright)")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    statuses: list[tuple[int, str]] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROME_ARGS)
        ctx = browser.new_context(viewport={"width": 1600, "height": 950})
        page = ctx.new_page()
        page.set_default_timeout(60_000)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("response", lambda r: statuses.append((r.status, r.url)))
        try:
            page.goto(guarded_url + "/")
            # the shell loaded; the first API call was refused, so the form shows
            page.wait_for_selector("#login:not([hidden])")
            assert any(s == 401 and u.endswith("/api/params") for s, u in statuses), statuses
            page.screenshot(path=str(ARTIFACTS / "login-form.png"))

            page.fill("#login-token", "not-the-token")
            page.click("#login-submit")
            page.wait_for_selector("#login-error:has-text('Wrong token')")

            page.fill("#login-token", TOKEN)
            with page.expect_navigation():
                page.click("#login-submit")
            page.wait_for_selector("body[data-ready='1']")
            assert page.locator("#login").is_hidden()
            # the cookie is HttpOnly: the page's scripts cannot read it
            assert "apu_auth" not in page.evaluate("document.cookie")
            assert "apu_auth" in {c["name"] for c in ctx.cookies()}

            # a run fills the plots
            page.wait_for_function("S.runCount >= 1 && !S.busy")
            lengths = page.evaluate("S.plots.map(p => p.u.data[1].filter(v => v !== null).length)")
            assert lengths and all(n > 100 for n in lengths), lengths

            # the 3D scene: the viser relay and the scene channel took the cookie
            page.frame_locator("#scene").locator("text=Connected").first.wait_for(timeout=120_000)
            page.wait_for_function(
                "document.querySelector('#scene-status').textContent.includes('connected')", timeout=120_000
            )

            # a live session streams states
            page.click("button[data-tab='tab-live']")
            page.click("#live-toggle")
            page.wait_for_function("S.live && S.liveBuf && S.liveBuf.t.length > 5", timeout=120_000)
            # a DOM click: while live states stream and the scene renders in software, the page's
            # main thread may be too busy for Playwright's actionability checks
            page.evaluate("document.querySelector('#live-toggle').click()")
            page.wait_for_function("S.live === null")

            # the Studies tab runs a job (it was refused with a token set before)
            page.click("button[data-tab='tab-studies']")
            page.click("button[data-study='sweep_d1']")
            page.wait_for_function(
                "document.querySelector('#message').textContent.includes('Study done')"
                " || document.querySelector('#message').classList.contains('error')",
                timeout=300_000,
            )
            message = page.locator("#message").inner_text()
            assert "Study done" in message, message
            assert page.locator("#study-card").is_visible()
            page.screenshot(path=str(ARTIFACTS / "login-studies.png"))
        finally:
            ctx.close()
            browser.close()
    after = statuses[[i for i, (_, u) in enumerate(statuses) if u.endswith("/api/login")][-1] :]
    refused = [(s, u) for s, u in after if s == 401]
    assert not refused, refused
    assert not errors, errors
