"""The fit job: POST /api/jobs {"kind": "fit"}, its progress, its result, its errors, a restart."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from model import ServoParams
from model.flow import static_pressure
from model.torque_motor import gap
from server.app import create_app
from server.jobs import JobRunner, JobStore

from .conftest import make_settings


def static_csv(d1: float = 0.9e-3) -> str:
    p = ServoParams(d1=d1)
    i = np.linspace(0.0, p.i_max, 21)
    rows = [f"{a},{b}" for a, b in zip(i, static_pressure(gap(i, p), p), strict=True)]
    return "current [A],p2 [Pa]\n" + "\n".join(rows) + "\n"


def wait(c: Any, job_id: str) -> dict[str, Any]:
    for _ in range(1200):
        j = c.get(f"/api/jobs/{job_id}").json()
        if j["state"] in ("done", "failed", "cancelled"):
            return j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} stayed {j['state']}")


@pytest.fixture(scope="module")
def fc(tmp_path_factory: pytest.TempPathFactory):
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("fit")))) as c:
        yield c


def test_fit_job_returns_the_estimates(fc: TestClient) -> None:
    r = fc.post("/api/jobs", json={"kind": "fit", "free": ["d1"], "data": static_csv()})
    assert r.status_code == 202, r.text
    job = wait(fc, r.json()["id"])
    assert job["state"] == "done", job
    assert job["kind"] == "fit" and "beginning" in job["on_restart"]
    assert job["progress"]["done"] == job["progress"]["total"] > 0
    body = fc.get(f"/api/jobs/{job['id']}/results").json()
    res = body["result"]
    assert body["rows"] == [{"case": 0, "ok": True, "result": res}] and body["format_version"] >= 1
    assert set(res) >= {"estimates", "correlation", "rms_pct", "identifiable", "warnings"}
    e = res["estimates"]["d1"]
    assert e["value"] == pytest.approx(0.9e-3, rel=1e-3) and e["unit"] == "m"
    assert res["identifiable"] is True and res["correlation"] == [[1.0]]
    csv_text = fc.get(f"/api/jobs/{job['id']}/results", params={"format": "csv"}).text
    assert "case,parameter,value,ci_low,ci_high,unit" in csv_text and "\n0,d1," in csv_text


@pytest.mark.parametrize(
    ("body", "loc", "says"),
    [
        (
            {"free": ["d1"], "data": "current [A],p2 [Pa]\n0,1\n0.01,nan\n0.02,3\n0.03,4\n0.04,5\n"},
            "data",
            "row 3",
        ),
        ({"free": ["d1"], "data": "current [A],p2 [bar]x\n0,1\n"}, "data", "no unit"),
        (
            {"free": ["d1"], "data": "current [A],theta [rad]\n0,1\n1,2\n2,3\n3,4\n4,5\n"},
            "data",
            "missing columns",
        ),
        ({"free": ["nope"], "data": static_csv()}, "free", "'nope' is not a numeric parameter"),
        ({"free": [], "data": static_csv()}, "free", "at least 1"),
    ],
)
def test_bad_fit_request_is_422_naming_the_field(fc: TestClient, body: dict, loc: str, says: str) -> None:
    r = fc.post("/api/jobs", json={"kind": "fit", **body})
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"][0] == "body" and item["loc"][-1] == loc and says in item["msg"], item


def test_a_fit_left_running_starts_again_after_a_restart(tmp_path: Path) -> None:
    settings = make_settings(tmp_path)
    store = JobStore(settings.job_db_path)
    base = ServoParams().model_dump()
    spec = {"kind": "fit", "free": ["d1"], "data": static_csv(1.1e-3), "base": base, "scenario": {}}
    job_id = store.create("fit", spec, base, {})
    store.set_state(job_id, "running")
    store.set_progress(job_id, 4, 10)  # the server stopped half way through
    runner = JobRunner(settings, store)
    runner.start()
    try:
        for _ in range(600):
            if store.get(job_id)["state"] == "done":  # type: ignore[index]
                break
            time.sleep(0.1)
    finally:
        runner.stop()
    assert store.get(job_id)["state"] == "done"  # type: ignore[index]
    (row,) = store.rows(job_id)
    row = row["result"]
    assert row["estimates"]["d1"]["value"] == pytest.approx(1.1e-3, rel=1e-3)
