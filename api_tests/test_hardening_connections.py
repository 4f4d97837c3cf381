"""Hardening, the connection level (``server/serving.py``): what a client can hold before a request
exists. Over raw sockets on loopback, each bounded by generous timeouts; the times are printed,
not asserted.

A refusal here is an HTTP/1.1 answer in the app's one error shape (JSON) followed by a close, or,
where the client is still sending when the server closes, a reset: both are a refused connection.
"""

from __future__ import annotations

import contextlib
import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import websockets.exceptions
import websockets.sync.client

from server.app import create_app

from .conftest import ThreadServer, make_settings

pytestmark = pytest.mark.hardening

TIMEOUT = 30.0  # s: a bound on every wait, far past the limits under test


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ThreadServer]:
    settings = make_settings(
        tmp_path_factory.mktemp("conn"), header_timeout=1.0, body_timeout=1.0, max_headers=50
    )
    with ThreadServer(create_app(settings)) as s:
        yield s


def _connect(srv: ThreadServer) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=TIMEOUT)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _read_all(s: socket.socket) -> bytes:
    """Everything the server sends until it closes (a reset ends it too)."""
    out = b""
    with contextlib.suppress(ConnectionResetError):
        while chunk := s.recv(65536):
            out += chunk
    return out


def _answer(raw: bytes) -> tuple[int, dict]:
    head, _, body = raw.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    assert headers["content-type"] == "application/json", headers
    assert headers["connection"] == "close", headers
    detail = json.loads(body)["detail"]
    assert isinstance(detail, list) and detail and {"loc", "msg", "type"} <= set(detail[0]), detail
    return status, detail[0]


def _health_ok(srv: ThreadServer) -> None:
    r = httpx.get(srv.url + "/api/health", timeout=TIMEOUT)
    assert r.status_code == 200, r.text


def test_a_huge_header_is_refused_quickly(srv: ThreadServer) -> None:
    # 4 MB of one header: past max_header_bytes (32 KiB) the server answers 431 and closes, without
    # reading the rest (the client's send then fails, or its read sees the 431 or a reset)
    s = _connect(srv)
    t0 = time.monotonic()
    head = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + b"a" * 4_000_000 + b"\r\n\r\n"
    sent = 0
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):
        for i in range(0, len(head), 65536):
            s.sendall(head[i : i + 65536])
            sent = i + 65536
    raw = _read_all(s)
    s.close()
    elapsed = time.monotonic() - t0
    print(f"\n4 MB header: {sent / 1e6:.2f} MB sent before the refusal, {elapsed * 1e3:.0f} ms, {raw[:12]!r}")
    assert sent < len(head)  # refused before the whole head went in
    if raw:
        status, item = _answer(raw)
        assert status == 431 and item["type"] == "header_too_large", item
    _health_ok(srv)


def test_a_head_just_past_the_limit_is_a_json_431(srv: ThreadServer) -> None:
    s = _connect(srv)
    s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + b"a" * 40_000 + b"\r\n\r\n")
    status, item = _answer(_read_all(s))
    s.close()
    assert status == 431 and "too large" in item["msg"], item


def test_too_many_headers_are_a_431(srv: ThreadServer) -> None:
    s = _connect(srv)
    fields = b"".join(b"X-%d: 1\r\n" % i for i in range(60))  # max_headers is 50 here
    s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + fields + b"\r\n")
    status, item = _answer(_read_all(s))
    s.close()
    assert status == 431 and "too many header fields" in item["msg"], item
    # a request inside the limit is served on the same server
    s = _connect(srv)
    s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
    assert _read_all(s).startswith(b"HTTP/1.1 200")
    s.close()


def test_bytes_that_are_not_http_are_a_json_400(srv: ThreadServer) -> None:
    s = _connect(srv)
    s.sendall(b"NOT HTTP AT ALL\x00\r\n\r\n")
    status, item = _answer(_read_all(s))
    s.close()
    assert status == 400 and item["type"] == "bad_request", item


@pytest.mark.parametrize("drip", [b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ", b""])
def test_a_slow_or_silent_head_is_closed_after_the_header_timeout(srv: ThreadServer, drip: bytes) -> None:
    # a byte every 0.2 s (the attack sent one a second): the header timeout (1 s here) runs from the
    # first byte and is not restarted by later ones; a connection that sends nothing gets the same
    s = _connect(srv)
    s.settimeout(0.2)
    t0 = time.monotonic()
    raw = b""
    for i in range(int(TIMEOUT / 0.2)):
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            s.sendall(drip[i : i + 1] if i < len(drip) else (b"a" if drip else b""))
        try:
            chunk = s.recv(65536)
        except TimeoutError:
            continue
        except ConnectionResetError:
            break
        raw += chunk
        if not chunk:
            break
    elapsed = time.monotonic() - t0
    s.close()
    print(f"\n{'slow' if drip else 'silent'} head closed after {elapsed:.2f} s (header_timeout 1 s)")
    assert elapsed < TIMEOUT
    status, item = _answer(raw)
    assert status == 408 and item["type"] == "request_timeout" and "head" in item["msg"], item


def test_a_body_shorter_than_its_content_length_is_closed_after_the_body_timeout(srv: ThreadServer) -> None:
    s = _connect(srv)
    s.sendall(
        b"POST /api/simulate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        b"Content-Length: 1000\r\n\r\n" + b'{"scenario": '
    )
    t0 = time.monotonic()
    raw = _read_all(s)
    elapsed = time.monotonic() - t0
    s.close()
    print(f"\nshort body closed after {elapsed:.2f} s (body_timeout 1 s)")
    status, item = _answer(raw)
    assert status == 408 and "body" in item["msg"], item
    _health_ok(srv)


def test_a_slow_body_that_keeps_coming_is_read(srv: ThreadServer) -> None:
    # the body timeout is an idle timeout: a body sent in pieces with pauses under it is served
    body = json.dumps({"scenario": {"kind": "angle_step", "t_end": 0.05}}).encode()
    s = _connect(srv)
    s.sendall(
        b"POST /api/simulate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        b"Connection: close\r\nContent-Length: %d\r\n\r\n" % len(body)
    )
    for i in range(0, len(body), len(body) // 3 + 1):
        time.sleep(0.4)
        s.sendall(body[i : i + len(body) // 3 + 1])
    raw = _read_all(s)
    s.close()
    assert raw.startswith(b"HTTP/1.1 200"), raw[:300]


def test_past_the_connection_cap_new_connections_are_refused_and_health_answers(tmp_path: Path) -> None:
    cap = 8
    settings = make_settings(tmp_path, max_connections=cap, header_timeout=60.0)
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=TIMEOUT) as c:
        assert c.get("/api/health").status_code == 200  # one kept-alive connection: 1 of 8
        idle = [_connect(srv) for _ in range(cap - 1)]  # the other 7, holding their place
        refused: list[str] = []
        deadline = time.monotonic() + TIMEOUT
        while len(refused) < 20 and time.monotonic() < deadline:
            s = _connect(srv)
            t0 = time.monotonic()
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            raw = _read_all(s)
            s.close()
            if raw.startswith(b"HTTP/1.1 200"):  # the idle ones were not counted yet
                time.sleep(0.05)
                continue
            if raw:
                status, item = _answer(raw)
                assert status == 503 and item["type"] == "overloaded", item
                refused.append(f"503 in {(time.monotonic() - t0) * 1e3:.1f} ms")
            else:
                refused.append(f"closed in {(time.monotonic() - t0) * 1e3:.1f} ms")
            # the connection already open is served all along
            assert c.get("/api/health").status_code == 200
        print(f"\npast the cap of {cap}: {len(refused)} refused: {', '.join(refused[:5])}, ...")
        assert len(refused) == 20
        for s in idle:
            s.close()
        # the places come back: a new connection is served again
        deadline = time.monotonic() + TIMEOUT
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(srv.url + "/api/health", timeout=TIMEOUT).status_code == 200:
                    break
            assert time.monotonic() < deadline
            time.sleep(0.05)


def test_a_websocket_message_past_the_transport_bound_closes_with_1009(srv: ThreadServer) -> None:
    # the transport takes at most 4 x max_ws_message_bytes (64 KiB by default) in one message
    url = srv.url.replace("http", "ws") + "/api/live"
    with websockets.sync.client.connect(url, open_timeout=TIMEOUT, close_timeout=5) as ws:
        ws.send("x" * (4 * 16_384 + 1))
        with pytest.raises(websockets.exceptions.ConnectionClosed) as info:
            for _ in range(1000):
                ws.recv(timeout=TIMEOUT)
    assert info.value.rcvd is not None and info.value.rcvd.code == 1009, info.value
