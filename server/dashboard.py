"""The dashboard: the page (frontend_assets/) and the 3D scene (viser, proxied at /viser/).

``setup(app, settings)`` adds the page's routes; ``running(app, settings)`` is entered by the app's
lifespan and starts and stops the scene server.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse

from .settings import Settings

ASSETS = Path(__file__).resolve().parent.parent / "frontend_assets"


def setup(app: FastAPI, settings: Settings) -> None:
    """Add the page's routes to ``app``."""

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(ASSETS / "index.html")


@contextmanager
def running(app: FastAPI, settings: Settings) -> Iterator[None]:
    """Start the scene server for the app's lifetime (nothing yet)."""
    yield
