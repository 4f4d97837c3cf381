"""Shared dependencies of the routes: the settings, the server's limits, the Origin check."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, Request

from .settings import Settings
from .validation import Overloaded


def host_allowed(hostname: str, settings: Settings) -> bool:
    """``hostname`` (no port) is one of ``settings.allowed_hosts`` ('*.x' matches subdomains of x)."""
    hostname = hostname.lower()
    for pattern in settings.allowed_hosts:
        pattern = pattern.lower()
        if pattern == "*" or hostname == pattern:
            return True
        if pattern.startswith("*.") and hostname.endswith(pattern[1:]):
            return True
    return False


def origin_allowed(origin: str | None, host: str | None, settings: Settings) -> bool:
    """The one Origin check of every websocket (live session, scene channel, viser relay).

    No Origin (not a browser) is allowed: the check protects browsers from other sites' pages,
    which always send one. Otherwise the Origin must be listed (``allowed_origins`` or
    ``cors_origins``), or be http(s) on the request's own Host with a host name the server
    allows (``allowed_hosts``), so a rebound name (evil.example pointing at 127.0.0.1) is refused
    even when its Origin equals its Host.
    """
    if origin is None:
        return True
    if origin in settings.allowed_origins or origin in settings.cors_origins:
        return True
    parts = urlsplit(origin)
    return (
        host is not None
        and parts.scheme in ("http", "https")
        and parts.netloc.lower() == host.lower()
        and host_allowed(parts.hostname or "", settings)
    )


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


class Limit:
    """At most ``most`` holders at once, per key (one key, ``""``, for a server-wide limit).

    The one limiter type of the server: simulations, streams per client and live sessions. A
    request past the limit is refused at once with :class:`~server.validation.Overloaded`
    (``status`` 503, or 429 for a per-client limit) rather than queued: a queue would hold
    connections open and hide the overload from the client.

    >>> lim = Limit(1, "{most} runs are running, the server's limit")
    >>> with lim.hold():
    ...     lim.active()
    1
    >>> lim.acquire(); lim.acquire()
    Traceback (most recent call last):
    ...
    server.validation.Overloaded: 1 runs are running, the server's limit
    """

    def __init__(self, most: int, refusal: str, status: int = 503) -> None:
        self.most, self.refusal, self.status = most, refusal, status
        self._lock = threading.Lock()
        self._held: Counter[str] = Counter()

    def acquire(self, key: str = "") -> None:
        """Take a slot, or raise :class:`Overloaded` (the 503/429 answer) when none is free."""
        with self._lock:
            if self._held[key] >= self.most:
                raise Overloaded(self.refusal.format(most=self.most), status=self.status)
            self._held[key] += 1

    def release(self, key: str = "") -> None:
        with self._lock:
            self._held[key] -= 1
            if self._held[key] <= 0:
                del self._held[key]

    @contextmanager
    def hold(self, key: str = "") -> Iterator[None]:
        """A slot for the ``with`` block."""
        self.acquire(key)
        try:
            yield
        finally:
            self.release(key)

    def active(self, key: str | None = None) -> int:
        """Slots held under ``key``, or in all (``None``)."""
        with self._lock:
            return sum(self._held.values()) if key is None else self._held[key]


class RunLimiter:
    """The server's limits, each a :class:`Limit`: simulations at once (``max_concurrent_runs``),
    open streams per client (``max_streams_per_client``) and live sessions (``max_live_sessions``)."""

    def __init__(self, settings: Settings) -> None:
        self.runs = Limit(
            settings.max_concurrent_runs, "{most} simulations are running, the server's limit; retry shortly"
        )
        self.streams = Limit(
            settings.max_streams_per_client,
            "{most} streams are open from this client, the server's limit",
            status=429,
        )
        self.live = Limit(settings.max_live_sessions, "{most} live sessions are open, the server's limit")

    @property
    def active(self) -> int:
        """Simulations running now."""
        return self.runs.active()

    def run(self) -> AbstractContextManager[None]:
        return self.runs.hold()

    def stream(self, client: str) -> AbstractContextManager[None]:
        return self.streams.hold(client)


def get_limiter(request: Request) -> RunLimiter:
    return request.app.state.limiter


LimiterDep = Annotated[RunLimiter, Depends(get_limiter)]
