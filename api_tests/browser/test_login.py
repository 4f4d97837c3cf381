"""The dashboard with a token set (``APU_SERVO_API_TOKEN``), in headless Chromium.

The page shell loads, the first API answer is a 401 and the login form shows; a wrong token is
refused in the form; the right one sets the login cookie and the page reloads and works: a run
fills the plots, the 3D scene connects through the viser relay, a live session streams, and the
Studies tab runs one of the paper's sweeps (a job) without a 401. Nothing waits on a clock: every
wait is for a state of the page, with a generous ceiling.

Skips where chromium or Playwright is missing, and fails instead under ``CI=true``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from .kit import ARTIFACTS, NO_LOOP, Server

pytestmark = pytest.mark.browser

TOKEN = "a-token-for-the-browser-test"


@pytest.fixture(scope="module")
def guarded_url(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A second server, as the tier's but with a token set."""
    env = {"APU_SERVO_API_TOKEN": TOKEN, "APU_SERVO_JOB_WORKERS": "1"}
    s = Server(tmp_path_factory.mktemp("guarded"), env)
    s.start()
    try:
        yield s.url
    finally:
        s.stop()


def test_the_page_logs_in_and_then_works(browser: Any, guarded_url: str) -> None:
    statuses: list[tuple[int, str]] = []
    ctx = browser.new_context(viewport={"width": 1600, "height": 950})
    ctx.add_init_script(NO_LOOP)  # each run plays once (kit.open_page)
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
    after = statuses[[i for i, (_, u) in enumerate(statuses) if u.endswith("/api/login")][-1] :]
    refused = [(s, u) for s, u in after if s == 401]
    assert not refused, refused
    assert not errors, errors


def test_a_trainee_with_only_the_join_link_follows_a_guarded_presentation(
    browser: Any, guarded_url: str
) -> None:
    """The trainer logs in and presents; a trainee's browser with no token and no login cookie
    opens the join link: no login form, the trainer's run on screen, the panel read-only, and
    the trainer's next run follows; detached, it stops following, and following again catches up."""
    trainer_ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    trainee_ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    for c in (trainer_ctx, trainee_ctx):
        c.add_init_script(NO_LOOP)  # each run plays once (kit.open_page)
    try:
        r = trainer_ctx.request.post(guarded_url + "/api/login", data={"token": TOKEN})
        assert r.ok, r.text()
        trainer = trainer_ctx.new_page()
        trainer.set_default_timeout(120_000)
        trainer.goto(guarded_url + "/")
        trainer.wait_for_function("S.runCount >= 1 && !S.busy")
        trainer.click("#demo-start")
        trainer.click("#presenter-start")
        trainer.wait_for_selector("#presenter-status[data-code]")
        code = trainer.get_attribute("#presenter-status", "data-code")

        trainee = trainee_ctx.new_page()
        trainee.set_default_timeout(120_000)
        errors: list[str] = []
        trainee.on("pageerror", lambda e: errors.append(str(e)))
        statuses: list[tuple[int, str]] = []
        trainee.on("response", lambda resp: statuses.append((resp.status, resp.url)))
        trainee.goto(guarded_url + f"/?join={code}")
        trainee.wait_for_selector("body[data-ready='1']")
        # the trainer's run on screen (the demo's first step), with the trainer's parameters
        trainer.wait_for_function("S.runCount >= 2 && !S.busy")
        d1 = trainer.evaluate("S.run.params.d1")
        trainee.wait_for_function(f"S.run && Math.abs(S.run.params.d1 - {d1}) < 1e-12 && !S.busy")
        assert trainee.locator("#login").is_hidden()
        assert trainee.evaluate("document.querySelector('#panel').inert")  # read-only
        assert "apu_auth" not in {c["name"] for c in trainee_ctx.cookies()}  # no login: the join's cookie
        # the trainer's next run reaches the trainee
        trainer.fill("#p-d1", "0.9")
        trainer.dispatch_event("#p-d1", "change")
        trainee.wait_for_function("S.run && Math.abs(S.run.params.d1 - 0.9e-3) < 1e-9 && !S.busy")
        # detached, the trainee stops following; following again brings the trainer's newest state
        trainee.click("#presenter-follow")
        assert not trainee.evaluate("document.querySelector('#panel').inert")
        trainer.fill("#p-d1", "1.0")
        trainer.dispatch_event("#p-d1", "change")
        trainer.wait_for_function("Math.abs(S.run.params.d1 - 1.0e-3) < 1e-9 && !S.busy")
        seq = int(trainee.evaluate("document.body.dataset.followSeq || '0'"))
        trainer.evaluate("setPlaying(false); setPlaying(true)")  # a state sent after the new run
        trainee.wait_for_function(f"Number(document.body.dataset.followSeq || 0) > {seq}")
        assert trainee.evaluate("S.run.params.d1") == pytest.approx(0.9e-3), "a detached trainee followed"
        trainee.click("#presenter-follow")
        trainee.wait_for_function("Math.abs(S.run.params.d1 - 1.0e-3) < 1e-9 && !S.busy")
        assert trainee.evaluate("document.querySelector('#panel').inert")
        refused = [(s, u) for s, u in statuses if s in (401, 403)]
        assert not refused, refused
        assert not errors, errors
        trainee.screenshot(path=str(ARTIFACTS / "login-follower.png"))
    finally:
        trainee_ctx.close()
        trainer_ctx.close()
