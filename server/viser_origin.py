"""The Origin check on viser's own port: one small patch of viser's websocket handshake.

viser listens on 127.0.0.1, but it accepts a websocket upgrade from any Origin, so any web page
the user opens could connect to it from the user's browser (``new WebSocket("ws://127.0.0.1:8081")``)
and read or drive the scene. Browsers reach the scene only through the app's relay (``/viser``),
which checks the Origin (``server.deps.origin_allowed``) and connects upstream without one. viser
offers no hook for this: its ``WebsockServer`` calls ``websockets.asyncio.server.serve`` with its
own ``process_request`` inside a private method.

So :func:`guard` replaces the name ``websockets`` inside viser's module ``viser.infra._infra``
only (nothing else in the process sees a change) with a view on the real package whose
``asyncio.server.serve`` wraps viser's ``process_request`` with the app's one Origin check: an
upgrade with no Origin (the relay, a non-browser client) or an Origin the app allows (its own
host under an allowed name, or listed) goes on to viser; any other is answered 403 before the
handshake. viser's plain HTTP (its page) is unchanged.

Written for viser :data:`server.scene.VISER_VERSION` (1.1.1); :func:`guard` raises on any other
version, and ``api_tests/test_hardening_exposure.py`` fails loudly when viser's module no longer
calls ``websockets.asyncio.server.serve`` as this patch expects. When viser changes, re-read
``viser/infra/_infra.py`` (``start_server``) and move the patch or drop it for a hook viser grew.
"""

from __future__ import annotations

import http
import inspect
from collections.abc import Callable
from typing import Any

from .deps import origin_allowed
from .scene import VISER_VERSION
from .settings import Settings

_settings: Settings | None = None  # the settings of the app whose viser is guarded (one per process)


class ViserChanged(RuntimeError):
    """The installed viser is not the version this patch was written for."""


class _View:
    """A module seen through: the attributes named in ``over`` replaced, every other one the module's."""

    def __init__(self, real: Any, **over: Any) -> None:
        self._real, self._over = real, over

    def __getattr__(self, name: str) -> Any:
        return self._over[name] if name in self._over else getattr(self._real, name)


def _checked(process_request: Callable[..., Any] | None) -> Callable[..., Any]:
    async def process(connection: Any, request: Any) -> Any:
        headers = request.headers
        if headers.get("Upgrade", "").lower() == "websocket" and (
            _settings is None or not origin_allowed(headers.get("Origin"), headers.get("Host"), _settings)
        ):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "origin not allowed\n")
        if process_request is None:
            return None
        out = process_request(connection, request)
        return await out if inspect.isawaitable(out) else out

    return process


def guard(settings: Settings) -> None:
    """Make viser's port refuse websocket upgrades from Origins the app would refuse.

    Call before ``viser.ViserServer(...)``; idempotent. Raises :class:`ViserChanged` on a viser
    other than :data:`~server.scene.VISER_VERSION`.
    """
    global _settings
    import viser
    import viser.infra._infra as infra

    if viser.__version__ != VISER_VERSION:
        raise ViserChanged(
            f"server/viser_origin.py patches viser {VISER_VERSION}'s websocket handshake, but viser "
            f"{viser.__version__} is installed: re-check viser/infra/_infra.py and update the patch"
        )
    _settings = settings
    if isinstance(infra.websockets, _View):
        return
    real = infra.websockets
    serve = real.asyncio.server.serve

    def guarded_serve(*args: Any, process_request: Callable[..., Any] | None = None, **kw: Any) -> Any:
        return serve(*args, process_request=_checked(process_request), **kw)

    infra.websockets = _View(  # type: ignore[assignment]
        real, asyncio=_View(real.asyncio, server=_View(real.asyncio.server, serve=guarded_serve))
    )


def guarded() -> bool:
    """Whether viser's module carries the patch (for the tests)."""
    import viser.infra._infra as infra

    return isinstance(infra.websockets, _View)
