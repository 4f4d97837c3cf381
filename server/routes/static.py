"""POST /api/static/{curve}: the model's static characteristics."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from model.static import static_curve

from ..deps import LimiterDep
from ..schemas import ErrorOut, StaticOut, StaticRequest
from ..serialize import jsonable, series_csv, stamped
from ..validation import build_params

router = APIRouter(tags=["static"])

Curve = Literal["torque_motor", "flapper", "actuator", "chain", "n_family"]


@router.post(
    "/api/static/{curve}",
    response_model=StaticOut,
    responses={422: {"model": ErrorOut}, 200: {"content": {"text/csv": {}}}},
    summary="A static curve",
)
def static_route(
    curve: Curve,
    limiter: LimiterDep,
    req: StaticRequest | None = None,
    format: Literal["json", "csv"] = "json",
) -> Any:
    """``torque_motor`` (Eq. 1: baffle displacement and gap against current), ``flapper`` (static
    p2 against gap and current), ``actuator`` (holding pressure against opening), ``chain``
    (current -> gap -> p2 -> theta) or ``n_family`` (the paper's flapper curves for several n).
    Columns are SI; ``?format=csv`` gives a table."""
    req = req or StaticRequest()
    p = build_params(req.preset, req.params)
    with limiter.run():
        c = static_curve(curve, p, n=req.n_points)
    if format == "csv":
        return Response(series_csv(c.columns, c.units), media_type="text/csv")
    return JSONResponse(stamped(jsonable(c.to_dict())))
