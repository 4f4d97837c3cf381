"""Presenter mode: a trainer's page followed live, read-only, by any number of trainees.

A presentation is a websocket room. ``POST /api/presentations`` starts one and answers a short
join code (for the trainees) and a presenter token (for the trainer's page only). The presenter
connects with ``?token=``; anybody with the code connects as a follower. The code grants view
rights to that presentation only and expires with it (``end``, ``DELETE``, or after
:data:`TTL` s).

Messages (JSON text) of ``WS /api/presentations/{code}``::

    presenter -> {"type": "state", "state": {...}}       the page's state (the page-state schema,
                                                         versioned by the page; opaque here)
    presenter -> {"type": "question", "id", "choices"}   open a question (the lesson's)
    presenter -> {"type": "end"}                          end the presentation
    follower  -> {"type": "answer", "id", "choice"}       one answer a follower, the last counts
    server    -> {"type": "joined", "code", "followers"}  to a follower, first
    server    -> {"type": "state", "state", "seq"}        to followers: the latest state (a slow
                                                         follower skips to the newest, never queues)
    server    -> {"type": "question", "id", "choices"}    to followers
    server    -> {"type": "tally", "id", "counts", "followers"}   to the presenter: how many chose
                                                         what, no names
    server    -> {"type": "ended"}                        to followers, then the socket closes
    server    -> {"type": "error", "detail": [...]}       a typed error; the session goes on

A follower cannot drive: a state or question from a follower is answered with an error.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import secrets
import time
from dataclasses import dataclass, field
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect

from .validation import error_item

CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"  # no 0/O, 1/I: read aloud, typed by hand
CODE_LENGTH = 6
MAX_PRESENTATIONS = 20
MAX_FOLLOWERS = 200
MAX_STATE_BYTES = 64_000
TTL = 8 * 3600.0  # s, a presentation's longest life
ENDED = json.dumps({"type": "ended"})


def _error(loc: list[Any], msg: str, type: str = "value_error") -> str:
    return json.dumps({"type": "error", "detail": [error_item(loc, msg, None, type)]})


@dataclass(eq=False)
class Follower:
    """One follower's socket and the newest message waiting for it (older ones are dropped)."""

    ws: WebSocket
    pending: list[str] = field(default_factory=list)
    wake: asyncio.Event = field(default_factory=asyncio.Event)

    def post(self, text: str, *, latest_only: bool = False) -> None:
        if latest_only:  # a state: only the newest matters
            self.pending = [m for m in self.pending if not m.startswith('{"type": "state"')]
        self.pending.append(text)
        self.wake.set()

    async def pump(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            out, self.pending = self.pending, []
            for text in out:
                await self.ws.send_text(text)
                if text == ENDED:  # the presentation ended: so does the follower's socket
                    await self.ws.close(code=1000)
                    return


@dataclass(eq=False)
class Presentation:
    code: str
    token: str
    created: float = field(default_factory=time.monotonic)
    state: str | None = None  # the last state message, as sent to followers
    seq: int = 0
    followers: set[Follower] = field(default_factory=set)
    presenter: WebSocket | None = None
    question: dict[str, Any] | None = None
    answers: dict[int, int] = field(default_factory=dict)  # id(follower) -> choice, no names
    ended: bool = False

    def tally(self) -> str:
        q = self.question or {"id": None, "choices": 0}
        counts = [0] * int(q["choices"])
        for choice in self.answers.values():
            if 0 <= choice < len(counts):
                counts[choice] += 1
        return json.dumps(
            {"type": "tally", "id": q["id"], "counts": counts, "followers": len(self.followers)}
        )


class Rooms:
    """The presentations of this server, by join code."""

    def __init__(self, most: int = MAX_PRESENTATIONS) -> None:
        self.rooms: dict[str, Presentation] = {}
        self.most = most

    def _expire(self) -> None:
        now = time.monotonic()
        for code in [c for c, p in self.rooms.items() if now - p.created > TTL]:
            self.end(code)

    def start(self) -> Presentation:
        self._expire()
        if len(self.rooms) >= self.most:
            raise ValueError(f"{self.most} presentations are running; end one first")
        while True:
            code = "".join(secrets.choice(CODE_ALPHABET) for _ in range(CODE_LENGTH))
            if code not in self.rooms:
                break
        room = self.rooms[code] = Presentation(code, secrets.token_urlsafe(24))
        return room

    def get(self, code: str) -> Presentation | None:
        self._expire()
        return self.rooms.get(code.upper())

    def end(self, code: str) -> bool:
        room = self.rooms.pop(code.upper(), None)
        if room is None:
            return False
        room.ended = True
        for f in list(room.followers):
            f.post(ENDED)
        return True

    def is_presenter(self, room: Presentation, token: str | None) -> bool:
        return token is not None and secrets.compare_digest(token.encode(), room.token.encode())


async def _frames(ws: WebSocket) -> Any:
    """The JSON messages of a socket; a bad frame gets a typed error and is skipped."""
    while True:
        frame = await ws.receive()
        if frame["type"] == "websocket.disconnect":
            return
        text = frame.get("text")
        if text is None or len(text) > MAX_STATE_BYTES:
            await ws.send_text(
                _error(["message"], f"send JSON text messages of at most {MAX_STATE_BYTES} bytes")
            )
            continue
        try:
            msg = json.loads(text)
        except ValueError as exc:
            await ws.send_text(_error(["message"], f"not JSON: {exc}", "json_invalid"))
            continue
        if not isinstance(msg, dict):
            await ws.send_text(_error(["message"], "a message is a JSON object with a 'type'", "dict_type"))
            continue
        yield msg


async def _present(rooms: Rooms, room: Presentation, ws: WebSocket) -> None:
    room.presenter = ws
    async for msg in _frames(ws):
        kind = msg.get("type")
        if kind == "state" and isinstance(msg.get("state"), dict):
            room.seq += 1
            room.state = json.dumps({"type": "state", "state": msg["state"], "seq": room.seq})
            for f in list(room.followers):
                f.post(room.state, latest_only=True)
        elif kind == "question" and isinstance(msg.get("choices"), int) and 2 <= msg["choices"] <= 8:
            room.question, room.answers = {"id": msg.get("id"), "choices": msg["choices"]}, {}
            text = json.dumps({"type": "question", **room.question})
            for f in list(room.followers):
                f.post(text)
            await ws.send_text(room.tally())
        elif kind == "end":
            rooms.end(room.code)
            await ws.send_text(ENDED)
            return
        else:
            await ws.send_text(
                _error(
                    ["message", "type"],
                    f"type = {kind!r} with these fields is not a presenter message; allowed: "
                    "state {state: {...}}, question {id, choices: 2 .. 8}, end",
                    "literal_error",
                )
            )


async def _follow(room: Presentation, ws: WebSocket) -> None:
    if len(room.followers) >= MAX_FOLLOWERS:
        await ws.send_text(
            _error(["code"], f"the presentation has {MAX_FOLLOWERS} followers already", "overloaded")
        )
        return
    me = Follower(ws)
    room.followers.add(me)
    me.post(json.dumps({"type": "joined", "code": room.code, "followers": len(room.followers)}))
    if room.state is not None:
        me.post(room.state)
    if room.question is not None:
        me.post(json.dumps({"type": "question", **room.question}))
    pump = asyncio.create_task(me.pump())
    try:
        async for msg in _frames(ws):
            if room.ended:
                break
            q = room.question
            if msg.get("type") != "answer":
                me.post(
                    _error(
                        ["message", "type"], "a follower cannot drive: only 'answer' messages", "forbidden"
                    )
                )
            elif q is None or msg.get("id") != q["id"]:
                me.post(_error(["message", "id"], "no such question is open"))
            elif not (isinstance(msg.get("choice"), int) and 0 <= msg["choice"] < q["choices"]):
                me.post(_error(["message", "choice"], f"choice must be 0 .. {q['choices'] - 1}"))
            else:
                room.answers[id(me)] = msg["choice"]
                if room.presenter is not None:
                    with contextlib.suppress(Exception):
                        await room.presenter.send_text(room.tally())
    finally:
        room.followers.discard(me)
        room.answers.pop(id(me), None)
        pump.cancel()
        with contextlib.suppress(BaseException):
            await pump


async def serve(rooms: Rooms, ws: WebSocket, code: str, token: str | None) -> None:
    """Serve one accepted socket of presentation ``code`` (the presenter's with its token)."""
    room = rooms.get(code)
    if room is None:
        await ws.send_text(
            _error(["path", "code"], f"no presentation {code!r} (it may have ended)", "not_found")
        )
        await ws.close(code=4404)
        return
    try:
        if rooms.is_presenter(room, token):
            await _present(rooms, room, ws)
        else:
            await _follow(room, ws)
    except WebSocketDisconnect:
        pass
    finally:
        if room.presenter is ws:
            room.presenter = None
    if room.ended:
        with contextlib.suppress(Exception):
            await ws.close(code=1000)
