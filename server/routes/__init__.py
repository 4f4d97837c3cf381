"""One router per resource."""

from . import health, jobs, lessons, linearize, live, params, presenter, simulate, static

ROUTERS = [
    health.router,
    params.router,
    simulate.router,
    static.router,
    linearize.router,
    jobs.router,
    live.router,
    lessons.router,
    presenter.router,
]
