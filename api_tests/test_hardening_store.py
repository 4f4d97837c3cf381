"""Hardening, the job store under faults: a damaged or foreign database is moved aside, never
emptied; an unusable data dir takes the jobs down with a 503 that says why and nothing else; a
storage error mid-job leaves the runner alive, health 'degraded', and the job goes on by itself
once the store writes again. Each over a real loopback socket."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import httpx
import pytest

from server.app import create_app
from server.jobs import JobStore

from .conftest import ThreadServer, make_settings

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
