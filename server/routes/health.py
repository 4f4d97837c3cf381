"""GET /api/health: liveness and versions."""

from __future__ import annotations

import contextlib
import platform
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter, Request

from .. import warmup
from ..auth import authenticated
from ..schemas import Health

router = APIRouter(tags=["health"])


@lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("apu-servo", "numpy", "scipy", "pydantic", "fastapi", "uvicorn", "viser"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out


@router.get(
    "/api/health",
    response_model=Health,
    response_model_exclude_none=True,
    summary="Liveness and versions",
)
async def health(request: Request) -> Health:
    """Answers at once (it runs on the event loop and does no work), so it also shows that the
    loop is not blocked by simulations or jobs. It needs no credential; with a token set, a
    request without one sees only ``status`` (a liveness probe needs no more)."""
    runner = getattr(request.app.state, "jobs", None)
    problem = runner.status() if runner is not None else None
    if not authenticated(request):
        return Health(status="degraded" if problem else "ok")
    counts = runner.counts() if runner is not None else {}
    v = _versions()
    return Health(
        status="degraded" if problem else "ok",
        problems=[f"jobs: {problem}"] if problem else [],
        version=v.get("apu-servo", "0"),
        versions=v,
        jobs=counts,
        dask=bool(request.app.state.settings.dask_scheduler),
        live_sessions=request.app.state.limiter.live.active(),
        runs=request.app.state.limiter.active,
        solver_path=warmup.solver_path(),
    )
