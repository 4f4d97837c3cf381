"""Presenter mode over the websocket room: follow, read-only, answers counted, the code expires."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect


def _start(client: TestClient) -> dict:
    r = client.post("/api/presentations")
    assert r.status_code == 201, r.text
    return r.json()


def test_followers_see_the_presenter_s_state_and_cannot_drive(client: TestClient) -> None:
    p = _start(client)
    assert len(p["code"]) == 6 and p["join"] == f"/?join={p['code']}"
    with client.websocket_connect(f"/api/presentations/{p['code']}?token={p['token']}") as pres:
        pres.send_json({"type": "state", "state": {"version": 1, "t": 0.5}})
        with client.websocket_connect(f"/api/presentations/{p['code']}") as a:
            assert a.receive_json()["type"] == "joined"
            first = a.receive_json()  # a late joiner gets the latest state at once
            assert first["type"] == "state" and first["state"] == {"version": 1, "t": 0.5}
            pres.send_json({"type": "state", "state": {"version": 1, "t": 0.6}})
            assert a.receive_json()["state"]["t"] == 0.6
            a.send_json({"type": "state", "state": {"version": 1, "t": 9}})  # a follower tries to drive
            err = a.receive_json()
            assert err["type"] == "error" and "cannot drive" in err["detail"][0]["msg"]
            with client.websocket_connect(f"/api/presentations/{p['code']}?token=wrong") as b:
                assert b.receive_json()["type"] == "joined"
                assert b.receive_json()["state"]["t"] == 0.6  # a wrong token is only a follower


def test_answers_are_counted_without_names(client: TestClient) -> None:
    p = _start(client)
    url = f"/api/presentations/{p['code']}"
    with (
        client.websocket_connect(f"{url}?token={p['token']}") as pres,
        client.websocket_connect(url) as a,
        client.websocket_connect(url) as b,
    ):
        assert a.receive_json()["type"] == b.receive_json()["type"] == "joined"
        pres.send_json({"type": "question", "id": "q1", "choices": 3})
        assert pres.receive_json() == {"type": "tally", "id": "q1", "counts": [0, 0, 0], "followers": 2}
        assert a.receive_json() == {"type": "question", "id": "q1", "choices": 3}
        assert b.receive_json()["id"] == "q1"
        a.send_json({"type": "answer", "id": "q1", "choice": 2})
        assert pres.receive_json()["counts"] == [0, 0, 1]
        b.send_json({"type": "answer", "id": "q1", "choice": 2})
        assert pres.receive_json()["counts"] == [0, 0, 2]
        a.send_json({"type": "answer", "id": "q1", "choice": 0})  # the last answer counts
        assert pres.receive_json()["counts"] == [1, 0, 1]
        b.send_json({"type": "answer", "id": "q1", "choice": 7})
        assert "choice must be 0 .. 2" in b.receive_json()["detail"][0]["msg"]


def test_the_code_expires_with_the_presentation(client: TestClient) -> None:
    p = _start(client)
    code = p["code"]
    with (
        client.websocket_connect(f"/api/presentations/{code}?token={p['token']}") as pres,
        client.websocket_connect(f"/api/presentations/{code}") as a,
    ):
        assert a.receive_json()["type"] == "joined"
        pres.send_json({"type": "end"})
        assert pres.receive_json() == {"type": "ended"}
        assert a.receive_json() == {"type": "ended"}
        with pytest.raises(WebSocketDisconnect):
            a.receive_json()
    with client.websocket_connect(f"/api/presentations/{code}") as late:
        msg = late.receive_json()
        assert msg["type"] == "error" and msg["detail"][0]["type"] == "not_found"
    assert (
        client.delete(f"/api/presentations/{code}", headers={"X-Presenter-Token": p["token"]}).status_code
        == 404
    )


def test_only_the_presenter_ends_it_over_rest(client: TestClient) -> None:
    p = _start(client)
    url = f"/api/presentations/{p['code']}"
    assert client.delete(url, headers={"X-Presenter-Token": "nope"}).status_code == 403
    assert client.delete(url, headers={"X-Presenter-Token": p["token"]}).status_code == 204
    assert client.delete(url, headers={"X-Presenter-Token": p["token"]}).status_code == 404
