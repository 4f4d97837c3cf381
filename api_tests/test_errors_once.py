"""The error path, once: one conversion, items completed in the handler, one range formatter,
one limiter type."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from model import ServoParams
from model.params import range_text
from server.deps import Limit
from server.validation import Overloaded, RequestError, fail, items_of, located, raise_from


def _validation_error() -> ValidationError:
    with pytest.raises(ValidationError) as info:
        ServoParams(d1="10 mm")
    return info.value


@pytest.mark.parametrize(
    ("args", "text"),
    [
        ((0.05e-3, 5e-3, "m", "mm"), "0.05 .. 5 mm"),
        ((0.0, math.pi / 2, "rad", "deg"), "0 .. 90 deg"),
        ((0.0, 0.1, "A", "mA"), "0 .. 100 mA"),
        ((200.0, 700.0, "K", "degC"), "-73.15 .. 426.85 degC"),
        ((1e-6, 1e-3, "m^3", "mL"), "1 .. 1000 mL"),
        ((0.001, 60.0, "s"), "0.001 .. 60 s"),
        ((None, 1.0, "s"), "-inf .. 1 s"),
    ],
)
def test_one_range_formatter_uses_the_unit_library(args: tuple, text: str) -> None:
    assert range_text(*args) == text


def test_located_is_raw_and_items_of_completes() -> None:
    exc = _validation_error()
    raw = located(exc, ["body", "params"])
    assert [e["loc"] for e in raw] == [["body", "params", "d1"]]
    assert "allowed range" in raw[0]["msg"]  # the model's own message
    (item,) = items_of(exc, ["message", "values"], ServoParams)
    assert set(item) == {"loc", "msg", "type", "input", "ctx"}
    assert item["loc"] == ["message", "values", "d1"]
    assert "d1 = 10 mm" in item["msg"] and "0.05 .. 5 mm" in item["msg"]
    assert item["ctx"]["display_unit"] == "mm" and "error" not in item["ctx"]


def test_raise_from_and_fail_raise_request_errors_that_carry_their_model() -> None:
    with pytest.raises(RequestError) as info:
        raise_from(_validation_error(), ["body", "vary", "d1", 0], ServoParams)
    assert info.value.model is ServoParams
    assert info.value.errors()[0]["loc"] == ["body", "vary", "d1", 0, "d1"]
    with pytest.raises(RequestError) as info:
        raise_from(ValueError("preset = 'x' is not known\nmore"), ["body", "preset"])
    assert info.value.errors()[0]["msg"] == "preset = 'x' is not known"
    with pytest.raises(RequestError) as info:
        fail(["body", "x"], "x is wrong", 1, "limit_exceeded", maximum=2)
    assert info.value.errors()[0]["ctx"] == {"maximum": 2}


def test_the_handler_completes_with_the_model_of_the_error(client: TestClient) -> None:
    """A job's vary value is located outside ``params``: the range comes from the error's model."""
    r = client.post("/api/jobs", json={"kind": "sweep", "vary": {"d1": ["1 mm", "10 mm"]}})
    assert r.status_code == 422, r.text
    (item,) = r.json()["detail"]
    assert item["loc"] == ["body", "vary", "d1", 1, "d1"]
    assert "d1 = 10 mm" in item["msg"] and "0.05 .. 5 mm" in item["msg"]
    assert item["ctx"]["display_unit"] == "mm"
    r = client.post("/api/simulate", json={"scenario": {"controller": {"kp": -1}}})
    (item,) = r.json()["detail"]
    assert item["loc"] == ["body", "scenario", "controller", "kp"] and "mA/deg" in item["msg"]


def test_one_limiter_type() -> None:
    runs = Limit(2, "{most} simulations are running")
    with runs.hold(), runs.hold():
        assert runs.active() == 2
        with pytest.raises(Overloaded) as info:
            runs.acquire()
        assert info.value.status == 503 and str(info.value) == "2 simulations are running"
    assert runs.active() == 0
    streams = Limit(1, "{most} streams from this client", status=429)
    streams.acquire("a")
    streams.acquire("b")  # per key
    with pytest.raises(Overloaded) as info:
        streams.acquire("a")
    assert info.value.status == 429
    assert (streams.active("a"), streams.active()) == (1, 2)
    streams.release("a")
    streams.release("b")
    assert streams.active() == 0


def test_the_app_uses_one_limiter_type(client: TestClient) -> None:
    limiter = client.app.state.limiter  # type: ignore[attr-defined]
    assert all(isinstance(x, Limit) for x in (limiter.runs, limiter.streams, limiter.live))
    assert client.get("/api/health").json()["live_sessions"] == limiter.live.active() == 0
