"""Hardening, the error path: whatever the request, the answer is JSON in the one documented shape
(``{"detail": [{"loc", "msg", "type", "input", "ctx"}]}``), never a text 500 or a reset, over a real
socket; and the server keeps serving after each."""

from __future__ import annotations

import json
import urllib.parse

import httpx
import pytest

pytestmark = pytest.mark.hardening

SIMULATE = {"scenario": {"kind": "angle_step", "t_end": 0.2}}


def _shape(r: httpx.Response) -> list[dict]:
    assert r.headers["content-type"].startswith("application/json"), r.text[:200]
    items = r.json()["detail"]
    assert isinstance(items, list) and items, items
    for item in items:
        assert {"loc", "msg", "type"} <= set(item), item
        assert isinstance(item["msg"], str) and item["msg"]
    return items


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


@pytest.mark.parametrize(
    ("method", "path", "body", "status"),
    [
        ("GET", "/api/jobs/nope", None, 404),
        ("DELETE", "/api/params", None, 405),
        ("GET", "/api/nothing-here", None, 404),
        ("POST", "/api/simulate", {"output": {"n_points": int("9" * 300)}}, 422),
        ("POST", "/api/simulate", {"params": {"d1": "3**3**15 mm"}}, 422),
        ("POST", "/api/simulate", {"params": {"d1": "0.75 mm\ud800"}}, 422),
        ("POST", "/api/simulate", {"scenario": {"target": "80 deg", "t_end": "1e999 s"}}, 422),
    ],
)
def test_every_error_is_json_in_one_shape(live_server, method, path, body, status):
    with httpx.Client(base_url=live_server.url, timeout=30) as c:
        content = None if body is None else json.dumps(body).encode("utf-8", "surrogatepass")
        r = c.request(method, path, content=content, headers={"content-type": "application/json"})
        assert r.status_code == status, r.text[:300]
        _shape(r)
        assert c.post("/api/simulate", json=SIMULATE).status_code == 200  # still serving


def test_deeply_nested_stream_request_is_a_422(live_server):
    with httpx.Client(base_url=live_server.url, timeout=30) as c:
        q = urllib.parse.quote('{"params": ' + _nested(5_000) + "}")  # deeper than json's recursion
        r = c.get(f"/api/simulate/stream?request={q}")
        assert r.status_code in (400, 413, 414, 422, 431), r.text[:300]
        if r.status_code != 414 and r.status_code != 431:
            _shape(r)
        r = c.post("/api/simulate", content=('{"params": ' + _nested(50_000) + "}").encode())
        assert 400 <= r.status_code < 500
        _shape(r)
        assert c.get("/api/health").status_code == 200


HOSTILE_FRAMES = [
    "[" * 3000 + "]" * 3000,  # nested deeper than the JSON reader recurses, under the size limit
    json.dumps({"type": "setpoint", "value": "3**3**15 deg"}),  # an exponent tower
    json.dumps({"type": "setpoint", "value": int("9" * 400)}),  # hundreds of digits
    json.dumps({"type": "params", "params": {"d1": "1" * 400}}),
    '{"type": "params", "params": ' + '{"a":' * 2000 + "1" + "}" * 2000 + "}",
    json.dumps({"type": "setpoint", "value": "70 deg\ud800"}),
]


def test_the_live_session_answers_every_bad_frame_and_goes_on(live_server):
    from websockets.sync.client import connect

    with connect(live_server.url.replace("http", "ws") + "/api/live", open_timeout=30) as ws:
        assert json.loads(ws.recv(timeout=30))["type"] == "state"
        for frame in HOSTILE_FRAMES:
            ws.send(frame)
            for _ in range(200):  # states stream meanwhile; the typed error comes among them
                msg = json.loads(ws.recv(timeout=10))
                if msg["type"] == "error":
                    break
            else:
                pytest.fail(f"no error for {frame[:40]!r}")
            assert msg["detail"][0]["msg"]
        ws.send(json.dumps({"type": "setpoint", "value": "70 deg"}))
        kinds = {json.loads(ws.recv(timeout=10))["type"] for _ in range(5)}
        assert "ack" in kinds or "state" in kinds  # the session goes on
