"""The dashboard's routes without a browser: the page and its assets, the viser page and relay,
the Origin checks, each page's scene session kept apart from the others, the scene fed by the
server (runs by reference from the run cache, live states pushed by the live session), and the one
read of viser's private state."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from model import Scenario, ServoParams, simulate
from server.app import create_app
from server.dashboard import MAX_SCENE_MESSAGE, viser_subprotocol
from server.scene import VISER_VERSION, RunCache, connection_path
from server.settings import Settings


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    settings = Settings(viser=True, viser_port=0, data_dir=tmp_path_factory.mktemp("data"), job_workers=1)
    with TestClient(create_app(settings)) as c:
        yield c


def _run_message(client, target: str) -> dict:
    """Run on the server; the page's message is the run's reference, never its series."""
    body = {"scenario": {"kind": "angle_step", "target": target, "t_end": 1.0}, "output": {"n_points": 201}}
    res = client.post("/api/simulate", json=body).json()
    assert isinstance(res["run"], str) and res["run"]
    msg = {"type": "show", "run": res["run"], "t": 0.0}
    assert len(json.dumps(msg)) < 200
    return msg


def test_page_and_assets(client):
    r = client.get("/")
    assert r.status_code == 200 and '<script type="module" src="/assets/js/main.js">' in r.text
    for path in (
        "/assets/js/main.js",
        "/assets/js/state.js",
        "/assets/js/scene.js",
        "/assets/app.css",
        "/assets/vendor/uplot/uPlot.iife.min.js",
        "/assets/vendor/uplot/LICENSE",
    ):
        assert client.get(path).status_code == 200, path
    assert "javascript" in client.get("/assets/js/main.js").headers["content-type"]  # a module script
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
        a.send_text(json.dumps(_run_message(client, "80 deg")))
        b.send_text(json.dumps(_run_message(client, "50 deg")))
        a.send_text(json.dumps({"type": "time", "t": 0.9}))
        b.send_text(json.dumps({"type": "time", "t": 0.9}))
        b.send_text(json.dumps({"type": "bogus"}))
        assert "unknown message type" in b.receive_json()["detail"]  # also: b's messages are all in
        sa, sb = hub.session("page-one-0001"), hub.session("page-two-0002")
        with sa.lock, sb.lock:
            fa, fb = sa.frame(), sb.frame()
        assert math.isclose(math.degrees(fa.theta), 80.0, abs_tol=2.0)
        assert math.isclose(math.degrees(fb.theta), 50.0, abs_tol=4.0)
        # a live state (pushed by the server's live session) moves one page's scene only
        sa.live_state({"t": 1.0, "theta": math.radians(30), "p2": 150e3})
        with sa.lock, sb.lock:
            assert math.isclose(math.degrees(sa.frame().theta), 30.0)
            assert math.isclose(math.degrees(sb.frame().theta), math.degrees(fb.theta))


def test_scene_channel_carries_no_series(client):
    """The channel takes a reference and a time; a run's series (the old protocol) is refused."""
    r = simulate(ServoParams(), Scenario(kind="angle_step", target="80 deg", t_end=1.0))
    series = {"t": r.t.tolist(), "theta": r["theta"].tolist()}
    with client.websocket_connect("/dashboard/scene?session=no-series-0001") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_text(json.dumps({"type": "run", "params": r.params.model_dump(), "series": series}))
        msg = ws.receive_json()
        assert msg["type"] == "error" and "too large" in msg["detail"]
        ws.send_text(json.dumps({"type": "run", "series": {"t": [0.0, 1.0]}}))
        assert "unknown message type" in ws.receive_json()["detail"]
    assert MAX_SCENE_MESSAGE <= 4096


def test_unknown_run_reference_is_a_typed_error(client):
    with client.websocket_connect("/dashboard/scene?session=stale-ref-0001") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_text(json.dumps({"type": "show", "run": "0" * 32, "t": 0.0}))
        msg = ws.receive_json()
        assert msg == {"type": "error", "code": "run_not_cached", "run": "0" * 32, "detail": msg["detail"]}


def test_the_stream_returns_a_run_reference(client):
    body = {"scenario": {"kind": "angle_step", "target": "60 deg", "t_end": 0.5}, "output": {"n_points": 51}}
    text = client.post("/api/simulate/stream", json=body).text
    tail = next(line for line in text.splitlines() if line.startswith("data:") and '"metrics"' in line)
    ref = json.loads(tail[len("data:") :])["run"]
    assert client.app.state.run_cache.get(ref) is not None
    assert client.post("/api/simulate", json=body).json()["run"] == ref  # keyed by params and scenario


def test_run_cache_is_bounded_in_count_and_bytes():
    runs = [
        simulate(ServoParams(), Scenario(kind="angle_step", target=f"{a} deg", t_end=0.5))
        for a in (50, 60, 70)
    ]
    cache = RunCache(max_runs=2)
    keys = [cache.put(r) for r in runs]
    assert len(set(keys)) == 3 and len(cache) == 2
    assert cache.get(keys[0]) is None and cache.get(keys[2]) is not None
    one = cache.get(keys[2]).nbytes
    small = RunCache(max_runs=10, max_bytes=int(1.5 * one))
    for r in runs:
        small.put(r)
    assert len(small) == 1 and small.nbytes <= 1.5 * one
    # the most recently read is kept: LRU
    lru = RunCache(max_runs=2)
    a, b = lru.put(runs[0]), lru.put(runs[1])
    lru.get(a)
    lru.put(runs[2])
    assert lru.get(a) is not None and lru.get(b) is None


def test_live_session_feeds_its_pages_scene(tmp_path):
    """``WS /api/live?scene=<id>`` pushes its states to that page's scene; the page forwards none."""
    from websockets.sync.client import connect

    from api_tests.conftest import ThreadServer

    settings = Settings(viser=True, viser_port=0, data_dir=tmp_path, job_workers=1)
    with ThreadServer(create_app(settings)) as srv:
        hub = srv.server.config.app.state.scene_hub
        ws_url = srv.url.replace("http", "ws")
        with connect(ws_url + "/dashboard/scene?session=live-feed-0001") as page:
            assert json.loads(page.recv(timeout=10))["type"] == "hello"
            s = hub.existing("live-feed-0001")
            with connect(ws_url + "/api/live?scene=live-feed-0001") as live:
                live.send(json.dumps({"type": "setpoint", "value": "60 deg"}))
                for _ in range(20):
                    json.loads(live.recv(timeout=10))
                with s.lock:
                    assert s.live is not None and s.live.t > 0
            deadline = time.monotonic() + 10
            while True:  # the live session ended: the scene goes back to the page's run
                with s.lock:
                    if s.live is None:
                        break
                assert time.monotonic() < deadline, "the live frame stayed after the session ended"
                time.sleep(0.05)


def test_viser_private_attribute_is_still_there(client):
    """The scene reads each viser client's connection path from viser's private state (viser has no
    public API for it). This fails, naming what changed, when viser moves it."""
    import viser

    server = client.app.state.scene_hub.server
    assert hasattr(server, "_websock_server") and hasattr(server._websock_server, "_live_connections"), (
        f"viser {viser.__version__} no longer has ViserServer._websock_server._live_connections "
        f"(server/scene.py's connection_path was written for viser {VISER_VERSION}); find the client's "
        "request path another way"
    )
    proto = viser_subprotocol()
    with client.websocket_connect("/viser?session=private-attr-01", subprotocols=[proto]) as ws:
        ws.receive_bytes()
        paths = [connection_path(server, cid) for cid in list(server._websock_server._live_connections)]
        assert any(p and "session=private-attr-01" in p for p in paths), (
            f"viser {viser.__version__}: a connection's request.path no longer carries its query "
            f"(written for viser {VISER_VERSION}): {paths}"
        )
    if viser.__version__ != VISER_VERSION:
        pytest.fail(
            f"viser is {viser.__version__}, server/scene.py's connection_path was written for "
            f"{VISER_VERSION}: check its private read and update VISER_VERSION"
        )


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
