"""The dashboard: the page (frontend_assets/) and the 3D scene (viser, proxied at /viser/).

``setup(app, settings)`` adds the page's routes; ``running(app, settings)`` is entered by the app's
lifespan and starts and stops the scene server.

Routes added here:

``GET /``
    the dashboard page, ``frontend_assets/index.html``.
``GET /assets/{path}``
    the page's scripts, styles and vendored libraries, from ``frontend_assets/`` only.
``GET /viser/``
    the installed viser package's client page (never a copy: client and server versions must match).
``WS /viser``
    a relay to the viser server on 127.0.0.1, passing its ``viser-v<version>`` subprotocol on and
    checking the Origin. The relay tags the upstream connection with the browser's scene session so
    that each page gets its own scene (see :mod:`server.scene`).
``WS /dashboard/scene``
    the page's side of its scene: the page sends the reference of the run it shows (a run the
    server keeps in its :class:`server.scene.RunCache`) and the time it is at; the scene's own
    controls send commands back. No series goes over it: the scene reads the run on the server,
    and a live session (``WS /api/live?scene=<id>``) pushes its state to the scene itself.

With a token set (:mod:`server.auth`) the page and its assets and viser's page stay open (static
files: the login form must show), while the three websockets need the login cookie (or a Bearer
header) and are refused before the upgrade without it. The scene's two (``/viser`` and
``/dashboard/scene``) take a running presentation's follower cookie too: a trainee's page shows
its own scene of the runs it may load, and a scene runs nothing.

How a page and its viser client are linked: the page picks a random session id, puts it in the
iframe's address (``/viser/?session=<id>``) and in a cookie ``apu_scene`` scoped to ``/viser``; the
relay reads the id from the websocket's query or, failing that, the cookie, and connects upstream to
``ws://127.0.0.1:<port>/?session=<id>``, which the scene reads when viser reports the new client.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import quote

from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, RedirectResponse, Response

from .auth import authenticated
from .deps import origin_allowed
from .scene import RUN_NOT_CACHED, RunCache, RunNotCached
from .settings import Settings
from .viser_origin import guard as guard_viser_origin

ASSETS = (Path(__file__).resolve().parent.parent / "frontend_assets").resolve()
SESSION_COOKIE = "apu_scene"
MAX_SCENE_MESSAGE = 4096  # bytes: a reference and a time, never a series
_SID = re.compile(r"^[A-Za-z0-9_-]{8,64}$")
log = logging.getLogger(__name__)


def viser_client_index() -> Path:
    """The installed viser package's single-file client page."""
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


def viser_subprotocol() -> str:
    import viser

    return f"viser-v{viser.__version__}"


def session_id(value: str | None) -> str | None:
    """A well-formed session id, or None (ids are random, URL-safe, 8..64 characters)."""
    return value if value and _SID.match(value) else None


def _asset_path(path: str) -> Path:
    """Resolve ``path`` inside frontend_assets/, refusing anything that leaves it."""
    try:
        target = (ASSETS / path).resolve()
        found = target.is_relative_to(ASSETS) and target.is_file()
    except (OSError, ValueError):  # a NUL byte or a name the file system refuses: no such file
        found = False
    if not found:
        raise HTTPException(status_code=404, detail="Not Found")
    return target


def _may_upgrade(ws: WebSocket, settings: Settings) -> bool:
    """The Origin check and the credential check (:mod:`server.auth`) of the page's websockets."""
    return origin_allowed(ws.headers.get("origin"), ws.headers.get("host"), settings) and authenticated(
        ws, follower=True
    )


def run_cache(app: Any) -> RunCache | None:
    """The app's cache of recent runs (set by :func:`setup`), or None."""
    return getattr(app.state, "run_cache", None)


def scene_feed(ws: WebSocket) -> Callable[[dict[str, Any] | None], None] | None:
    """The scene a live session feeds: the page's session id in ``?scene=<id>``, or None.

    The returned callable takes each live state (SI) and, with None, says the session ended.
    """
    hub = getattr(ws.app.state, "scene_hub", None)
    sid = session_id(ws.query_params.get("scene"))
    if hub is None or sid is None:
        return None

    def feed(state: dict[str, Any] | None) -> None:
        s = hub.existing(sid)
        if s is None:
            return
        if state is None:
            s.live_ended()
        else:
            s.live_state(state)

    return feed


def setup(app: FastAPI, settings: Settings) -> None:
    """Add the page's routes to ``app``, and the cache of recent runs the scene reads."""
    app.state.run_cache = RunCache()

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(ASSETS / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/assets/{path:path}", include_in_schema=False)
    def asset(path: str) -> FileResponse:
        return FileResponse(_asset_path(path), headers={"Cache-Control": "no-cache"})

    @app.get("/viser", include_in_schema=False)
    def viser_redirect(request: Request) -> RedirectResponse:
        query = request.url.query
        return RedirectResponse("/viser/" + (f"?{query}" if query else ""), status_code=307)

    @app.get("/viser/", include_in_schema=False)
    def viser_page() -> Response:
        if not settings.viser:
            return Response(
                "the 3D scene is switched off (APU_SERVO_VISER=false)",
                status_code=503,
                media_type="text/plain",
            )
        return FileResponse(viser_client_index(), media_type="text/html")

    @app.websocket("/viser")
    async def viser_relay(ws: WebSocket) -> None:
        await _relay(ws, app, settings)

    @app.websocket("/dashboard/scene")
    async def scene_channel(ws: WebSocket) -> None:
        await _scene_channel(ws, app, settings)


async def _relay(ws: WebSocket, app: FastAPI, settings: Settings) -> None:
    """Relay one viser client's websocket to the viser server on 127.0.0.1, frames both ways."""
    import websockets

    if not _may_upgrade(ws, settings):
        await ws.close(code=1008, reason="origin not allowed or not authenticated")
        return
    port = getattr(app.state, "viser_port", None)
    if port is None:
        await ws.close(code=1011, reason="the 3D scene is not running")
        return
    proto = viser_subprotocol()
    offered = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
    sid = session_id(ws.query_params.get("session")) or session_id(ws.cookies.get(SESSION_COOKIE))
    upstream_url = f"ws://127.0.0.1:{port}/" + (f"?session={quote(sid)}" if sid else "")
    # Offer the client's own protocol upstream: on a version mismatch viser closes with 1002 and
    # says why, which the client shows.
    upstream_protocols = [p for p in offered if p.startswith("viser-v")] or [proto]
    try:
        upstream = await websockets.connect(
            upstream_url,
            subprotocols=upstream_protocols,  # type: ignore[arg-type]
            max_size=None,
            compression=None,
            open_timeout=5,
        )
    except Exception as exc:  # viser not reachable: tell the client, do not crash the app
        log.warning("viser relay: upstream connect failed: %s", exc)
        await ws.close(code=1011, reason="the 3D scene is not reachable")
        return
    await ws.accept(subprotocol=upstream.subprotocol)

    async def down() -> None:  # viser -> browser
        async for msg in upstream:
            if isinstance(msg, bytes):
                await ws.send_bytes(msg)
            else:
                await ws.send_text(msg)

    async def up() -> None:  # browser -> viser
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t
        with contextlib.suppress(Exception):
            await upstream.close()
        with contextlib.suppress(Exception):
            await ws.close()


async def _scene_channel(ws: WebSocket, app: FastAPI, settings: Settings) -> None:
    """The page's link to its own scene: it sends a run's reference and its clock; gets commands back.

    Messages from the page (JSON, at most :data:`MAX_SCENE_MESSAGE` bytes): ``{"type": "show",
    "run": "<reference from POST /api/simulate>", "t": 0.0}`` and ``{"type": "time", "t": 1.25}``.
    To the page: ``{"type": "hello", "clients": n}`` when scene clients come and go,
    ``{"type": "command", "action": "play" | "pause" | "restart"}`` from the scene's own buttons,
    ``{"type": "error", "code": "run_not_cached", "run": ref, "detail": ...}`` for a reference the
    server does not (or no longer) keep (the page runs again), and ``{"type": "error", "detail"}``
    for a bad message.
    """
    if not _may_upgrade(ws, settings):
        await ws.close(code=1008, reason="origin not allowed or not authenticated")
        return
    hub = getattr(app.state, "scene_hub", None)
    sid = session_id(ws.query_params.get("session"))
    if hub is None or sid is None:
        await ws.accept()
        await ws.send_json(
            {
                "type": "error",
                "detail": "the 3D scene is not running"
                if hub is None
                else "a session id (8..64 of A-Z a-z 0-9 _ -) is required",
            }
        )
        await ws.close(code=1008 if sid is None else 1011)
        return
    await ws.accept()
    loop = asyncio.get_running_loop()
    outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=64)

    def notify(msg: dict[str, Any]) -> None:  # called from viser's threads
        def put() -> None:
            with contextlib.suppress(asyncio.QueueFull):
                outbox.put_nowait(msg)

        loop.call_soon_threadsafe(put)

    session = hub.open(sid, notify)
    if session is None:
        await ws.send_json({"type": "error", "detail": "too many scene sessions are open; try again later"})
        await ws.close(code=1013)
        return

    async def sender() -> None:
        while True:
            await ws.send_json(await outbox.get())

    send_task = asyncio.create_task(sender())
    try:
        while True:
            raw = await ws.receive_text()
            if len(raw) > MAX_SCENE_MESSAGE:
                await ws.send_json(
                    {"type": "error", "detail": f"message too large ({MAX_SCENE_MESSAGE} bytes at most)"}
                )
                continue
            try:
                msg = json.loads(raw)
                if not isinstance(msg, dict):
                    raise TypeError("a message is a JSON object with a 'type'")
                session.handle(msg)
            except RunNotCached as exc:
                await ws.send_json(
                    {"type": "error", "code": RUN_NOT_CACHED, "run": exc.key, "detail": str(exc)}
                )
            except RecursionError:
                await ws.send_json({"type": "error", "detail": "bad scene message: nested too deeply"})
            except Exception as exc:  # never drop the channel over one message: say what failed
                await ws.send_json({"type": "error", "detail": f"bad scene message: {exc}"[:300]})
    except WebSocketDisconnect:
        pass
    finally:
        send_task.cancel()
        with contextlib.suppress(BaseException):
            await send_task
        hub.close(sid, notify)


@contextmanager
def running(app: FastAPI, settings: Settings) -> Iterator[None]:
    """Start the scene server (viser on 127.0.0.1) for the app's lifetime, and stop it after."""
    app.state.viser_port = None
    app.state.scene_hub = None
    if not settings.viser:
        yield
        return
    import viser

    from .scene import SceneHub

    guard_viser_origin(settings)  # viser's own port refuses foreign Origins too (server/viser_origin.py)
    server = viser.ViserServer(host="127.0.0.1", port=settings.viser_port, verbose=False)
    try:
        got = server.get_port()
        # viser silently moves to the next port when the one asked for is busy: refuse that, so a
        # second instance cannot end up serving another's scene.
        if settings.viser_port != 0 and got != settings.viser_port:
            raise RuntimeError(
                f"viser asked for port {settings.viser_port} on 127.0.0.1 but got {got} "
                "(is another instance running?)"
            )
        hub = SceneHub(server, run_cache(app))
        hub.start()
        app.state.viser_port = got
        app.state.scene_hub = hub
        try:
            yield
        finally:
            hub.stop()
            app.state.viser_port = None
            app.state.scene_hub = None
    finally:
        server.stop()
