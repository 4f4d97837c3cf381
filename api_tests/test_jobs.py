"""Batch jobs: lifecycle, results, cancel, 404/422/limits, the token, restart survival, Dask."""

from __future__ import annotations

import csv
import io
import sqlite3
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from server.app import create_app

from .conftest import ProcessServer, make_settings

SC = {"kind": "feedforward_step", "target": "80 deg", "t_end": 0.5}


def wait_job(
    c: Any, job_id: str, states: tuple[str, ...] = ("done", "failed", "cancelled"), n: int = 1200
) -> dict:
    for _ in range(n):
        j = c.get(f"/api/jobs/{job_id}").json()
        if j["state"] in states:
            return j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} stayed {j['state']}")


@pytest.fixture(scope="module")
def jc(tmp_path_factory: pytest.TempPathFactory):
    settings = make_settings(tmp_path_factory.mktemp("jobs"), max_cases=50)
    with TestClient(create_app(settings)) as c:
        yield c


def test_sweep_grid_with_hold_and_results(jc: TestClient) -> None:
    body = {
        "kind": "sweep",
        "vary": {"d1": ["0.75 mm", "1 mm"], "V": ["25 mL", "50 mL"]},
        "hold": ["n"],
        "scenario": SC,
    }
    r = jc.post("/api/jobs", json=body)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    assert r.headers["location"] == f"/api/jobs/{job_id}" and r.json()["state"] == "queued"
    j = wait_job(jc, job_id)
    assert j["state"] == "done" and j["progress"] == {"done": 4, "total": 4, "failed": 0}
    rows = jc.get(f"/api/jobs/{job_id}/results").json()["rows"]
    assert [row["case"] for row in rows] == [0, 1, 2, 3]
    assert {(round(row["d1"], 6), round(row["V"], 7)) for row in rows} == {
        (0.00075, 2.5e-5),
        (0.00075, 5e-5),
        (0.001, 2.5e-5),
        (0.001, 5e-5),
    }
    assert all(row["ok"] and row["n"] == pytest.approx(rows[-1]["n"]) for row in rows)  # n held
    assert all(row["p2.settling_time_5pct"] is None or row["p2.settling_time_5pct"] > 0 for row in rows)
    text = jc.get(f"/api/jobs/{job_id}/results", params={"format": "csv"}).text
    table = list(csv.DictReader(line for line in io.StringIO(text) if not line.startswith("#")))
    assert len(table) == 4 and "p2.settling_time_2pct [s]" in table[0] and table[0]["case"] == "0"
    assert list(table[0])[:2] == ["case", "d1 [m]"]  # the case index first, units in the headers


def test_monte_carlo_and_cases_with_series(jc: TestClient) -> None:
    mc = {
        "kind": "monte_carlo",
        "samples": 3,
        "seed": 1,
        "tolerances": {
            "p1": {"dist": "uniform", "half_width": "10 kPa"},
            "T2": {"dist": "normal", "sigma": "5 K"},
        },
        "scenario": SC,
    }
    a = jc.post("/api/jobs", json=mc).json()["id"]
    b = jc.post(
        "/api/jobs",
        json={
            "kind": "cases",
            "cases": [{"d1": "0.75 mm"}, {"V": "25 mL"}],
            "scenario": SC,
            "with_series": True,
        },
    ).json()["id"]
    rows = wait_job(jc, a) and jc.get(f"/api/jobs/{a}/results").json()["rows"]
    assert len(rows) == 3 and len({round(r["p1"], 3) for r in rows}) == 3
    assert wait_job(jc, b)["state"] == "done"
    with_series = jc.get(f"/api/jobs/{b}/results", params={"series": True}).json()["rows"]
    assert len(with_series[0]["series"]["t"]) == 601 and with_series[1]["V"] == pytest.approx(25e-6)
    assert "series" not in jc.get(f"/api/jobs/{b}/results").json()["rows"][0]


def test_failed_case_is_a_row_not_a_failed_job(jc: TestClient) -> None:
    # the supply cannot hold 80 deg at 120 kPa: that case's row says why
    job_id = jc.post(
        "/api/jobs", json={"kind": "cases", "cases": [{"p1": "120 kPa"}, {"p1": "190 kPa"}], "scenario": SC}
    ).json()["id"]
    j = wait_job(jc, job_id)
    assert j["state"] == "done" and j["progress"]["failed"] == 1
    rows = jc.get(f"/api/jobs/{job_id}/results").json()["rows"]
    assert rows[0]["ok"] is False and "cannot be held" in rows[0]["error"] and rows[1]["ok"] is True


def test_cancel(jc: TestClient) -> None:
    body = {
        "kind": "sweep",
        "vary": {"d1": [f"{0.5 + 0.02 * k:.2f} mm" for k in range(40)]},
        "scenario": {**SC, "t_end": 2.0},
    }
    job_id = jc.post("/api/jobs", json=body).json()["id"]
    r = jc.delete(f"/api/jobs/{job_id}")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    done_at_cancel = r.json()["progress"]["done"]
    j = wait_job(jc, job_id)
    assert j["state"] == "cancelled" and j["progress"]["done"] < 40
    assert jc.delete(f"/api/jobs/{job_id}").json()["state"] == "cancelled"
    # cancel is final: a batch in flight when DELETE answered lands nowhere
    time.sleep(1.0)
    rows = jc.get(f"/api/jobs/{job_id}/results").json()["rows"]
    assert len(rows) == done_at_cancel == jc.get(f"/api/jobs/{job_id}").json()["progress"]["done"]


def test_404(jc: TestClient) -> None:
    assert jc.get("/api/jobs/nope").status_code == 404
    assert jc.get("/api/jobs/nope/results").status_code == 404
    assert jc.delete("/api/jobs/nope").status_code == 404
    (item,) = jc.get("/api/jobs/nope").json()["detail"]  # the one error shape, as the schema says
    assert "nope" in item["msg"] and item["type"] == "http_404"


@pytest.mark.parametrize(
    ("body", "loc", "word"),
    [
        ({"kind": "sweep", "vary": {"d1": ["9 mm"]}}, ["body", "vary", "d1", 0, "d1"], "0.05 .. 5 mm"),
        ({"kind": "sweep", "vary": {"zz": [1]}}, ["body", "vary", "zz"], "not a parameter"),
        ({"kind": "sweep", "vary": {"d1": []}}, ["body", "vary", "d1"], "no values"),
        ({"kind": "sweep", "vary": {}}, ["body", "vary"], "at least one"),
        ({"kind": "sweep", "vary": {"d1": [1e-3] * 8, "V": [5e-5] * 8}}, ["body", "vary"], "limit"),
        ({"kind": "monte_carlo", "samples": 51, "tolerances": {}}, ["body", "samples"], "limit"),
        (
            {"kind": "monte_carlo", "samples": 2, "tolerances": {"chamber": {}}},
            ["body", "tolerances", "chamber"],
            "numeric",
        ),
        (
            {"kind": "monte_carlo", "samples": 2, "tolerances": {"p1": {"dist": "cauchy"}}},
            ["body", "monte_carlo", "tolerances", "p1", "dist"],
            "cauchy",
        ),
        ({"kind": "cases", "cases": [{"V": "2 L"}]}, ["body", "cases", 0, "V"], "allowed range"),
        ({"kind": "cases", "cases": []}, ["body", "cases", "cases"], ""),
        (
            {"kind": "cases", "cases": [{}], "scenario": {"t_end": 100}},
            ["body", "scenario", "t_end"],
            "limit",
        ),
        ({"kind": "cases", "cases": [{}], "hold": ["d2"]}, ["body", "cases", "hold", 0], ""),
        ({"kind": "cases", "cases": [{}] * 2, "with_series": True, "scenario": SC}, None, None),
        ({"kind": "lottery"}, ["body"], "lottery"),
    ],
)
def test_422(jc: TestClient, body: dict, loc: list | None, word: str | None) -> None:
    r = jc.post("/api/jobs", json=body)
    if loc is None:
        assert r.status_code == 202
        return
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"][: len(loc)] == loc, item
    assert word in item["msg"]


def test_job_survives_a_killed_server(tmp_path: Path) -> None:
    """kill -9 mid-job, restart on the same database: every case present exactly once."""
    n = 14
    body = {
        "kind": "sweep",
        "vary": {"d1": [f"{0.6 + 0.03 * k:.2f} mm" for k in range(n)]},
        # the plain-Python integrator, two cases per task: the job lasts long enough to be cut
        "scenario": {**SC, "t_end": 1.0, "solver": {"method": "LSODA"}},
    }
    # a short lease: the restarted server (a new id) takes over once the killed one's has run out
    env = {"APU_SERVO_JOB_BATCH_CASES": "2", "APU_SERVO_JOB_LEASE_S": "2"}
    srv = ProcessServer(tmp_path, **env).start()
    try:
        job_id = httpx.post(srv.url + "/api/jobs", json=body, timeout=30).json()["id"]
        for _ in range(1200):
            j = httpx.get(f"{srv.url}/api/jobs/{job_id}", timeout=30).json()
            if j["progress"]["done"] >= 2:
                break
            time.sleep(0.1)
        assert 2 <= j["progress"]["done"] < n, j  # killed mid-job
        before = httpx.get(f"{srv.url}/api/jobs/{job_id}/results", timeout=30).json()["rows"]
        srv.kill()
    finally:
        srv.stop()
    srv2 = ProcessServer(tmp_path, **env).start()
    try:
        j = wait_job(httpx.Client(base_url=srv2.url, timeout=30), job_id)
        assert j["state"] == "done" and j["progress"] == {"done": n, "total": n, "failed": 0}
        assert j["note"].startswith("resumed after a server restart:"), j
        rows = httpx.get(f"{srv2.url}/api/jobs/{job_id}/results", timeout=30).json()["rows"]
    finally:
        srv2.stop()
    assert [r["case"] for r in rows] == list(range(n))  # each case once, in order
    assert rows[: len(before)] == before  # rows written before the kill are kept as they were
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    count, distinct = db.execute(
        "SELECT COUNT(*), COUNT(DISTINCT idx) FROM results WHERE job_id = ?", (job_id,)
    ).fetchone()
    assert count == distinct == n


def test_job_on_a_dask_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # loopback only, any free port
    ) as cluster:
        settings = make_settings(tmp_path, dask_scheduler=cluster.scheduler_address)
        with TestClient(create_app(settings)) as c:
            assert c.get("/api/health").json()["dask"] is True
            body = {
                "kind": "cases",
                "cases": [{"d1": "0.75 mm"}, {"d1": "1 mm"}, {"V": "25 mL"}],
                "scenario": SC,
            }
            job_id = c.post("/api/jobs", json=body).json()["id"]
            j = wait_job(c, job_id)
            rows = c.get(f"/api/jobs/{job_id}/results").json()["rows"]
        assert j["state"] == "done" and [r["case"] for r in rows] == [0, 1, 2] and all(r["ok"] for r in rows)
        assert "run_cases" in cluster.scheduler.task_prefixes  # the cases ran on the cluster
