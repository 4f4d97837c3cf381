"""Presenter mode (server/presenter.py): start and end a presentation, and its websocket room."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, WebSocket

from ..auth import require_auth
from ..deps import origin_allowed
from ..presenter import Rooms, serve

router = APIRouter(tags=["presenter"])


def rooms_of(app: Any) -> Rooms:
    rooms = getattr(app.state, "presentations", None)
    if rooms is None:
        rooms = app.state.presentations = Rooms(app.state.settings.max_presentations)
    return rooms


@router.post(
    "/api/presentations",
    status_code=201,
    summary="Start a presentation",
    dependencies=[Depends(require_auth)],
)
def start_route(request: Request) -> dict[str, Any]:
    """A new presentation: its join ``code`` (view rights to it only, for the trainees'
    ``join`` link), and the presenter's ``token`` (keep it on the trainer's page)."""
    try:
        room = rooms_of(request.app).start()
    except ValueError as exc:
        raise HTTPException(503, str(exc)) from None
    return {"code": room.code, "token": room.token, "join": f"/?join={room.code}"}


@router.delete("/api/presentations/{code}", status_code=204, summary="End a presentation")
def end_route(code: str, request: Request, x_presenter_token: str = Header(...)) -> None:
    """End it (the presenter's token in ``X-Presenter-Token``): the followers are told, the code expires."""
    rooms = rooms_of(request.app)
    room = rooms.get(code)
    if room is None:
        raise HTTPException(404, f"no presentation {code!r}")
    if not rooms.is_presenter(room, x_presenter_token):
        raise HTTPException(403, "only the presenter can end the presentation")
    rooms.end(code)


@router.websocket("/api/presentations/{code}")
async def room_route(
    ws: WebSocket, code: str, token: str | None = Query(None, description="The presenter's token.")
) -> None:
    """The room: the presenter (with ``token``) sends states and questions, followers receive
    them and answer (see :mod:`server.presenter` for the messages)."""
    settings = ws.app.state.settings
    if not origin_allowed(ws.headers.get("origin"), ws.headers.get("host"), settings):
        await ws.close(code=1008, reason="origin not allowed")
        return
    await ws.accept()
    await serve(rooms_of(ws.app), ws, code, token)
