"""Hardening, load: the bounded loopback load test (benchmarks/load_test.py), both phases.

At the rated load nothing fails; past it the server sheds the excess with 429 / 503 and keeps
serving. The figures are printed (docs/reliability.md reports a longer run of the same script);
none is asserted.
"""

from __future__ import annotations

import asyncio

import httpx
import pytest

from benchmarks.load_test import OVERLOAD, RATED, local_server, report, run_phase

pytestmark = pytest.mark.hardening

DURATION = 5.0  # seconds per phase: the tier is bounded
MAX_REQUESTS = 3000


def test_rated_load_holds_and_overload_is_shed() -> None:
    with local_server() as url:
        rated = asyncio.run(run_phase(url, RATED, DURATION, MAX_REQUESTS))
        over = asyncio.run(run_phase(url, OVERLOAD, DURATION, MAX_REQUESTS))
        after = httpx.post(url + "/api/simulate", json={"scenario": {"t_end": 1.0}}, timeout=60)
    print("\n" + report([rated, over]))
    # rated: every request answered 2xx, every stream ended, every live session served states
    for kind in ("simulate", "stream", "live", "health"):
        assert rated[kind]["errors"] == 0, (kind, rated[kind])
    assert set(rated["simulate"]["status"]) == {"200"} and set(rated["stream"]["status"]) == {"200"}
    assert rated["simulate"]["requests"] > 0 and rated["stream"]["requests"] > 0
    assert rated["live"]["status"] == {"open": RATED.live} and rated["live"]["states"] > 0
    # overload: only 2xx, 429 or 503 (with Retry-After); some of it shed; health always 200
    for kind in ("simulate", "stream", "live", "health"):
        assert over[kind]["errors"] == 0, (kind, over[kind])
    shed = sum(over[k]["status"].get(c, 0) for k in ("simulate", "stream") for c in ("429", "503"))
    served = sum(over[k]["status"].get("200", 0) for k in ("simulate", "stream"))
    assert shed > 0 and served > 0, over
    assert set(over["health"]["status"]) == {"200"} and over["health"]["requests"] > 0
    # and afterwards: every slot came back, the server serves as before
    assert rated["runs_after"] == 0 and over["runs_after"] == 0
    assert after.status_code == 200
