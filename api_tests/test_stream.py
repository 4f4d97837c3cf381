"""GET/POST /api/simulate/stream over real HTTP, parsed as a browser's EventSource would."""

from __future__ import annotations

import json
import time

import httpx
import pytest

from .conftest import ThreadServer, sse_events

REQ = {
    "params": {"d1": "0.75 mm"},
    "scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 1.0},
    "output": {"n_points": 301},
}


def _stream_get(c: httpx.Client, req: dict, **params: str) -> list[dict]:
    with c.stream("GET", "/api/simulate/stream", params={"request": json.dumps(req), **params}) as r:
        assert r.status_code == 200, r.read()
        assert r.headers["content-type"].startswith("text/event-stream")
        return sse_events(r.iter_lines())


def _concat(events: list[dict]) -> dict[str, list]:
    cols: dict[str, list] = {}
    for ev in events:
        if ev["event"] == "sample":
            for k, v in ev["json"].items():
                cols.setdefault(k, []).extend(v)
    return cols


def test_stream_samples_equal_post(compiled: None, live_server: ThreadServer) -> None:
    with httpx.Client(base_url=live_server.url, timeout=60) as c:
        post = c.post("/api/simulate", json=REQ).json()
        events = _stream_get(c, REQ)
    kinds = [e["event"] for e in events]
    assert kinds[-2:] == ["metrics", "end"] and set(kinds[:-2]) == {"sample"}
    assert kinds.count("sample") > 1  # chunks as the integrator advances, not one blob
    cols = _concat(events)
    assert set(cols) == set(post["series"])
    for k, v in post["series"].items():
        assert cols[k] == v, k  # exactly equal, sample for sample
    assert events[-1]["json"] == {"samples": 301}
    assert events[-2]["json"]["metrics"] == post["metrics"]
    # ids count the samples sent up to each chunk (an EventSource's Last-Event-ID)
    ids = [int(e["id"]) for e in events if e["event"] == "sample"]
    assert ids == sorted(set(ids)) and ids[-1] == 301 and events[-1]["id"] == "end"


def test_reconnecting_eventsource_resumes_and_stops(live_server: ThreadServer) -> None:
    params = {"request": json.dumps(REQ)}
    with httpx.Client(base_url=live_server.url, timeout=60) as c:
        full = _concat(_stream_get(c, REQ))
        with c.stream("GET", "/api/simulate/stream", params=params, headers={"Last-Event-ID": "120"}) as r:
            rest = _concat(sse_events(r.iter_lines()))
        assert {k: v[120:] for k, v in full.items()} == rest  # the rest of the run, no repeats
        r = c.get("/api/simulate/stream", params=params, headers={"Last-Event-ID": "end"})
        assert r.status_code == 204 and r.content == b""  # an EventSource stops on 204


def test_stream_post_variant_series_pace_and_chunk(live_server: ThreadServer) -> None:
    req = {**REQ, "output": {"n_points": 101, "series": ["theta"]}, "pace": 50, "chunk": 10}
    with httpx.Client(base_url=live_server.url, timeout=60) as c:
        with c.stream("POST", "/api/simulate/stream", json=req) as r:
            assert r.status_code == 200
            events = sse_events(r.iter_lines())
        post = c.post(
            "/api/simulate", json={k: v for k, v in req.items() if k not in ("pace", "chunk")}
        ).json()
    samples = [e for e in events if e["event"] == "sample"]
    assert all(len(e["json"]["t"]) <= 10 for e in samples)
    cols = _concat(events)
    assert set(cols) == {"t", "theta"} and cols["theta"] == post["series"]["theta"]


def test_stream_errors_before_the_stream(live_server: ThreadServer) -> None:
    with httpx.Client(base_url=live_server.url, timeout=60) as c:
        r = c.get("/api/simulate/stream", params={"request": json.dumps({"params": {"d1": "9 mm"}})})
        assert r.status_code == 422 and r.headers["content-type"] == "application/json"
        item = r.json()["detail"][0]
        assert item["loc"] == ["query", "request", "params", "d1"] and "0.05 .. 5 mm" in item["msg"]
        r = c.get("/api/simulate/stream", params={"request": "{oops"})
        assert r.status_code == 422 and r.json()["detail"][0]["type"] == "json_invalid"
        r = c.get("/api/simulate/stream", params={"request": "[]"})
        assert r.status_code == 422
        r = c.get("/api/simulate/stream", params={"request": json.dumps(REQ), "pace": "slow"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][:3] == ["query", "request", "pace"]
        r = c.post("/api/simulate/stream", json={"scenario": {"t_end": 1e6}})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "scenario", "t_end"]
        r = c.post("/api/simulate/stream", json={"params": {"p1": "120 kPa"}})
        assert r.status_code == 422 and "cannot be held" in r.json()["detail"][0]["msg"]


@pytest.fixture
def tight_server(tmp_path):
    from server.app import create_app

    from .conftest import make_settings

    with ThreadServer(create_app(make_settings(tmp_path, max_streams_per_client=1))) as srv:
        yield srv


def test_streams_per_client_limit(tight_server: ThreadServer) -> None:
    slow = {**REQ, "pace": 0.5}  # 1 s of model time over 2 s: the first stream stays open
    with httpx.Client(base_url=tight_server.url, timeout=60) as c:
        with c.stream("POST", "/api/simulate/stream", json=slow) as first:
            assert first.status_code == 200
            lines = first.iter_lines()  # kept: dropping the iterator would close the response
            assert next(lines) == "event: sample"  # the stream is open and holds its slot
            second = c.post("/api/simulate/stream", json=REQ)
            assert second.status_code == 429
            assert second.json()["detail"][0]["type"] == "overloaded"
        # the first stream closed early (the client went away): its slot is free again
        for _ in range(100):
            r = c.post("/api/simulate/stream", json={**REQ, "output": {"n_points": 11}})
            if r.status_code == 200:
                break
            time.sleep(0.05)
        assert r.status_code == 200 and "event: end" in r.text


def test_concurrent_run_limit_answers_503(tmp_path) -> None:
    from server.app import create_app

    from .conftest import make_settings

    app = create_app(make_settings(tmp_path, max_concurrent_runs=1))
    with (
        ThreadServer(app) as srv,
        httpx.Client(base_url=srv.url, timeout=60) as c,
        c.stream("POST", "/api/simulate/stream", json={**REQ, "pace": 0.5}) as first,
    ):
        assert first.status_code == 200
        lines = first.iter_lines()  # kept: dropping the iterator would close the response
        assert next(lines) == "event: sample"  # the paced stream is open and holds the one run slot
        r = c.post("/api/simulate", json=REQ)
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert r.json()["detail"][0]["type"] == "overloaded"
        assert c.get("/api/health").status_code == 200  # health does not need a slot
