"""WS /api/live: a live session (see :mod:`server.live` for the messages)."""

from __future__ import annotations

import threading

from fastapi import APIRouter, Query, WebSocket

from ..live import origin_allowed, run_session

router = APIRouter(tags=["live"])

_lock = threading.Lock()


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
    if not origin_allowed(ws, settings):
        await ws.close(code=1008, reason="origin not allowed")
        return
    with _lock:
        busy = app.state.live_sessions >= settings.max_live_sessions
        if not busy:
            app.state.live_sessions += 1
    if busy:
        await ws.accept()
        await ws.send_json(
            {
                "type": "error",
                "detail": [
                    {
                        "loc": [],
                        "msg": f"{settings.max_live_sessions} live sessions are open, the server's limit",
                        "type": "overloaded",
                        "input": None,
                        "ctx": {},
                    }
                ],
            }
        )
        await ws.close(code=1013)
        return
    try:
        await ws.accept()
        await run_session(ws, settings, preset, speed)
    finally:
        with _lock:
            app.state.live_sessions -= 1
