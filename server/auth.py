"""Who may talk to the server: the API token, the login cookie, the failed-attempt limit.

With ``APU_SERVO_API_TOKEN`` set, every route but liveness (``GET /api/health``) and the login
itself needs one of two credentials:

- ``Authorization: Bearer <token>`` (API clients; :data:`bearer`, so the OpenAPI document
  carries the ``bearer`` security scheme and every guarded route declares it), or
- the login cookie :data:`COOKIE`, set by ``POST /api/login`` (browsers: a page cannot put an
  Authorization header on a websocket, so the cookie carries the credential there).

The cookie's value is not the token: it is an HMAC-SHA256, keyed with a secret drawn at random
when the process starts, of the token. It proves that its holder once sent the token, shows
nothing of it, and stops working when the server restarts or the token changes. Every comparison
is of two SHA-256 digests with :func:`hmac.compare_digest` (constant time, equal lengths).

A client address that sent ``max_auth_failures`` wrong tokens in the last minute (a wrong
``Bearer`` header or a wrong login; a missing or stale cookie is no attempt) is refused with 429
(``Retry-After``) until the oldest of them is a minute old, whatever it sends: the token cannot be
found by trying. Without a token set, everything is open and nothing here is checked.

Websockets (the live session, the scene channel, the viser relay) call :func:`authenticated` before
the upgrade; a refusal closes before accepting, which uvicorn answers with 403.

A trainee holds a third, narrower credential: the follower cookie :data:`FOLLOW_COOKIE`, set by
``POST /api/presentations/{code}/join`` for a running presentation's join code. Its value is the
code and an HMAC (the same process secret) of the code and that presentation's own secret, so it
names one presentation and no other, and it is checked against the running presentations on every
request: it stops working when the presentation ends (and a later presentation that draws the same
code does not revive it). It admits only :data:`FOLLOWER_ROUTES`, the reads a follower's page
makes (the parameters, the lessons) and, of those, only the lessons and runs that the presenter's
states showed (:meth:`server.presenter.Presentation.note`; the run is checked by ``POST
/api/simulate`` itself, which needs the body), plus the page's own scene websockets. Anything else
is 403. A wrong or ended join code counts as a failed attempt, like a wrong token.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Annotated, Any
from urllib.parse import parse_qs

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.requests import HTTPConnection

from .presenter import Presentation, rooms_of
from .schemas import ErrorOut
from .settings import Settings
from .validation import Overloaded, error_item, fail

COOKIE = "apu_auth"
FOLLOW_COOKIE = "apu_follow"
WINDOW = 60.0  # s: the failed-attempt limit counts the failures of the last minute
MAX_TRACKED = 10_000  # client addresses with recent failures kept before the quiet ones are dropped
NEEDED = "a valid 'Authorization: Bearer <token>' header or the login cookie (POST /api/login) is needed"

# what the follower cookie admits (method, route path); the lesson must be one the presenter
# showed, and the run one its states showed (checked by the simulate route: see server.presenter)
FOLLOWER_ROUTES = frozenset(
    {
        ("GET", "/api/params"),
        ("GET", "/api/lessons"),
        ("GET", "/api/lessons/{lesson_id}"),
        ("POST", "/api/simulate"),
    }
)
FOLLOWER_SCOPE = (
    "GET /api/params, GET /api/lessons, the presenter's lessons (GET /api/lessons/{id}) and the "
    "presenter's runs (POST /api/simulate)"
)

# the answers every guarded route may give (its OpenAPI entry lists them)
RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorOut, "description": "No credential, or a wrong one (WWW-Authenticate: Bearer)."},
    403: {"model": ErrorOut, "description": "A follower's cookie (a join code), which does not admit this."},
    429: {"model": ErrorOut, "description": "Too many wrong tokens from this client; see Retry-After."},
}

bearer = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="The server's token (APU_SERVO_API_TOKEN); browsers log in with POST /api/login instead.",
)


def _bytes(value: str) -> bytes:
    # surrogatepass: a token from the environment may hold undecodable bytes (surrogateescape)
    return value.encode("utf-8", "surrogatepass")


def _digest(value: str) -> bytes:
    return hashlib.sha256(_bytes(value)).digest()


class Auth:
    """The token check of one app: the token, the process's cookie secret, the failure counts."""

    def __init__(self, settings: Settings) -> None:
        self.token = settings.api_token
        self.max_failures = settings.max_auth_failures
        self._secret = secrets.token_bytes(32)
        self._lock = threading.Lock()
        self._failures: dict[str, deque[float]] = {}

    @property
    def on(self) -> bool:
        return self.token is not None

    def cookie_value(self) -> str:
        """The login cookie's value: an HMAC of the token under this process's secret."""
        assert self.token is not None
        return hmac.new(self._secret, _bytes(self.token), hashlib.sha256).hexdigest()

    def token_ok(self, value: str) -> bool:
        return self.token is not None and hmac.compare_digest(_digest(value), _digest(self.token))

    def cookie_ok(self, value: str) -> bool:
        return self.token is not None and hmac.compare_digest(_digest(value), _digest(self.cookie_value()))

    def follow_value(self, room: Presentation) -> str:
        """The follower cookie of ``room``: its code and an HMAC of the code and the room's secret."""
        mac = hmac.new(self._secret, _bytes(f"follow:{room.code}:{room.token}"), hashlib.sha256)
        return f"{room.code}.{mac.hexdigest()}"

    def follow_ok(self, value: str, room: Presentation) -> bool:
        return hmac.compare_digest(_digest(value), _digest(self.follow_value(room)))

    def credentials_ok(self, authorization: str | None, cookie: str | None) -> bool:
        """A Bearer token or the login cookie, either one right (both are compared, always)."""
        scheme, _, value = (authorization or "").partition(" ")
        by_header = scheme.lower() == "bearer" and self.token_ok(value.strip())
        by_cookie = self.cookie_ok(cookie or "")
        return by_header or by_cookie

    # --- the failed-attempt limit ----------------------------------------------------------------

    def _recent(self, client: str, now: float) -> deque[float]:
        q = self._failures.setdefault(client, deque())
        while q and q[0] <= now - WINDOW:
            q.popleft()
        return q

    def check_not_locked(self, client: str) -> None:
        """Raise the 429 answer while ``client`` has ``max_failures`` failures in the window."""
        now = time.monotonic()
        with self._lock:
            q = self._recent(client, now)
            if len(q) >= self.max_failures:
                wait = max(1, int(q[0] + WINDOW - now) + 1)
                raise Overloaded(
                    f"{len(q)} wrong tokens or join codes from this client in the last {WINDOW:.0f} s "
                    f"(the server's limit is {self.max_failures}); retry in {wait} s",
                    status=429,
                    retry_after=wait,
                )
            if not q:
                self._failures.pop(client, None)

    def failed(self, client: str) -> None:
        now = time.monotonic()
        with self._lock:
            if len(self._failures) > MAX_TRACKED:  # many addresses: forget the ones gone quiet
                for key in [k for k, q in self._failures.items() if not q or q[-1] <= now - WINDOW]:
                    del self._failures[key]
            self._recent(client, now).append(now)


def get_auth(conn: HTTPConnection) -> Auth:
    return conn.app.state.auth


def client_of(conn: HTTPConnection) -> str:
    """The client's address, which the failed-attempt limit counts by."""
    return conn.client.host if conn.client else "?"


def follower_room(conn: HTTPConnection) -> Presentation | None:
    """The running presentation whose follower cookie ``conn`` carries, or None.

    A cookie of an ended presentation, or a forged one, is None: no attempt counts (like a stale
    login cookie, it is 256 bits that nobody guesses).
    """
    value = conn.cookies.get(FOLLOW_COOKIE)
    if not value:
        return None
    code = value.partition(".")[0]
    room = rooms_of(conn.app).get(code) if code else None
    return room if room is not None and get_auth(conn).follow_ok(value, room) else None


def check_code(conn: HTTPConnection, code: str) -> Presentation:
    """The running presentation of join ``code``, else a 403. With a token set, a wrong or ended
    code is a failed attempt (as a wrong token is), and a locked-out client is a 429."""
    auth = get_auth(conn)
    client = client_of(conn)
    if auth.on:
        auth.check_not_locked(client)
    room = rooms_of(conn.app).get(code)
    if room is None:
        if auth.on:
            auth.failed(client)
        raise forbidden(
            ["path", "code"],
            f"join code {code!r}: no presentation with this code is running (a wrong code, or the "
            "presentation ended)",
            code,
        )
    return room


def forbidden(loc: list[str | int], msg: str, input: Any = None) -> HTTPException:
    """The 403 answer, in the one error shape."""
    return HTTPException(403, [error_item(loc, msg, input, "forbidden")])


def unauthorized(loc: list[str | int] | None = None, msg: str = NEEDED) -> HTTPException:
    """The 401 answer, in the one error shape, with ``WWW-Authenticate: Bearer``."""
    item = error_item(loc or ["header", "authorization"], msg, None, "unauthorized")
    return HTTPException(401, [item], {"WWW-Authenticate": "Bearer"})


def _check(conn: HTTPConnection) -> bool:
    """A right credential; else a wrong Bearer token counts as a failed attempt of the client.

    Only a token sent counts: the token may be a word a person chose, while the cookie is 256
    random bits (a stale one, from before a restart, is no attack and must not lock the page out).
    """
    auth = get_auth(conn)
    client = client_of(conn)
    auth.check_not_locked(client)
    authorization = conn.headers.get("authorization")
    if auth.credentials_ok(authorization, conn.cookies.get(COOKIE)):
        return True
    if authorization and authorization.partition(" ")[0].lower() == "bearer":
        auth.failed(client)
    return False


def holds_credential(conn: HTTPConnection) -> bool:
    """The server's own credential (a Bearer token or the login cookie), not a follower's cookie;
    a wrong Bearer token counts, a locked client is a 429 (:func:`_check`)."""
    return _check(conn)


def require_auth(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """The dependency of every guarded route: 401 without a right credential, 429 when locked.

    A follower's cookie admits :data:`FOLLOWER_ROUTES` only (403 elsewhere); the route then finds
    the presentation in ``request.state.follower`` (the simulate route checks the run against it).
    """
    if not get_auth(request).on or _check(request):
        return
    room = follower_room(request)
    if room is None:
        if request.cookies.get(FOLLOW_COOKIE):
            raise unauthorized(
                ["cookie", FOLLOW_COOKIE],
                f"the join code's cookie admits no more: its presentation has ended; {NEEDED}",
            )
        raise unauthorized()
    route = getattr(request.scope.get("route"), "path", request.url.path)
    if (request.method, route) not in FOLLOWER_ROUTES:
        raise forbidden(
            ["cookie", FOLLOW_COOKIE],
            f"{request.method} {request.url.path}: the join code of presentation {room.code} admits only its "
            f"view ({FOLLOWER_SCOPE}); this needs the server's token",
        )
    lesson = request.path_params.get("lesson_id")
    if lesson is not None and lesson not in room.lessons:
        raise forbidden(
            ["path", "lesson_id"],
            f"lesson_id = {lesson!r} is not a lesson presentation {room.code} has shown; a follower "
            "loads only the presenter's lessons",
            lesson,
        )
    request.state.follower = room


def presenter_shows(
    request: Request, run: Callable[[], str], run_of: Callable[[dict[str, Any]], str | None]
) -> None:
    """For a follower (``request.state.follower``): 403 unless ``run()`` (the reference of the run
    asked for) is one of the presenter's recent runs; ``run_of(request_dict)`` gives a shown
    request's reference (None for one that does not validate). Nothing for any other client."""
    room: Presentation | None = getattr(request.state, "follower", None)
    if room is None:
        return
    if run() not in room.shown_runs(run_of):
        raise forbidden(
            ["body"],
            f"this run is not one that presentation {room.code} has shown: a follower's join code "
            "runs only the presenter's runs (the page state's run and kept runs)",
        )


def authenticated(conn: HTTPConnection, *, follower: bool = False) -> bool:
    """A right credential (cookie or Bearer header), or no token set; never raises.

    For the websockets (checked before the upgrade) and for health (which shows more with a
    credential, so it counts wrong tokens like any route: no oracle that escapes the limit). A
    locked-out client is not authenticated. With ``follower``, a running presentation's follower
    cookie is enough too (the page's own scene websockets: a view, no run of its own).
    """
    if not get_auth(conn).on:
        return True
    try:
        return _check(conn) or (follower and follower_room(conn) is not None)
    except Overloaded:
        return False


# --- POST /api/login, POST /api/logout ---------------------------------------------------------

router = APIRouter(tags=["auth"])

_LOGIN_BODY = {
    "required": True,
    "content": {
        media: {
            "schema": {
                "type": "object",
                "properties": {"token": {"type": "string", "description": "The server's API token."}},
                "required": ["token"],
            }
        }
        for media in ("application/json", "application/x-www-form-urlencoded")
    },
}


async def _sent_token(request: Request) -> str:
    """The ``token`` of a JSON or form body; a 422 at ``body.token`` when there is none."""
    raw = await request.body()
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    token: Any = None
    try:
        if kind == "application/x-www-form-urlencoded":
            token = next(iter(parse_qs(raw.decode("utf-8"), max_num_fields=10).get("token", [])), None)
        else:
            data = json.loads(raw) if raw else None
            token = data.get("token") if isinstance(data, dict) else None
    except (ValueError, UnicodeError):
        token = None
    if not isinstance(token, str) or not token.strip():
        fail(
            ["body", "token"],
            "token is missing: send {'token': '<the server's token>'} as JSON or a form field",
            None,
            "missing",
        )
    return token.strip()


@router.post(
    "/api/login",
    status_code=204,
    summary="Log in: exchange the token for the login cookie",
    openapi_extra={"requestBody": _LOGIN_BODY},
    responses={
        401: {"model": ErrorOut, "description": "Wrong token."},
        422: {"model": ErrorOut, "description": "No token in the body."},
        429: RESPONSES[429],
    },
)
async def login(request: Request) -> Response:
    """With the right token, sets the cookie ``apu_auth`` (HttpOnly, SameSite=Strict, Path=/,
    Secure over https) that every route and websocket accepts; the answer never shows the token.
    Without a token set on the server, it succeeds and sets no cookie."""
    auth = get_auth(request)
    token = await _sent_token(request)
    if not auth.on:
        return Response(status_code=204)
    client = client_of(request)
    auth.check_not_locked(client)
    if not auth.token_ok(token):
        auth.failed(client)
        raise unauthorized(["body", "token"], "token: the token sent is not the server's token")
    resp = Response(status_code=204)
    resp.set_cookie(
        COOKIE,
        auth.cookie_value(),
        httponly=True,
        samesite="strict",
        path="/",
        secure=request.url.scheme == "https",
    )
    return resp


@router.post("/api/logout", status_code=204, summary="Log out: clear the login cookie")
async def logout(request: Request) -> Response:
    """Clears the login cookie of this browser (other holders of the cookie keep theirs until the
    server restarts or the token changes)."""
    resp = Response(status_code=204)
    https = request.url.scheme == "https"
    resp.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=https)
    return resp
