"""Bounded loopback load test: simulate, stream and live sessions together.

Each phase runs a fixed set of clients for a fixed duration, and stops early once a fixed number
of requests has been sent; it prints throughput, latency percentiles, the answers by status and
the errors. Two phases by default:

``rated``
    a load inside the server's limits (fewer runs at once than ``max_concurrent_runs``, fewer
    streams per client than ``max_streams_per_client``): every request must succeed.
``overload``
    far past them: the server must shed the excess with 429 / 503 (and ``Retry-After``), answer
    nothing else, and keep serving (``/api/health`` is polled all along).

Without ``--url`` the server is started here (``apu-servo serve``, as deployed, on a free
port of 127.0.0.1, its own temporary data folder, the 3D scene off) and stopped by its PID.

    python -m benchmarks.load_test                 # both phases, 8 s each
    python -m benchmarks.load_test --duration 20 --json
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parent.parent

# one ordinary run: the paper's step, 3 s of model time, 601 samples (the compiled path: ~ms)
SIMULATE = {"scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 3.0}}
# a stream of the same run, as fast as the integrator goes, in chunks of 50 samples
STREAM = {**SIMULATE, "pace": "max", "chunk": 50}
# the overload phase asks for heavier runs (the plain-Python integrator), so that they overlap
HEAVY = {"scenario": {**SIMULATE["scenario"], "solver": {"method": "LSODA"}}}


@dataclass
class Phase:
    name: str
    simulate: int  # concurrent POST /api/simulate clients
    streams: int  # concurrent SSE clients (all from this one address)
    live: int  # live websocket sessions
    body: dict[str, Any] = field(default_factory=lambda: SIMULATE)
    stream_body: dict[str, Any] = field(default_factory=lambda: STREAM)


RATED = Phase("rated", simulate=3, streams=2, live=2)
OVERLOAD = Phase("overload", simulate=24, streams=10, live=4, body=HEAVY, stream_body={**HEAVY, "chunk": 50})


@dataclass
class Tally:
    latencies: list[float] = field(default_factory=list)
    status: Counter[str] = field(default_factory=Counter)
    errors: list[str] = field(default_factory=list)
    extra: dict[str, float] = field(default_factory=dict)

    def summary(self, wall: float) -> dict[str, Any]:
        lat = sorted(self.latencies)
        out: dict[str, Any] = {
            "requests": sum(self.status.values()),
            "per_s": round(sum(self.status.values()) / wall, 1) if wall > 0 else 0.0,
            "status": dict(sorted(self.status.items())),
            "errors": len(self.errors),
            "error_samples": self.errors[:5],
        }
        if lat:
            q = statistics.quantiles(lat, n=100, method="inclusive") if len(lat) > 1 else lat * 99
            out["latency_ms"] = {
                "p50": round(q[49] * 1e3, 1),
                "p95": round(q[94] * 1e3, 1),
                "p99": round(q[98] * 1e3, 1),
                "max": round(lat[-1] * 1e3, 1),
            }
        out.update(self.extra)
        return out


class Budget:
    """Stop at the deadline or once ``max_requests`` have been started, whichever comes first."""

    def __init__(self, duration: float, max_requests: int) -> None:
        self.deadline = time.monotonic() + duration
        self.left = max_requests

    def take(self) -> bool:
        if time.monotonic() >= self.deadline or self.left <= 0:
            return False
        self.left -= 1
        return True

    @property
    def over(self) -> bool:
        return time.monotonic() >= self.deadline


def _classify(t: Tally, code: int, shed_ok: bool) -> None:
    t.status[str(code)] += 1
    if 200 <= code < 300 or (shed_ok and code in (429, 503)):
        return
    t.errors.append(f"HTTP {code}")


async def _simulate_client(
    c: httpx.AsyncClient, body: dict[str, Any], budget: Budget, t: Tally, shed_ok: bool
) -> None:
    while budget.take():
        t0 = time.perf_counter()
        try:
            r = await c.post("/api/simulate", json=body)
        except httpx.HTTPError as exc:
            t.errors.append(f"{type(exc).__name__}: {exc}")
            continue
        t.latencies.append(time.perf_counter() - t0)
        _classify(t, r.status_code, shed_ok)
        if r.status_code in (429, 503):
            if "retry-after" not in r.headers:
                t.errors.append(f"HTTP {r.status_code} without Retry-After")
            await asyncio.sleep(0.05)  # a polite client backs off a little


async def _stream_client(
    c: httpx.AsyncClient, body: dict[str, Any], budget: Budget, t: Tally, shed_ok: bool
) -> None:
    first: list[float] = []
    while budget.take():
        t0 = time.perf_counter()
        try:
            async with c.stream("POST", "/api/simulate/stream", json=body) as r:
                if r.status_code != 200:
                    await r.aread()
                    _classify(t, r.status_code, shed_ok)
                    if r.status_code in (429, 503):
                        await asyncio.sleep(0.05)
                    continue
                ended = False
                async for line in r.aiter_lines():
                    if line.startswith("event: sample") and not first:
                        first.append(time.perf_counter() - t0)
                    if line == "event: end":
                        ended = True
                    if line == "event: error":
                        t.errors.append("stream sent an error event")
                if not ended:
                    t.errors.append("stream ended without an end event")
        except httpx.HTTPError as exc:
            t.errors.append(f"{type(exc).__name__}: {exc}")
            continue
        t.latencies.append(time.perf_counter() - t0)
        _classify(t, 200, shed_ok)
    if first:
        t.extra["first_event_ms"] = round(min(first) * 1e3, 1)


async def _live_client(ws_url: str, budget: Budget, t: Tally) -> None:
    from websockets.asyncio.client import connect

    try:
        async with connect(ws_url, open_timeout=30, max_size=2**22) as ws:
            t.status["open"] += 1
            states = 0
            started = time.monotonic()
            next_change = started + 0.5
            sent_at: float | None = None
            target = 70
            while not budget.over:
                now = time.monotonic()
                if now >= next_change:
                    await ws.send(json.dumps({"type": "setpoint", "value": f"{target} deg"}))
                    sent_at, target, next_change = time.perf_counter(), 130 - target, now + 0.5
                try:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), timeout=10))
                except TimeoutError:
                    t.errors.append("live: no message for 10 s")
                    break
                if msg["type"] == "state":
                    states += 1
                elif msg["type"] == "ack" and sent_at is not None:
                    t.latencies.append(time.perf_counter() - sent_at)  # setpoint -> ack
                    sent_at = None
                elif msg["type"] == "error":
                    t.errors.append(f"live error: {msg['detail'][0]['msg']}")
            wall = time.monotonic() - started
            t.extra.setdefault("states", 0)
            t.extra["states"] += states
            t.extra.setdefault("state_rate_min_hz", 1e9)
            t.extra["state_rate_min_hz"] = round(min(t.extra["state_rate_min_hz"], states / wall), 1)
    except Exception as exc:
        t.errors.append(f"live: {type(exc).__name__}: {exc}")


# The health probe runs in its own process: in the load generator's event loop its latency would
# mostly measure the generator itself (dozens of clients parsing large JSON answers).
_PROBE = """
import json, sys, time, httpx
url, duration = sys.argv[1], float(sys.argv[2])
lat, codes, errors = [], [], []
end = time.monotonic() + duration
with httpx.Client(base_url=url, timeout=10) as c:
    while time.monotonic() < end:
        t0 = time.perf_counter()
        try:
            codes.append(c.get("/api/health").status_code)
            lat.append(time.perf_counter() - t0)
        except httpx.HTTPError as exc:
            errors.append(f"{type(exc).__name__}: {exc}")
        time.sleep(0.1)
print(json.dumps({"lat": lat, "codes": codes, "errors": errors}))
"""


async def _health_poller(url: str, duration: float, t: Tally) -> None:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", _PROBE, url, str(duration), stdout=asyncio.subprocess.PIPE
    )
    out, _ = await proc.communicate()
    try:
        got = json.loads(out)
    except ValueError:
        t.errors.append(f"health probe failed (exit {proc.returncode})")
        return
    t.latencies += got["lat"]
    for code in got["codes"]:
        _classify(t, code, False)
    t.errors += [f"health: {e}" for e in got["errors"]]


async def run_phase(url: str, phase: Phase, duration: float, max_requests: int) -> dict[str, Any]:
    """One phase; returns its figures by kind of client."""
    shed_ok = phase.name != "rated"
    tallies = {k: Tally() for k in ("simulate", "stream", "live", "health")}
    limits = httpx.Limits(max_connections=phase.simulate + phase.streams + 8)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as c:
        budget = Budget(duration, max_requests)
        health_budget = Budget(duration, 10**9)
        ws_url = url.replace("http", "ws", 1) + "/api/live"
        t0 = time.perf_counter()
        tasks = [
            _simulate_client(c, phase.body, budget, tallies["simulate"], shed_ok)
            for _ in range(phase.simulate)
        ]
        tasks += [
            _stream_client(c, phase.stream_body, budget, tallies["stream"], shed_ok)
            for _ in range(phase.streams)
        ]
        tasks += [_live_client(ws_url, health_budget, tallies["live"]) for _ in range(phase.live)]
        tasks += [_health_poller(url, duration, tallies["health"])]
        await asyncio.gather(*tasks)
        wall = time.perf_counter() - t0
        # after the phase: the server still answers, and every slot came back
        runs_after = None
        for _ in range(100):
            h = (await c.get("/api/health")).json()
            runs_after = h["runs"]
            if runs_after == 0 and h["live_sessions"] == 0:
                break
            await asyncio.sleep(0.05)
    out: dict[str, Any] = {
        "phase": phase.name,
        "clients": {"simulate": phase.simulate, "stream": phase.streams, "live": phase.live},
        "duration_s": round(wall, 2),
        "runs_after": runs_after,
    }
    for k, t in tallies.items():
        out[k] = t.summary(wall)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def local_server(**env: str) -> Iterator[str]:
    """The server as a subprocess on a free loopback port; stopped by its PID afterwards."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        full = {**os.environ, "APU_SERVO_VISER": "false", "APU_SERVO_DATA_DIR": tmp, **env}
        cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
        cmd += ["--log-level", "warning"]
        log_path = Path(tmp) / "server.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(cmd, cwd=ROOT, env=full, stdout=log, stderr=subprocess.STDOUT)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 60
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"the server exited: {log_path.read_text()[-2000:]}")
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                        break
                if time.monotonic() > deadline:
                    raise RuntimeError("the server did not answer /api/health")
                time.sleep(0.2)
            # warm the compiled path up, so that the first phase measures serving, not compiling
            for _ in range(3):
                httpx.post(url + "/api/simulate", json=SIMULATE, timeout=120)
            yield url
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait(10)


def run(url: str | None, phases: list[Phase], duration: float, max_requests: int) -> list[dict[str, Any]]:
    if url is None:
        with local_server() as local:
            return [asyncio.run(run_phase(local, p, duration, max_requests)) for p in phases]
    return [asyncio.run(run_phase(url, p, duration, max_requests)) for p in phases]


def report(results: list[dict[str, Any]]) -> str:
    lines = []
    for res in results:
        c = res["clients"]
        lines.append(
            f"phase {res['phase']}: {c['simulate']} simulate + {c['stream']} stream + {c['live']} live "
            f"clients for {res['duration_s']} s (runs left after: {res['runs_after']})"
        )
        for kind in ("simulate", "stream", "live", "health"):
            s = res[kind]
            lat = s.get("latency_ms", {})
            what = "setpoint->ack" if kind == "live" else "latency"
            extra = {k: v for k, v in s.items() if k in ("first_event_ms", "states", "state_rate_min_hz")}
            lines.append(
                f"  {kind:8s} {s['requests']:6d} answers {s['per_s']:8.1f}/s  status {s['status']}  "
                f"{what} p50 {lat.get('p50', '-')} p95 {lat.get('p95', '-')} p99 {lat.get('p99', '-')} "
                f"max {lat.get('max', '-')} ms  errors {s['errors']} {extra or ''}"
            )
            for e in s["error_samples"]:
                lines.append(f"      error: {e}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", help="a running server (default: start one on a free loopback port)")
    ap.add_argument("--duration", type=float, default=8.0, help="seconds per phase")
    ap.add_argument("--max-requests", type=int, default=5000, help="requests per phase at most")
    ap.add_argument("--phase", choices=["rated", "overload", "both"], default="both")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if args.url and not args.url.startswith(("http://127.0.0.1", "http://localhost", "http://[::1]")):
        ap.error("the load test only targets a loopback address")
    phases = {"rated": [RATED], "overload": [OVERLOAD], "both": [RATED, OVERLOAD]}[args.phase]
    results = run(args.url, phases, args.duration, args.max_requests)
    print(json.dumps(results, indent=2) if args.json else report(results))
    failed = any(res[k]["errors"] for res in results for k in ("simulate", "stream", "live", "health"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
