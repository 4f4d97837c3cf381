"""WS /api/live: a live session (see :mod:`server.live` for the messages)."""

from __future__ import annotations

from fastapi import APIRouter, Query, WebSocket

from ..auth import authenticated
from ..deps import origin_allowed
from ..live import run_session
from ..validation import Overloaded, error_item

router = APIRouter(tags=["live"])


@router.websocket("/api/live")
async def live(
    ws: WebSocket,
    preset: str = Query("paper", description="Base parameter set."),
    speed: float = Query(1.0, gt=0, le=100, description="Real-time factor."),
) -> None:
    """The server advances the model in real time (times ``speed``) and sends the state at the
    settings' rate; the client sends setpoint, current, mode, params, speed, pause, resume, reset."""
    app = ws.app
    settings = app.state.settings
    if not origin_allowed(ws.headers.get("origin"), ws.headers.get("host"), settings):
        await ws.close(code=1008, reason="origin not allowed")
        return
    if not authenticated(ws):  # closed before the upgrade: uvicorn answers 403
        await ws.close(code=1008, reason="not authenticated")
        return
    limit = app.state.limiter.live
    try:
        limit.acquire()
    except Overloaded as exc:
        await ws.accept()
        await ws.send_json({"type": "error", "detail": [error_item([], str(exc), None, "overloaded")]})
        await ws.close(code=1013)
        return
    try:
        await ws.accept()
        await run_session(ws, settings, preset, speed)
    finally:
        limit.release()
