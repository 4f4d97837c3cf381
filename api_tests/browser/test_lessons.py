"""Lessons on the page, in headless Chromium: pick a lesson, its faults and question, an upload.

The tier's server and browser (``conftest``) and one page for the module; every wait is for a
state of the page.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from .kit import NO_LOOP, open_page

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page(browser, base_url: str):
    pg = open_page(browser, base_url + "/", 1600, 950, timeout=60_000)
    yield pg
    pg.context.close()


BAD = "id: broken\ntitle: Broken\nsteps:\n  - {title: One, caption: x, params: {d1: -1 mm}}\n"
GOOD = (
    "id: mine\ntitle: My lesson\nsteps:\n"
    "  - title: A leak\n    caption: A leak opens at 1 s.\n"
    "    scenario: {kind: current_step, current: 12 mA, t_end: 2}\n"
    "    faults: ['chamber_leak=0.3mm@1']\n"
)


def test_a_lesson_sets_its_faults_and_asks(page):
    page.wait_for_selector("body[data-ready='1']")
    page.click("#demo-start")
    page.wait_for_selector("#demo[data-done='1']")
    options = page.locator("#lesson-pick option").all_inner_texts()
    assert any("Troubleshooting" in o for o in options), options
    page.select_option("#lesson-pick", "troubleshooting")
    page.wait_for_function("document.querySelector('#demo-step').textContent === 'step 1 / 9'")
    page.wait_for_selector("#demo[data-done='1']")
    page.click("#demo-next")
    page.wait_for_selector("#demo[data-done='2']")
    assert "orifice_clog=0.6@1~1.5" in page.locator("#faults-text").input_value()
    assert page.evaluate("S.faults") == ["orifice_clog=0.6@1~1.5"]
    assert page.locator("#metrics tbody tr").count() == 2  # the healthy run kept beside it
    assert "current" in page.locator("#lesson-look").inner_text()
    page.click("#lesson-question button[data-choice='0']")
    answer = page.locator("#lesson-question .lesson-answer")
    assert answer.inner_text().startswith("Right.")
    assert not page.errors, page.errors  # type: ignore[attr-defined]


def test_an_uploaded_lesson_is_checked_then_played(page, tmp_path: Path):
    bad = tmp_path / "broken.yaml"
    bad.write_text(BAD)
    page.set_input_files("#lesson-file", str(bad))
    msg = page.locator("#message.error")
    msg.wait_for()
    assert "steps[0].params" in msg.inner_text() and "d1" in msg.inner_text()
    good = tmp_path / "mine.yaml"
    good.write_text(GOOD)
    page.set_input_files("#lesson-file", str(good))
    page.wait_for_function("S.lessonId === 'mine'")
    page.wait_for_selector("#demo[data-done='1']")
    assert page.locator("#demo-title").inner_text() == "A leak"
    assert page.evaluate("S.faults") == ["chamber_leak=0.3mm@1"]
    assert not page.errors, page.errors  # type: ignore[attr-defined]


def test_a_follower_sees_the_presenter_s_lesson_and_answers(page):
    """Two browser contexts: the trainer presents, a trainee follows read-only and answers."""
    page.click("#demo-start")
    page.wait_for_selector("#demo[data-done='1']")
    page.click("#presenter-start")
    page.wait_for_selector("#presenter-status[data-code]")
    code = page.get_attribute("#presenter-status", "data-code")
    follower_ctx = page.context.browser.new_context(viewport={"width": 1600, "height": 950})
    follower_ctx.add_init_script(NO_LOOP)  # each run plays once (kit.open_page)
    follower = follower_ctx.new_page()
    errors: list[str] = []
    follower.on("pageerror", lambda e: errors.append(str(e)))
    follower.set_default_timeout(60_000)
    follower.goto(page.url.split("?")[0] + f"?join={code}")
    follower.wait_for_selector("body[data-ready='1']")
    follower.wait_for_function("S.lessonId === 'mine' && S.demo === 0")  # the presenter's lesson
    assert follower.evaluate("document.querySelector('#panel').inert")  # read-only
    # the troubleshooting lesson: the trainer drives, the trainee follows the fault and answers
    page.select_option("#lesson-pick", "troubleshooting")
    page.wait_for_function("document.querySelector('#demo-step').textContent === 'step 1 / 9'")
    page.wait_for_selector("#demo[data-done='1']")
    page.click("#demo-next")
    page.wait_for_selector("#demo[data-done='2']")
    follower.wait_for_function("S.lessonId === 'troubleshooting' && S.demo === 1")
    # the trainer's faulted run is on the trainee's screen, the healthy one kept beside it
    follower.wait_for_function(
        "S.run && JSON.stringify(S.run.scenario.faults || []).includes('orifice_clog') && !S.busy"
    )
    follower.wait_for_function("document.querySelectorAll('#metrics tbody tr').length === 2")
    page.wait_for_selector("#presenter-tally:not([hidden])")
    follower.click("#lesson-question button[data-choice='0']")
    page.wait_for_function("document.querySelector('#presenter-tally').dataset.counts === '1,0,0'")
    follower.click("#presenter-follow")  # detach: explore a copy
    assert not follower.evaluate("document.querySelector('#panel').inert")
    follower.context.close()
    assert not errors, errors
    assert not page.errors, page.errors  # type: ignore[attr-defined]
