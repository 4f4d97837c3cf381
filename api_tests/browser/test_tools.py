"""The dashboard's analysis tools and four of its bugs, in headless Chromium (Playwright).

The tier's server and browser (``conftest``) and one page for the module; the checks run
in order on that page. Nothing waits on a clock: every wait is for a state of the page. Screenshots at
1024x700 and 1400x900 go to ``test-artifacts/browser/tools-*.png``.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from .kit import ARTIFACTS, open_page

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page(browser, base_url: str):
    pg = open_page(browser, base_url + "/", 1400, 900, accept_downloads=True)
    pg.wait_for_function("S.runCount >= 1 && !S.busy")
    pg.evaluate("setPlaying(false)")
    yield pg
    pg.context.close()


def _wait_run(page, n: int) -> None:
    page.wait_for_function(f"S.runCount >= {n} && !S.busy")


def _set(page, sel: str, value: str) -> None:
    page.fill(sel, value)
    page.press(sel, "Tab")  # the change event: auto-run


def _run(page, **fields: str) -> None:
    """Fill the fields (auto-run off, so that only this run runs), press Run, wait for it."""
    page.uncheck("#autorun")
    n = page.evaluate("S.runCount")
    for sel, v in fields.items():
        page.fill(f"#{sel.replace('_', '-')}", v)
    page.click("#run")
    _wait_run(page, n + 1)
    page.check("#autorun")
    page.evaluate("setPlaying(false)")


def _download(page, selector: str) -> bytes:
    with page.expect_download() as d:
        page.click(selector)
    return Path(d.value.path()).read_bytes()


def _csv(text: str) -> list[list[str]]:
    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    return list(csv.reader(io.StringIO("\n".join(lines))))


def test_flat_range_does_not_throw(page):
    """Bug 1: a steady signal (the live theta plot after ~10 s) gave uPlot a zero-height range."""
    page.evaluate(
        """() => {
        for (const p of S.plots) {
          const t = Array.from({ length: 200 }, (_, i) => i * 0.05);
          p.u.setData([t, t.map((_, i) => 80 + (i % 2) * 1e-13), t.map(() => 80)]);
        }
        for (const p of S.plots) p.u.setData([[0, 1], [null, null], [null, null]]);
      }"""
    )
    page.wait_for_function("S.plots.every(p => p.u.scales.y.max > p.u.scales.y.min)")
    assert not page.errors, page.errors  # type: ignore[attr-defined]
    page.click("#zoom-reset")  # the data set here spanned 0..1 s
    page.click("#run")
    page.wait_for_function("!S.busy")


def test_exports_are_what_is_on_screen(page):
    """Bug 4: CSV and the share link carried the panel's unrun values, not the run on screen."""
    _run(page, sc_tend="1")
    page.uncheck("#autorun")
    try:
        page.fill("#p-d1", "0.6")  # typed, not run
        page.press("#p-d1", "Tab")
        rows = _csv(_download(page, "#export-csv").decode())
        head, body = rows[0], rows[1:]
        p2 = [float(r[head.index("p2 [Pa]")]) for r in body]
        shown = page.evaluate("S.run.series.p2")
        assert len(p2) == len(shown)
        assert p2 == pytest.approx(shown, rel=1e-9)
        js = json.loads(_download(page, "#export-json"))
        assert js["params"]["d1"] == pytest.approx(page.evaluate("S.run.params.d1"))
        assert js["params"]["d1"] != pytest.approx(0.6e-3)
        assert len(js["series"]["t"]) == len(shown) and js["units"]["p2"] == "Pa"
        page.click("#share")
        assert "p.d1=0.6" not in page.url
    finally:
        page.check("#autorun")
        page.click("#reset")


def test_unsettled_wording(page):
    """Bug 9: a limit cycle says so; no "no time", no "— s", no settling or overshoot numbers."""
    page.click("#reset")
    _run(page, p_V="125", sc_target="80", sc_tend="4")
    msg = page.inner_text("#message")
    assert "no time" not in msg and "in —" not in msg, msg
    assert "does not settle: limit cycle" in msg, msg
    row = page.locator("#metrics tbody tr").last.inner_text()
    assert "does not settle: limit cycle" in row, row
    assert "— s" not in row and "—s" not in row, row
    cells = page.locator("#metrics tbody tr").last.locator("td").all_inner_texts()
    assert cells[3] == "—" and cells[6] == "—", cells  # t63 and overshoot of an unsettled run
    page.click("#reset")


def test_kept_runs_keep_their_span_and_labels_differ(page):
    """Bug 10: kept runs were cut to the current run's span; t_end alone gave equal labels."""
    page.click("#clear-compare")
    _run(page, sc_tend="3")
    page.click("#keep")
    _run(page, sc_tend="2")
    labels = page.evaluate("[S.kept[0].label, S.runLabel]")
    assert labels[0] != labels[1] and "t_end=3" in labels[0] and "t_end=2" in labels[1], labels
    last_t, kept_tail = page.evaluate(
        "(() => { const u = S.plots[0].u; const n = u.data[0].length - 1;"
        " return [u.data[0][n], u.data[1][n]]; })()"
    )
    assert last_t == pytest.approx(3.0) and kept_tail is not None
    assert page.evaluate("S.plots[0].u.scales.x.max") == pytest.approx(3.0)


def test_zoom_syncs_and_resets(page):
    over = page.locator(".plot[data-key=p2] .u-over")
    box = over.bounding_box()
    page.mouse.move(box["x"] + 40, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + 160, box["y"] + box["height"] / 2, steps=4)
    page.mouse.up()
    page.wait_for_function("S.zoom !== null")
    ranges = page.evaluate("S.plots.filter(p => !p.xy).map(p => [p.u.scales.x.min, p.u.scales.x.max])")
    assert len({(round(a, 9), round(b, 9)) for a, b in ranges}) == 1, ranges
    assert ranges[0][1] - ranges[0][0] < 2.9
    over.dblclick(position={"x": 100, "y": 10})
    page.wait_for_function("S.zoom === null && S.plots[1].u.scales.x.max > 2.99")


def test_cursor_readout_and_measurement(page):
    over = page.locator(".plot[data-key=theta] .u-over")
    box = over.bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + 10)
    page.wait_for_function(
        "document.querySelector('.plot[data-key=theta] .plot-readout').textContent.includes('t ')"
    )
    text = page.inner_text(".plot[data-key=theta] .plot-readout")
    # each shown run's value at the cursor, with the unit
    assert text.count("#") == 2 and "deg" in text, text
    page.keyboard.down("Shift")
    over.click(position={"x": box["width"] * 0.2, "y": 10})
    over.click(position={"x": box["width"] * 0.5, "y": 10})
    page.keyboard.up("Shift")
    page.wait_for_function("S.marks.length === 2")
    m = page.inner_text("#measure")
    assert "dt" in m and "theta" in m, m
    page.click("#marks-clear")


def test_signal_chooser_and_xy(page):
    names = page.evaluate("[...document.querySelectorAll('[data-signal]')].map(c => c.dataset.signal)")
    for k in ("F", "M", "gap", "Q1", "Q2", "setpoint"):
        assert k in names, names
    page.check("[data-signal=F]")
    page.check("[data-signal=gap]")
    page.wait_for_selector(".plot[data-key=F]")
    assert page.evaluate("S.plots.find(p => p.key === 'gap').u.data[1].some(v => v > 0)")
    assert "N" in page.inner_text(".plot[data-key=F] .u-axis, .plot[data-key=F]")
    page.check("#xy-on")
    page.select_option("#xy-y", "y")
    page.select_option("#xy-x", "p2")
    page.wait_for_function("S.plots.some(p => p.xy)")
    xy = page.evaluate(
        "(() => { const p = S.plots.find(q => q.xy);"
        " return [p.title, p.u.data[0].length, p.u.data[1].filter(v => v != null).length]; })()"
    )
    assert xy[0] == "y against p2" and xy[1] > 100 and xy[2] > 100, xy
    page.screenshot(path=str(ARTIFACTS / "tools-1400x900.png"))
    page.set_viewport_size({"width": 1024, "height": 700})
    page.wait_for_function("S.plots.length > 0")
    page.evaluate("window.dispatchEvent(new Event('resize'))")
    page.screenshot(path=str(ARTIFACTS / "tools-1024x700.png"))
    page.set_viewport_size({"width": 1400, "height": 900})
    page.evaluate("window.dispatchEvent(new Event('resize'))")
    page.uncheck("#xy-on")
    page.uncheck("[data-signal=gap]")


def test_difference_of_two_runs(page):
    page.locator("#diff-a").focus()
    page.select_option("#diff-a", "0")
    page.locator("#diff-b").focus()
    page.select_option("#diff-b", "run")
    page.select_option("#diff-key", "theta")
    page.click("#diff-show")
    page.wait_for_function("S.plots.some(p => p.title.startsWith('difference'))")
    assert not page.errors, page.errors  # type: ignore[attr-defined]
    page.click("#diff-clear")


def test_kept_runs_hide_rename_delete_and_export(page):
    page.on("dialog", lambda d: d.accept("baseline"))
    page.click("[data-run-rename='0']")
    page.wait_for_function("S.kept[0].label === 'baseline'")
    assert "baseline" in page.inner_text("#legend")
    rows = _csv(_download(page, "#export-csv").decode())
    assert rows[0][0] == "run" and rows[0][1] == "t [s]"
    assert {r[0] for r in rows[1:]} == set(page.evaluate("[S.kept[0].label, S.runLabel]"))
    js = json.loads(_download(page, "#export-json"))
    assert len(js["runs"]) == 2 and js["units"]["p2"] == "Pa" and "model_version" in js
    png = _download(page, "#export-png")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    page.click("[data-run-hide='0']")
    page.wait_for_function("S.plots[0].u.series.length === 2")  # the x axis and the current run
    page.click("[data-run-hide='0']")
    page.wait_for_function("S.plots[0].u.series.length === 3")


def test_session_save_and_load(page, tmp_path):
    data = _download(page, "#session-save")
    state = json.loads(data)
    assert state["schema"] == "apu-servo/page-state" and state["version"] == 1
    assert len(state["kept"]) == 1 and state["kept"][0]["name"] == "baseline"
    assert state["model_version"] == page.evaluate("S.meta.versions.model_version")
    page.click("#clear-compare")
    page.wait_for_function("S.kept.length === 0")
    f = tmp_path / "session.json"
    f.write_bytes(data)
    n = page.evaluate("S.runCount")
    page.set_input_files("#session-load", str(f))
    page.wait_for_function(f"S.kept.length === 1 && S.runCount >= {n + 2} && !S.busy")
    assert page.evaluate("S.kept[0].label") == "baseline"
    assert page.evaluate("S.runBody.scenario.t_end") == state["run"]["scenario"]["t_end"]
    # an older model's state opens and says what changed; a newer page's is refused
    older = {**state, "model_version": 1, "kept": []}
    notes = page.evaluate("(s) => applyPageState(s)", older)
    assert any("model version 1" in x for x in notes), notes
    with pytest.raises(Exception, match="newer page"):
        page.evaluate("(s) => applyPageState(s)", {**state, "version": 99})
    page.set_input_files("#session-load", str(f))
    page.wait_for_function("S.kept.length === 1 && !S.busy")


def test_share_link_carries_kept_runs(page):
    page.click("#share")
    url = page.url
    assert "state=" in url
    p2 = open_page(page.context.browser, url, 1280, 800)
    try:
        p2.wait_for_function("S.kept.length === 1 && S.runCount >= 2 && !S.busy")
        assert p2.evaluate("S.kept[0].label") == "baseline"
        assert p2.evaluate("S.runBody.scenario.t_end") == page.evaluate("S.runBody.scenario.t_end")
    finally:
        p2.context.close()


def test_bode_and_margins(page):
    page.fill("#lin-theta", "60")
    page.click("#lin-run")
    page.wait_for_selector("#lin-out table")
    text = page.inner_text("#lin-out")
    for what in ("Eq. 8 time constant", "phase margin", "gain margin", "deg/mA"):
        assert what in text, text
    assert page.evaluate("S.bodeMag.data[0].length") > 10
    assert page.evaluate("S.bodePhase.data[1].every(Number.isFinite)")


def test_job_with_progress_bar(page):
    page.select_option("#job-kind", "sweep")
    page.select_option("#job-param", "d1")
    page.fill("#job-values", "0.75, 1, 1.25")
    page.check("#job-hold")
    page.evaluate("say('')")
    page.click("#job-run")
    page.wait_for_function(
        "document.querySelector('#message').textContent.startsWith('Job done') ||"
        " document.querySelector('#message').classList.contains('error')"
    )
    assert page.inner_text("#message").startswith("Job done"), page.inner_text("#message")
    bar = page.evaluate("(b => [b.value, b.max])(document.querySelector('#job-progress'))")
    assert bar == [3, 3], bar
    assert page.locator("#job-table tbody tr").count() == 3
    assert page.evaluate("S.jobPlot.data[0].length") == 3


def test_what_if_slider_redraws_from_f32(page):
    n = page.evaluate("S.whatif.latencies.length")
    page.evaluate(
        """() => { const s = document.querySelector('.pslider[data-slider="d1"]');
        s.value = '0.83'; s.dispatchEvent(new Event('input', { bubbles: true })); }"""
    )
    page.wait_for_function(f"S.whatif.latencies.length > {n}")
    assert page.input_value("#p-d1") == "0.83"
    assert page.evaluate("S.run.params.d1") == pytest.approx(0.83e-3)
    assert any("format=f32" in u for u in page.requests)  # type: ignore[attr-defined]
    # only the series drawn came
    assert set(page.evaluate("Object.keys(S.run.series)")) <= {
        "t",
        *page.evaluate("S.plots.map(p => p.key)"),
        "setpoint",
    }
    assert not page.errors, page.errors  # type: ignore[attr-defined]
