"""Presenter mode under load: one presenter sending page states at 30 Hz to 30 followers.

``python -m benchmarks.presenter [--followers 30] [--rate 30] [--seconds 10]``: starts
``apu-servo serve`` (benchmarks.server_load.server), opens a presentation, connects the followers
and the presenter as protocol-level websocket clients, sends a state of about 2 kB (a page state's
size) at the rate for the duration, and prints per follower the states received, the rate and the
delivery latency (send to receive, the same clock). Bounded: a fixed duration, then every socket
closes and the server stops.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import time
from typing import Any

from .server_load import server, wait_ready


async def _follower(url: str, stop: asyncio.Event, out: list[float]) -> None:
    from websockets.asyncio.client import connect

    async with connect(url, max_size=2**20) as ws:
        while not stop.is_set():
            try:
                text = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            msg = json.loads(text)
            if msg.get("type") == "state":
                out.append(time.perf_counter() - msg["state"]["sent"])


async def _run(base: str, followers: int, rate: float, seconds: float) -> dict[str, Any]:
    import httpx
    from websockets.asyncio.client import connect

    async with httpx.AsyncClient() as c:
        p = (await c.post(f"{base}/api/presentations")).json()
    ws_base = base.replace("http", "ws") + f"/api/presentations/{p['code']}"
    stop = asyncio.Event()
    lat: list[list[float]] = [[] for _ in range(followers)]
    tasks = [asyncio.create_task(_follower(ws_base, stop, lat[i])) for i in range(followers)]
    await asyncio.sleep(1.0)  # the followers join
    filler = "x" * 2000
    sent = 0
    async with connect(f"{ws_base}?token={p['token']}") as pres:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            sent += 1
            state = {"version": 1, "seq": sent, "sent": time.perf_counter(), "pad": filler}
            await pres.send(json.dumps({"type": "state", "state": state}))
            await asyncio.sleep(max(0.0, t0 + sent / rate - time.perf_counter()))
        elapsed = time.perf_counter() - t0
        await asyncio.sleep(0.5)  # the last states arrive
        stop.set()
        await asyncio.gather(*tasks)
        await pres.send(json.dumps({"type": "end"}))
    got = [len(x) for x in lat]
    all_lat = sorted(v for x in lat for v in x)
    return {
        "followers": followers,
        "sent": sent,
        "sent_rate_hz": round(sent / elapsed, 1),
        "received_min": min(got),
        "received_median": statistics.median(got),
        "received_rate_min_hz": round(min(got) / elapsed, 1),
        "latency_median_ms": round(1e3 * statistics.median(all_lat), 2) if all_lat else None,
        "latency_p99_ms": round(1e3 * all_lat[int(0.99 * (len(all_lat) - 1))], 2) if all_lat else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--followers", type=int, default=30)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    import httpx

    with server({"APU_SERVO_VISER": "false"}) as (base, _t, proc), httpx.Client() as c:
        wait_ready(c, base, proc)
        print(json.dumps(asyncio.run(_run(base, args.followers, args.rate, args.seconds)), indent=1))


if __name__ == "__main__":
    main()
