"""Hardening, exposure: what the service shows to the network and to other sites' pages.

viser listens on 127.0.0.1 only; the websockets (the viser relay, the scene channel, the live
session) refuse a foreign Origin; CORS is off unless configured; the page's static files cannot
reach outside frontend_assets/; the Docker image runs as a non-root user; the repository holds no
secrets. The API token and the login cookie: test_hardening_auth.py.
"""

from __future__ import annotations

import re
import socket
import subprocess
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from server.app import create_app
from server.dashboard import ASSETS, viser_subprotocol
from server.settings import Settings

from .conftest import ROOT, ThreadServer, make_settings

pytestmark = pytest.mark.hardening


def _listening(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net shows them) of the sockets listening on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        p = Path(table)
        if not p.exists():
            continue
        for line in p.read_text().splitlines()[1:]:
            cols = line.split()
            addr, state = cols[1], cols[3]
            host, _, port_hex = addr.rpartition(":")
            if state == "0A" and int(port_hex, 16) == port:  # 0A: LISTEN
                out.add(host)
    return out


@pytest.fixture(scope="module")
def scene_server(tmp_path_factory: pytest.TempPathFactory):
    """The app with its viser scene on (a free port), served on loopback."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("exposure"), job_workers=1, viser_port=0)
    app = create_app(settings)
    with ThreadServer(app) as srv:
        yield srv, app


def test_defaults_listen_on_loopback_only() -> None:
    s = Settings()
    assert s.host == "127.0.0.1"
    assert s.cors_origins == [] and s.allowed_origins == [] and s.api_token is None
    assert s.forwarded_allow_ips == []  # X-Forwarded-For believed from no one


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_viser_listens_on_127_0_0_1_only(scene_server) -> None:
    srv, app = scene_server
    port = app.state.viser_port
    assert port
    hosts = _listening(port)
    assert hosts == {"0100007F"}, hosts  # 127.0.0.1, and no 0.0.0.0 or IPv6 socket
    assert _listening(srv.port) == {"0100007F"}


FOREIGN = [
    "http://evil.example",
    "null",
    "https://127.0.0.1.evil.example",
    "http://127.0.0.1:1",  # the right host, another port
    "file://",
]


@pytest.mark.parametrize("origin", FOREIGN)
def test_websockets_refuse_a_foreign_origin(scene_server, origin: str) -> None:
    srv, _app = scene_server
    base = srv.url.replace("http", "ws")
    for path, protos in (
        ("/viser", [viser_subprotocol()]),
        ("/dashboard/scene?session=abcdefgh1234", None),
        ("/api/live", None),
    ):
        with pytest.raises(InvalidStatus) as info:
            connect(base + path, origin=origin, subprotocols=protos, open_timeout=30)  # type: ignore[arg-type]
        assert info.value.response.status_code == 403, (path, origin)


@pytest.mark.parametrize("origin", FOREIGN)
def test_viser_s_own_port_refuses_a_foreign_origin(scene_server, origin: str) -> None:
    """A page of another site connecting to viser's port directly (bypassing the relay): 403."""
    _srv, app = scene_server
    url = f"ws://127.0.0.1:{app.state.viser_port}/"
    with pytest.raises(InvalidStatus) as info:
        connect(url, origin=origin, subprotocols=[viser_subprotocol()], open_timeout=30)  # type: ignore[arg-type,list-item]
    assert info.value.response.status_code == 403, origin
    # a rebound name with its Origin equal to its Host: refused too
    port = app.state.viser_port
    assert " 403 " in _upgrade(port, "/", f"evil.example:{port}", f"http://evil.example:{port}")


def test_viser_s_own_port_serves_the_relay_and_its_own_page(scene_server) -> None:
    """No Origin (the relay's upstream connection) and viser's own origin on loopback connect."""
    _srv, app = scene_server
    port = app.state.viser_port
    for origin in (None, f"http://127.0.0.1:{port}"):
        with connect(
            f"ws://127.0.0.1:{port}/", origin=origin, subprotocols=[viser_subprotocol()], open_timeout=30
        ) as ws:  # type: ignore[arg-type,list-item]
            assert len(ws.recv(timeout=30)) > 0
    assert httpx.get(f"http://127.0.0.1:{port}/", timeout=30).status_code == 200  # viser's page, as before


def test_the_viser_origin_patch_fits_the_installed_viser() -> None:
    """Fails loudly when viser changes: the patch (server/viser_origin.py) is written for one
    version and one call in viser's module; re-check both before moving the pin."""
    import inspect

    import viser
    import viser.infra._infra as infra

    from server.scene import VISER_VERSION
    from server.viser_origin import ViserChanged, guard, guarded

    assert viser.__version__ == VISER_VERSION, (
        f"viser {viser.__version__} is installed; server/viser_origin.py patches viser {VISER_VERSION}"
    )
    source = inspect.getsource(infra)
    assert "websockets.asyncio.server.serve(" in source and "process_request=" in source, (
        "viser no longer calls websockets.asyncio.server.serve(process_request=...): the Origin patch "
        "of its port would do nothing"
    )
    guard(Settings())
    assert guarded()
    real = viser.__version__
    try:
        viser.__version__ = "0.0.0"
        with pytest.raises(ViserChanged):
            guard(Settings())
    finally:
        viser.__version__ = real


def _upgrade(port: int, path: str, host: str, origin: str | None) -> str:
    """A websocket handshake on a raw socket with the Host and Origin given; the status line back."""
    lines = [
        f"GET {path} HTTP/1.1",
        f"Host: {host}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
        "Sec-WebSocket-Version: 13",
        *([f"Origin: {origin}"] if origin else []),
    ]
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        try:
            return sock.recv(4096).decode("latin-1").split("\r\n", 1)[0]
        except (ConnectionResetError, TimeoutError):
            return "refused"


@pytest.mark.parametrize("path", ["/api/live", "/viser", "/scene?session=abcdefgh12345678"])
def test_dns_rebinding_is_refused(scene_server, path: str) -> None:
    """A rebound name (evil.example resolving to 127.0.0.1) with Origin == Host: not 101."""
    srv, _ = scene_server
    evil = f"evil.example:{srv.port}"
    assert " 101 " not in _upgrade(srv.port, path, evil, f"http://{evil}")
    # and over HTTP: the job route does not take a job for a foreign Host
    r = httpx.post(f"{srv.url}/api/jobs", json={"kind": "cases", "cases": [{}]}, headers={"Host": evil})
    assert r.status_code == 400


@pytest.mark.parametrize(
    "origin", ["ftp://127.0.0.1:{port}", "null", "127.0.0.1:{port}", "http://evil.example"]
)
def test_live_refuses_an_origin_of_another_scheme_or_host(scene_server, origin: str) -> None:
    srv, _ = scene_server
    status = _upgrade(srv.port, "/api/live", f"127.0.0.1:{srv.port}", origin.format(port=srv.port))
    assert " 101 " not in status, status


def test_websockets_accept_the_servers_own_origin(scene_server) -> None:
    srv, _app = scene_server
    base = srv.url.replace("http", "ws")
    with connect(
        base + "/viser?session=abcdefgh1234", origin=srv.url, subprotocols=[viser_subprotocol()]
    ) as ws:  # type: ignore[list-item]
        assert ws.subprotocol == viser_subprotocol()
        assert len(ws.recv(timeout=30)) > 0
    with connect(base + "/api/live", origin=srv.url) as ws:
        assert b'"state"' in ws.recv(timeout=30).encode()


def test_an_allowed_origin_is_configurable(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, allowed_origins=["https://dash.example"]))
    with ThreadServer(app) as srv:
        url = srv.url.replace("http", "ws") + "/api/live"
        with connect(url, origin="https://dash.example") as ws:  # type: ignore[arg-type]
            assert ws.recv(timeout=30)
        with pytest.raises(InvalidStatus):
            connect(url, origin="https://other.example")  # type: ignore[arg-type]


def test_cors_off_by_default_and_configurable(tmp_path: Path) -> None:
    pre = {"Origin": "https://dash.example", "Access-Control-Request-Method": "POST"}
    with ThreadServer(create_app(make_settings(tmp_path))) as srv, httpx.Client(base_url=srv.url) as c:
        r = c.options("/api/simulate", headers=pre)
        assert "access-control-allow-origin" not in r.headers and r.status_code >= 400
        r = c.get("/api/health", headers={"Origin": "https://dash.example"})
        assert "access-control-allow-origin" not in r.headers
    app = create_app(make_settings(tmp_path, cors_origins=["https://dash.example"]))
    with ThreadServer(app) as srv, httpx.Client(base_url=srv.url) as c:
        r = c.options("/api/simulate", headers=pre)
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "https://dash.example"
        r = c.options("/api/simulate", headers={**pre, "Origin": "https://other.example"})
        assert "access-control-allow-origin" not in r.headers
        r = c.get("/api/health", headers={"Origin": "https://other.example"})
        assert "access-control-allow-origin" not in r.headers


TRAVERSALS = [
    "../server/app.py",
    "..%2fserver%2fapp.py",
    "%2e%2e/server/app.py",
    "%2e%2e%2fserver%2fapp.py",
    "%252e%252e%252fserver%252fapp.py",
    "..%5cserver%5capp.py",
    "....//server/app.py",
    "vendor/../../server/app.py",
    "vendor/%2e%2e/%2e%2e/server/app.py",
    "%2fetc%2fpasswd",
    "/etc/passwd",
    "//etc/passwd",
    "..%00/server/app.py",
    "app.js%00.png",
    "..",
    ".",
    "",
    "vendor",
    "%c0%ae%c0%ae/server/app.py",
]


@pytest.fixture(scope="module")
def page_server(tmp_path_factory: pytest.TempPathFactory):
    with ThreadServer(create_app(make_settings(tmp_path_factory.mktemp("static")))) as srv:
        yield srv


@pytest.mark.parametrize("path", TRAVERSALS)
def test_static_files_cannot_escape_frontend_assets(page_server: ThreadServer, path: str) -> None:
    secret = (ROOT / "server" / "app.py").read_bytes()
    passwd = Path("/etc/passwd").read_bytes() if Path("/etc/passwd").exists() else b"\x00never"
    # percent-encodings reach the server as written (literal dot segments: see the raw test below)
    with httpx.Client(base_url=page_server.url) as c:
        r = c.get("/assets/" + path)
    # 307: "/assets/." normalised to "/assets/", redirected to "/assets" (no body), never a file
    # (and "/assets/.." normalised by the client to "/" is the page itself)
    page = r.url.path == "/" and r.content == (ASSETS / "index.html").read_bytes()
    assert r.status_code in (307, 400, 404, 405) or page, (path, r.status_code)
    assert secret[:200] not in r.content and passwd[:40] not in r.content


def test_raw_traversal_on_the_socket(page_server: ThreadServer) -> None:
    """Dot segments sent as they are (no client normalising them)."""
    import socket

    secret = (ROOT / "server" / "app.py").read_bytes()[:200]
    for target in (
        "/assets/../server/app.py",
        "/assets/../../etc/passwd",
        "/assets/..\\server\\app.py",
        "/../server/app.py",
        "/assets/%2e%2e/server/app.py",
    ):
        with socket.create_connection(("127.0.0.1", page_server.port), timeout=30) as s:
            s.sendall(f"GET {target} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
            data = b""
            while chunk := s.recv(65536):
                data += chunk
        status = int(data.split(b" ", 2)[1])
        assert status in (400, 404), (target, data[:200])
        assert secret not in data and b"root:" not in data


def test_the_page_files_are_served(page_server: ThreadServer) -> None:
    with httpx.Client(base_url=page_server.url) as c:
        for f in ("js/main.js", "app.css"):
            r = c.get(f"/assets/{f}")
            assert r.status_code == 200 and r.content == (ASSETS / f).read_bytes()


def test_dockerfile_runs_as_non_root() -> None:
    text = (ROOT / "Dockerfile").read_text()
    stages = re.split(r"(?im)^FROM\s", text)
    final = stages[-1]
    users = re.findall(r"(?im)^USER\s+(\S+)", final)
    assert users, "the final stage sets no USER"
    user = users[-1].split(":")[0]
    assert user not in ("root", "0"), user
    # nginx on all interfaces inside the container, the app and viser on 127.0.0.1 behind it
    assert "APU_SERVO_VISER_HOST" not in text
    assert "APU_SERVO_HOST=127.0.0.1" in text and "docker/entrypoint.sh" in text


def test_the_image_s_reverse_proxy_carries_the_connection_limits() -> None:
    """docker/nginx.conf holds the settings' figures (the app's defaults) at the network edge."""
    conf = (ROOT / "docker" / "nginx.conf").read_text()
    s = Settings()
    assert f"client_header_timeout {s.header_timeout:g}s;" in conf
    assert f"client_body_timeout {s.body_timeout:g}s;" in conf
    assert f"client_max_body_size {s.max_body_bytes // 1_000_000}m;" in conf
    assert "large_client_header_buffers 4 8k;" in conf and s.max_header_bytes == 4 * 8 * 1024
    assert "server 127.0.0.1:8001;" in conf and "listen 8000" in conf
    assert "proxy_set_header Host $http_host;" in conf  # the app's Host allowlist sees the client's Host


SECRET_PATTERNS = {
    "private key": re.compile(rb"-----BEGIN (?:RSA |EC |OPENSSH |DSA |ENCRYPTED )?PRIVATE KEY-----"),
    "AWS access key": re.compile(rb"AKIA[0-9A-Z]{16}"),
    "GitHub token": re.compile(rb"gh[pousr]_[A-Za-z0-9]{30,}"),
    "Slack token": re.compile(rb"xox[abprs]-[A-Za-z0-9-]{10,}"),
    "OpenAI-style key": re.compile(rb"sk-[A-Za-z0-9]{32,}"),
    "Google API key": re.compile(rb"AIza[0-9A-Za-z_-]{35}"),
    "password assignment": re.compile(rb"(?i)(?:password|passwd|secret_key)\s*[:=]\s*['\"][^'\"\s]{6,}['\"]"),
}


def test_no_secrets_in_the_repository() -> None:
    try:
        files = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=30
        ).stdout.split(b"\0")
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout")
    found = []
    names = [f.decode() for f in files if f]
    for name in names:
        base = Path(name).name
        if base in (".env", "id_rsa", "id_ed25519", ".netrc", ".pypirc") or base.endswith(
            (".pem", ".key", ".p12")
        ):
            found.append(f"{name}: a credentials file")
        path = ROOT / name
        if not path.is_file() or path.stat().st_size > 5_000_000:
            continue
        data = path.read_bytes()
        for what, pat in SECRET_PATTERNS.items():
            if pat.search(data):
                found.append(f"{name}: {what}")
    assert not found, found
    assert len(names) > 50  # the scan saw the repository
