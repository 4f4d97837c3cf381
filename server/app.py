"""The FastAPI application: one port for the dashboard, the API and the 3D scene.

``create_app(settings)`` builds it (``apu-servo serve`` runs it under uvicorn as a factory). Its
lifespan starts the job runner (which resumes unfinished jobs) and enters the dashboard's
``running`` context (the viser scene); the dashboard's ``setup`` adds the page routes.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi_offline import FastAPIOffline
from starlette.middleware.trustedhost import TrustedHostMiddleware

from . import dashboard, warmup
from .auth import RESPONSES as AUTH_RESPONSES
from .auth import Auth, require_auth
from .deps import RunLimiter
from .jobs import JobRunner
from .openapi import conform
from .routes import GUARDED, OPEN, SOCKETS
from .settings import Settings
from .validation import TotalErrors, install_handlers

log = logging.getLogger("apu_servo")


class BodyLimit:
    """413 for a request body past ``max_body_bytes`` (declared or streamed), before any parsing."""

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    declared = int(v)
                except ValueError:
                    declared = 0
                if declared > self.max_bytes:
                    return await self._reject(send)
        # Read the body here, counting, before the app sees it: a body past the limit streamed
        # without a Content-Length must be a 413 too (an error raised from inside the app's
        # receive would be caught by FastAPI's body parser and become a 400).
        messages: list[Any] = []
        seen = 0
        while True:
            msg = await receive()
            messages.append(msg)
            if msg["type"] != "http.request":
                break
            seen += len(msg.get("body", b""))
            if seen > self.max_bytes:
                return await self._reject(send)
            if not msg.get("more_body", False):
                break

        async def replay() -> Any:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)

    async def _reject(self, send: Any) -> None:
        import json

        body = json.dumps(
            {
                "detail": [
                    {
                        "loc": ["body"],
                        "msg": f"the request body is past the server's limit of {self.max_bytes} bytes",
                        "type": "limit_exceeded",
                        "input": None,
                        "ctx": {"maximum": self.max_bytes},
                    }
                ]
            }
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for ``settings`` (from the environment, ``APU_SERVO_*``, when not given)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runner = JobRunner(settings)
        app.state.jobs = runner
        runner.start()
        # the compiled path compiles (the first time) in a child process and loads in the
        # background; meanwhile the scipy path serves, so the server answers at once
        warmup.start()
        warmup.settle_heap()  # no full-heap collection pauses of the event loop (see there)
        try:
            with dashboard.running(app, settings):
                yield
        finally:
            runner.stop()

    # /docs (Swagger UI) and /redoc from the package's own copies of their scripts: no CDN, so the
    # API's documentation renders offline too
    app = FastAPIOffline(
        title="apu-servo",
        summary="Simulator of an APU pneumatic servo valve",
        description="REST, Server-Sent Events and WebSocket API of the apu-servo model. Units are "
        "SI everywhere (Pa absolute, m, m^3, K, s, rad, A, N); where a person types a value a string "
        'with a unit is accepted too (`"0.75 mm"`, `"62 kPa gauge"`, `"80 deg"`). Errors are '
        '`{"detail": [{"loc", "msg", "type", "input", "ctx"}]}` with `msg` naming the field, the '
        "value and the allowed range.",
        version=_version(),
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.limiter = RunLimiter(settings)
    # the job store is opened (and created) by the lifespan, when the server starts: a bad path
    # fails the start-up, while an app built for a test that never starts holds no database
    app.state.jobs = None
    app.state.auth = Auth(settings)
    install_handlers(app)
    plain_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = conform(plain_openapi())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    for r in [*OPEN, *SOCKETS]:
        app.include_router(r)
    for r in GUARDED:
        app.include_router(r, dependencies=[Depends(require_auth)], responses=AUTH_RESPONSES)
    dashboard.setup(app, settings)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["content-type", "authorization"],
        )
    app.add_middleware(TotalErrors)
    # a Host the server does not know is refused before anything else (DNS rebinding)
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.allowed_hosts)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    return app


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("apu-servo")
    except PackageNotFoundError:
        return "0"
