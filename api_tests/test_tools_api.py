"""POST /api/tune and the stability_map job kind."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from model import Scenario, ServoParams, simulate
from model.scenario import Controller
from model.sweeps import apply_case
from server.app import create_app

from .conftest import make_settings
from .test_jobs import wait_job

DEG = math.pi / 180


@pytest.fixture(scope="module")
def tc(tmp_path_factory: pytest.TempPathFactory):
    settings = make_settings(tmp_path_factory.mktemp("tools"), max_cases=50)
    with TestClient(create_app(settings)) as c:
        yield c


def test_tune_fills_gains_that_settle_and_gives_before_and_after(tc: TestClient) -> None:
    r = tc.post(
        "/api/tune", json={"params": {"V": "125 mL"}, "target": "80 deg", "spec": {"overshoot": "5 %"}}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert set(body["gains"]) == {"kp", "ki", "kd"} and body["meets_spec"]
    assert body["margins"]["stable"] and body["margins"]["phase_margin_deg"] >= 45
    assert body["verification"]["metrics"]["settled"]
    before, after = body["steps"]["before"], body["steps"]["after"]
    assert not before["metrics"]["settled"] and after["metrics"]["settled"]
    assert len(after["t"]) == len(after["theta"]) == len(after["current"])
    assert body["format_version"] >= 1 and body["schedule"] is None


@pytest.mark.parametrize(
    ("body", "loc", "words"),
    [
        ({"target": "95 deg"}, ["body", "target"], "allowed range"),
        ({"target": "30 deg"}, ["body", "target"], "cannot be held"),
        ({"spec": {"phase_margin": "120 deg"}}, ["body", "spec"], "0 .. 90 deg"),
        ({"schedule": 50}, ["body", "schedule"], ""),
        ({"scenario": {"t_end": 1e6}}, ["body", "scenario", "t_end"], "allowed range"),
    ],
)
def test_tune_422_names_the_field(tc: TestClient, body: dict, loc: list, words: str) -> None:
    r = tc.post("/api/tune", json=body)
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"][: len(loc)] == loc and words in item["msg"]


def test_stability_map_job_matches_direct_runs(tc: TestClient) -> None:
    body = {
        "kind": "stability_map",
        "vary": {"V": ["50 mL", "125 mL"], "d1": ["0.5 mm", "1 mm"]},
        "hold": ["n"],
    }
    r = tc.post("/api/jobs", json=body)
    assert r.status_code == 202, r.text
    j = wait_job(tc, r.json()["id"])
    assert j["state"] == "done" and j["kind"] == "stability_map" and j["progress"]["done"] == 4
    rows = tc.get(f"/api/jobs/{j['id']}/results").json()["rows"]
    sc = Scenario(kind="angle_step", target=80 * DEG)  # the map's default scenario
    for row in rows:
        m = simulate(apply_case(ServoParams(), {"V": row["V"], "d1": row["d1"]}, ("n",)), sc).metrics["theta"]
        want = {None: "settles", "saturated": "saturates"}.get(m.reason, m.reason)
        assert row["class"] == want
        assert row["settling_time"] == (pytest.approx(m.settling_time_2pct) if m.settled else None)


def test_stability_map_over_the_gains(tc: TestClient) -> None:
    body = {
        "kind": "stability_map",
        "vary": {"controller.kp": ["2 mA/deg", "12 mA/deg"]},
        "params": {"V": "125 mL"},
    }
    j = wait_job(tc, tc.post("/api/jobs", json=body).json()["id"])
    rows = tc.get(f"/api/jobs/{j['id']}/results").json()["rows"]
    kp = [2e-3 / DEG, 12e-3 / DEG]
    assert [row["controller.kp"] for row in rows] == pytest.approx(kp)
    for row, k in zip(rows, kp, strict=True):
        s = Scenario(kind="angle_step", controller=Controller(kp=k))
        m = simulate(ServoParams(V=125e-6), s).metrics["theta"]
        assert row["class"] == {None: "settles", "saturated": "saturates"}.get(m.reason, m.reason)


@pytest.mark.parametrize(
    ("vary", "loc", "words"),
    [
        ({"controller.kq": [1]}, ["body", "vary", "controller.kq"], "nor a gain"),
        ({"controller.kp": [-1]}, ["body", "vary", "controller.kp", 0], "allowed range"),
        ({"V": [1e-5] * 8, "d1": [1e-3] * 8}, ["body", "vary"], "limit"),
    ],
)
def test_stability_map_422(tc: TestClient, vary: dict, loc: list, words: str) -> None:
    r = tc.post("/api/jobs", json={"kind": "stability_map", "vary": vary})
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"][: len(loc)] == loc and words in item["msg"]


SCHEDULE = [
    {"setpoint": "41 deg", "kp": "3.33 mA/deg", "kd": "0.0285 mA*s/deg"},
    {"setpoint": "89 deg", "kp": "8.77 mA/deg", "kd": "1.39 mA*s/deg"},
]


def test_simulate_runs_a_gain_schedule(client: TestClient) -> None:
    body = {
        "params": {"V": "125 mL", "load_model": "angle_dependent"},
        "scenario": {"kind": "angle_step", "target": "80 deg", "controller": {"schedule": SCHEDULE}},
        "output": {"series": ["theta"]},
    }
    r = client.post("/api/simulate", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["metrics"]["theta"]["settled"]
    plain = client.post(
        "/api/simulate", json={**body, "scenario": {"kind": "angle_step", "target": "80 deg"}}
    )
    assert not plain.json()["metrics"]["theta"]["settled"]


def test_simulate_422_names_the_schedules_row(client: TestClient) -> None:
    bad = [SCHEDULE[0], {**SCHEDULE[1], "kd": "2000 mA*s/deg"}]
    r = client.post(
        "/api/simulate", json={"scenario": {"kind": "angle_step", "controller": {"schedule": bad}}}
    )
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"] == ["body", "scenario", "controller", "schedule"]
    assert (
        "schedule[1].kd = 2000 mA*s/deg" in item["msg"]
        and "allowed range 0 .. 174.533 mA*s/deg" in item["msg"]
    )
