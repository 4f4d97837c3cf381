"""Faults through REST (POST /api/simulate) and a live session's ``fault`` message."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from server.live import LiveError, LiveSession

DEG = math.pi / 180


def test_simulate_takes_faults_and_names_a_bad_one(client: TestClient) -> None:
    body = {"scenario": {"kind": "current_step", "current": "12 mA", "t_end": 3}}
    healthy = client.post("/api/simulate", json=body).json()
    body["scenario"]["faults"] = ["chamber_leak=0.3mm@1", {"kind": "piston_drag", "size": 3, "at": 0.5}]
    r = client.post("/api/simulate", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["series"]["p2"][-1] < healthy["series"]["p2"][-1] - 1e3
    body["scenario"]["faults"] = ["orifice_clog=1.5@1"]
    r = client.post("/api/simulate", json=body)
    assert r.status_code == 422, r.text
    msg = " ".join(d["msg"] for d in r.json()["detail"])
    assert "orifice_clog" in msg and "0 .. 1" in msg


def test_a_fault_injected_while_live_acts_from_the_present() -> None:
    s = LiveSession(method="LSODA", setpoint=60 * DEG)
    for _ in range(40):
        s.advance(0.05)
    t_now = s.t
    assert s.apply({"type": "fault", "fault": "sensor_bias=5deg"}) == {"type": "ack", "of": "fault"}
    assert s.faults[0].at == pytest.approx(t_now)
    theta_before = s.state()["theta"]
    for _ in range(60):
        s.advance(0.05)
    assert s.state()["theta"] < theta_before - 2 * DEG  # the loop holds the biased reading
    s.apply({"type": "fault", "clear": True})
    assert s.faults == []


@pytest.mark.parametrize(
    ("msg", "words"),
    [
        ({"type": "fault", "fault": "valve_gone=1"}, ["valve_gone", "allowed"]),
        ({"type": "fault", "kind": "nozzle_block", "size": 2}, ["nozzle_block", "remaining fraction"]),
        ({"type": "fault"}, ["fault"]),
        ({"type": "fault", "fault": "supply_drop=-150kPa"}, ["supply_drop", "p1"]),
    ],
)
def test_a_bad_live_fault_gets_a_typed_error_and_the_session_goes_on(msg, words) -> None:
    s = LiveSession(method="LSODA")
    with pytest.raises(LiveError) as info:
        s.apply(msg)
    text = " ".join(i["msg"] for i in info.value.items)
    for w in words:
        assert w in text, text
    assert info.value.items[0]["loc"][:2] == ["message", "fault"]
    s.advance(0.05)  # the session goes on
    assert s.faults == []


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        ({"kind": "valve_gone", "size": 1}, ["kind", "valve_gone"]),
        ({"kind": "orifice_clog", "size": 2}, ["orifice_clog", "0 .. 1"]),
        ("orifice_clog=2@1", ["orifice_clog", "0 .. 1"]),
        ({"kind": "supply_drop", "size": "-150 kPa"}, ["supply_drop", "p1 would be"]),
    ],
)
def test_a_bad_fault_is_one_422_naming_it(client: TestClient, fault, words) -> None:
    r = client.post("/api/simulate", json={"scenario": {"faults": [fault]}})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert len(detail) == 1, detail
    for w in words:
        assert w in detail[0]["msg"], detail
