"""The job store: leases (a job held by a server that stopped is taken over once its lease has
run out, one held under a live lease is left alone), the per-user default data dir, the listing,
retention, the interactive lane, and a single-computation kind registered here only. Over real
HTTP on loopback; the store's rows are prepared directly where a test needs a state no request
makes (a dead server's lease, an old finished job)."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.app import create_app
from server.jobs import KINDS, RESTARTED, JobKind, JobStore
from server.settings import Settings, default_data_dir

from .conftest import ThreadServer, make_settings

SC = {"kind": "angle_step", "t_end": 0.3}
FAR = 3600.0  # a lease that does not run out during a test


def wait_for(c: httpx.Client, job_id: str, states=("done", "failed", "cancelled"), timeout=180.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        j = c.get(f"/api/jobs/{job_id}").json()
        if j["state"] in states:
            return j
        assert time.monotonic() < deadline, f"job {job_id} stayed {j['state']}: {j}"
        time.sleep(0.1)


def dead_server_job(db: Path, n: int, done: int, lease_s: float, kind: str = "cases") -> str:
    """A job that a server (now gone) took and ran ``done`` cases of; its lease lasts ``lease_s``
    from now (negative: it has run out)."""
    store = JobStore(db, owner="gone-host:1:dead")
    cases = [{"d1": 0.0006 + 0.00005 * k} for k in range(n)]
    job_id = store.create(kind, {"kind": kind}, {}, {"kind": "angle_step", "t_end": 0.3}, [], False, cases)
    job = store.claim(lease_s, [kind])
    assert job is not None and job["id"] == job_id
    store.record_many(job_id, [(i, {"case": i, "ok": True, "by": "the dead server"}) for i in range(done)])
    return job_id


# --- leases ---


def test_a_job_under_a_live_lease_is_left_alone_and_taken_over_when_it_runs_out(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, job_batch_cases=2)
    held = dead_server_job(settings.job_db_path, n=6, done=2, lease_s=FAR)
    app = create_app(settings)
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        # a job submitted after the held one runs to its end: the held one was skipped, not slow
        later = c.post("/api/jobs", json={"kind": "cases", "cases": [{}], "scenario": SC}).json()["id"]
        assert wait_for(c, later)["state"] == "done"
        j = c.get(f"/api/jobs/{held}").json()
        assert j["state"] == "running" and j["server"] == "gone-host:1:dead" and j["progress"]["done"] == 2
        assert app.state.jobs.cases_run == 1
        # the holder is gone: once its lease runs out (here: made to), this server takes over
        with sqlite3.connect(settings.job_db_path) as db:
            db.execute("UPDATE jobs SET lease_until = ? WHERE id = ?", (time.time() - 1, held))
        j = wait_for(c, held)
        rows = c.get(f"/api/jobs/{held}/results").json()["rows"]
    assert j["state"] == "done" and j["progress"] == {"done": 6, "total": 6, "failed": 0}, j
    assert j["note"] == "resumed after a server restart: 2 of 6 cases were done"
    assert [r["case"] for r in rows] == list(range(6))
    assert [r.get("by") for r in rows[:2]] == ["the dead server"] * 2  # its rows kept, not run again
    assert app.state.jobs.cases_run == 1 + 4  # only the 4 cases without a row


def test_a_clean_stop_gives_the_job_back_at_once(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, job_lease_s=FAR)
    store = JobStore(settings.job_db_path, owner="me")
    job_id = store.create("cases", {}, {}, {}, [], False, [{}])
    assert store.claim(FAR, ["cases"]) is not None
    other = JobStore(settings.job_db_path, owner="other")
    assert other.claim(FAR, ["cases"]) is None  # held: the other server gets nothing
    assert not other.renew(job_id, FAR) and store.renew(job_id, FAR)
    assert other.record_many(job_id, [(0, {"ok": True})]) == 0  # nor may it write the job's rows
    store.release(job_id)
    taken = other.claim(FAR, ["cases"])
    assert taken is not None and taken["id"] == job_id and taken["interrupted"]


# --- the data dir ---


def test_the_default_data_dir_is_per_user_not_the_working_directory(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("APU_SERVO_DATA_DIR", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert Settings().data_dir == tmp_path / "xdg" / "apu-servo" == default_data_dir()
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert Settings().data_dir == tmp_path / "home" / ".local" / "share" / "apu-servo"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/dir")  # the XDG spec: a relative path is ignored
    assert Settings().data_dir.is_absolute()
    monkeypatch.setenv("APU_SERVO_DATA_DIR", str(tmp_path / "mine"))
    assert Settings().data_dir == tmp_path / "mine" and Settings().job_db_path.parent == tmp_path / "mine"


# --- listing and retention ---


def _finished(db: Path, n: int, state: str, age_days: float, kind: str = "cases") -> list[str]:
    store = JobStore(db)
    ids = []
    for _ in range(n):
        job_id = store.create(kind, {}, {}, {}, [], False, [{}])
        t = time.time() - age_days * 86400
        with sqlite3.connect(db) as con:
            con.execute(
                "UPDATE jobs SET state = ?, created = ?, finished = ?, done = 1 WHERE id = ?",
                (state, t - 1, t, job_id),
            )
            con.execute('INSERT INTO results VALUES (?, 0, 1, \'{"case": 0, "ok": true}\')', (job_id,))
        ids.append(job_id)
    return ids


def test_the_listing_pages_filters_and_refuses_an_unknown_state(tmp_path: Path) -> None:
    settings = make_settings(tmp_path)
    db = settings.job_db_path
    old = _finished(db, 2, "failed", 3.0)
    mid = _finished(db, 3, "done", 2.0)
    new = _finished(db, 1, "cancelled", 1.0)
    queued = JobStore(db).create("not_a_kind_here", {}, {}, {}, [], False, [{}])  # no runner takes it
    newest_first = [queued, *new[::-1], *mid[::-1], *old[::-1]]
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        page = c.get("/api/jobs").json()
        assert page["total"] == 7 and [j["id"] for j in page["jobs"]] == newest_first
        page = c.get("/api/jobs", params={"limit": 2, "offset": 2}).json()
        assert page["total"] == 7 and page["limit"] == 2 and page["offset"] == 2
        assert [j["id"] for j in page["jobs"]] == newest_first[2:4]
        page = c.get("/api/jobs", params={"state": ["done", "failed"]}).json()
        assert page["total"] == 5 and {j["state"] for j in page["jobs"]} == {"done", "failed"}
        page = c.get("/api/jobs", params={"state": "queued"}).json()
        assert [j["id"] for j in page["jobs"]] == [queued] and page["jobs"][0]["priority"] == "batch"
        assert c.get("/api/jobs", params={"offset": 100}).json() == {
            "total": 7,
            "limit": 50,
            "offset": 100,
            "jobs": [],
        }
        r = c.get("/api/jobs", params={"state": "finished"})
        assert r.status_code == 422
        (item,) = r.json()["detail"]
        assert item["loc"] == ["query", "state", 0] and "'finished'" in item["msg"]
        assert all(s in item["msg"] for s in ("queued", "running", "done", "failed", "cancelled"))
        for bad in ({"limit": 0}, {"limit": 1001}, {"offset": -1}):
            r = c.get("/api/jobs", params=bad)
            assert r.status_code == 422 and next(iter(bad)) in r.json()["detail"][0]["msg"], r.text


@pytest.mark.parametrize(
    ("retention", "kept_finished"), [({"job_retention_days": 2.5}, 4), ({"job_retention_count": 2}, 2)]
)
def test_retention_removes_finished_jobs_with_their_results(
    tmp_path: Path, retention: dict[str, Any], kept_finished: int
) -> None:
    settings = make_settings(tmp_path, **retention)
    db = settings.job_db_path
    old = _finished(db, 2, "failed", 10.0) + _finished(db, 1, "done", 5.0)
    recent = _finished(db, 3, "done", 2.0) + _finished(db, 1, "cancelled", 1.0)
    ancient_active = JobStore(db).create("not_a_kind_here", {}, {}, {}, [], False, [{}])
    with sqlite3.connect(db) as con:  # an active job is never removed, however old
        con.execute("UPDATE jobs SET created = ? WHERE id = ?", (time.time() - 90 * 86400, ancient_active))
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        deadline = time.monotonic() + 60
        while (page := c.get("/api/jobs").json())["total"] != kept_finished + 1:
            assert time.monotonic() < deadline, page["total"]
            time.sleep(0.1)
        kept = [j["id"] for j in page["jobs"]]
        assert kept == [*(recent[::-1][:kept_finished]), ancient_active]
        for gone in old:
            assert c.get(f"/api/jobs/{gone}").status_code == 404
    with sqlite3.connect(db) as con:
        ids = {r[0] for r in con.execute("SELECT DISTINCT job_id FROM results")}
    assert ids == set(kept) - {ancient_active}  # the results went with their jobs


# --- priority ---


def test_an_interactive_job_goes_ahead_of_a_big_batch(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, job_batch_cases=2)
    n = 24
    batch = {
        "kind": "sweep",
        "vary": {"d1": [f"{0.6 + 0.02 * k:.2f} mm" for k in range(n)]},
        # the plain-Python integrator: the batch job lasts many batches
        "scenario": {"kind": "angle_step", "t_end": 0.5, "solver": {"method": "LSODA"}},
    }
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        big = c.post("/api/jobs", json=batch).json()["id"]
        deadline = time.monotonic() + 180
        while c.get(f"/api/jobs/{big}").json()["progress"]["done"] < 2:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        body = {"kind": "cases", "cases": [{}], "scenario": SC, "priority": "interactive"}
        quick = c.post("/api/jobs", json=body).json()["id"]
        q = wait_for(c, quick)
        at_quick_end = c.get(f"/api/jobs/{big}").json()
        b = wait_for(c, big)
        rows = c.get(f"/api/jobs/{big}/results").json()["rows"]
    assert q["state"] == "done" and q["priority"] == "interactive"
    assert at_quick_end["progress"]["done"] < n, at_quick_end  # the batch job was not over
    assert q["finished"] < b["finished"]
    assert b["state"] == "done" and [r["case"] for r in rows] == list(range(n)) and b["note"] is None


# --- a single-computation kind ---


def _tiny(spec: dict[str, Any], progress: Any) -> dict[str, Any]:
    CALLS.append(spec)
    total = 0
    for i in range(spec["n"]):
        progress(i, spec["n"])
        total += i
    return {"sum": total, "n": spec["n"]}


CALLS: list[dict[str, Any]] = []


def test_a_single_computation_kind_runs_once_and_restarts_from_the_beginning(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setitem(KINDS, "tiny", JobKind("tiny", "single", run=_tiny))
    CALLS.clear()
    settings = make_settings(tmp_path)
    # a tiny job that a server (now gone) had started: it restarts from the beginning
    interrupted = dead_server_job(settings.job_db_path, n=1, done=0, lease_s=-1, kind="tiny")
    with sqlite3.connect(settings.job_db_path) as con:
        con.execute(
            "UPDATE jobs SET request = '{\"n\": 7}', done = 3, total = 7 WHERE id = ?", (interrupted,)
        )
    app = create_app(settings)
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=30) as c:
        j = wait_for(c, interrupted)
        assert j["state"] == "done" and j["note"] == RESTARTED, j
        assert j["progress"]["done"] == j["progress"]["total"] == 7
        (row,) = c.get(f"/api/jobs/{interrupted}/results").json()["rows"]
        assert row == {"case": 0, "ok": True, "result": {"sum": 21, "n": 7}}
        # a new one, as another engineer's route would submit it
        fresh = app.state.jobs.store.create("tiny", {"n": 4}, priority="interactive")
        app.state.jobs.wake()
        j = wait_for(c, fresh)
        assert j["state"] == "done" and j["note"] is None and j["priority"] == "interactive"
        assert c.get(f"/api/jobs/{fresh}/results").json()["rows"][0]["result"] == {"sum": 6, "n": 4}
    assert CALLS == [{"n": 7}, {"n": 4}]  # each ran once, the interrupted one from its start


def test_a_single_kind_needs_its_run() -> None:
    from server.jobs import register

    with pytest.raises(ValueError, match="needs a run"):
        register(JobKind("broken", "single"))


def test_a_version_1_database_gets_the_lease_columns_in_place(tmp_path: Path) -> None:
    db = tmp_path / "jobs.sqlite3"
    with sqlite3.connect(db) as con:  # the schema before leases, with one finished job
        con.executescript(
            "CREATE TABLE jobs (id TEXT PRIMARY KEY, kind TEXT NOT NULL, request TEXT NOT NULL, "
            "base TEXT NOT NULL, scenario TEXT NOT NULL, hold TEXT NOT NULL, with_series INTEGER NOT NULL, "
            "cases TEXT NOT NULL, state TEXT NOT NULL, total INTEGER NOT NULL, done INTEGER NOT NULL "
            "DEFAULT 0, failed INTEGER NOT NULL DEFAULT 0, error TEXT, created REAL NOT NULL, started REAL, "
            "finished REAL);"
            "CREATE TABLE results (job_id TEXT NOT NULL, idx INTEGER NOT NULL, ok INTEGER NOT NULL, "
            "row TEXT NOT NULL, PRIMARY KEY (job_id, idx));"
            "INSERT INTO jobs VALUES ('old', 'cases', '{}', '{}', '{}', '[]', 0, '[{}]', 'done', 1, 1, 0, "
            "NULL, 1.0, 2.0, 3.0);"
            "INSERT INTO results VALUES ('old', 0, 1, '{\"case\": 0, \"ok\": true}');"
            "PRAGMA user_version = 1;"
        )
    store = JobStore(db)
    job = store.get("old")
    assert job is not None and job["state"] == "done" and job["priority"] == "batch" and job["note"] is None
    assert store.rows("old") == [{"case": 0, "ok": True}]
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == 2
