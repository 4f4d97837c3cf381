"""One router per resource."""

from . import fmu, health, jobs, linearize, live, params, simulate, static

ROUTERS = [
    health.router,
    params.router,
    simulate.router,
    static.router,
    linearize.router,
    jobs.router,
    fmu.router,
    live.router,
]
