"""Hardening, the job store under faults: a damaged or foreign database is moved aside, never
emptied; an unusable data dir takes the jobs down with a 503 that says why and nothing else; a
storage error mid-job (a full disk, a store gone read-only) leaves the runner alive, health
'degraded', and the job goes on by itself once the store writes again; a second server on the
same data dir starts, runs no case twice, and takes a killed server's job over once its lease
has run out. Each over a real loopback socket."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from server.app import create_app
from server.jobs import JobStore
from server.settings import Settings

from .conftest import ProcessServer, ThreadServer, make_settings

pytestmark = pytest.mark.hardening

JOB = {"kind": "cases", "cases": [{}, {"d1": "0.9 mm"}], "scenario": {"kind": "angle_step", "t_end": 0.3}}
SIMULATE = {"scenario": {"kind": "angle_step", "t_end": 0.2}}


def _serve_and_check(settings, why: str) -> None:
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        r = c.post("/api/jobs", json=JOB)
        assert r.status_code == 503, r.text
        assert why in r.json()["detail"][0]["msg"]
        assert c.post("/api/simulate", json=SIMULATE).status_code == 200  # everything else serves
        h = c.get("/api/health").json()
        assert h["status"] == "degraded" and why in h["problems"][0]


def _corrupt_middle(path: Path) -> None:
    data = bytearray(path.read_bytes())
    page = 4096  # SQLite's default page size: a whole page overwritten, its b-tree header too
    mid = (len(data) // 2) // page * page
    data[mid : mid + page] = b"\xff" * page
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["empty", "foreign", "corrupt"])
def test_a_damaged_database_is_moved_aside_not_emptied(tmp_path: Path, damage: str) -> None:
    settings = make_settings(tmp_path)
    db = settings.job_db_path
    db.parent.mkdir(parents=True, exist_ok=True)
    if damage == "empty":
        db.write_bytes(b"")
    elif damage == "foreign":
        with sqlite3.connect(db) as con:
            con.execute("CREATE TABLE invoices (id INTEGER)")
    else:
        store = JobStore(db)
        for _ in range(200):  # enough pages that the middle of the file is data
            store.create("cases", {}, {}, {}, [], False, [{"x": "y" * 200}] * 20)
        with sqlite3.connect(db) as con:
            con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        _corrupt_middle(db)
    before = db.read_bytes()
    _serve_and_check(settings, "damaged")
    aside = [
        p for p in db.parent.iterdir() if ".damaged-" in p.name and not p.name.endswith(("-wal", "-shm"))
    ]
    assert len(aside) == 1 and aside[0].read_bytes() == before  # kept whole, for a person to look at
    assert not db.exists() or db.stat().st_size == 0 or damage != "empty"


def test_an_unusable_data_dir_takes_down_the_jobs_only(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the data dir should be")
    _serve_and_check(make_settings(tmp_path, job_db=blocker / "data" / "jobs.sqlite3"), "cannot be opened")


def test_a_storage_error_mid_job_degrades_then_recovers(tmp_path: Path, monkeypatch) -> None:
    settings = make_settings(tmp_path)
    real = JobStore.record_many
    failing = {"on": True}

    def disk_full(self, job_id, rows):
        if failing["on"]:
            raise sqlite3.OperationalError("database or disk is full")
        return real(self, job_id, rows)

    monkeypatch.setattr(JobStore, "record_many", disk_full)
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        job = c.post("/api/jobs", json=JOB).json()["id"]
        deadline = time.monotonic() + 60
        while c.get("/api/health").json()["status"] != "degraded":
            assert time.monotonic() < deadline, "health never said degraded"
            time.sleep(0.1)
        assert "disk is full" in c.get("/api/health").json()["problems"][0]
        assert c.post("/api/simulate", json=SIMULATE).status_code == 200
        failing["on"] = False  # the fault clears: the job goes on by itself
        while c.get(f"/api/jobs/{job}").json()["state"] != "done":
            assert time.monotonic() < deadline, "the job did not resume"
            time.sleep(0.1)
        assert len(c.get(f"/api/jobs/{job}/results").json()["rows"]) == 2
        assert c.get("/api/health").json()["status"] == "ok"


def test_two_servers_on_one_data_dir_run_every_case_once(tmp_path: Path) -> None:
    """Two servers whose settings differ in nothing (the port is their socket's) on one data dir:
    both start and serve; the jobs submitted to either run, each case exactly once, by one of them."""
    settings = make_settings(tmp_path, job_batch_cases=2, job_lease_s=10.0)
    apps = [create_app(settings), create_app(settings)]
    n_jobs, n_cases = 4, 6
    with ThreadServer(apps[0]) as a, ThreadServer(apps[1]) as b:
        assert a.port != b.port
        clients = [httpx.Client(base_url=s.url, timeout=30) for s in (a, b)]
        ids = []
        for k in range(n_jobs):
            cases = [{"d1": f"{0.6 + 0.05 * i + 0.01 * k:.2f} mm"} for i in range(n_cases)]
            r = clients[k % 2].post(
                "/api/jobs", json={"kind": "cases", "cases": cases, "scenario": JOB["scenario"]}
            )
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        deadline = time.monotonic() + 300
        for job_id in ids:
            while (j := clients[1].get(f"/api/jobs/{job_id}").json())["state"] != "done":
                assert j["state"] in ("queued", "running") and time.monotonic() < deadline, j
                time.sleep(0.1)
        # both see every job
        assert {j["id"] for j in clients[0].get("/api/jobs").json()["jobs"]} == set(ids)
        for c in clients:
            assert c.get("/api/health").json()["status"] == "ok"
            c.close()
    runs = [app.state.jobs.cases_run for app in apps]
    assert sum(runs) == n_jobs * n_cases, runs  # no case ran twice, none was skipped
    with sqlite3.connect(settings.job_db_path) as con:
        count, distinct = con.execute(
            "SELECT COUNT(*), COUNT(DISTINCT job_id || ':' || idx) FROM results"
        ).fetchone()
    assert count == distinct == n_jobs * n_cases


def test_a_killed_servers_job_is_taken_over_by_the_other_after_its_lease(tmp_path: Path) -> None:
    """Server A (a process) runs a job; server B on the same data dir leaves it alone while A
    holds it; A is killed (-9): once A's lease runs out B finishes the job, each case once."""
    n = 12
    body = {
        "kind": "sweep",
        "vary": {"d1": [f"{0.6 + 0.03 * k:.2f} mm" for k in range(n)]},
        "scenario": {"kind": "angle_step", "t_end": 0.5, "solver": {"method": "LSODA"}},
    }
    lease = 5.0  # long enough that a busy host never lets A's lease lapse while A lives
    a = ProcessServer(tmp_path, APU_SERVO_JOB_BATCH_CASES="1", APU_SERVO_JOB_LEASE_S=str(lease)).start()
    app_b = create_app(make_settings(tmp_path, job_batch_cases=1, job_lease_s=lease))
    try:
        with ThreadServer(app_b) as b, httpx.Client(base_url=b.url, timeout=30) as c:
            job_id = httpx.post(a.url + "/api/jobs", json=body, timeout=30).json()["id"]
            deadline = time.monotonic() + 180
            while (j := c.get(f"/api/jobs/{job_id}").json())["progress"]["done"] < 2:
                assert time.monotonic() < deadline, j
                time.sleep(0.05)
            assert j["server"] is not None and app_b.state.jobs.id != j["server"]  # A holds it
            a.kill()
            done_by_a = c.get(f"/api/jobs/{job_id}").json()["progress"]["done"]
            assert done_by_a < n
            while (j := c.get(f"/api/jobs/{job_id}").json())["state"] != "done":
                assert time.monotonic() < deadline + 120, j
                time.sleep(0.1)
            rows = c.get(f"/api/jobs/{job_id}/results").json()["rows"]
    finally:
        a.stop()
    assert j["progress"] == {"done": n, "total": n, "failed": 0}
    assert j["note"] == f"resumed after a server restart: {done_by_a} of {n} cases were done"
    assert [r["case"] for r in rows] == list(range(n)) and all(r["ok"] for r in rows)
    assert app_b.state.jobs.cases_run == n - done_by_a  # B ran only what A had not finished


def test_two_servers_differing_only_in_port_both_start(tmp_path: Path, monkeypatch) -> None:
    """Default settings (the 3D scene on, the per-user data dir: here under a tmp home), two
    servers on two ports: both start, serve their scene and take jobs."""
    monkeypatch.delenv("APU_SERVO_DATA_DIR", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    apps = [create_app(Settings(job_workers=1)), create_app(Settings(job_workers=1))]
    with ThreadServer(apps[0]) as a, ThreadServer(apps[1]) as b:
        for srv in (a, b):
            with httpx.Client(base_url=srv.url, timeout=30) as c:
                assert c.get("/api/health").json()["status"] == "ok"
                assert c.get("/api/jobs").status_code == 200
        assert apps[0].state.viser_port != apps[1].state.viser_port
        assert (
            apps[0].state.jobs.store.path
            == apps[1].state.jobs.store.path
            == tmp_path / "apu-servo" / "jobs.sqlite3"
        )


def test_a_read_only_store_serves_reads_degrades_and_recovers(tmp_path: Path) -> None:
    """The store goes read-only under a running server (a read-only remount: the tests run as root,
    whom file modes do not stop, so the server's connections are opened read-only instead): the
    job routes still read, a new job is a 503 that says why, health says 'degraded', and a job
    waiting in the store runs by itself once the store writes again."""
    settings = make_settings(tmp_path)
    read_only = {"on": False}
    app = create_app(settings)
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        store = app.state.jobs.store
        writable = store._connect

        @contextmanager
        def connect() -> Iterator[sqlite3.Connection]:
            if not read_only["on"]:
                with writable() as db:
                    yield db
                return
            db = sqlite3.connect(f"file:{store.path}?mode=ro", uri=True, timeout=30, isolation_level=None)
            db.row_factory = sqlite3.Row
            try:
                yield db
            finally:
                db.close()

        store._connect = connect  # this server's store only: the test's own store below writes
        read_only["on"] = True
        job = JobStore(settings.job_db_path).create("cases", {}, {}, JOB["scenario"], [], False, [{}, {}])
        app.state.jobs.wake()
        deadline = time.monotonic() + 60
        while c.get("/api/health").json()["status"] != "degraded":
            assert time.monotonic() < deadline, "health never said degraded"
            time.sleep(0.1)
        assert "readonly" in c.get("/api/health").json()["problems"][0]
        assert c.get(f"/api/jobs/{job}").json()["state"] == "queued"  # reads serve
        assert c.get("/api/jobs").json()["total"] == 1
        r = c.post("/api/jobs", json=JOB)
        assert r.status_code == 503 and "readonly" in r.json()["detail"][0]["msg"], r.text
        read_only["on"] = False  # writable again: the job goes on by itself
        while c.get(f"/api/jobs/{job}").json()["state"] != "done":
            assert time.monotonic() < deadline + 120, "the job did not run"
            time.sleep(0.1)
        assert len(c.get(f"/api/jobs/{job}/results").json()["rows"]) == 2
        assert c.get("/api/health").json()["status"] == "ok"
