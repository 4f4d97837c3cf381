"""The one way the app is served: uvicorn with the h11 parser and connection-level limits.

uvicorn alone does not bound what a client can hold before a request exists: its default parser
(httptools) ignores a header size limit, it has no header-read timeout and no body-read timeout,
and ``--limit-concurrency`` counts requests, answering ``/api/health`` with a plain 503 too. So:

- the **h11** parser, whose ``h11_max_incomplete_event_size`` bounds the request head
  (``max_header_bytes``); a head past it, or with more than ``max_headers`` fields, is a 431;
- :class:`GuardedH11Protocol`, a thin subclass of uvicorn's ``H11Protocol``, adds the rest at
  the connection: a request head must arrive within ``header_timeout`` of its first byte (or of
  the connection), a body may pause at most ``body_timeout`` between bytes (a body shorter than
  its Content-Length is closed then), each answered 408; and past ``max_connections`` open
  connections a new one is answered 503 at once and closed, before any byte of it is read;
- websocket messages are bounded at the transport too: :data:`WS_FRAME_FACTOR` times
  ``max_ws_message_bytes`` (64 KiB by default; a larger message closes the connection with 1009,
  a smaller one past the setting gets the app's typed error), and at most :data:`WS_MAX_QUEUE`
  of them wait unread, so one websocket holds at most about 320 KiB of messages.

These answers come before the app sees a request, so they are written here, as raw HTTP/1.1, in
the app's one error shape (``{"detail": [{"loc": [], "msg", "type", ...}]}``, JSON) with
``Connection: close``. A client that has already sent its request when a connection past the cap
is closed may see a reset instead of the 503: either way the connection is refused.

``apu-servo serve`` and the tests' servers both build their uvicorn ``Config`` with
:func:`uvicorn_config`, so every deployment value of the server has one home.
"""

from __future__ import annotations

import asyncio
import http
import logging
import time
from dataclasses import dataclass
from typing import Any

import h11
import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from .settings import Settings, proxy_options
from .validation import ErrorResponse, error_item

log = logging.getLogger("apu_servo")

WS_FRAME_FACTOR = 4  # the transport's message bound, over the app's (which answers with a typed error)
WS_MAX_QUEUE = 4  # websocket messages buffered per connection before reading pauses (uvicorn's is 32)
_REFUSAL_LOG_EVERY = 10.0  # s: refusals are counted and logged at most this often (a flood is many)


@dataclass(frozen=True)
class ConnectionLimits:
    """What one connection may hold: the settings' connection-level limits."""

    max_headers: int
    header_timeout: float
    body_timeout: float
    max_connections: int

    @classmethod
    def of(cls, s: Settings) -> ConnectionLimits:
        return cls(s.max_headers, s.header_timeout, s.body_timeout, s.max_connections)


def refusal(status: int, msg: str, type: str) -> bytes:
    """A complete HTTP/1.1 answer in the app's error shape, closing the connection."""
    body = ErrorResponse({"detail": [error_item([], msg, None, type)]}).body
    head = [
        f"HTTP/1.1 {status} {http.HTTPStatus(status).phrase}",
        "content-type: application/json",
        f"content-length: {len(body)}",
        "connection: close",
    ]
    if status == 503:
        head.append("retry-after: 1")
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


class _Connection(h11.Connection):
    """h11's server side, refusing a request head with too many fields or too many bytes (431), and
    keeping the last protocol error so that the answer can say which limit it was."""

    def __init__(self, max_header_bytes: int, max_headers: int) -> None:
        super().__init__(h11.SERVER, max_incomplete_event_size=max_header_bytes)
        self.max_headers = max_headers
        self.error: h11.RemoteProtocolError | None = None

    def next_event(self) -> Any:
        try:
            event = super().next_event()
        except h11.RemoteProtocolError as exc:
            self.error = exc
            raise
        if isinstance(event, h11.Request):
            # h11 bounds a head that is still arriving; one that came whole in one read is measured here
            size = len(event.method) + len(event.target) + 12
            size += sum(len(k) + len(v) + 4 for k, v in event.headers)
            if len(event.headers) > self.max_headers:
                msg = f"too many header fields ({len(event.headers)}; {self.max_headers} at most)"
            elif size > self._max_incomplete_event_size:
                msg = f"request head too large ({self._max_incomplete_event_size} bytes at most)"
            else:
                return event
            self.error = h11.RemoteProtocolError(msg, error_status_hint=431)
            raise self.error
        return event


class _Refusals:
    """Counts refusals and logs them at most every :data:`_REFUSAL_LOG_EVERY` seconds."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.logged = 0.0

    def add(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self.logged >= _REFUSAL_LOG_EVERY:
            log.warning("connections refused: %s", ", ".join(f"{k} {n}" for k, n in self.counts.items()))
            self.counts, self.logged = {}, now


_refusals = _Refusals()


class GuardedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with header and body read timeouts and a connection cap."""

    limits: ConnectionLimits  # set on the subclass :func:`protocol_class` makes

    def __init__(self, config: uvicorn.Config, *args: Any, **kw: Any) -> None:
        super().__init__(config, *args, **kw)
        assert config.h11_max_incomplete_event_size is not None
        self.conn: _Connection = _Connection(config.h11_max_incomplete_event_size, self.limits.max_headers)
        self._timer: asyncio.TimerHandle | None = None
        self._waiting_for = ""  # "head" or "body" while a timer runs
        self._refused = False

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        if len(self.connections) >= self.limits.max_connections:
            # before super(): the connection is not counted, and no byte of it is read
            self._refused = True
            self.transport = transport
            msg = f"too many connections ({self.limits.max_connections} at most); try again later"
            transport.write(refusal(503, msg, "overloaded"))
            transport.close()
            _refusals.add("past the connection cap")
            return
        super().connection_made(transport)
        self._arm("head")

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        if not self._refused:
            super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        super().data_received(data)
        if self.transport.get_protocol() is not self or self.transport.is_closing():
            self._disarm()  # upgraded to a websocket, or answered and closed
        elif self.conn.their_state is h11.IDLE:
            if self._waiting_for != "head":  # from the first byte of this head: never re-armed by bytes
                self._arm("head")
        elif self.conn.their_state is h11.SEND_BODY:
            self._arm("body")  # an idle timeout: each chunk restarts it
        else:
            self._disarm()

    def send_400_response(self, msg: str) -> None:
        err = self.conn.error
        if err is not None and err.error_status_hint == 431:
            text = str(err)
            if text.startswith("Receive buffer too long"):
                text = f"request head too large ({self.config.h11_max_incomplete_event_size} bytes at most)"
            self._refuse(431, text, "header_too_large")
        else:
            self._refuse(400, f"invalid HTTP request: {err or msg}"[:300], "bad_request")

    def _refuse(self, status: int, msg: str, type: str) -> None:
        self._disarm()
        if self.cycle is not None and not self.cycle.response_complete:
            started = self.cycle.response_started
            self.cycle.disconnected = True  # the app's task writes nothing more
            if started:  # a response is under way: its end cannot be replaced
                self.transport.close()
                return
        self.transport.write(refusal(status, msg, type))
        self.transport.close()
        _refusals.add(type)

    def _arm(self, what: str) -> None:
        self._disarm()
        timeout = self.limits.header_timeout if what == "head" else self.limits.body_timeout
        self._timer = self.loop.call_later(timeout, self._expired, what)
        self._waiting_for = what

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._timer, self._waiting_for = None, ""

    def _expired(self, what: str) -> None:
        self._timer, self._waiting_for = None, ""
        if self.transport.is_closing() or self.transport.get_protocol() is not self:
            return
        if what == "head" and self.conn.their_state is h11.IDLE:
            if self.cycle is not None and not self.cycle.response_complete:
                return  # a response is being written (pipelining): not the client's wait
            msg = f"the request head did not arrive within {self.limits.header_timeout:g} s"
            self._refuse(408, msg, "request_timeout")
        elif what == "body" and self.conn.their_state is h11.SEND_BODY:
            if self.flow.read_paused:  # the app is not reading yet: not the client's pause
                self._arm("body")
                return
            msg = f"the request body paused for more than {self.limits.body_timeout:g} s"
            self._refuse(408, msg, "request_timeout")


def protocol_class(limits: ConnectionLimits) -> type[GuardedH11Protocol]:
    """The protocol uvicorn instantiates per connection, carrying these limits."""
    return type("GuardedH11Protocol", (GuardedH11Protocol,), {"limits": limits})


def uvicorn_config(settings: Settings, app: Any = "server.app:create_app", **kw: Any) -> uvicorn.Config:
    """uvicorn's Config for this app under these settings: the one place it is built.

    ``app`` is the factory's import string (``apu-servo serve``) or an app object (the tests);
    ``kw`` passes on uvicorn options that are not deployment settings (``log_level``).
    """
    return uvicorn.Config(
        app,
        factory=isinstance(app, str),
        host=settings.host,
        port=settings.port,
        workers=1,  # one process: viser, the run cache and the limits are per process
        http=protocol_class(ConnectionLimits.of(settings)),
        h11_max_incomplete_event_size=settings.max_header_bytes,
        ws_max_size=WS_FRAME_FACTOR * settings.max_ws_message_bytes,
        ws_max_queue=WS_MAX_QUEUE,
        **proxy_options(settings),  # X-Forwarded-* only from configured proxies
        **kw,
    )


def serve(settings: Settings, **kw: Any) -> None:
    """Serve the app (``apu-servo serve``) until interrupted."""
    import resource

    soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and settings.max_connections + 64 > soft:
        # past the descriptor limit, accept() fails before the cap can answer
        log.warning(
            "max_connections = %d is near the file-descriptor limit (ulimit -n = %d): "
            "lower one or raise the other",
            settings.max_connections,
            soft,
        )
    uvicorn.Server(uvicorn_config(settings, **kw)).run()
