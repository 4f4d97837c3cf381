"""Hardening, limits: every limit of the settings answered with a clear, typed error, and the event
loop kept free (``/api/health`` answers while heavy jobs and runs are under way).

Latencies are measured and printed (docs/reliability.md reports them), never asserted: the only
timed condition is a generous timeout on each request.
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from server.app import create_app

from .conftest import ProcessServer, ThreadServer, make_settings

pytestmark = pytest.mark.hardening

# one case of the plain-Python integrator that takes a while (about 0.2 .. 1 s on a shared core)
HEAVY_SC = {"kind": "angle_step", "target": "70 deg", "t_end": 10.0, "solver": {"method": "LSODA"}}
QUICK = {
    "scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 0.5},
    "output": {"n_points": 51},
}
PACED = {
    **QUICK,
    "scenario": {**QUICK["scenario"], "t_end": 1.0},
    "pace": 0.25,
    "chunk": 1,
}  # 4 s of wall time


def item(r: httpx.Response | Any) -> dict[str, Any]:
    body = r.json()
    assert isinstance(body["detail"], list) and body["detail"], body
    return body["detail"][0]


def test_request_size_limits_are_422_naming_the_limit(tmp_path: Path) -> None:
    s = make_settings(tmp_path, max_t_end=5.0, max_samples=1000, max_cases=10, max_stream_wall_time=8.0)
    with TestClient(create_app(s)) as c:
        r = c.post("/api/simulate", json={"scenario": {"t_end": 6}})
        assert r.status_code == 422
        assert item(r)["loc"] == ["body", "scenario", "t_end"] and item(r)["type"] == "limit_exceeded"
        assert "5 s" in item(r)["msg"]
        r = c.post("/api/simulate", json={"scenario": {"t_end": 1}, "output": {"n_points": 1001}})
        assert item(r)["loc"] == ["body", "output", "n_points"] and "1000" in item(r)["msg"]
        r = c.post("/api/simulate", json={"scenario": {"t_end": 5}, "output": {"dt": 1e-3}})
        assert item(r)["loc"] == ["body", "output", "dt"] and item(r)["type"] == "limit_exceeded"
        # the same limits hold on the stream routes, GET and POST
        r = c.get("/api/simulate/stream", params={"request": json.dumps({"scenario": {"t_end": 9}})})
        assert r.status_code == 422 and item(r)["loc"] == ["query", "request", "scenario", "t_end"]
        # a paced stream is bounded in wall time: t_end / pace <= max_stream_wall_time
        r = c.post("/api/simulate/stream", json={"scenario": {"t_end": 1}, "pace": 0.1})
        assert r.status_code == 422 and item(r)["loc"] == ["body", "pace"]
        assert "8 s" in item(r)["msg"] and item(r)["type"] == "limit_exceeded"
        # cases per job, for each kind of job
        bodies = {
            "cases": {"kind": "cases", "cases": [{"d1": "1 mm"}] * 11},
            "vary": {"kind": "sweep", "vary": {"d1": [1e-3, 2e-3, 3e-3, 4e-3], "V": [2e-5, 3e-5, 4e-5]}},
            "samples": {"kind": "monte_carlo", "samples": 11, "tolerances": {"p1": {"sigma": "1 kPa"}}},
        }
        for field, body in bodies.items():
            r = c.post("/api/jobs", json=body)
            assert r.status_code == 422, r.text
            assert item(r)["loc"] == ["body", field] and item(r)["type"] == "limit_exceeded"
            assert "10 cases" in item(r)["msg"]


def test_concurrent_runs_past_the_limit_are_503_and_the_slot_comes_back(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, max_concurrent_runs=2, max_streams_per_client=10))
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c, ExitStack() as streams:
        held = []
        for _ in range(2):  # two paced streams hold both run slots
            resp = streams.enter_context(c.stream("POST", "/api/simulate/stream", json=PACED))
            assert resp.status_code == 200
            lines = resp.iter_lines()  # kept: dropping the iterator would close the response
            assert next(lines) == "event: sample"
            held.append((resp, lines))
        assert c.get("/api/health").json()["runs"] == 2
        codes: list[int] = []

        def burst() -> None:
            with httpx.Client(base_url=srv.url, timeout=60) as c2:
                r = c2.post("/api/simulate", json=QUICK)
                codes.append(r.status_code)
                if r.status_code == 503:
                    assert r.headers["retry-after"] == "1" and item(r)["type"] == "overloaded"

        threads = [threading.Thread(target=burst) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert codes == [503] * 6
        for route, body in (("/api/static/flapper", {}), ("/api/linearize", {"theta": "45 deg"})):
            assert c.post(route, json=body).status_code == 503  # every route that runs the model
        assert c.get("/api/health").status_code == 200  # health needs no slot
        for resp, _lines in held:
            resp.close()  # the clients go away mid-stream
        for _ in range(200):
            if c.get("/api/health").json()["runs"] == 0:
                break
            time.sleep(0.05)
        assert c.get("/api/health").json()["runs"] == 0  # both slots freed by the disconnects
        assert c.post("/api/simulate", json=QUICK).status_code == 200


def test_streams_per_client_past_the_limit_are_429(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, max_streams_per_client=2))
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c, ExitStack() as streams:
        held = []
        for _ in range(2):
            resp = streams.enter_context(c.stream("POST", "/api/simulate/stream", json=PACED))
            lines = resp.iter_lines()
            assert next(lines) == "event: sample"
            held.append((resp, lines))
        r = c.get("/api/simulate/stream", params={"request": json.dumps(QUICK)})
        assert r.status_code == 429 and item(r)["type"] == "overloaded" and "2 streams" in item(r)["msg"]
        assert c.post("/api/simulate", json=QUICK).status_code == 200  # plain runs are not streams
        for resp, _lines in held:
            resp.close()


def _recv_json(ws: Any) -> dict[str, Any]:
    return json.loads(ws.recv(timeout=30))


def test_websocket_message_rate_size_and_binary(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, max_ws_messages_per_s=20, max_ws_message_bytes=4096))
    with ThreadServer(app) as srv:
        url = srv.url.replace("http", "ws") + "/api/live"
        with connect(url) as ws:
            sent = 200
            for _ in range(sent):  # far past 20 per second
                ws.send(json.dumps({"type": "resume"}))
            acks = limited = 0
            for _ in range(5000):
                msg = _recv_json(ws)
                if msg["type"] == "ack":
                    acks += 1
                elif msg["type"] == "error":
                    assert msg["detail"][0]["type"] == "rate_limited", msg
                    assert "20 messages per second" in msg["detail"][0]["msg"]
                    limited += 1
                if acks + limited == sent:
                    break
            print(f"\nwebsocket rate: {sent} messages sent at once, {acks} applied, {limited} refused")
            assert limited > 0 and acks >= 20 and acks + limited == sent
            time.sleep(1.1)  # a new one-second window
            ws.send(json.dumps({"type": "pause", "pad": "x" * 5000}))
            msg = next(m for m in iter(lambda: _recv_json(ws), None) if m["type"] != "state")
            assert msg["detail"][0]["type"] == "limit_exceeded" and "4096 bytes" in msg["detail"][0]["msg"]
            ws.send(b"\x00\x01 not text")
            msg = next(m for m in iter(lambda: _recv_json(ws), None) if m["type"] != "state")
            assert msg["detail"][0]["type"] == "message_type"
            ws.send(json.dumps({"type": "setpoint", "value": "60 deg"}))  # the session goes on
            msg = next(m for m in iter(lambda: _recv_json(ws), None) if m["type"] != "state")
            assert msg == {"type": "ack", "of": "setpoint"}


def test_live_sessions_past_the_limit_are_refused(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, max_live_sessions=2))
    with ThreadServer(app) as srv:
        url = srv.url.replace("http", "ws") + "/api/live"
        with connect(url) as a, connect(url) as b:
            assert _recv_json(a)["type"] == _recv_json(b)["type"] == "state"
            with connect(url) as c:
                msg = _recv_json(c)
                assert msg["type"] == "error" and msg["detail"][0]["type"] == "overloaded"
                with pytest.raises(Exception) as info:
                    c.recv(timeout=30)
                assert getattr(info.value, "rcvd", None) is None or info.value.rcvd.code == 1013
        for _ in range(200):
            if httpx.get(srv.url + "/api/health").json()["live_sessions"] == 0:
                break
            time.sleep(0.05)
        with connect(url) as d:  # the closed sessions freed their places
            assert _recv_json(d)["type"] == "state"


def test_a_run_past_its_wall_time_budget_is_stopped_with_a_clear_error(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, run_wall_time=0.05))
    body = {"scenario": {**HEAVY_SC, "t_end": 30.0}, "output": {"n_points": 601}}
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        t0 = time.perf_counter()
        r = c.post("/api/simulate", json=body)
        took = time.perf_counter() - t0
        assert r.status_code == 422 and item(r)["type"] == "model_error"
        assert "wall-time budget" in item(r)["msg"], item(r)
        with c.stream("POST", "/api/simulate/stream", json=body) as resp:
            assert resp.status_code == 200
            text = resp.read().decode()
        assert "event: error" in text and "wall-time budget" in text and "event: end" not in text
        # a client may ask for a shorter budget, never a longer one
        r = c.post(
            "/api/simulate",
            json={
                **body,
                "scenario": {**body["scenario"], "solver": {"method": "LSODA", "max_wall_time": 100.0}},
            },
        )
        assert r.status_code == 422 and "wall-time budget" in item(r)["msg"]
        assert c.get("/api/health").json()["runs"] == 0
    print(f"\nwall-time budget 0.05 s: the run was stopped and answered after {took:.2f} s")


def _percentiles(xs: list[float]) -> str:
    xs = sorted(xs)
    q = statistics.quantiles(xs, n=100, method="inclusive") if len(xs) > 1 else xs * 99
    return (
        f"n={len(xs)} p50={statistics.median(xs) * 1e3:.1f} ms p95={q[94] * 1e3:.1f} ms "
        f"p99={q[98] * 1e3:.1f} ms max={xs[-1] * 1e3:.1f} ms"
    )


def test_health_answers_while_two_heavy_jobs_and_two_heavy_runs_go_on(tmp_path: Path) -> None:
    """The server in its own process (two job workers); the client polls /api/health meanwhile."""
    n = 6
    job = {
        "kind": "sweep",
        "vary": {"d1": [f"{0.6 + 0.06 * k:.2f} mm" for k in range(n)]},
        "scenario": HEAVY_SC,
    }
    srv = ProcessServer(tmp_path, APU_SERVO_JOB_WORKERS="2", APU_SERVO_JOB_BATCH_CASES="1").start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            ids = [c.post("/api/jobs", json=job).json()["id"] for _ in range(2)]
            runs_done: list[int] = []

            def heavy_run() -> None:  # in the server's thread pool, next to the event loop
                with httpx.Client(base_url=srv.url, timeout=120) as c2:
                    body = {"scenario": {**HEAVY_SC, "t_end": 30.0}, "output": {"n_points": 3001}}
                    runs_done.append(c2.post("/api/simulate", json=body).status_code)

            lat_jobs: list[float] = []
            lat_runs: list[float] = []
            runners = [threading.Thread(target=heavy_run) for _ in range(2)]
            for t in runners:
                t.start()
            states: list[str] = []
            for _ in range(3000):  # bounded by a count; each request has a generous timeout
                t0 = time.perf_counter()
                r = c.get("/api/health", timeout=10)
                dt = time.perf_counter() - t0
                assert r.status_code == 200
                body = r.json()
                if body["runs"] > 0:
                    lat_runs.append(dt)
                if body["jobs"].get("running", 0) or body["jobs"].get("queued", 0):
                    lat_jobs.append(dt)
                states = [c.get(f"/api/jobs/{i}").json()["state"] for i in ids]
                if all(s == "done" for s in states) and not any(t.is_alive() for t in runners):
                    break
                time.sleep(0.02)
            for t in runners:
                t.join(120)
            assert states == ["done", "done"], states
            assert runs_done == [200, 200]
            for i in ids:
                rows = c.get(f"/api/jobs/{i}/results").json()["rows"]
                assert [r["case"] for r in rows] == list(range(n)) and all(r["ok"] for r in rows)
    finally:
        srv.stop()
    print(f"\n/api/health while jobs ran (2 jobs x {n} cases, 2 workers): {_percentiles(lat_jobs)}")
    if lat_runs:
        print(f"/api/health while heavy runs ran in the thread pool: {_percentiles(lat_runs)}")
    assert len(lat_jobs) >= 5  # the polling did overlap the jobs
