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

What a follower's page may load with the code alone (a server token set, :mod:`server.auth`): the
room records, from each presenter state, the runs its page state shows (``state.page.state.run``
and ``state.page.state.kept[].request``, the page-state schema's requests) and the lesson it is at
(``state.lesson.id``), the newest :data:`MAX_SHOWN` of each, *before* relaying the state. The
follower's cookie admits exactly those runs and lessons (the page re-runs a state's requests, as a
share link does): the presenter's state carries what a follower needs, and nothing else.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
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
MAX_SHOWN = 64  # the presenter's recent runs (and lessons) a follower may load: a follower's page
# applies states in order, so it may still run one that the presenter has moved past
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
    # the presenter's recent runs (request JSON -> request) and lesson ids, newest last
    shown: OrderedDict[str, dict[str, Any]] = field(default_factory=OrderedDict)
    lessons: OrderedDict[str, None] = field(default_factory=OrderedDict)
    _runs: dict[str, str | None] = field(default_factory=dict)  # shown request -> its run reference
    _lock: threading.Lock = field(default_factory=threading.Lock)  # the routes' threads read shown

    @property
    def left(self) -> float:
        """Seconds until the presentation expires by itself (:data:`TTL`)."""
        return max(0.0, self.created + TTL - time.monotonic())

    def note(self, state: dict[str, Any]) -> None:
        """Record what a presenter state shows: the runs and the lesson its followers may load."""
        page = state.get("page")
        inner = page.get("state") if isinstance(page, dict) else None
        if isinstance(inner, dict):
            kept = inner.get("kept")
            requests = [inner.get("run")]
            if isinstance(kept, list):
                requests += [k.get("request") for k in kept if isinstance(k, dict)]
            with self._lock:
                for req in requests:
                    if isinstance(req, dict):
                        _remember(self.shown, json.dumps(req, sort_keys=True), req)
        lesson = state.get("lesson")
        if isinstance(lesson, dict) and isinstance(lesson.get("id"), str):
            with self._lock:
                _remember(self.lessons, lesson["id"], None)

    def shown_runs(self, run_of: Callable[[dict[str, Any]], str | None]) -> set[str]:
        """The references of the shown runs: ``run_of(request)`` of each (None: it does not
        validate), worked out once per request."""
        with self._lock:
            for text in [t for t in self._runs if t not in self.shown]:
                del self._runs[text]
            for text, req in self.shown.items():
                if text not in self._runs:
                    self._runs[text] = run_of(req)
            return {r for r in self._runs.values() if r is not None}

    def tally(self) -> str:
        q = self.question or {"id": None, "choices": 0}
        counts = [0] * int(q["choices"])
        for choice in self.answers.values():
            if 0 <= choice < len(counts):
                counts[choice] += 1
        return json.dumps(
            {"type": "tally", "id": q["id"], "counts": counts, "followers": len(self.followers)}
        )


def _remember(seen: OrderedDict[str, Any], key: str, value: Any) -> None:
    seen[key] = value
    seen.move_to_end(key)
    while len(seen) > MAX_SHOWN:
        seen.popitem(last=False)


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


def rooms_of(app: Any) -> Rooms:
    """The app's presentations (made on first use)."""
    rooms = getattr(app.state, "presentations", None)
    if rooms is None:
        rooms = app.state.presentations = Rooms(app.state.settings.max_presentations)
    return rooms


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
            room.note(msg["state"])  # before the followers get it: they may load what it shows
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
