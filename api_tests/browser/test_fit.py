"""The Fit tab in headless Chromium: a CSV uploaded and fitted, a bad CSV refused by row, the
sensitivity bar chart, the FMU link. Every wait is for a state of the page, with a ceiling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model import ServoParams
from model.flow import static_pressure
from model.torque_motor import gap

from .kit import open_page

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def page(browser, base_url: str):
    pg = open_page(browser, base_url + "/", 1400, 900)
    pg.wait_for_selector("body[data-ready='1']")
    pg.click("button[data-tab='tab-fit']")
    yield pg
    pg.context.close()


def static_csv(path: Path, d1: float = 0.9e-3) -> Path:
    p = ServoParams(d1=d1)
    i = np.linspace(0.0, p.i_max, 21)
    rows = [f"{a * 1e3},{b / 1e3}" for a, b in zip(i, static_pressure(gap(i, p), p), strict=True)]
    path.write_text("current [mA],p2 [kPa]\n" + "\n".join(rows) + "\n")
    return path


def test_fit_tab_fits_an_uploaded_csv(page, tmp_path: Path) -> None:
    page.set_input_files("#fit-file", str(static_csv(tmp_path / "curve.csv")))
    page.fill("#fit-free", "d1")
    page.click("#fit-run")
    page.wait_for_selector("#fit-table:not([hidden]) tbody tr")
    cells = page.locator("#fit-table tbody tr").first.locator("td").all_inner_texts()
    assert cells[0] == "d1" and float(cells[1]) == pytest.approx(0.9e-3, rel=1e-3) and cells[3] == "m"
    assert "identifiable" in page.inner_text("#fit-summary")
    assert page.is_visible("#tool-plot canvas")
    assert not page.errors  # type: ignore[attr-defined]


def test_fit_tab_names_the_bad_row(page, tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("current [mA],p2 [kPa]\n0,40\n5,nan\n10,46\n15,50\n20,54\n")
    page.set_input_files("#fit-file", str(bad))
    page.click("#fit-run")
    page.wait_for_function("document.querySelector('#message').textContent.includes('row 3')")
    assert "column 'p2'" in page.inner_text("#message")


def test_sensitivity_bar_chart_and_fmu_link(page) -> None:
    page.fill("#sens-tol", "p1=5 kPa, Fc=1 N")
    page.fill("#sens-n", "2")
    page.click("#sens-run")
    page.wait_for_selector("#sens-chart .sens-row")
    assert page.locator("#sens-chart .sens-row").count() >= 2
    assert "12 runs" in page.inner_text("#sens-progress")
    href = page.get_attribute("#fmu-link", "href")
    assert href.startswith("/api/fmu?preset=paper")
