"""POST /api/linearize: the linear model about an operating point, with Bode data and margins."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from fastapi import APIRouter
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from model.linearize import linearize
from model.params import range_text
from model.scenario import Controller
from model.units import UnitError, from_si, to_si

from ..deps import LimiterDep
from ..schemas import ErrorOut, LinearizeOut, LinearizeRequest
from ..serialize import jsonable
from ..validation import build_params, fail, raise_from

router = APIRouter(tags=["linearize"])


@router.post(
    "/api/linearize",
    response_model=LinearizeOut,
    responses={422: {"model": ErrorOut}},
    summary="Linearise about an opening",
)
def linearize_route(req: LinearizeRequest, limiter: LimiterDep) -> Any:
    """The whole system linearised about the static equilibrium at ``theta`` (input: coil
    current; outputs theta and p2): state space, poles, the slowest time constant, the static
    gain, the transfer function to theta, the paper's Eq. 8 valve coefficients, Bode data of both
    outputs and the margins of the angle loop with the controller's gains."""
    p = build_params(req.preset, req.params)
    try:
        theta = to_si(req.theta, "rad")
    except UnitError as exc:
        fail(
            ["body", "theta"],
            f"theta: {exc}; allowed range {range_text(0.0, p.theta_max, 'rad', 'deg')} (exclusive)",
            req.theta,
        )
    if not (math.isfinite(theta) and 0.0 < theta < p.theta_max):
        fail(
            ["body", "theta"],
            f"theta = {from_si(theta, 'rad', 'deg'):g} deg is outside the allowed range "
            f"{range_text(0.0, p.theta_max, 'rad', 'deg')} (exclusive: the piston must be free)",
            req.theta,
        )
    if req.w_min >= req.w_max:
        fail(
            ["body", "w_max"],
            f"w_max = {req.w_max:g} must exceed w_min = {req.w_min:g} rad/s",
            req.w_max,
        )
    ctrl = None
    if req.controller is not None:
        try:
            ctrl = Controller(**req.controller.model_dump(exclude_unset=True))
        except ValidationError as exc:
            raise_from(exc, ["body", "controller"], Controller)
    with limiter.run():
        lin = linearize(p, theta)
        w = np.logspace(np.log10(req.w_min), np.log10(req.w_max), req.n_w)
        out = lin.to_dict()
        poles = lin.poles()
        real = [-1.0 / z.real for z in poles if z.real < 0 and abs(z.imag) < 1e-9 * max(1.0, abs(z.real))]
        out["time_constant"] = max(real) if real else None
        try:
            out["dc_gain_theta"] = float(np.real(lin.freqresp("theta", np.array([1e-9]))[0]))
        except np.linalg.LinAlgError:
            out["dc_gain_theta"] = None
        out["bode"] = {name: lin.bode(name, w) for name in lin.outputs}
        out["margins"] = lin.margins(ctrl)
    return JSONResponse(jsonable(out))
