"""GET /api/fmu: the model as an FMI 2.0 co-simulation FMU, the same options as ``apu-servo fmu``."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import ValidationError

from model import Scenario, ServoParams

from ..deps import LimiterDep
from ..fmu import fmu_bytes
from ..schemas import ErrorOut, PresetName
from ..validation import fail, raise_from

router = APIRouter(tags=["fmu"])


def _overrides(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for j, item in enumerate(items):
        name, eq, value = item.partition("=")
        if not eq:
            fail(["query", "set", j], f"set = {item!r}: expected NAME=VALUE, e.g. set=d1=0.75mm", item)
        if name.strip() not in ServoParams.model_fields:
            fail(["query", "set", j], f"set {name.strip()!r} is not a parameter (see GET /api/params)", item)
        out[name.strip()] = value.strip()
    return out


@router.get(
    "/api/fmu",
    responses={200: {"content": {"application/octet-stream": {}}}, 422: {"model": ErrorOut}},
    summary="Download the model as an FMI 2.0 co-simulation FMU",
    response_class=Response,
)
def fmu_route(
    limiter: LimiterDep,
    preset: PresetName = "paper",
    set: Annotated[list[str], Query(description="Parameter overrides NAME=VALUE (SI or with a unit).")] = [],  # noqa: B006
    current: Annotated[
        str | None, Query(description="Start value of the current input, e.g. '30 mA'.")
    ] = None,
) -> Response:
    """The FMU (inputs ``current`` and ``p1``; outputs ``p2``, ``y``, ``theta``, ``F``; the main
    physical parameters) built with ``preset`` and the overrides; the target runs it in a Python
    with ``apu-servo`` installed (docs/tools.md)."""
    try:
        params = ServoParams.preset(preset, **_overrides(set))
    except ValidationError as exc:
        raise_from(exc, ["query", "set"], ServoParams)
    try:
        i0 = Scenario(kind="current_step", current=current or 0.0).current or 0.0
    except ValidationError as exc:
        raise_from(exc, ["query"])
    with limiter.run():
        data = fmu_bytes(params, float(i0))
    return Response(
        data,
        media_type="application/octet-stream",
        headers={"Content-Disposition": 'attachment; filename="apu_servo.fmu"'},
    )
