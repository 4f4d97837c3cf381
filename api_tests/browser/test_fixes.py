"""The dashboard bugs a new user hit, in headless Chromium (Debian's /usr/bin/chromium, Playwright).

The tier's server and browser (``conftest``); the restart test stops that server and starts it
again on the same port under the open page (last here: the tier's later modules open their pages
on the restarted server). Every wait is for a state of the page, with a generous ceiling; nothing
is timed. Screenshots at 1024x700 and 1400x900 go to ``test-artifacts/browser/fixes-*.png``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from .kit import ARTIFACTS, LONG, Server, dismiss_notice, open_page, scene_drawn, scene_pixels

pytestmark = pytest.mark.browser


def _open(browser: Any, server: Server, width: int, height: int, query: str = "") -> Any:
    pg = open_page(browser, server.url + "/" + query, width, height)
    pg.wait_for_function("document.body.dataset.ready === '1' && window.S && S.run && !S.busy")
    return pg


@pytest.fixture(scope="module")
def page(browser: Any, server: Server) -> Iterator[Any]:
    """The page most tests share, at 1400x900."""
    pg = _open(browser, server, 1400, 900)
    yield pg
    pg.context.close()


def _runs(pg: Any) -> int:
    return int(pg.evaluate("S.runCount"))


def _wait_run_after(pg: Any, n: int) -> None:
    pg.wait_for_function(f"S.runCount > {n} && !S.busy")


def _message(pg: Any) -> tuple[str, str]:
    return pg.eval_on_selector("#message", "m => [m.className, m.hidden ? '' : m.textContent]")


def _set(pg: Any, sel: str, value: str) -> None:
    pg.fill(sel, value)
    pg.dispatch_event(sel, "change")


def _in_view(pg: Any, sel: str) -> bool:
    return bool(
        pg.eval_on_selector(
            sel,
            "e => { const r = e.getBoundingClientRect(); return r.width > 0 && r.top >= 0 && r.left >= 0 "
            "&& r.bottom <= innerHeight && r.right <= innerWidth; }",
        )
    )


def _clipped_ticks(pg: Any) -> list[str]:
    """Y tick labels wider than the room their axis has (uPlot draws them on its canvas)."""
    return pg.evaluate(
        """() => {
      const c = document.createElement("canvas").getContext("2d");
      const out = [];
      for (const p of S.plots) {
        const ax = p.u.axes[1];
        c.font = (ax.font && ax.font[0]) || "12px system-ui";
        for (const v of ax._values || []) {
          const w = c.measureText(String(v)).width;
          if (w + (ax.gap || 5) + (ax.ticks?.size || 10) > ax._size) out.push(`${p.key}: ${v}`);
        }
      }
      return out;
    }"""
    )


# --- 8. layout ------------------------------------------------------------------------------------


# what sticks out of the panel on its active tab: the panel's own sideways scroll, a tab button, or
# a box (or its content) past the panel's right edge
_PANEL_OVERFLOW = """() => {
  const a = document.querySelector('aside'), edge = a.getBoundingClientRect().right;
  const out = a.scrollWidth > a.clientWidth + 1 ? [`aside ${a.scrollWidth}/${a.clientWidth} px`] : [];
  const boxes = [...a.querySelectorAll('.tabs button, .tab.active fieldset, .tab.active > *')];
  for (const e of boxes) {
    if (e.scrollWidth > e.clientWidth + 1 || e.getBoundingClientRect().right > edge + 0.5)
      out.push(`${e.id || e.textContent.trim().slice(0, 20) || e.tagName}`);
  }
  return out;
}"""


@pytest.mark.parametrize("size", [(1024, 700), (1400, 900)])
def test_layout_fits_and_keeps_the_header_and_the_demo_in_view(browser: Any, server: Server, size) -> None:
    w, h = size
    pg = _open(browser, server, w, h)
    try:
        assert pg.evaluate("document.documentElement.scrollWidth") <= w, "the page scrolls sideways"
        right = pg.eval_on_selector("#plots-col", "e => e.getBoundingClientRect().right")
        assert right <= w, f"the plots end at {right} px, past the window's {w} px"
        # the Scenario box holds its controls ("feedforward" not clipped)
        over = pg.eval_on_selector_all(
            "#tab-params fieldset", "fs => fs.filter(f => f.scrollWidth > f.clientWidth + 1).length"
        )
        assert over == 0, "a fieldset of the panel overflows"
        # every tab of the panel fits it: no sideways scroll, the tab buttons and each box inside
        for tab in ("tab-live", "tab-studies", "tab-fit", "tab-params"):
            pg.click(f"button[data-tab='{tab}']")
            wide = pg.evaluate(_PANEL_OVERFLOW)
            assert wide == [], f"{tab} at {w} px: {wide} overflow the panel"
        # the parameter and gain fields show their whole value (kd = 0.115 mA*s/deg at 1024 px)
        clipped = pg.eval_on_selector_all(
            "#tab-params .prow input[type=text], #tab-params .prow input:not([type])",
            "es => es.filter(e => e.offsetParent && e.scrollWidth > e.clientWidth + 1).map(e => e.id)",
        )
        assert clipped == [], f"at {w} px these fields clip their value: {clipped}"
        kind = pg.eval_on_selector("#sc-kind", "s => s.getBoundingClientRect().right")
        box = pg.eval_on_selector("#tab-params fieldset", "f => f.getBoundingClientRect().right")
        assert kind <= box
        assert _clipped_ticks(pg) == [], "y tick labels are clipped"
        # the header stays on top when the page scrolls
        pg.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        pg.wait_for_function("window.scrollY > 0 || document.body.scrollHeight <= innerHeight")
        assert pg.eval_on_selector("header", "e => e.getBoundingClientRect().top") == 0
        assert _in_view(pg, "#run") and _in_view(pg, "#play") and _in_view(pg, "#clock")
        # the guided demo's caption and its Next button are in view
        n = _runs(pg)
        pg.click("#demo-start")
        _wait_run_after(pg, n)
        assert _in_view(pg, "#demo-caption") and _in_view(pg, "#demo-next")
        pg.screenshot(path=str(ARTIFACTS / f"fixes-demo-{w}x{h}.png"))
        pg.click("#demo-exit")
        pg.evaluate("window.scrollTo(0, 0)")
        pg.screenshot(path=str(ARTIFACTS / f"fixes-{w}x{h}.png"))
        assert pg.errors == []  # type: ignore[attr-defined]
    finally:
        pg.context.close()


# --- 5. auto-run ----------------------------------------------------------------------------------


def test_reset_and_a_preset_change_rerun_and_clear_a_stale_error(page: Any) -> None:
    n = _runs(page)
    _set(page, "#p-d1", "0.7")
    _wait_run_after(page, n)
    n = _runs(page)
    page.click("#reset")
    _wait_run_after(page, n)
    assert not page.eval_on_selector("#p-d1", "e => e.classList.contains('changed')"), "reset kept d1"
    _set(page, "#p-d1", "99")  # out of range: an error
    page.wait_for_function("document.querySelector('#message').classList.contains('error')")
    n = _runs(page)
    page.select_option("#preset", "physical")
    _wait_run_after(page, n)
    cls, text = _message(page)
    assert "error" not in cls, f"a stale error stayed up: {text}"
    n = _runs(page)
    page.select_option("#preset", "paper")
    _wait_run_after(page, n)


# --- 14. the panel --------------------------------------------------------------------------------


def test_panel_takes_unit_strings_and_shows_the_servers_message(page: Any) -> None:
    n = _runs(page)
    _set(page, "#p-d1", "0.75mm")
    _wait_run_after(page, n)
    assert page.evaluate("S.run.params.d1") == pytest.approx(0.75e-3)
    assert "error" not in _message(page)[0]
    _set(page, "#p-d1", "0,75")
    page.wait_for_function("document.querySelector('#message').classList.contains('error')")
    text = _message(page)[1]
    assert "decimal point" in text, text
    assert page.eval_on_selector("#p-d1", "e => e.classList.contains('bad') && e.title.includes('decimal')")
    n = _runs(page)
    page.click("#reset")
    _wait_run_after(page, n)


def test_the_filter_leaves_no_empty_group_heading(page: Any) -> None:
    page.fill("#param-filter", "d1")
    page.dispatch_event("#param-filter", "input")
    shown = page.eval_on_selector_all(
        "#params .group",
        "gs => gs.filter(g => !g.hidden).map(g => g.querySelectorAll('.prow:not([hidden])').length)",
    )
    assert shown and all(k > 0 for k in shown), f"group headings over no rows: {shown}"
    page.fill("#param-filter", "")
    page.dispatch_event("#param-filter", "input")


# --- 11. t_end ------------------------------------------------------------------------------------


def test_t_end_messages_quote_the_servers_range(page: Any) -> None:
    try:
        for value in ("0", "120"):
            page.evaluate("window.say('')")  # the previous value's error is not this value's
            _set(page, "#sc-tend", value)
            # the answer to this value: an error, not the message of the run it started
            page.wait_for_function(
                "(() => { const m = document.querySelector('#message');"
                " return m.classList.contains('error') && !/^Running/.test(m.textContent); })()"
            )
            text = _message(page)[1]
            assert "0.001 .. 60 s" in text and "3600" not in text, text
            assert page.eval_on_selector("#sc-tend", "e => e.classList.contains('bad')")
    finally:  # the module's later tests share the page
        n = _runs(page)
        _set(page, "#sc-tend", "3")
        _wait_run_after(page, n)


# --- first start: the page shows the path -------------------------------------------------------


def test_the_page_shows_the_solver_path(page: Any) -> None:
    page.wait_for_function("!document.querySelector('#solver-path').hidden")
    text = page.text_content("#solver-path")
    assert "compiled" in text or "scipy" in text
    assert page.evaluate("S.run.solver_path") in ("compiled", "scipy")


# --- 6, 7, 15. live -------------------------------------------------------------------------------


STALE_LIVE_MESSAGE = (
    "window.say('Live: stale', 'error'); document.querySelector('#message').dataset.source = 'live'"
)


def test_live_slider_range_params_live_and_30_s_without_error(page: Any) -> None:
    page.click("[data-tab=tab-live]")
    page.select_option("#live-mode", "closed_loop")
    page.wait_for_function("S.reach !== null")
    lo = float(page.get_attribute("#live-slider", "min"))
    chain_lo = page.evaluate("S.reach.theta[0]")
    assert lo > chain_lo > 30, "the slider offers setpoints the static chain cannot hold"
    assert "reachable" in page.text_content("#live-range")
    runs = _runs(page)
    page.click("#live-toggle")
    page.wait_for_function("S.liveBuf && S.liveBuf.t.length > 5")  # not blank
    ws = page.evaluate_handle("S.live")
    # the lowest setpoint the slider offers is accepted
    page.eval_on_selector("#live-slider", "s => { s.value = s.min; s.dispatchEvent(new Event('input')); }")
    # a parameter change is applied live: the same session, no run
    page.click("[data-tab=tab-params]")  # the session goes on while the panel shows
    _set(page, "#p-V", "60")
    page.click("[data-tab=tab-live]")
    page.wait_for_function("S.liveBuf.t.length > 40")
    assert page.evaluate("(w) => S.live === w", ws), f"the live session ended: {_message(page)}"
    assert _runs(page) == runs, "the parameter change started a normal run"
    # 30 s of live: theta keeps updating, no page error, no error message
    t0 = page.evaluate("S.liveLast.t")
    held = []
    for target in ("75", "50", "80"):
        page.eval_on_selector(
            "#live-slider", f"s => {{ s.value = '{target}'; s.dispatchEvent(new Event('input')); }}"
        )
        t_now = page.evaluate("S.liveLast.t")
        page.wait_for_function(f"S.liveLast.t > {t_now + 10}", timeout=180_000)
        held.append(page.evaluate("S.liveLast.theta * 180 / Math.PI"))
    assert page.evaluate("S.liveLast.t") - t0 >= 30
    assert held == pytest.approx([75, 50, 80], abs=3), f"theta did not follow the setpoint: {held}"
    assert "error" not in _message(page)[0], _message(page)[1]
    assert page.errors == []  # type: ignore[attr-defined]
    # a mode change and Stop clear the live session's messages
    page.evaluate(STALE_LIVE_MESSAGE)
    page.select_option("#live-mode", "open_loop")
    assert _message(page)[1] == ""
    page.evaluate(STALE_LIVE_MESSAGE)
    page.click("#live-toggle")
    assert _message(page)[1] == ""
    page.select_option("#live-mode", "closed_loop")
    page.click("[data-tab=tab-params]")
    n = _runs(page)
    page.click("#reset")
    _wait_run_after(page, n)


# --- 12. /docs offline ----------------------------------------------------------------------------


def test_docs_and_redoc_render_offline(browser: Any, server: Server) -> None:
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    foreign: list[str] = []
    ctx.route(
        "**/*",
        lambda route: (
            route.continue_()
            if route.request.url.startswith(server.url)
            else (foreign.append(route.request.url), route.abort())
        ),
    )
    pg = ctx.new_page()
    pg.set_default_timeout(LONG)
    try:
        pg.goto(server.url + "/docs")
        pg.wait_for_selector(".swagger-ui .info .title")
        assert "apu-servo" in pg.text_content(".swagger-ui .info .title")
        pg.wait_for_function("document.querySelectorAll('.swagger-ui .opblock').length > 5")  # the routes
        pg.goto(server.url + "/redoc")
        pg.wait_for_selector("h1:has-text('apu-servo')")
        # ReDoc's bundle links its maker's logo in the sidebar's footer (an image, refused here):
        # the page renders without it; nothing else may leave the server
        foreign = [u for u in foreign if not u.startswith("https://cdn.redoc.ly/redoc/logo")]
        assert foreign == [], f"the docs asked for {foreign}"
    finally:
        ctx.close()


# --- 2. the scene after a restart (last: it restarts the module's server) -------------------------


def _scene_connected(pg: Any) -> None:
    pg.wait_for_function(
        "S.sceneClients > 0 && /connected/.test(document.querySelector('#scene-status').textContent)"
    )


def test_the_scene_comes_back_after_a_server_restart(page: Any, server: Server) -> None:
    _scene_connected(page)
    page.evaluate("window.__sameDocument = true")
    server.stop()
    page.wait_for_function("S.sceneClients === 0 || S.sceneDropped === true")
    server.start()
    # the page's channel reconnects and reloads the 3D client; the scene connects again
    page.wait_for_function("S.sceneDropped === false", timeout=180_000)
    _scene_connected(page)
    assert page.evaluate("window.__sameDocument === true"), "the page was reloaded"
    page.frame_locator("#scene").get_by_text("Connected").first.wait_for(timeout=180_000)
    # and the scene shows a run again (the new server's cache had none: the page ran it again)
    n = _runs(page)
    page.click("#run")
    _wait_run_after(page, n)
    _scene_connected(page)
    # the plate is drawn again (the first pixels follow a one-time shader compile)
    deadline = time.monotonic() + 180
    while not scene_drawn(scene_pixels(page)):
        assert time.monotonic() < deadline, "the scene connected again but draws nothing"
        dismiss_notice(page)
        page.wait_for_timeout(1000)
    page.screenshot(path=str(ARTIFACTS / "fixes-after-restart.png"))
