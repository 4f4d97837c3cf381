"""The dashboard's routes without a browser: the page and its assets, the viser page and relay,
the Origin checks, and each page's scene session kept apart from the others."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from model import Scenario, ServoParams, simulate
from server.app import create_app
from server.dashboard import viser_subprotocol
from server.settings import Settings


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    settings = Settings(viser=True, viser_port=0, data_dir=tmp_path_factory.mktemp("data"), job_workers=1)
    with TestClient(create_app(settings)) as c:
        yield c


def _run_message(target: str) -> dict:
    r = simulate(ServoParams(), Scenario(kind="angle_step", target=target, t_end=1.0))
    series = {"t": r.t.tolist(), **{k: r[k].tolist() for k in ("theta", "p2", "y", "current", "F", "gap")}}
    return {"type": "run", "params": r.params.model_dump(), "series": series, "t": 0.0}


def test_page_and_assets(client):
    r = client.get("/")
    assert r.status_code == 200 and "/assets/app.js" in r.text
    for path in (
        "/assets/app.js",
        "/assets/app.css",
        "/assets/vendor/uplot/uPlot.iife.min.js",
        "/assets/vendor/uplot/LICENSE",
    ):
        assert client.get(path).status_code == 200, path
    # nothing outside frontend_assets/ is served
    for path in (
        "/assets/../pyproject.toml",
        "/assets/%2e%2e/pyproject.toml",
        "/assets/..%2fserver/app.py",
        "/assets/nope.js",
        "/assets/",
    ):
        assert client.get(path).status_code == 404, path


def test_viser_page_is_the_installed_client(client):
    import viser

    r = client.get("/viser/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    installed = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    assert r.content == installed


def test_relay_passes_the_subprotocol_and_frames(client):
    proto = viser_subprotocol()
    with client.websocket_connect("/viser?session=abcdefgh1234", subprotocols=[proto]) as ws:
        assert ws.accepted_subprotocol == proto
        first = ws.receive_bytes()  # viser's first messages (msgpack), relayed as binary frames
        assert len(first) > 0


def test_relay_refuses_other_origins(client):
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect(
            "/viser", subprotocols=[viser_subprotocol()], headers={"origin": "http://evil.example"}
        ) as ws,
    ):
        ws.receive_bytes()
    assert exc.value.code == 1008
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect(
            "/dashboard/scene?session=abcdefgh1234", headers={"origin": "http://evil.example"}
        ) as ws,
    ):
        ws.receive_json()
    assert exc.value.code == 1008


def test_scene_channel_needs_a_session_id(client):
    with client.websocket_connect("/dashboard/scene?session=x") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and "session id" in msg["detail"]


def test_each_page_has_its_own_scene(client):
    hub = client.app.state.scene_hub
    with (
        client.websocket_connect("/dashboard/scene?session=page-one-0001") as a,
        client.websocket_connect("/dashboard/scene?session=page-two-0002") as b,
    ):
        assert a.receive_json()["type"] == "hello"
        assert b.receive_json()["type"] == "hello"
        a.send_text(json.dumps(_run_message("80 deg")))
        b.send_text(json.dumps(_run_message("50 deg")))
        a.send_text(json.dumps({"type": "time", "t": 0.9}))
        b.send_text(json.dumps({"type": "time", "t": 0.9}))
        b.send_text(json.dumps({"type": "bogus"}))
        assert "unknown message type" in b.receive_json()["detail"]  # also: b's messages are all in
        sa, sb = hub.session("page-one-0001"), hub.session("page-two-0002")
        with sa.lock, sb.lock:
            fa, fb = sa.frame(), sb.frame()
        assert math.isclose(math.degrees(fa.theta), 80.0, abs_tol=2.0)
        assert math.isclose(math.degrees(fb.theta), 50.0, abs_tol=4.0)
        # a live state moves one page's scene only
        a.send_text(json.dumps({"type": "state", "t": 1.0, "theta": math.radians(30), "p2": 150e3}))
        a.send_text(json.dumps({"type": "bogus"}))
        a.receive_json()
        with sa.lock, sb.lock:
            assert math.isclose(math.degrees(sa.frame().theta), 30.0)
            assert math.isclose(math.degrees(sb.frame().theta), math.degrees(fb.theta))


def test_viser_off(tmp_path):
    settings = Settings(viser=False, data_dir=tmp_path, job_workers=1)
    with TestClient(create_app(settings)) as c:
        assert c.get("/viser/").status_code == 503
        assert c.get("/").status_code == 200
        with c.websocket_connect("/dashboard/scene?session=abcdefgh1234") as ws:
            assert "not running" in ws.receive_json()["detail"]
        with (
            pytest.raises(WebSocketDisconnect) as exc,
            c.websocket_connect("/viser", subprotocols=[viser_subprotocol()]) as ws,
        ):
            ws.receive_bytes()
        assert exc.value.code == 1011


def test_viser_refuses_a_moved_port(tmp_path):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        settings = Settings(viser=True, viser_port=port, data_dir=tmp_path, job_workers=1)
        with pytest.raises(RuntimeError, match="got"), TestClient(create_app(settings)):
            pass
