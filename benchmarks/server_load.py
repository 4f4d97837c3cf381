"""Server benchmarks: cold start, REST latency and throughput, live sessions.

The server is ``apu-servo serve`` started here as a subprocess on a free loopback port (its own
data folder, viser on another free port) and stopped by its handle at the end. The load
generators are bounded: a fixed number of requests or a fixed duration.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from .load_test import free_port

BODY = {"scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 3.0}}


@contextlib.contextmanager
def server(extra_env: dict[str, str] | None = None) -> Iterator[tuple[str, float, subprocess.Popen[bytes]]]:
    """Start ``apu-servo serve``; yield (base URL, spawn time, process); stop it by its handle."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "APU_SERVO_DATA_DIR": tmp,
            "APU_SERVO_VISER_PORT": str(free_port()),
            **(extra_env or {}),
        }
        code = "import sys; from server.cli import main; sys.exit(main(sys.argv[1:]))"
        cmd = [sys.executable, "-c", code, "serve", "--host", "127.0.0.1", "--port", str(port)]
        cmd += ["--log-level", "warning"]
        t_spawn = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            yield f"http://127.0.0.1:{port}", t_spawn, proc
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def wait_ready(client: Any, base: str, proc: subprocess.Popen[bytes], timeout: float = 60.0) -> None:
    t_stop = time.perf_counter() + timeout
    while time.perf_counter() < t_stop:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            raise RuntimeError(f"the server exited: {err[-2000:]}")
        try:
            if client.get(f"{base}/api/health", timeout=2.0).status_code == 200:
                return
        except Exception:
            pass
        time.sleep(0.05)
    raise RuntimeError("the server did not answer /api/health in time")


def bench_cold_start(row: Callable[..., None]) -> None:
    import httpx

    with server() as (base, t_spawn, proc), httpx.Client() as c:
        wait_ready(c, base, proc)
        t_ready = time.perf_counter() - t_spawn
        t0 = time.perf_counter()
        r = c.post(f"{base}/api/simulate", json=BODY, timeout=60)
        first = time.perf_counter() - t0
        r.raise_for_status()
    verdict = "met" if first <= 2.0 else "NOT met"
    row(
        "cold start: first POST /api/simulate after ready",
        f"{first * 1e3:.0f} ms",
        "2 s target",
        f"{2.0 / first:.0f}x",
        f"{verdict} (<= 2 s)",
    )
    row("  from spawning 'apu-servo serve' to /api/health", f"{t_ready:.2f} s", "", "", "")


def bench_rest(row: Callable[..., None], quick: bool) -> None:
    import httpx

    n_seq = 60 if quick else 200
    duration = 4.0 if quick else 8.0
    with server() as (base, _, proc), httpx.Client() as c:
        wait_ready(c, base, proc)
        for _ in range(5):
            c.post(f"{base}/api/simulate", json=BODY, timeout=30).raise_for_status()
        lat = []
        size = 0
        for _ in range(n_seq):
            t0 = time.perf_counter()
            r = c.post(f"{base}/api/simulate", json=BODY, timeout=30)
            lat.append(time.perf_counter() - t0)
            r.raise_for_status()
            size = len(r.content)
        p50 = statistics.median(lat)
        p90 = sorted(lat)[int(0.9 * len(lat))]
        verdict = "met" if p50 <= 0.025 else "NOT met"
        row(
            f"POST /api/simulate p50, sequential ({size // 1024} KiB JSON)",
            f"{p50 * 1e3:.1f} ms",
            "25 ms target",
            f"{0.025 / p50:.2f}",
            f"{verdict} (<= 25 ms)",
        )
        row("  p90", f"{p90 * 1e3:.1f} ms", "", "", "")

        # sustained: 4 client threads for a fixed time
        counts = [0] * 4
        errors = [0] * 4
        t_stop = time.perf_counter() + duration

        def worker(j: int) -> None:
            with httpx.Client() as cc:
                while time.perf_counter() < t_stop:
                    r = cc.post(f"{base}/api/simulate", json=BODY, timeout=30)
                    if r.status_code == 200:
                        counts[j] += 1
                    else:
                        errors[j] += 1

        t0 = time.perf_counter()
        threads = [threading.Thread(target=worker, args=(j,)) for j in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        rate = sum(counts) / (time.perf_counter() - t0)
        verdict = "met" if rate >= 40 else "NOT met"
        row(
            f"POST /api/simulate sustained, 4 clients, {duration:g} s",
            f"{rate:.0f} req/s",
            "40 req/s target",
            f"{rate / 40:.2f}",
            f"{verdict} (>= 40/s; {sum(errors)} errors)",
        )


async def _live_clients(url: str, n: int, duration: float) -> list[float]:
    import websockets

    async def one() -> float:
        async with websockets.connect(url, max_size=2**20, open_timeout=20) as ws:
            await ws.send(json.dumps({"type": "setpoint", "value": "70 deg"}))
            t_first = None
            count = 0
            t_end = time.perf_counter() + duration + 5.0
            while time.perf_counter() < t_end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=2.0)
                except TimeoutError:
                    break
                if json.loads(msg).get("type") != "state":
                    continue
                now = time.perf_counter()
                if t_first is None:
                    t_first = now
                    t_end = now + duration
                    continue
                count += 1
            return count / duration if t_first is not None else 0.0

    return list(await asyncio.gather(*(one() for _ in range(n))))


def bench_live(row: Callable[..., None], quick: bool) -> None:
    import httpx

    duration = 4.0 if quick else 8.0
    with server() as (base, _, proc), httpx.Client() as c:
        wait_ready(c, base, proc)
        url = base.replace("http://", "ws://") + "/api/live"
        rates = asyncio.run(_live_clients(url, 20, duration))
    worst, med = min(rates), statistics.median(rates)
    verdict = "met" if worst >= 57 else "NOT met"  # within 5 % of 60 Hz for every client
    row(
        f"live: 20 clients, {duration:g} s, state rate per client (worst)",
        f"{worst:.1f} Hz",
        "60 Hz target",
        f"{worst / 60:.2f}",
        f"{verdict} (every client >= 57 Hz)",
    )
    row("  median client", f"{med:.1f} Hz", "", "", "")


def run_all(args: Any, row: Callable[..., None]) -> None:
    print("\n[server] apu-servo serve on a free loopback port, a bounded loopback load")
    for f in (bench_cold_start, lambda r: bench_rest(r, args.quick), lambda r: bench_live(r, args.quick)):
        try:
            f(row)
        except Exception as exc:  # a broken server is a figure too: say so and go on
            row("server benchmark failed", type(exc).__name__, "", "", str(exc)[:120])
