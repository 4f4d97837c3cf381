"""The dashboard's engineering tools in headless Chromium: the Tune button and the stability map.

The tier's server and browser (``conftest``) and one page for the module; every wait is for a
state of the page.
"""

from __future__ import annotations

import pytest

from .kit import open_page, shot, wait_run

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page(browser, base_url: str):
    pg = open_page(browser, base_url + "/", 1600, 950)
    yield pg
    pg.context.close()


def test_tune_button_fills_the_gains_and_shows_before_and_after(page):
    wait_run(page, 1)
    page.select_option("#sc-kind", "angle_step")
    page.fill("#p-V", "125")  # mL: the default gains do not settle it
    page.dispatch_event("#p-V", "change")
    kp_before = page.input_value("#c-kp")
    n = page.evaluate("S.runCount")
    page.click("#tune")
    page.wait_for_function("document.querySelector('#study-card').dataset.tool === 'tune'", timeout=120_000)
    wait_run(page, n + 1)
    page.wait_for_function("!S.busy && S.run && S.run.params.V > 1.2e-4")
    assert page.input_value("#c-kp") != kp_before and "changed" in page.get_attribute("#c-kp", "class")
    assert "before and after" in page.inner_text("#study-title")
    caption = page.inner_text("#study-caption")
    assert "Before: does not settle" in caption and "After: settles" in caption and "stable" in caption
    assert page.evaluate("S.studyPlot.series.length") == 3  # t, before, after
    assert page.evaluate("S.run.metrics.theta.settled") is True  # the page's run with the tuned gains
    shot(page, "tools-1-tune")


def test_stability_map_draws_and_a_click_loads_the_case(page):
    wait_run(page, 1)
    page.click("button[data-tab='tab-studies']")
    page.click("#map-run")
    page.wait_for_function(
        "!document.querySelector('#map-card').hidden ||"
        " document.querySelector('#message').classList.contains('error')",
        timeout=180_000,
    )
    assert "Stability map done: 256 cases" in page.inner_text("#message"), page.inner_text("#message")
    legend = page.inner_text("#map-legend")
    assert "settles" in legend or "limit_cycle" in legend
    canvas = page.locator("#map-canvas")
    height, cell = page.evaluate("[document.querySelector('#map-canvas').height, S.map.cell]")
    n = page.evaluate("S.runCount")
    canvas.click(position={"x": cell / 2, "y": height - cell / 2})  # bottom left: the smallest V and d1
    page.wait_for_function("document.querySelector('#map-card').dataset.loaded === '0'")
    wait_run(page, n + 1)
    assert page.input_value("#p-V") == "25" and page.input_value("#p-d1") == "0.25"
    assert page.evaluate("S.run.params.d1") == pytest.approx(0.25e-3)
    assert page.input_value("#sc-kind") == "angle_step"
    shot(page, "tools-2-map")
    page.click("button[data-tab='tab-params']")
