"""The dashboard in headless Chromium (Debian's /usr/bin/chromium, driven by Playwright).

The tier's server and browser (``conftest``); one page goes through the checks in order (page,
scene, run, re-run, compare, bad value, demo), so the scene's one-time shader compile is paid once.
Nothing waits on a clock: every wait is for a state of the page, with a generous ceiling.

Screenshots: every step under ``test-artifacts/browser/``; with ``APU_SERVO_UPDATE_SCREENSHOT=1`` the
dashboard mid-animation also replaces ``docs/screenshot.png`` (the README's).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .kit import ARTIFACTS, ROOT, dismiss_notice, open_page, scene_drawn, scene_pixels, shot, wait_run

pytestmark = pytest.mark.browser

# The README's screenshot is rewritten only on request (APU_SERVO_UPDATE_SCREENSHOT=1), so that a
# test run leaves the tree clean; otherwise it goes with the other artifacts.
SCREENSHOT = (
    ROOT / "docs" / "screenshot.png"
    if os.environ.get("APU_SERVO_UPDATE_SCREENSHOT") == "1"
    else ARTIFACTS / "screenshot.png"
)


@pytest.fixture(scope="module")
def page(browser: Any, base_url: str) -> Iterator[Any]:
    # the page must work offline: every request it makes stays on this server
    pg = open_page(browser, base_url + "/", 1600, 950, init_script=SCENE_SPY, timeout=60_000)
    pg.foreign = [u for u in pg.requests if _foreign(u, base_url)]
    pg.on("request", lambda r: pg.foreign.append(r.url) if _foreign(r.url, base_url) else None)
    yield pg
    pg.context.close()


SCENE_SPY = """
window.__sceneSent = [];
const send = WebSocket.prototype.send;
WebSocket.prototype.send = function (data) {
  if (String(this.url).includes("/dashboard/scene")) window.__sceneSent.push(String(data));
  return send.call(this, data);
};
"""


def _foreign(url: str, base_url: str) -> bool:
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    if parts.scheme in ("data", "blob", "about", "chrome", "chrome-extension"):
        return False
    return parts.netloc != urlsplit(base_url).netloc


def _run_count(page) -> int:
    return page.evaluate("S.runCount")


def test_page_loads(page):
    page.wait_for_selector("body[data-ready='1']")
    assert "apu-servo" in page.title()
    # the parameter panel comes from GET /api/params, with display units and ranges
    assert page.locator("#p-d1").input_value() == "1"
    assert "mm" in page.locator(".prow[data-name='d1'] .punit").inner_text()
    assert "allowed" in page.locator(".prow[data-name='d1'] .pdesc").inner_text()
    assert page.locator("#preset option").count() >= 2
    assert not page.errors, page.errors  # type: ignore[attr-defined]


def test_scene_connects_and_draws(page):
    frame = page.frame_locator("#scene")
    frame.locator("text=Connected").first.wait_for(timeout=60_000)
    page.wait_for_function("document.querySelector('#scene-status').textContent.includes('connected')")
    wait_run(page, 1)
    deadline = time.monotonic() + 60
    while not scene_drawn(scene_pixels(page)):
        assert time.monotonic() < deadline, "the scene never drew the mechanism"
        time.sleep(0.5)
    dismiss_notice(page)
    # the server's compiled path has loaded (a fresh server loads it in its own process for a few
    # seconds after it starts, the scene's drawing thread waiting meanwhile)
    page.wait_for_function("document.body.dataset.solverPath === 'compiled'", timeout=300_000)
    import numpy as np

    # playing sends the clock to the scene: the page's channel carries "time" messages
    page.select_option("#speed", "0.1")
    sent = page.evaluate("window.__sceneSent.filter((m) => m.includes('\"time\"')).length")
    page.evaluate("setPlaying(false); setTime(0); setPlaying(true)")
    page.wait_for_function("S.t > 0.1")
    page.wait_for_function(f"window.__sceneSent.filter((m) => m.includes('\"time\"')).length > {sent + 5}")
    # and the picture follows the clock: from the closed plate at t = 0 to the opening plate at
    # 0.6 s, the picture must change. One move of the clock, not a stream of them: with the suite's
    # other worker holding a core, a picture watched during slow playback once did not change in
    # three minutes while the page sent 4,215 clock messages (the server logged no error); one
    # move is followed within seconds
    page.evaluate("setPlaying(false); setTime(0)")
    page.wait_for_timeout(1000)
    a = scene_pixels(page)
    page.evaluate("setTime(0.6)")
    changed = 0
    deadline = time.monotonic() + 180
    while changed <= 2000 and time.monotonic() < deadline:
        page.wait_for_timeout(500)
        changed = np.count_nonzero(np.abs(a - scene_pixels(page)).sum(axis=-1) > 40)
    state = page.evaluate(
        "({t: S.t, playing: S.playing, clients: S.sceneClients, run: S.run && S.run.run,"
        " status: document.querySelector('#scene-status').textContent,"
        " shows: window.__sceneSent.filter((m) => m.includes('show')).slice(-3),"
        " sent: window.__sceneSent.length})"
    )
    if changed <= 2000:  # what the 3D client did meanwhile: its frames in one second
        fr = next(f for f in page.frames if "/viser/" in f.url)
        state["client"] = fr.evaluate(
            "() => new Promise((ok) => { let n = 0; const t = () => { n++; requestAnimationFrame(t); };"
            " requestAnimationFrame(t); setTimeout(() => ok({frames_per_s: n}), 1000); })"
        )
    assert changed > 2000, f"only {changed} pixels changed after the clock moved to 0.6 s: {state}"
    page.evaluate("setPlaying(true)")
    shot(page, "1-scene-playing")
    # from here on, runs play once and quickly: software WebGL is costly on a shared machine
    page.evaluate("setPlaying(false)")
    page.uncheck("#loop")
    page.select_option("#speed", "2")


def test_run_fills_plots(page):
    wait_run(page, 1)
    lengths = page.evaluate("S.plots.map(p => [p.key, p.u.data[1].filter(v => v !== null).length])")
    assert [k for k, _ in lengths] == ["p2", "y", "v", "theta", "current"]
    assert all(n > 100 for _, n in lengths), lengths
    # p2 in kPa gauge rises from 0 to about 62 (the holding pressure of 80 deg)
    p2_end = page.evaluate("S.plots[0].u.data[1].at(-1)")
    assert 50 < p2_end < 75
    assert "#1" in page.locator("#legend").inner_text()
    assert page.locator("#metrics tbody tr").count() == 1
    # export: the run as JSON (what the page holds) and as CSV (from the server)
    with page.expect_download() as dl:
        page.click("#export-json")
    body = json.loads(Path(dl.value.path()).read_text())
    assert len(body["series"]["t"]) == 601 and "metrics" in body
    with page.expect_download() as dl:
        page.click("#export-csv")
    first, header = Path(dl.value.path()).read_text().splitlines()[:2]
    assert first.startswith("# apu-servo format_version=")  # the versions line (docs/api.md)
    assert header.startswith("t [s],p2 [Pa]")
    # the time cursor follows the clock
    page.evaluate("setPlaying(false); setTime(1.5)")
    left = page.evaluate("parseFloat(S.plots[0].cur.dataset.x)")
    assert left > 10


def test_scene_buttons_drive_the_page(page):
    """The scene's own Playback buttons (viser GUI, in the iframe) reach the page's clock."""
    frame = page.frame_locator("#scene")
    frame.locator("text=Connected").first.wait_for()
    dismiss_notice(page)
    # viser's panel starts minimised to its bar, its folders closed: open both as a user would
    frame.get_by_role("button", name="Expand panel").click()
    frame.locator("text=Playback").first.click()
    pause = frame.get_by_role("button", name="Pause")
    pause.wait_for()
    page.evaluate("setPlaying(true)")
    pause.evaluate("b => b.click()")
    page.wait_for_function("S.playing === false")
    frame.get_by_role("button", name="Play", exact=True).evaluate("b => b.click()")
    page.wait_for_function("S.playing === true")
    page.evaluate("setPlaying(false)")


def test_parameter_change_reruns(page):
    n = _run_count(page)
    before = page.locator("#metrics tbody tr").first.inner_text()
    page.fill("#p-d1", "0.75")
    page.press("#p-d1", "Tab")  # change event: auto-run
    wait_run(page, n + 1)
    assert "d1=0.75 mm" in page.locator("#legend").inner_text()
    after = page.locator("#metrics tbody tr").first.inner_text()
    assert after != before
    assert "p.d1=0.75" in page.url  # the shareable URL carries the change
    shot(page, "2-rerun")


def test_compare_overlay_shows_two_traces(page):
    n = _run_count(page)
    page.click("#keep")
    page.fill("#p-d1", "0.5")
    page.press("#p-d1", "Tab")
    wait_run(page, n + 1)
    legend = page.locator("#legend > span")
    assert legend.count() == 2
    traces = page.evaluate("S.plots[0].u.series.length - 1")
    assert traces == 2
    colours = page.evaluate("S.plots[0].u.series.slice(1).map(s => s._stroke || s.stroke)")
    assert len(set(map(str, colours))) == 2
    assert page.locator("#metrics tbody tr").count() == 2
    shot(page, "3-compare")
    page.click("#clear-compare")


def test_bad_value_shows_error(page):
    n = _run_count(page)
    page.fill("#p-d1", "50")
    page.press("#p-d1", "Tab")
    msg = page.locator("#message.error")
    msg.wait_for()
    text = msg.inner_text()
    assert "d1" in text and "allowed range" in text, text
    assert "bad" in (page.locator("#p-d1").get_attribute("class") or "")
    assert _run_count(page) == n  # nothing ran
    shot(page, "4-bad-value")
    page.click("#reset")


def test_demo_advances(page):
    n = _run_count(page)
    page.click("#demo-start")
    page.wait_for_selector("#demo[data-done='1']")
    assert page.locator("#demo-step").inner_text() == "step 1 / 4"
    assert "80 deg" in page.locator("#demo-title").inner_text()
    page.click("#demo-next")
    page.wait_for_selector("#demo[data-done='2']")
    assert page.locator("#demo-step").inner_text() == "step 2 / 4"
    assert "orifice" in page.locator("#demo-caption").inner_text()
    assert _run_count(page) >= n + 2
    # the first step's run is kept for comparison with the smaller orifice
    assert page.locator("#metrics tbody tr").count() == 2
    shot(page, "5-demo")
    # the README's screenshot: the dashboard mid-animation (the smaller orifice's plate on its way
    # open, the first step's run kept beside it)
    page.select_option("#speed", "0.1")
    dismiss_notice(page)
    page.evaluate("setPlaying(false); setTime(0); setPlaying(true)")
    page.wait_for_function("S.t > 0.42")
    SCREENSHOT.parent.mkdir(exist_ok=True)
    dismiss_notice(page)
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(SCREENSHOT))
    page.evaluate("setPlaying(false)")
    page.select_option("#speed", "2")
    assert not page.errors, page.errors  # type: ignore[attr-defined]


def test_live_mode_plate_follows_the_slider(page):
    page.click("button[data-tab='tab-live']")
    page.click("#live-toggle")
    page.wait_for_function("S.live && S.liveBuf && S.liveBuf.t.length > 5")
    page.evaluate(
        "const s = document.querySelector('#live-slider'); s.value = '80';s.dispatchEvent(new Event('input'))"
    )
    page.wait_for_function("S.liveBuf.theta.length && S.liveBuf.theta.at(-1) > 75", timeout=60_000)
    shot(page, "6-live")
    page.click("#live-toggle")
    page.wait_for_function("S.live === null")
    page.click("button[data-tab='tab-params']")


def test_two_pages_have_their_own_scenes(page, base_url):
    # a shared link carries the parameters: the second page opens with them and runs them
    link = "/?preset=paper&kind=angle_step&target=70&t_end=2&p.d1=0.75"
    p2 = open_page(page.context.browser, base_url + link, 1280, 800, timeout=60_000)
    try:
        p2.wait_for_function("S.sceneClients >= 1 && S.runCount >= 1 && !S.busy")
        assert p2.locator("#p-d1").input_value() == "0.75"
        assert "angle_step 70 deg, d1=0.75 mm" in p2.locator("#legend").inner_text()
        page.wait_for_function("S.sceneClients >= 1")
        assert p2.evaluate("S.sid") != page.evaluate("S.sid")
        # each session counts only its own viser client: the scenes are not shared
        assert p2.evaluate("S.sceneClients") == 1
        assert page.evaluate("S.sceneClients") == 1
    finally:
        p2.context.close()


def test_share_link_carries_the_versions(page, base_url):
    v = page.evaluate("S.meta.versions")
    assert f"v={v['format_version']}.{v['model_version']}" in page.url
    # a link made under another model version still opens, and says what may differ
    link = "/?v=1.999&preset=paper&kind=angle_step&target=70&t_end=1"
    p2 = open_page(page.context.browser, base_url + link, 1280, 800, timeout=60_000)
    try:
        p2.wait_for_function("S.runCount >= 1 && !S.busy")
        p2.wait_for_function("document.querySelector('#message').textContent.includes('version 999')")
        assert f"runs version {v['model_version']}" in p2.locator("#message").inner_text()
    finally:
        p2.context.close()


def test_studies_one_click(page):
    page.click("button[data-tab='tab-studies']")
    for study, title in [
        ("actuator", "holds each opening"),
        ("n_family", "throttling ratios"),
        ("sweep_d1", "sweep of d1"),
    ]:
        page.evaluate("say('')")
        page.click(f"button[data-study='{study}']")
        page.wait_for_function(
            "document.querySelector('#message').textContent.startsWith('Study done') ||"
            " document.querySelector('#message').classList.contains('error')"
        )
        assert "Study done" in page.inner_text("#message"), page.inner_text("#message")
        assert title in page.inner_text("#study-title")
        assert page.evaluate("S.studyPlot.series.length") >= 2
    assert page.evaluate("S.studyPlot.series.length") == 6  # five cases of d1 and the x axis
    assert "settling time" in page.inner_text("#study-caption")
    shot(page, "7-study")
    page.click("button[data-tab='tab-params']")


def test_scene_channel_carries_no_series(page):
    """Every message the page sent its scene is a run's reference or the time: small, no series."""
    sent = page.evaluate("window.__sceneSent")
    kinds = {json.loads(m)["type"] for m in sent}
    assert "show" in kinds and "time" in kinds, kinds
    assert kinds <= {"show", "time"}, kinds
    assert max(len(m) for m in sent) < 200, max(sent, key=len)
    assert not any("series" in json.loads(m) for m in sent)


def test_page_stayed_offline(page):
    assert not page.foreign, page.foreign  # type: ignore[attr-defined]
    assert not page.errors, page.errors  # type: ignore[attr-defined]
