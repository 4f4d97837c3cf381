"""WS /api/live over a real socket: the setpoint changes and theta follows; typed errors."""

from __future__ import annotations

import json
import math
import time
from typing import Any

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from .conftest import ThreadServer

DEG = math.pi / 180


def _states_until(ws: Any, cond: Any, limit: int = 3000) -> dict:
    """Read messages until a state satisfies ``cond`` (bounded by a message count, not a clock)."""
    for _ in range(limit):
        msg = json.loads(ws.recv(timeout=30))
        if msg["type"] == "state" and cond(msg):
            return msg
        if msg["type"] == "error":
            raise AssertionError(msg)
    raise AssertionError("condition never met")


def _reply(ws: Any, kind: str) -> dict:
    for _ in range(1000):
        msg = json.loads(ws.recv(timeout=30))
        if msg["type"] == kind:
            return msg
    raise AssertionError(f"no {kind} message")


def test_setpoint_changes_and_theta_follows(live_server: ThreadServer) -> None:
    url = live_server.url.replace("http", "ws") + "/api/live?speed=4"
    with connect(url) as ws:
        first = _states_until(ws, lambda m: True)
        assert set(first) >= {"t", "p2", "y", "v", "theta", "current", "setpoint"}
        assert first["setpoint"] == pytest.approx(45 * DEG)
        _states_until(ws, lambda m: abs(m["theta"] - 45 * DEG) < 1 * DEG)
        ws.send(json.dumps({"type": "setpoint", "value": "70 deg"}))
        assert _reply(ws, "ack")["of"] == "setpoint"
        s = _states_until(ws, lambda m: abs(m["theta"] - 70 * DEG) < 0.5 * DEG)
        assert s["setpoint"] == pytest.approx(70 * DEG)
        t_at = s["t"]
        ws.send(json.dumps({"type": "setpoint", "value": 55 * DEG}))
        s = _states_until(ws, lambda m: abs(m["theta"] - 55 * DEG) < 0.5 * DEG)
        assert s["t"] > t_at  # the model time advances with the wall clock


def test_open_loop_pause_resume_reset_params(live_server: ThreadServer) -> None:
    url = live_server.url.replace("http", "ws") + "/api/live?speed=4"
    with connect(url) as ws:
        ws.send(json.dumps({"type": "current", "value": "30 mA"}))
        s = _states_until(ws, lambda m: m["mode"] == "open_loop")
        assert s["current"] == pytest.approx(0.03) and s["setpoint"] is None
        ws.send(json.dumps({"type": "pause"}))
        paused = _states_until(ws, lambda m: m["paused"])
        later = _states_until(ws, lambda m: True)
        assert later["t"] == paused["t"]  # no model time passes while paused
        ws.send(json.dumps({"type": "resume"}))
        _states_until(ws, lambda m: not m["paused"] and m["t"] > paused["t"])
        ws.send(json.dumps({"type": "params", "values": {"V": "25 mL"}}))
        assert _reply(ws, "ack")["of"] == "params"
        before = _states_until(ws, lambda m: m["t"] > paused["t"] + 1.0)
        ws.send(json.dumps({"type": "reset"}))
        assert _reply(ws, "ack")["of"] == "reset"
        s = _states_until(ws, lambda m: True)
        assert s["t"] < before["t"]
        ws.send(json.dumps({"type": "mode", "value": "closed_loop"}))
        _states_until(ws, lambda m: m["mode"] == "closed_loop")


@pytest.mark.parametrize(
    ("msg", "loc", "words"),
    [
        ({"type": "setpoint", "value": "120 deg"}, ["message", "value"], ["120 deg", "0 .. 90 deg"]),
        ({"type": "setpoint", "value": "20 deg"}, ["message", "value"], ["20 deg", "cannot be held"]),
        ({"type": "setpoint", "value": "fast"}, ["message", "value"], ["fast", "allowed range"]),
        ({"type": "setpoint"}, ["message", "value"], ["value"]),
        ({"type": "current", "value": "500 mA"}, ["message", "value"], ["500 mA", "0 .. 100 mA"]),
        ({"type": "mode", "value": "auto"}, ["message", "value"], ["auto", "closed_loop"]),
        ({"type": "params", "values": {"d1": "9 mm"}}, ["message", "values", "d1"], ["d1", "0.05 .. 5 mm"]),
        ({"type": "params", "values": {"zz": 1}}, ["message", "values", "zz"], ["zz"]),
        ({"type": "jump"}, ["message", "type"], ["jump", "setpoint"]),
        ([1, 2], ["message"], ["object"]),
        ({"type": "speed", "value": 0}, ["message", "value"], ["range"]),
    ],
)
def test_bad_messages_get_typed_errors(live_server: ThreadServer, msg: Any, loc: list, words: list) -> None:
    url = live_server.url.replace("http", "ws") + "/api/live"
    with connect(url) as ws:
        ws.send(json.dumps(msg))
        err = _reply(ws, "error")
        item = err["detail"][0]
        assert set(item) >= {"loc", "msg", "type", "input", "ctx"}
        assert item["loc"] == loc
        for w in words:
            assert w in item["msg"], item["msg"]
        _states_until(ws, lambda m: True)  # the session goes on


def test_not_json_too_big_and_bad_origin(live_server: ThreadServer) -> None:
    url = live_server.url.replace("http", "ws") + "/api/live"
    with connect(url) as ws:
        ws.send("{nope")
        assert _reply(ws, "error")["detail"][0]["type"] == "json_invalid"
        ws.send(json.dumps({"type": "pause", "pad": "x" * 20_000}))
        assert _reply(ws, "error")["detail"][0]["type"] == "limit_exceeded"
    with pytest.raises(InvalidStatus) as info:
        connect(url, origin="http://evil.example")
    assert info.value.response.status_code == 403
    # the server's own origin is allowed
    with connect(url, origin=live_server.url) as ws:
        _states_until(ws, lambda m: True)


def test_work_stops_when_the_client_goes_away(live_server: ThreadServer) -> None:
    import httpx

    url = live_server.url.replace("http", "ws") + "/api/live"
    with connect(url) as ws:
        _states_until(ws, lambda m: True)
        assert httpx.get(live_server.url + "/api/health").json()["live_sessions"] == 1
    for _ in range(200):
        if httpx.get(live_server.url + "/api/health").json()["live_sessions"] == 0:
            break
        time.sleep(0.05)
    assert httpx.get(live_server.url + "/api/health").json()["live_sessions"] == 0


def test_compiled_step_matches_lsoda_on_the_rhs() -> None:
    """The live step (the model's compiled advance) and LSODA on the model's rhs agree."""
    from server.live import LiveSession

    fast, ref = LiveSession(method="compiled"), LiveSession(method="LSODA")
    for k in range(90):
        msgs = [{"type": "setpoint", "value": "70 deg"}] if k == 30 else []
        fast.tick(msgs, 1 / 30)
        ref.tick(msgs, 1 / 30)
    a, b = fast.state(), ref.state()
    assert a["t"] == pytest.approx(b["t"])
    assert a["theta"] == pytest.approx(b["theta"], abs=1e-5)
    assert a["p2"] == pytest.approx(b["p2"], rel=1e-5)
