"""One router per resource."""

from . import health, jobs, linearize, live, params, simulate, static, tune

ROUTERS = [
    health.router,
    params.router,
    simulate.router,
    static.router,
    linearize.router,
    tune.router,
    jobs.router,
    live.router,
]
