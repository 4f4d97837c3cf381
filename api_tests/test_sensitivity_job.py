"""The sensitivity option of the monte_carlo job: N(2D+2) runs, stated up front; Sobol indices."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from server.app import create_app

from .conftest import make_settings

BODY = {
    "kind": "monte_carlo",
    "samples": 4,
    "seed": 0,
    "tolerances": {
        "p1": {"dist": "uniform", "half_width": "5 kPa"},
        "Fc": {"dist": "normal", "sigma": "0.5 N"},
    },
    "sensitivity": ["response_time", "final_angle"],
    "scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 1.0},
}


@pytest.fixture(scope="module")
def sc(tmp_path_factory: pytest.TempPathFactory):
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("sens"), max_cases=30))) as c:
        yield c


def test_sensitivity_job_states_its_runs_and_reports_indices(sc: TestClient) -> None:
    r = sc.post("/api/jobs", json=BODY)
    assert r.status_code == 202, r.text
    assert r.json()["runs"] == 4 * (2 * 2 + 2)  # stated before it starts
    job_id = r.json()["id"]
    for _ in range(1200):
        j = sc.get(f"/api/jobs/{job_id}").json()
        if j["state"] not in ("queued", "running"):
            break
        time.sleep(0.1)
    assert j["state"] == "done" and j["progress"]["total"] == 24
    body = sc.get(f"/api/jobs/{job_id}/results").json()
    s = body["sensitivity"]
    assert s["parameters"] == ["p1", "Fc"] and s["runs"] == 24
    assert set(s) >= {"response_time", "final_angle"} and "overshoot" not in s
    fa = s["final_angle"]
    assert sorted(fa["ranking"]) == ["Fc", "p1"] and set(fa["ST"]) == {"p1", "Fc"}
    assert fa["runs_used"] + fa["runs_excluded"] == 24


def test_sensitivity_past_the_limit_names_samples(sc: TestClient) -> None:
    r = sc.post("/api/jobs", json={**BODY, "samples": 6})  # 6 * 6 = 36 runs > 30
    assert r.status_code == 422
    item = r.json()["detail"][0]
    assert item["loc"][-1] == "samples" and "N(2D+2) = 36 cases" in item["msg"]


def test_a_plain_monte_carlo_has_no_sensitivity(sc: TestClient) -> None:
    body = {k: v for k, v in BODY.items() if k != "sensitivity"}
    r = sc.post("/api/jobs", json={**body, "samples": 2})
    assert r.status_code == 202 and r.json()["runs"] == 2
    assert sc.get(f"/api/jobs/{r.json()['id']}/results").json()["sensitivity"] is None
