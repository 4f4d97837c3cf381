"""Presenter mode (server/presenter.py): start and end a presentation, join it, and its websocket room."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, WebSocket
from fastapi.responses import JSONResponse

from ..auth import (
    FOLLOW_COOKIE,
    RESPONSES,
    check_code,
    client_of,
    get_auth,
    holds_credential,
    require_auth,
)
from ..deps import origin_allowed
from ..presenter import rooms_of, serve
from ..schemas import ErrorOut
from ..validation import Overloaded

router = APIRouter(tags=["presenter"])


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


@router.post(
    "/api/presentations/{code}/join",
    summary="Join a presentation as a follower",
    responses={
        403: {"model": ErrorOut, "description": "No presentation with this join code is running."},
        429: RESPONSES[429],
    },
)
def join_route(code: str, request: Request) -> JSONResponse:
    """A trainee's page opens with this, before it loads anything else. With a server token set,
    a running presentation's join code sets the follower cookie ``apu_follow`` (HttpOnly,
    SameSite=Strict, Path=/, Secure over https, for the presentation's remaining life): it admits
    the reads the follower's page makes and only the presenter's own lessons and runs, never a job,
    a stream, a tune or a live session, and it stops with the presentation. ``rights`` is ``view``
    (the cookie's scope) or ``all`` (no token set, or the client holds the server's credential).
    A wrong or ended code is a 403; with a token set it counts as a failed attempt, as a wrong
    token does (429 past the limit)."""
    room = check_code(request, code)
    auth = get_auth(request)
    rights = "all" if not auth.on or holds_credential(request) else "view"
    resp = JSONResponse({"code": room.code, "rights": rights, "expires_in": round(room.left)})
    if auth.on:
        resp.set_cookie(
            FOLLOW_COOKIE,
            auth.follow_value(room),
            max_age=max(1, round(room.left)),
            httponly=True,
            samesite="strict",
            path="/",
            secure=request.url.scheme == "https",
        )
    return resp


@router.delete("/api/presentations/{code}", status_code=204, summary="End a presentation")
def end_route(code: str, request: Request, x_presenter_token: str = Header(...)) -> None:
    """End it (the presenter's token in ``X-Presenter-Token``): the followers are told, the code
    expires, and so do the followers' cookies."""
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
    them and answer (see :mod:`server.presenter` for the messages). The code admits (a trainee
    needs no server token); with a token set, a wrong or ended one counts as a failed attempt, and
    a client past the limit is refused before the upgrade."""
    settings = ws.app.state.settings
    if not origin_allowed(ws.headers.get("origin"), ws.headers.get("host"), settings):
        await ws.close(code=1008, reason="origin not allowed")
        return
    auth, client = get_auth(ws), client_of(ws)
    rooms = rooms_of(ws.app)
    if auth.on:  # as for wrong tokens: without a token set, nothing is counted
        try:
            auth.check_not_locked(client)
        except Overloaded:
            await ws.close(code=1008, reason="too many wrong join codes or tokens from this client")
            return
        if rooms.get(code) is None:
            auth.failed(client)
    await ws.accept()
    await serve(rooms, ws, code, token)
