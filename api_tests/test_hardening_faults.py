"""Hardening, faults: clients that vanish mid-stream, a Dask worker killed mid-job.

The third fault of the issue, ``kill -9`` of the server mid-job then a restart on the same
database, is proven by ``test_jobs.py::test_job_survives_a_killed_server`` (every case once,
rows written before the kill kept as they were, WAL mode); it is not repeated here.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from server.app import create_app

from .conftest import ThreadServer, make_settings

pytestmark = pytest.mark.hardening

HEAVY_SC = {"kind": "angle_step", "target": "70 deg", "t_end": 10.0, "solver": {"method": "LSODA"}}


def _wait(cond: Any, n: int = 400, step: float = 0.05) -> bool:
    for _ in range(n):
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


def test_clients_that_vanish_mid_stream_free_their_slots(tmp_path: Path) -> None:
    """An SSE client that reads one event and drops the connection (a reset, not a close) and a
    live client that goes away: the run slot, the stream slot and the session are all freed."""
    app = create_app(make_settings(tmp_path, max_concurrent_runs=1, max_streams_per_client=1))
    body = {"scenario": {**HEAVY_SC, "t_end": 60.0}, "output": {"n_points": 6001}, "chunk": 10}
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        for attempt in range(3):  # three times in a row: nothing leaks
            raw = socket.create_connection(("127.0.0.1", srv.port))
            payload = json.dumps(body).encode()
            raw.sendall(
                b"POST /api/simulate/stream HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Type: application/json\r\nContent-Length: %d\r\n\r\n%s" % (len(payload), payload)
            )
            raw.settimeout(60)
            got = b""
            while b"event: sample" not in got:
                chunk = raw.recv(65536)
                assert chunk, got[:500]  # the server closed before the first sample
                got += chunk
            assert c.get("/api/health").json()["runs"] == 1, attempt
            # the one slot is held: a second run is refused meanwhile
            assert c.post("/api/simulate", json={"scenario": {"t_end": 0.5}}).status_code == 503
            # an abrupt reset (SO_LINGER 0), as when a laptop lid closes mid-run
            raw.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
            raw.close()
            assert _wait(lambda: c.get("/api/health").json()["runs"] == 0), "the run slot stayed taken"
        r = c.post("/api/simulate/stream", json={"scenario": {"t_end": 0.5}, "output": {"n_points": 11}})
        assert r.status_code == 200 and "event: end" in r.text  # the stream slot is free as well
        url = srv.url.replace("http", "ws") + "/api/live"
        for _ in range(3):
            ws = connect(url)
            assert json.loads(ws.recv(timeout=30))["type"] == "state"
            ws.socket.close()  # no close frame: the socket just goes
            assert _wait(lambda: c.get("/api/health").json()["live_sessions"] == 0)


def _worker_pids(cluster: Any) -> list[int]:
    pids = []
    for nanny in cluster.workers.values():
        proc = getattr(nanny, "process", None)
        pid = getattr(getattr(proc, "process", None), "pid", None) or getattr(proc, "pid", None)
        if pid:
            pids.append(int(pid))
    return pids


@pytest.mark.filterwarnings("ignore")
def test_a_dask_worker_killed_mid_job_has_its_cases_retried(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    n = 12
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,  # no dashboard: nothing listens but the scheduler and workers
        silence_logs=50,
    ) as cluster:
        pids = _worker_pids(cluster)
        assert len(pids) == 2, pids
        settings = make_settings(tmp_path, dask_scheduler=cluster.scheduler_address, job_batch_cases=1)
        with TestClient(create_app(settings)) as c:
            body = {
                "kind": "sweep",
                "vary": {"d1": [f"{0.6 + 0.03 * k:.2f} mm" for k in range(n)]},
                "scenario": HEAVY_SC,
            }
            job_id = c.post("/api/jobs", json=body).json()["id"]
            assert _wait(lambda: c.get(f"/api/jobs/{job_id}").json()["progress"]["done"] >= 1, n=1200)
            before = c.get(f"/api/jobs/{job_id}").json()["progress"]["done"]
            # kill -9 one worker process by its PID, mid-job (the nanny starts a new one)
            os.kill(pids[0], signal.SIGKILL)
            assert _wait(lambda: c.get(f"/api/jobs/{job_id}").json()["state"] != "running", n=2400, step=0.1)
            j = c.get(f"/api/jobs/{job_id}").json()
            rows = c.get(f"/api/jobs/{job_id}/results").json()["rows"]
        print(
            f"\ndask: worker {pids[0]} killed after {before} of {n} cases; job {j['state']}, {j['progress']}"
        )
        assert before < n, "the job ended before the kill: the test proves nothing"
        assert j["state"] == "done" and j["progress"] == {"done": n, "total": n, "failed": 0}, j
        assert [r["case"] for r in rows] == list(range(n)) and all(r["ok"] for r in rows)
        db = sqlite3.connect(tmp_path / "jobs.sqlite3")
        count, distinct = db.execute(
            "SELECT COUNT(*), COUNT(DISTINCT idx) FROM results WHERE job_id = ?", (job_id,)
        ).fetchone()
        db.close()
        assert count == distinct == n
