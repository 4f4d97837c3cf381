"""Health latency during each attack class of the hardening audit, in one bounded run.

The server is started here as ``apu-servo serve`` serves it (``server.serving``, default limits,
the 3D scene off, its own temporary data folder) on a free loopback port, and stopped by its PID.
For each attack the attacker runs for a few seconds while a separate process polls
``/api/health`` on one kept-alive connection (so that its latency is the server's, not the
attacker's, and so that the connection cap, which refuses *new* connections, does not refuse
it); then the next attack starts. Printed per attack: what the attacker's requests got (status
counts; ``closed``: the server closed or reset the connection), how many 4xx answers were not
JSON, and health p50 / p99 / max.

    python -m benchmarks.attacks                   # every attack, about 1.5 minutes
    python -m benchmarks.attacks --only flood,slow_headers --json

Bounded: at most 300 slow clients, 100 short bodies, 1,500 flood connections, a few seconds an
attack (12 s for the two that wait for the server's 10 s read timeouts), and every socket has a
timeout.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from .load_test import SIMULATE, free_port

ROOT = Path(__file__).resolve().parent.parent
HOST = "127.0.0.1"

_PROBE = r"""
import json, sys, time, httpx
url, duration = sys.argv[1], float(sys.argv[2])
lat, codes, errors = [], [], []
with httpx.Client(base_url=url, timeout=10) as c:
    c.get("/api/health")
    print("ready", flush=True)
    end = time.monotonic() + duration
    while time.monotonic() < end:
        t0 = time.perf_counter()
        try:
            r = c.get("/api/health")
            lat.append((time.perf_counter() - t0) * 1e3)
            codes.append(r.status_code)
        except httpx.HTTPError as e:
            errors.append(type(e).__name__)
        time.sleep(0.02)
print(json.dumps({"lat": lat, "codes": codes, "errors": errors}))
"""


@dataclass
class Tally:
    """What the attacker's requests got."""

    answers: Counter[str] = field(default_factory=Counter)
    not_json: int = 0
    notes: list[str] = field(default_factory=list)

    def http(self, raw: bytes) -> None:
        """Count one raw HTTP answer (or a close when ``raw`` is empty)."""
        if raw == HELD:
            self.answers["held"] += 1
            return
        if not raw.startswith(b"HTTP/1."):
            self.answers["closed"] += 1
            return
        head = raw.split(b"\r\n\r\n", 1)[0].lower()
        code = int(raw.split()[1])
        self.answers[str(code)] += 1
        if 400 <= code < 500 and b"content-type: application/json" not in head:
            self.not_json += 1

    def response(self, r: httpx.Response) -> None:
        self.answers[str(r.status_code)] += 1
        if 400 <= r.status_code < 500 and not r.headers.get("content-type", "").startswith(
            "application/json"
        ):
            self.not_json += 1


async def _raw(data: bytes | list[bytes], pause: float = 0.0, timeout: float = 20.0) -> bytes:
    """Send ``data`` (pieces with a pause between) on a new connection; what comes back until close."""
    out = b""
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_connection(HOST, _port), timeout)
    except (OSError, TimeoutError):
        return out
    try:
        with contextlib.suppress(OSError):
            for piece in data if isinstance(data, list) else [data]:
                writer.write(piece)
                await writer.drain()
                if pause:
                    await asyncio.sleep(pause)
            async with asyncio.timeout(timeout):
                while chunk := await reader.read(65536):
                    out += chunk
    except TimeoutError:
        return HELD  # still open when the client stopped waiting
    finally:
        writer.close()
    return out


_port = 0  # the server's, set by main
HELD = b"(held)"  # what _raw returns for a connection the server still held when the client gave up


def _until(end: float) -> bool:
    return time.monotonic() < end


async def _loop(end: float, n: int, one: Callable[[], Awaitable[None]]) -> None:
    """``n`` clients, each repeating ``one`` until ``end``."""

    async def client() -> None:
        while _until(end):
            await one()

    await asyncio.gather(*(client() for _ in range(n)))


async def _posts(end: float, t: Tally, path: str, bodies: list[bytes], n: int = 4) -> None:
    async with httpx.AsyncClient(base_url=f"http://{HOST}:{_port}", timeout=20) as c:
        i = 0

        async def one() -> None:
            nonlocal i
            i += 1
            try:
                r = await c.post(
                    path, content=bodies[i % len(bodies)], headers={"content-type": "application/json"}
                )
                t.response(r)
            except httpx.HTTPError:
                t.answers["closed"] += 1

        await _loop(end, n, one)


async def towers(end: float, t: Tally) -> None:
    """Unit-expression towers as d1, on simulate."""
    bodies = [
        json.dumps({"params": {"d1": s}}).encode() for s in ("3**3**15 mm", "9**9**9**9 mm", "2^2^30 m")
    ]
    await _posts(end, t, "/api/simulate", bodies)


async def digits(end: float, t: Tally) -> None:
    """An n_points of 300 digits."""
    await _posts(end, t, "/api/simulate", [b'{"output": {"n_points": ' + b"9" * 300 + b"}}"])


async def surrogate(end: float, t: Tally) -> None:
    """A lone UTF-16 surrogate in a unit string (echoed in the 422)."""
    await _posts(end, t, "/api/simulate", [b'{"params": {"d1": "0.75 mm\\ud800"}}', b'{"\\udfff": 1}'])


async def nested(end: float, t: Tally) -> None:
    """JSON nested 50,000 deep in a body (inside the size limit) and 5,000 deep in a query."""
    body = b"[" * 50_000 + b"]" * 50_000
    await _posts(end, t, "/api/simulate", [body, b'{"params": ' + b"[" * 5000 + b"]" * 5000 + b"}"], n=2)


async def huge_header(end: float, t: Tally) -> None:
    """Requests whose head grows to 100 MB (the server stops reading at 32 KiB)."""
    head = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: "
    pieces = [head] + [b"a" * 1_000_000] * 100

    async def one() -> None:
        t.http(await _raw(pieces))

    await _loop(end, 2, one)


async def slow_headers(end: float, t: Tally, n: int = 300) -> None:
    """300 clients sending a request head one byte a second (a connection each)."""
    line = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 1000

    async def one() -> None:
        pieces = [line[i : i + 1] for i in range(int(end - time.monotonic()) + 1)]
        t.http(await _raw(pieces, pause=1.0, timeout=max(end - time.monotonic(), 0.5)))

    await asyncio.gather(*(one() for _ in range(n)))
    t.notes.append(f"{n} slow clients")


async def short_bodies(end: float, t: Tally, n: int = 100) -> None:
    """100 bodies shorter than their Content-Length (1,000), held open."""
    head = (
        b"POST /api/simulate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        b'Content-Length: 1000\r\n\r\n{"scenario": '
    )

    async def one() -> None:
        t.http(await _raw(head, timeout=max(end - time.monotonic(), 0.5)))

    await asyncio.gather(*(one() for _ in range(n)))
    t.notes.append(f"{n} short bodies")


async def streams(end: float, t: Tally, n: int = 40) -> None:
    """40 concurrent SSE streams from one address, each read to its end."""
    body = {**SIMULATE, "pace": "max", "chunk": 50}
    async with httpx.AsyncClient(
        base_url=f"http://{HOST}:{_port}", timeout=20, limits=httpx.Limits(max_connections=n)
    ) as c:

        async def one() -> None:
            try:
                async with c.stream("POST", "/api/simulate/stream", json=body) as r:
                    t.response(r)
                    async for _ in r.aiter_bytes():
                        pass
            except httpx.HTTPError:
                t.answers["closed"] += 1

        await _loop(end, n, one)


async def flood(end: float, t: Tally, most: int = 1500) -> None:
    """1,500 connections opened as fast as possible and held (past the cap of 500)."""
    conns: list[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = []
    t0 = time.monotonic()
    while len(conns) < most and _until(end):
        try:
            conns.append(await asyncio.wait_for(asyncio.open_connection(HOST, _port), 5))
        except (TimeoutError, OSError):
            t.answers["closed"] += 1
    t.notes.append(f"{len(conns)} opened in {time.monotonic() - t0:.2f} s")

    async def answer(reader: asyncio.StreamReader) -> bytes:
        with contextlib.suppress(asyncio.TimeoutError, OSError):
            return await asyncio.wait_for(reader.read(65536), 0.5)
        return HELD

    try:
        for got in await asyncio.gather(*(answer(r) for r, _ in conns)):
            t.http(got)
        await asyncio.sleep(max(end - time.monotonic(), 0))
    finally:
        for _, w in conns:
            w.close()


async def ws_frames(end: float, t: Tally, n: int = 6) -> None:
    """6 live sessions sending binary frames, 20 kB, nested and tower messages, garbage, then 70 kB."""
    import websockets

    frames: list[str | bytes] = [
        b"\x00\x01\x02",
        "x" * 20_000,
        "[" * 5000 + "]" * 5000,
        '{"type": "setpoint", "value": "3**3**15 deg"}',
        '{"type": "setpoint", "value": ' + "9" * 4000 + "}",
        "not json",
    ]
    url = f"ws://{HOST}:{_port}/api/live"

    async def one() -> None:
        try:
            async with websockets.connect(url, open_timeout=10, max_size=None) as ws:
                for i in range(200):
                    if not _until(end):
                        return
                    frame = "y" * 70_000 if i == 199 else frames[i % len(frames)]
                    await ws.send(frame)
                    await asyncio.sleep(0.005)
                    with contextlib.suppress(asyncio.TimeoutError):
                        while True:
                            msg = json.loads(await asyncio.wait_for(ws.recv(), 0.001))
                            if msg.get("type") == "error":
                                t.answers["error " + msg["detail"][0]["type"]] += 1
                await ws.recv()
        except websockets.ConnectionClosed as exc:
            t.answers[f"close {exc.rcvd.code if exc.rcvd else 'none'}"] += 1
        except OSError:
            t.answers["closed"] += 1

    await _loop(end, n, one)


async def baseline(end: float, t: Tally) -> None:
    """No attack: health alone."""
    await asyncio.sleep(end - time.monotonic())


ATTACKS: dict[str, tuple[Callable[[float, Tally], Awaitable[None]], float]] = {
    "baseline": (baseline, 4),
    "towers": (towers, 4),
    "huge_header": (huge_header, 4),
    "slow_headers": (slow_headers, 12),
    "short_bodies": (short_bodies, 12),
    "nested": (nested, 4),
    "digits": (digits, 4),
    "surrogate": (surrogate, 4),
    "streams": (streams, 4),
    "flood": (flood, 6),
    "ws_frames": (ws_frames, 4),
}


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


async def run_attack(url: str, name: str) -> dict[str, Any]:
    attack, duration = ATTACKS[name]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", _PROBE, url, str(duration), stdout=asyncio.subprocess.PIPE
    )
    assert proc.stdout is not None
    await proc.stdout.readline()  # "ready": the probe's connection is open before the attack
    t = Tally()
    end = time.monotonic() + duration
    await attack(end, t)
    out, _ = await proc.communicate()
    got = json.loads(out)
    lat = got["lat"]
    return {
        "attack": name,
        "what": (attack.__doc__ or "").strip().splitlines()[0],
        "answers": dict(sorted(t.answers.items())),
        "not_json_4xx": t.not_json,
        "notes": t.notes,
        "health": {
            "n": len(lat),
            "p50_ms": round(_pct(lat, 0.5), 1),
            "p99_ms": round(_pct(lat, 0.99), 1),
            "max_ms": round(max(lat), 1) if lat else None,
            "not_200": sum(c != 200 for c in got["codes"]) + len(got["errors"]),
        },
    }


async def _warm_live(url: str) -> None:
    """One live session's first states: its one-off start-up cost is not an attack's."""
    import websockets

    async with websockets.connect(url.replace("http", "ws", 1) + "/api/live", open_timeout=60) as ws:
        for _ in range(10):
            await asyncio.wait_for(ws.recv(), 60)


@contextlib.contextmanager
def local_server(**env: str) -> Iterator[str]:
    """``apu-servo serve`` on a free loopback port with its own data folder; stopped by its PID."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        full = {**os.environ, "APU_SERVO_VISER": "false", "APU_SERVO_DATA_DIR": tmp, **env}
        cmd = [sys.executable, "-m", "server.cli", "serve", "--host", HOST, "--port", str(port)]
        log_path = Path(tmp) / "server.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                [*cmd, "--log-level", "error"], cwd=ROOT, env=full, stdout=log, stderr=subprocess.STDOUT
            )
        url = f"http://{HOST}:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"the server exited: {log_path.read_text()[-2000:]}")
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                        break
                if time.monotonic() > deadline:
                    raise RuntimeError("the server did not answer /api/health")
                time.sleep(0.2)
            for _ in range(3):  # warm the compiled path: measure serving, not compiling
                httpx.post(url + "/api/simulate", json=SIMULATE, timeout=120)
            asyncio.run(_warm_live(url))
            yield url
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait(10)


def report(results: list[dict[str, Any]]) -> str:
    rows = [
        "| attack | what was sent | answers | health n | p50 | p99 | max |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        h = r["health"]
        answers = ", ".join(f"{k}: {v}" for k, v in r["answers"].items()) or "-"
        if r["not_json_4xx"]:
            answers += f" (not JSON: {r['not_json_4xx']})"
        if r["notes"]:
            answers += f" ({'; '.join(r['notes'])})"
        rows.append(
            f"| {r['attack']} | {r['what']} | {answers} | {h['n']} | {h['p50_ms']} ms | {h['p99_ms']} ms "
            f"| {h['max_ms']} ms |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    global _port
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--only", help="comma-separated attack names (default: all): " + ", ".join(ATTACKS))
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else list(ATTACKS)
    unknown = [n for n in names if n not in ATTACKS]
    if unknown:
        ap.error(f"unknown attacks: {unknown}")
    results = []
    with local_server() as url:
        _port = int(url.rsplit(":", 1)[1])
        for name in names:
            t0 = time.monotonic()
            results.append(asyncio.run(run_attack(url, name)))
            h = results[-1]["health"]
            print(
                f"{name}: health p50 {h['p50_ms']} ms, p99 {h['p99_ms']} ms ({time.monotonic() - t0:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
            time.sleep(1)  # the server closes what the attack left open
    print(json.dumps(results, indent=1) if args.json else report(results))
    bad = [r["attack"] for r in results if r["not_json_4xx"] or r["health"]["not_200"]]
    if bad:
        print(f"attacks with a non-JSON 4xx or a failed health probe: {bad}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
