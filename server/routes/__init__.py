"""One router per resource.

``OPEN`` answers without a credential (liveness and the login itself); every router of
``GUARDED`` needs the API token or the login cookie when one is set (:mod:`server.auth`), and so
does every websocket of ``SOCKETS``, which checks it itself before the upgrade
(:func:`server.auth.authenticated`: a dependency cannot refuse a handshake).
"""

from .. import auth
from . import fmu, health, jobs, lessons, linearize, live, params, presenter, simulate, static, tune

# presenter: its websocket room and its join route admit by the join code or the presenter's
# token (a trainee needs no server token; the join sets the follower cookie that server.auth
# admits to a follower page's reads); starting a presentation needs the server's credential
OPEN = [health.router, auth.router, presenter.router]
GUARDED = [
    params.router,
    simulate.router,
    static.router,
    linearize.router,
    tune.router,
    jobs.router,
    fmu.router,
    lessons.router,
]
SOCKETS = [live.router]
ROUTERS = [*OPEN, *GUARDED, *SOCKETS]
