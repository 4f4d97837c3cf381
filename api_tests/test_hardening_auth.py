"""Hardening, who may talk to the server: the API token, the login cookie, the client's address.

With ``api_token`` set, every operation of the app's own OpenAPI document but liveness and the
login refuses six kinds of bad credential with a JSON 401 and serves the Bearer header and the
login cookie; the three websockets refuse a handshake without a credential and serve one with
it; an empty token does not start; wrong tokens past the limit are 429; ``X-Forwarded-For`` is
believed only from configured proxies. All over real sockets on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from server.app import create_app
from server.auth import COOKIE
from server.dashboard import viser_subprotocol
from server.settings import Settings

from .conftest import ROOT, ThreadServer, make_settings

pytestmark = pytest.mark.hardening

TOKEN = "t0ken-for-this-test-only"
GOOD = {"Authorization": f"Bearer {TOKEN}"}
BAD = [
    {},
    {"Authorization": "Bearer wrong"},
    {"Authorization": f"Basic {TOKEN}"},
    {"Authorization": TOKEN},
    {"Authorization": f"Bearer {TOKEN}x"},
    {"Authorization": "Bearer"},
]
SC = {"kind": "feedforward_step", "target": "80 deg", "t_end": 0.2}
QUICK = {"scenario": SC, "output": {"n_points": 21}}
JOB = {"kind": "cases", "cases": [{}], "scenario": SC}
LESSON = {"id": "auth_check", "title": "A lesson", "steps": [{"title": "One", "caption": "One step."}]}
OPEN = {
    ("GET", "/api/health"),
    ("POST", "/api/login"),
    ("POST", "/api/logout"),
    ("DELETE", "/api/presentations/{code}"),  # the presenter's own token ends it
    ("POST", "/api/presentations/{code}/join"),  # the join code admits (test_presenter_follower)
}


def _requests(job: str) -> dict[tuple[str, str], tuple[str, dict[str, Any]]]:
    """A valid request for each guarded operation of the OpenAPI document: (url, httpx keywords)."""
    return {
        ("GET", "/api/params"): ("/api/params", {}),
        ("POST", "/api/simulate"): ("/api/simulate", {"json": QUICK}),
        ("GET", "/api/simulate/stream"): ("/api/simulate/stream", {"params": {"request": json.dumps(QUICK)}}),
        ("POST", "/api/simulate/stream"): ("/api/simulate/stream", {"json": QUICK}),
        ("POST", "/api/static/{curve}"): ("/api/static/flapper", {"json": {"n_points": 11}}),
        ("POST", "/api/linearize"): ("/api/linearize", {"json": {}}),
        ("POST", "/api/tune"): ("/api/tune", {"json": {"target": "80 deg"}}),
        ("GET", "/api/fmu"): ("/api/fmu", {}),
        ("POST", "/api/jobs"): ("/api/jobs", {"json": JOB}),
        ("GET", "/api/jobs"): ("/api/jobs", {}),
        ("GET", "/api/lessons"): ("/api/lessons", {}),
        ("GET", "/api/lessons/{lesson_id}"): ("/api/lessons/guided_demo", {}),
        ("POST", "/api/lessons"): ("/api/lessons", {"json": LESSON}),
        ("POST", "/api/presentations"): ("/api/presentations", {}),
        ("GET", "/api/jobs/{job_id}"): (f"/api/jobs/{job}", {}),
        ("GET", "/api/jobs/{job_id}/results"): (f"/api/jobs/{job}/results", {}),
        ("DELETE", "/api/jobs/{job_id}"): (f"/api/jobs/{job}", {}),
    }


def _operations(spec: dict[str, Any]) -> set[tuple[str, str]]:
    return {(m.upper(), p) for p, ops in spec["paths"].items() for m in ops}


def _login(c: httpx.Client, token: str = TOKEN) -> httpx.Response:
    return c.post("/api/login", json={"token": token})


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory):
    """The app with a token (and a high failure limit: this module sends many wrong tokens)."""
    tmp = tmp_path_factory.mktemp("auth")
    app = create_app(make_settings(tmp, api_token=TOKEN, max_auth_failures=100_000))
    with ThreadServer(app) as srv:
        yield srv, app


def test_every_route_but_liveness_refuses_bad_credentials(guarded) -> None:
    srv, app = guarded
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        job = c.post("/api/jobs", json=JOB, headers=GOOD).json()["id"]
        table = _requests(job)
        # every operation of the app's own document is here: a new route cannot slip past
        assert set(table) == _operations(app.openapi()) - OPEN
        refused = 0
        for (method, _), (url, kw) in table.items():
            for h in BAD:
                r = c.request(method, url, headers=h, **kw)
                assert r.status_code == 401, (method, url, h, r.status_code, r.text[:200])
                assert r.headers["www-authenticate"] == "Bearer"
                assert r.headers["content-type"].startswith("application/json")
                item = r.json()["detail"][0]
                assert item["loc"] == ["header", "authorization"] and item["type"] == "unauthorized"
                assert "Bearer" in item["msg"] and TOKEN not in r.text
                refused += 1
        print(f"\nauth: {len(table)} operations x {len(BAD)} bad credentials: {refused} answers 401")
        assert refused == len(table) * len(BAD)


def test_the_bearer_header_and_the_login_cookie_are_served(guarded) -> None:
    srv, _ = guarded
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        job = c.post("/api/jobs", json=JOB, headers=GOOD).json()["id"]
        for (method, _), (url, kw) in _requests(job).items():
            r = c.request(method, url, headers=GOOD, **kw)
            assert 200 <= r.status_code < 300, (method, url, r.status_code, r.text[:300])
    with httpx.Client(base_url=srv.url, timeout=60) as browser:
        assert _login(browser).status_code == 204
        assert COOKIE in browser.cookies
        job = browser.post("/api/jobs", json=JOB).json()["id"]
        for (method, _), (url, kw) in _requests(job).items():
            r = browser.request(method, url, **kw)  # the cookie only, no header
            assert 200 <= r.status_code < 300, (method, url, r.status_code, r.text[:300])


def test_health_shows_only_its_status_without_a_credential(guarded) -> None:
    srv, _ = guarded
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        r = c.get("/api/health")
        assert r.status_code == 200 and r.json() == {"status": "ok"}
        full = c.get("/api/health", headers=GOOD).json()
        assert full["status"] == "ok" and {"version", "jobs", "runs", "live_sessions"} <= set(full)
        assert c.get("/api/health", headers={"Authorization": "Bearer wrong"}).json() == {"status": "ok"}


def test_login_sets_a_strict_http_only_cookie_that_is_not_the_token(guarded) -> None:
    srv, _ = guarded
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        r = _login(c)
        assert r.status_code == 204 and not r.content
        cookie = r.headers["set-cookie"]
        attrs = {a.strip().split("=")[0].lower(): a.strip() for a in cookie.split(";")[1:]}
        assert "httponly" in attrs and attrs["samesite"].lower() == "samesite=strict"
        assert attrs["path"] == "Path=/" and "secure" not in attrs  # plain http here: no Secure
        value = c.cookies[COOKIE]
        assert TOKEN not in value and TOKEN not in str(r.headers)
        # a form body works too (no JavaScript needed)
        form = {"content": f"token={TOKEN}", "headers": {"content-type": "application/x-www-form-urlencoded"}}
        assert c.post("/api/login", **form).status_code == 204
        # wrong and missing tokens: JSON in the one shape
        r = c.post("/api/login", json={"token": "wrong"})
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        assert r.json()["detail"][0]["loc"] == ["body", "token"] and "wrong" not in r.text
        r = c.post("/api/login", json={})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "token"]
        # a forged cookie is refused; logout clears the real one
        forged = {"Cookie": f"{COOKIE}={'0' * 64}"}
        assert httpx.get(srv.url + "/api/params", headers=forged, timeout=60).status_code == 401
        r = c.post("/api/logout")
        assert (
            r.status_code == 204
            and COOKIE in r.headers["set-cookie"]
            and "Max-Age=0" in r.headers["set-cookie"]
        )
        assert COOKIE not in c.cookies
        assert c.get("/api/params").status_code == 401


def test_a_cookie_dies_with_the_process_that_issued_it(tmp_path: Path) -> None:
    cookies = []
    for _ in range(2):
        app = create_app(make_settings(tmp_path, api_token=TOKEN))
        with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
            for old in cookies:  # the last process's cookie, the same token: refused
                assert c.get("/api/params", headers={"Cookie": f"{COOKIE}={old}"}).status_code == 401
            _login(c)
            cookies.append(c.cookies[COOKIE])
            assert c.get("/api/params").status_code == 200
    assert cookies[0] != cookies[1]


def test_wrong_tokens_past_the_limit_are_429_even_with_the_right_one(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, api_token=TOKEN, max_auth_failures=3))
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        assert c.get("/api/params").status_code == 401  # no credential: not an attempt
        stale = {"Cookie": f"{COOKIE}=stale"}
        assert c.get("/api/params", headers=stale).status_code == 401  # nor a stale cookie
        assert _login(c, "wrong-1").status_code == 401
        # health answers anyone, but shows more to a token: a wrong one counts there too
        assert c.get("/api/health", headers={"Authorization": "Bearer wrong-2"}).json() == {"status": "ok"}
        assert _login(c, "wrong-3").status_code == 401
        for attempt in (lambda: _login(c), lambda: c.get("/api/params", headers=GOOD)):
            r = attempt()
            assert r.status_code == 429, r.text
            assert int(r.headers["retry-after"]) >= 1
            item = r.json()["detail"][0]
            assert item["type"] == "overloaded" and "wrong tokens" in item["msg"] and "3" in item["msg"]
        assert c.get("/api/health", headers=GOOD).json() == {"status": "ok"}  # liveness only
        with pytest.raises(InvalidStatus):  # nor a websocket
            connect(srv.url.replace("http", "ws") + "/api/live", additional_headers=GOOD, open_timeout=30)


@pytest.fixture(scope="module")
def scene_guarded(tmp_path_factory: pytest.TempPathFactory):
    """The app with its viser scene on (a free port) and a token."""
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("auth-scene"), job_workers=1, viser_port=0, api_token=TOKEN
    )
    app = create_app(settings)
    with ThreadServer(app) as srv:
        yield srv


SOCKETS = [
    ("/api/live", None),
    ("/dashboard/scene?session=abcdefgh1234", None),
    ("/viser?session=abcdefgh1234", [viser_subprotocol()]),
]


def _first(ws: Any, path: str) -> Any:
    """What a served socket answers first: a state, the scene channel's hello, viser's bytes."""
    msg = ws.recv(timeout=120)
    if path.startswith("/viser"):
        assert isinstance(msg, bytes) and len(msg) > 0
    else:
        assert json.loads(msg)["type"] in ("state", "hello"), msg
    return msg


@pytest.mark.parametrize(("path", "protos"), SOCKETS)
def test_websockets_refuse_a_handshake_without_a_credential(scene_guarded, path: str, protos: Any) -> None:
    base = scene_guarded.url.replace("http", "ws")
    for headers in [*BAD, {"Cookie": f"{COOKIE}=forged"}]:
        with pytest.raises(InvalidStatus) as info:
            connect(base + path, subprotocols=protos, additional_headers=headers, open_timeout=30)
        assert info.value.response.status_code == 403, (path, headers)


@pytest.mark.parametrize(("path", "protos"), SOCKETS)
def test_websockets_serve_the_login_cookie_and_the_bearer_header(
    scene_guarded, path: str, protos: Any
) -> None:
    with httpx.Client(base_url=scene_guarded.url, timeout=60) as c:
        assert _login(c).status_code == 204
        cookie = c.cookies[COOKIE]
    base = scene_guarded.url.replace("http", "ws")
    origin = scene_guarded.url  # as the page sends it
    for headers in ({"Cookie": f"{COOKIE}={cookie}"}, GOOD):
        with connect(base + path, subprotocols=protos, additional_headers=headers, origin=origin) as ws:  # type: ignore[arg-type]
            _first(ws, path)


def test_an_empty_token_is_a_start_up_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for empty in ("", "   ", "\t\n"):
        with pytest.raises(ValidationError, match="APU_SERVO_API_TOKEN is set but empty"):
            make_settings(tmp_path, api_token=empty)
        monkeypatch.setenv("APU_SERVO_API_TOKEN", empty)
        with pytest.raises(ValidationError, match="APU_SERVO_API_TOKEN is set but empty"):
            create_app()
    # `apu-servo serve`: one line on stderr, exit status 2, before anything listens
    env = {**os.environ, "APU_SERVO_API_TOKEN": " ", "APU_SERVO_DATA_DIR": str(tmp_path)}
    p = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--port", "1"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "APU_SERVO_API_TOKEN is set but empty" in lines[0], p.stderr
    assert "dashboard at" not in p.stdout


PACED = {"scenario": {**SC, "t_end": 1.0}, "output": {"n_points": 51}, "pace": 0.25, "chunk": 1}


def _streams_with_made_up_addresses(url: str, n: int) -> list[int]:
    """``n`` paced streams held open at once, each claiming another X-Forwarded-For: their statuses."""
    statuses = []
    with httpx.Client(base_url=url, timeout=60) as c, ExitStack() as held:
        for k in range(n):
            xff = {"X-Forwarded-For": f"203.0.113.{k + 1}"}
            r = held.enter_context(c.stream("POST", "/api/simulate/stream", json=PACED, headers=xff))
            statuses.append(r.status_code)
    return statuses


def test_forwarded_for_is_believed_only_from_configured_proxies(tmp_path: Path) -> None:
    kw: dict[str, Any] = {"max_streams_per_client": 2, "max_concurrent_runs": 8}
    with ThreadServer(create_app(make_settings(tmp_path, **kw))) as srv:
        statuses = _streams_with_made_up_addresses(srv.url, 8)
    print(f"\n8 streams, 8 made-up X-Forwarded-For, no proxy configured: {statuses}")
    assert statuses == [200, 200] + [429] * 6
    # with the loopback configured as a proxy, each forwarded address is a client of its own
    app = create_app(make_settings(tmp_path, forwarded_allow_ips=["127.0.0.1"], **kw))
    with ThreadServer(app) as srv:
        statuses = _streams_with_made_up_addresses(srv.url, 8)
    print(f"8 streams, 8 X-Forwarded-For, 127.0.0.1 a trusted proxy: {statuses}")
    assert statuses == [200] * 8


def test_the_openapi_document_declares_the_bearer_scheme(guarded) -> None:
    srv, app = guarded
    checked_in = json.loads((ROOT / "api_tests" / "openapi.json").read_text())
    for spec in (app.openapi(), httpx.get(srv.url + "/openapi.json", timeout=30).json(), checked_in):
        assert spec["components"]["securitySchemes"]["bearer"] == {
            "type": "http",
            "scheme": "bearer",
            "description": spec["components"]["securitySchemes"]["bearer"]["description"],
        }
        for p, ops in spec["paths"].items():
            for m, op in ops.items():
                expected = None if (m.upper(), p) in OPEN else [{"bearer": []}]
                assert op.get("security") == expected, (m, p)
        assert TOKEN not in json.dumps(spec)
