"""POST /api/tune: PD or PID gains that meet a spec at a setpoint, verified on the nonlinear step."""

from __future__ import annotations

import math
from typing import Any, Literal

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from model import ModelError
from model.params import range_text
from model.scenario import Controller
from model.tune import parse_spec, reachable_setpoints, schedule, tune, verify
from model.units import UnitError, from_si, to_si

from ..deps import LimiterDep, SettingsDep
from ..schemas import ControllerIn, ErrorOut, Number, ParamsIn, PresetName, ScenarioIn
from ..serialize import jsonable, stamped
from ..validation import build_params, build_scenario, fail, raise_from

router = APIRouter(tags=["tune"])

SCHEDULE_MAX = 8  # setpoints of a schedule in one synchronous request (each a few seconds of tuning)


class TuneSpecIn(BaseModel):
    """What the tuned loop must meet; unset items keep the defaults (45 deg, 1 s, 5 %)."""

    model_config = ConfigDict(extra="forbid")
    phase_margin: Number | None = Field(None, description="Least phase margin (rad or '45 deg').")
    settling: Number | None = Field(None, description="Longest 2 % settling time of the step (s).")
    overshoot: Number | None = Field(None, description="Largest overshoot (a fraction, or '5 %').")


class TuneRequest(BaseModel):
    """The operating point, the spec, and the controller to compare against (the 'before')."""

    model_config = ConfigDict(extra="forbid")
    preset: PresetName = "paper"
    params: ParamsIn = Field(default_factory=ParamsIn)
    target: Number = Field("80 deg", description="The setpoint to tune at (rad or '80 deg').")
    spec: TuneSpecIn = Field(default_factory=TuneSpecIn)
    form: Literal["pd", "pid"] = "pd"
    controller: ControllerIn | None = Field(
        None, description="The gains in use, for the 'before' step (default: the model's controller)."
    )
    scenario: ScenarioIn = Field(
        default_factory=ScenarioIn,
        description="The verifying step's other settings (t_end, start, solver); kind and target "
        "are angle_step and the target.",
    )
    schedule: int | None = Field(
        None, ge=2, le=SCHEDULE_MAX, description="Also a gain schedule over this many setpoints."
    )


class TuneOut(BaseModel):
    format_version: int
    model_version: int
    target: float
    form: str
    spec: dict[str, float]
    gains: dict[str, float] | None = Field(description="kp (A/rad), ki (A/(rad s)), kd (A s/rad).")
    meets_spec: bool
    misses: list[str]
    margins: dict[str, Any] | None
    verification: dict[str, Any] | None
    reason: str | None
    steps: dict[str, Any] = Field(
        description="The step before (the given gains) and after: t, theta, current."
    )
    schedule: list[dict[str, Any]] | None = None


def _target(req: TuneRequest, theta_max: float) -> float:
    allowed = f"{range_text(0.0, theta_max, 'rad', 'deg')} (exclusive: the piston must be free)"
    try:
        th = to_si(req.target, "rad")
    except UnitError as exc:
        fail(["body", "target"], f"target: {exc}; allowed range {allowed}", req.target)
    if not (math.isfinite(th) and 0.0 < th < theta_max):
        fail(
            ["body", "target"],
            f"target = {from_si(th, 'rad', 'deg'):g} deg is outside the allowed range {allowed}",
            req.target,
        )
    return th


def _step(v: dict[str, Any]) -> dict[str, Any]:
    r = v["result"]
    return {
        "t": r.t,
        "theta": r.series["theta"],
        "current": r.series["current"],
        "metrics": v["metrics"],
        "saturation_chatter": v["saturation_chatter"],
    }


@router.post(
    "/api/tune",
    response_model=TuneOut,
    responses={422: {"model": ErrorOut}},
    summary="Tune the controller at a setpoint",
)
def tune_route(req: TuneRequest, limiter: LimiterDep, settings: SettingsDep) -> Any:
    """PD (or PID) gains from the whole-system linearisation at ``target`` that meet the spec,
    Nyquist-checked around the unstable open-loop pole and verified on the nonlinear closed-loop
    step (it must settle, with no limit cycle and no saturation chatter); the achieved margins;
    the step before (the given gains) and after; with ``schedule``, a table of gains against the
    setpoint over the reachable range. Takes seconds (a schedule a few per setpoint)."""
    p = build_params(req.preset, req.params)
    target = _target(req, p.theta_max)
    try:
        spec = parse_spec(req.spec.model_dump(exclude_none=True))
    except ValueError as exc:
        raise_from(exc, ["body", "spec"])
    scen = ScenarioIn(
        **{**req.scenario.model_dump(exclude_unset=True), "kind": "angle_step", "target": target}
    )
    sc = build_scenario(scen, settings)
    before_c = Controller()
    if req.controller is not None:
        try:
            before_c = Controller(**req.controller.model_dump(exclude_unset=True))
        except ValidationError as exc:
            raise_from(exc, ["body", "controller"], Controller)
    with limiter.run():
        try:
            out = tune(p, target, spec, form=req.form, scenario=sc)
        except ModelError as exc:
            fail(["body", "target"], str(exc), req.target, "model_error")
        steps: dict[str, Any] = {"before": _step(verify(p, sc, before_c, spec))}
        if out["gains"] is not None:
            steps["after"] = _step(verify(p, sc, Controller(**out["gains"]), spec))
        out["steps"] = steps
        out["schedule"] = None
        if req.schedule:
            out["schedule"] = schedule(
                p, reachable_setpoints(p, req.schedule), spec, form=req.form, scenario=sc
            )
    return JSONResponse(stamped(jsonable(out)))
