"""Presenter mode with a server token: the join code admits a follower's page, and no further.

A trainee with only the join link (no token, no login cookie) joins, gets the follower cookie,
loads what the page needs and follows the room; with it, only the presenter's own lessons and runs,
never a job, a tune, a stream, a live session or another presentation's runs; the cookie stops with
the presentation; wrong codes are a JSON 403 and count towards the failed-attempt limit. All over
real sockets on 127.0.0.1 (uvicorn in a thread).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from server.app import create_app
from server.auth import COOKIE, FOLLOW_COOKIE

from .conftest import ThreadServer, make_settings

TOKEN = "t0ken-for-the-follower-test"
GOOD = {"Authorization": f"Bearer {TOKEN}"}
SC = {"kind": "feedforward_step", "target": "80 deg", "t_end": 0.2}
RUN = {"preset": "paper", "params": {"d1": "0.75 mm"}, "scenario": SC, "output": {"n_points": 21}}
KEPT = {"preset": "paper", "params": {}, "scenario": SC, "output": {"n_points": 21}}
OTHER = {"preset": "paper", "params": {"d1": "0.5 mm"}, "scenario": SC, "output": {"n_points": 21}}


def _state(run: dict[str, Any], kept: list[dict[str, Any]], lesson: str | None = "guided_demo") -> dict:
    """A presenter's state as presenter.js sends it: the lesson step, the clock, the page state."""
    page = {
        "schema": "apu-servo/page-state",
        "version": 1,
        "run": run,
        "kept": [{"request": k} for k in kept],
    }
    return {
        "lesson": {"id": lesson, "step": 0} if lesson else None,
        "t": 0.1,
        "playing": False,
        "page": {"version": 1, "state": page},
    }


def _ws(srv: ThreadServer, path: str, cookies: httpx.Cookies | None = None) -> Any:
    headers = {"Cookie": "; ".join(f"{k}={v}" for k, v in (cookies or {}).items())} if cookies else {}
    return connect(
        srv.url.replace("http", "ws") + path, additional_headers=headers, origin=srv.url, open_timeout=30
    )  # type: ignore[arg-type]


def _recv(ws: Any) -> dict[str, Any]:
    return json.loads(ws.recv(timeout=30))


@pytest.fixture
def guarded(tmp_path: Path):
    app = create_app(make_settings(tmp_path, api_token=TOKEN, max_auth_failures=100))
    with ThreadServer(app) as srv:
        yield srv


def _present(srv: ThreadServer, state: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """Start a presentation (with the token) and send one state; the presenter's open socket."""
    p = httpx.post(srv.url + "/api/presentations", headers=GOOD, timeout=30).json()
    pres = _ws(srv, f"/api/presentations/{p['code']}?token={p['token']}")
    pres.send(json.dumps({"type": "state", "state": state}))
    return p, pres


def _refused(r: httpx.Response, status: int, loc: list[str]) -> dict[str, Any]:
    assert r.status_code == status, (r.request.method, r.request.url, r.status_code, r.text[:300])
    assert r.headers["content-type"].startswith("application/json")
    item = r.json()["detail"][0]
    assert item["loc"] == loc and TOKEN not in r.text, item
    return item


def test_a_follower_with_only_the_code_loads_the_page_and_follows(guarded: ThreadServer) -> None:
    p, pres = _present(guarded, _state(RUN, [KEPT]))
    with pres, httpx.Client(base_url=guarded.url, timeout=60) as trainee:
        assert trainee.get("/").status_code == 200  # the page and its assets are open anyway
        assert trainee.get("/assets/js/main.js").status_code == 200
        _refused(trainee.get("/api/params"), 401, ["header", "authorization"])  # not yet joined
        r = trainee.post(f"/api/presentations/{p['code'].lower()}/join")  # typed by hand
        assert r.status_code == 200, r.text
        assert r.json()["code"] == p["code"] and r.json()["rights"] == "view"
        assert 0 < r.json()["expires_in"] <= 8 * 3600
        cookie = r.headers["set-cookie"]
        assert cookie.startswith(f"{FOLLOW_COOKIE}=") and "HttpOnly" in cookie and "Path=/" in cookie
        assert "samesite=strict" in cookie.lower() and TOKEN not in cookie and p["token"] not in cookie
        assert COOKIE not in trainee.cookies  # not the login cookie

        # what the follower's page loads: the parameters, the lessons, the presenter's lesson
        for url in ("/api/params", "/api/lessons", "/api/lessons/guided_demo"):
            assert trainee.get(url).status_code == 200, url
        # the presenter's runs, however the page spells them again (the same run, not the same text)
        same = {**RUN, "scenario": {**SC, "target": 80 * 3.141592653589793 / 180}}
        for body in (RUN, same, KEPT):
            r = trainee.post("/api/simulate", json=body)
            assert r.status_code == 200, r.text
            assert r.json()["run"]
        assert trainee.post("/api/simulate?format=f32", json=RUN).status_code == 200

        # the room: the presenter's state, then the next one
        with _ws(guarded, f"/api/presentations/{p['code']}", trainee.cookies) as room:
            assert _recv(room)["type"] == "joined"
            assert _recv(room)["state"]["page"]["state"]["run"] == RUN
            pres.send(json.dumps({"type": "state", "state": _state(OTHER, [])}))
            assert _recv(room)["state"]["page"]["state"]["run"] == OTHER
        assert trainee.post("/api/simulate", json=OTHER).status_code == 200  # now shown

        # the page's own scene channel takes the cookie (viser is off here: it says so, after the
        # upgrade); the live session (a run of its own) does not
        with _ws(guarded, "/dashboard/scene?session=abcdefgh1234", trainee.cookies) as scene:
            assert "not running" in _recv(scene)["detail"]
        with pytest.raises(InvalidStatus) as info:
            _ws(guarded, "/api/live", trainee.cookies)
        assert info.value.response.status_code == 403


def test_the_code_admits_only_the_presenter_s_view(guarded: ThreadServer) -> None:
    p, pres = _present(guarded, _state(RUN, []))
    q, other = _present(guarded, _state(OTHER, [], lesson="troubleshooting"))  # another room
    with pres, other, httpx.Client(base_url=guarded.url, timeout=60) as trainee:
        assert trainee.post(f"/api/presentations/{p['code']}/join").status_code == 200
        # a run the presenter did not show, nor the other presentation's run or lesson
        for body in ({**RUN, "params": {"d1": "1 mm"}}, OTHER):
            item = _refused(trainee.post("/api/simulate", json=body), 403, ["body"])
            assert item["type"] == "forbidden" and p["code"] in item["msg"]
        item = _refused(trainee.get("/api/lessons/troubleshooting"), 403, ["path", "lesson_id"])
        assert "troubleshooting" in item["msg"]
        job = {"kind": "cases", "cases": [{}], "scenario": SC}
        for method, url, kw in [
            ("POST", "/api/jobs", {"json": job}),
            ("GET", "/api/jobs", {}),
            ("POST", "/api/tune", {"json": {"target": "80 deg"}}),
            ("POST", "/api/linearize", {"json": {}}),
            ("POST", "/api/static/chain", {"json": {"n_points": 11}}),
            ("POST", "/api/simulate/stream", {"json": RUN}),
            ("GET", "/api/fmu", {}),
            ("POST", "/api/lessons", {"json": {"id": "x", "title": "x", "steps": []}}),
            ("POST", "/api/presentations", {}),
        ]:
            item = _refused(trainee.request(method, url, **kw), 403, ["cookie", FOLLOW_COOKIE])
            assert url.split("?")[0] in item["msg"] and "token" in item["msg"], item
        # nor does it end a presentation, its own or another
        for code in (p["code"], q["code"]):
            assert (
                trainee.delete(f"/api/presentations/{code}", headers={"X-Presenter-Token": "x"}).status_code
                == 403
            )
        # the other room still needs its own code: the cookie names one presentation
        forged = trainee.cookies[FOLLOW_COOKIE].replace(p["code"], q["code"], 1)
        r = httpx.get(guarded.url + "/api/params", cookies={FOLLOW_COOKIE: forged})
        _refused(r, 401, ["cookie", FOLLOW_COOKIE])


def test_the_cookie_stops_with_the_presentation(guarded: ThreadServer) -> None:
    p, pres = _present(guarded, _state(RUN, []))
    with httpx.Client(base_url=guarded.url, timeout=60) as trainee:
        assert trainee.post(f"/api/presentations/{p['code']}/join").status_code == 200
        with _ws(guarded, f"/api/presentations/{p['code']}", trainee.cookies) as room:
            assert _recv(room)["type"] == "joined"
            assert trainee.get("/api/params").status_code == 200
            pres.send(json.dumps({"type": "end"}))
            assert _recv(room) == {"type": "state", "state": _state(RUN, []), "seq": 1}
            assert _recv(room) == {"type": "ended"}
        pres.close()
        for method, url, kw in [("GET", "/api/params", {}), ("POST", "/api/simulate", {"json": RUN})]:
            item = _refused(trainee.request(method, url, **kw), 401, ["cookie", FOLLOW_COOKIE])
            assert "ended" in item["msg"]
        with pytest.raises(InvalidStatus):
            _ws(guarded, "/dashboard/scene?session=abcdefgh1234", trainee.cookies)
        _refused(trainee.post(f"/api/presentations/{p['code']}/join"), 403, ["path", "code"])


def test_wrong_codes_are_refused_in_json_and_limited(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, api_token=TOKEN, max_auth_failures=3))
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        p = c.post("/api/presentations", headers=GOOD).json()
        item = _refused(c.post("/api/presentations/WRONG1/join"), 403, ["path", "code"])
        assert item["type"] == "forbidden" and "'WRONG1'" in item["msg"]
        assert FOLLOW_COOKIE not in c.cookies
        with _ws(srv, "/api/presentations/WRONG2") as ws:  # the room's socket counts them too
            assert _recv(ws)["detail"][0]["type"] == "not_found"
        _refused(c.post("/api/presentations/WRONG3/join"), 403, ["path", "code"])
        r = c.post(f"/api/presentations/{p['code']}/join")  # the right code, past the limit
        item = r.json()["detail"][0]
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
        assert item["type"] == "overloaded" and "join codes" in item["msg"]
        with pytest.raises(InvalidStatus) as info:
            _ws(srv, f"/api/presentations/{p['code']}")
        assert info.value.response.status_code == 403
        assert c.get("/api/params", headers=GOOD).status_code == 429  # one limit for tokens and codes


def test_without_a_token_the_join_sets_no_cookie(client: TestClient) -> None:
    p = client.post("/api/presentations").json()
    r = client.post(f"/api/presentations/{p['code']}/join")
    assert r.status_code == 200 and r.json()["rights"] == "all" and "set-cookie" not in r.headers
    assert client.post("/api/simulate", json=OTHER).status_code == 200  # everything is open
    r = client.post("/api/presentations/NOSUCH/join")
    assert r.status_code == 403 and r.json()["detail"][0]["loc"] == ["path", "code"]
