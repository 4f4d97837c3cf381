"""The browser tier's fixtures: one Chromium and one dashboard server for every module here.

Both are package-scoped: started once for the modules of ``api_tests/browser`` and closed after
the last one; the tier is one xdist group, so that one worker runs all of it. Each module opens
its own browser context and page (``kit.open_page``), so the modules share no page state; the
login module adds a second server, one with a token. The rest of the set-up (the server, skipping
or failing where chromium is missing) is in :mod:`kit`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .kit import ARTIFACTS, CHROME_ARGS, CHROMIUM, Server, unavailable

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tier is one xdist group: the suite's two workers (pyproject's addopts) give it to one
    worker, which starts its one browser and one server, while the other runs the rest."""
    for item in items:
        if HERE in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.xdist_group("browser"))


@pytest.fixture(scope="package")
def browser() -> Iterator[Any]:
    """One headless Chromium for the tier."""
    if not CHROMIUM.exists():
        unavailable(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        unavailable("the playwright package is not installed (pip install playwright)")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROME_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="package")
def server(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One dashboard server for the tier (viser on, no token)."""
    s = Server(tmp_path_factory.mktemp("dashboard"))
    s.start()
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="package")
def base_url(server: Server) -> str:
    return server.url
