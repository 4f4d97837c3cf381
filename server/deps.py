"""Shared dependencies of the routes: the settings, the run limiter, the job token."""

from __future__ import annotations

import hmac
import threading
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from .settings import Settings
from .validation import Overloaded


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


class RunLimiter:
    """At most ``max_concurrent_runs`` simulations at once, and a few open streams per client.

    A request past a limit is refused at once (503 / 429) rather than queued: a queue would hold
    connections open and hide the overload from the client.
    """

    def __init__(self, settings: Settings) -> None:
        self.max_runs = settings.max_concurrent_runs
        self.max_streams = settings.max_streams_per_client
        self._runs = threading.BoundedSemaphore(self.max_runs)
        self._lock = threading.Lock()
        self._streams: Counter[str] = Counter()
        self.active = 0

    @contextmanager
    def run(self) -> Iterator[None]:
        if not self._runs.acquire(blocking=False):
            raise Overloaded(f"{self.max_runs} simulations are running, the server's limit; retry shortly")
        with self._lock:
            self.active += 1
        try:
            yield
        finally:
            with self._lock:
                self.active -= 1
            self._runs.release()

    @contextmanager
    def stream(self, client: str) -> Iterator[None]:
        with self._lock:
            if self._streams[client] >= self.max_streams:
                raise Overloaded(
                    f"{self.max_streams} streams are open from this client, the server's limit",
                    status=429,
                )
            self._streams[client] += 1
        try:
            yield
        finally:
            with self._lock:
                self._streams[client] -= 1
                if self._streams[client] <= 0:
                    del self._streams[client]


def get_limiter(request: Request) -> RunLimiter:
    return request.app.state.limiter


LimiterDep = Annotated[RunLimiter, Depends(get_limiter)]


def require_token(request: Request) -> None:
    """With ``APU_SERVO_API_TOKEN`` set, the job routes need ``Authorization: Bearer <token>``."""
    token = request.app.state.settings.api_token
    if not token:
        return
    got = request.headers.get("authorization", "")
    scheme, _, value = got.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(value.strip().encode(), token.encode()):
        raise HTTPException(
            401,
            "a valid 'Authorization: Bearer <token>' header is needed",
            {"WWW-Authenticate": "Bearer"},
        )
