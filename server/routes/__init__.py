"""One router per resource.

``OPEN`` answers without a credential (liveness and the login itself); every router of
``GUARDED`` needs the API token or the login cookie when one is set (:mod:`server.auth`), and so
does every websocket of ``SOCKETS``, which checks it itself before the upgrade
(:func:`server.auth.authenticated`: a dependency cannot refuse a handshake).
"""

from .. import auth
from . import fmu, health, jobs, lessons, linearize, live, params, presenter, simulate, static, tune

# presenter: its websocket room admits by the join code or the presenter's token (a trainee
# needs no server token); starting a presentation needs the server's credential (require_auth)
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
