"""From requests to model objects, with errors in FastAPI's shape and the server's limits.

Every client mistake becomes a :class:`fastapi.exceptions.RequestValidationError` whose items are
``{"loc", "msg", "type", "input", "ctx"}``; ``msg`` names the field, the value and the allowed
range (the model's own messages already do; pydantic's generic ones are completed here). The
handlers in :func:`install_handlers` turn them, and :class:`model.ModelError`, into 422s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NoReturn

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ValidationError

from model import ModelError, Scenario, ServoParams
from model.params import field_meta, range_text
from model.results import SERIES

from .serialize import jsonable
from .settings import Settings

Loc = Sequence[str | int]


class Overloaded(Exception):
    """More work than the server's limits allow: answered with 503 (or 429 per client)."""

    def __init__(self, msg: str, status: int = 503, retry_after: int = 1) -> None:
        super().__init__(msg)
        self.status, self.retry_after = status, retry_after


class StreamOver(Exception):
    """A reconnecting EventSource whose stream had ended: 204 tells it to stop."""


def _range_ctx(model: type[BaseModel] | None, field: str) -> dict[str, Any]:
    if model is None or field not in model.model_fields:
        return {}
    meta = field_meta(model, field)
    keys = ("unit", "display_unit", "minimum", "maximum", "display_range")
    return {k: meta[k] for k in keys if k in meta}


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def error_item(
    loc: Loc,
    msg: str,
    input: Any = None,
    type: str = "value_error",
    ctx: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One error item in FastAPI's shape, JSON-safe (NaN and infinities become null)."""
    return {
        "loc": list(loc),
        "msg": msg,
        "type": type,
        "input": _safe(input),
        "ctx": _safe(ctx or {}),
    }


def _safe(v: Any) -> Any:
    if isinstance(v, BaseException):
        return str(v)
    if isinstance(v, dict):
        return {str(k): _safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")[:200]
    try:
        return _safe(jsonable(v)) if not isinstance(jsonable(v), type(v)) else str(v)
    except Exception:
        return str(v)


def complete(item: dict[str, Any], model: type[BaseModel] | None = None) -> dict[str, Any]:
    """Make ``msg`` name the field, the value and, where known, the allowed range."""
    loc = [x for x in item.get("loc", ()) if x != "__root__"]
    msg = str(item.get("msg", "")).removeprefix("Value error, ")
    field = next((x for x in reversed(loc) if isinstance(x, str)), "")
    ctx = {k: v for k, v in (item.get("ctx") or {}).items() if k != "error"}
    rng = {} if item.get("type") == "limit_exceeded" else _range_ctx(model, field)
    ctx = {**rng, **ctx}
    if field and field not in msg:
        shown = "" if item.get("type") == "missing" else f" = {_show(item.get('input'))}"
        msg = f"{field}{shown}: {msg}"
    if rng and "range" not in msg and ("minimum" in rng or "maximum" in rng):
        lo, hi = rng.get("minimum"), rng.get("maximum")
        msg = f"{msg} (allowed range {range_text(lo, hi, rng.get('unit', ''), rng.get('display_unit'))})"
    return error_item(loc, msg, item.get("input"), str(item.get("type", "value_error")), ctx)


def located(exc: ValidationError, loc: Loc) -> list[dict[str, Any]]:
    """The one conversion of pydantic's errors to raw items, each located under ``loc``.

    The items are completed (field, value and range in ``msg``) once, where they are answered:
    by the 422 handler of :func:`install_handlers`, or by :func:`items_of` for a websocket.
    """
    return [{**e, "loc": [*loc, *e.get("loc", ())]} for e in exc.errors(include_url=False)]


def items_of(exc: ValidationError, loc: Loc, model: type[BaseModel] | None = None) -> list[dict[str, Any]]:
    """Completed error items of ``exc`` under ``loc`` (for answers that do not pass the handler)."""
    return [complete(e, model or _guess_model(e["loc"])) for e in located(exc, loc)]


class RequestError(RequestValidationError):
    """A request error whose items belong to ``model`` (its fields' ranges complete the messages)."""

    def __init__(self, errors: Sequence[Any], model: type[BaseModel] | None = None) -> None:
        super().__init__(errors)
        self.model = model


def raise_from(exc: ValidationError | ValueError, loc: Loc, model: type[BaseModel] | None = None) -> NoReturn:
    """Re-raise a model-side error as a request error located under ``loc``."""
    if isinstance(exc, ValidationError):
        raise RequestError(located(exc, loc), model) from None
    raise RequestError([error_item(loc, str(exc).strip().splitlines()[0] if str(exc) else "invalid")])


def fail(loc: Loc, msg: str, input: Any = None, type: str = "value_error", **ctx: Any) -> NoReturn:
    """Answer 422 with one item at ``loc``."""
    raise RequestError([error_item(loc, msg, input, type, ctx)])


# --- building model objects -----------------------------------------------------------------------


def build_params(preset: str, params: BaseModel | None, loc: Loc = ("body",)) -> ServoParams:
    overrides = params.model_dump(exclude_unset=True) if params is not None else {}
    try:
        return ServoParams.preset(preset, **overrides)
    except ValidationError as exc:
        raise_from(exc, [*loc, "params"], ServoParams)
    except ValueError as exc:
        raise_from(exc, [*loc, "preset"])


def _scenario_model(loc_tail: Sequence[Any]) -> type[BaseModel]:
    from model.scenario import Controller, Profile, Solver

    parts: dict[str, type[BaseModel]] = {"controller": Controller, "solver": Solver, "profile": Profile}
    for x in loc_tail:
        if x in parts:
            return parts[x]
    return Scenario


def build_scenario(scenario: BaseModel | None, settings: Settings, loc: Loc = ("body",)) -> Scenario:
    """The scenario, with the server's wall-time budget and t_end limit applied."""
    data = scenario.model_dump(exclude_unset=True) if scenario is not None else {}
    try:
        sc = Scenario(**data)
    except ValidationError as exc:
        raise_from(exc, [*loc, "scenario"])  # the handler finds each item's model from its loc
    if sc.t_end > settings.max_t_end:
        fail(
            [*loc, "scenario", "t_end"],
            f"t_end = {sc.t_end:g} s is past the server's limit; allowed range "
            f"{range_text(0.001, settings.max_t_end, 's')}",
            data.get("t_end"),
            "limit_exceeded",
            maximum=settings.max_t_end,
            unit="s",
        )
    budget = settings.run_wall_time
    if sc.solver.max_wall_time is not None:
        budget = min(budget, sc.solver.max_wall_time)
    solver = sc.solver.model_copy(update={"max_wall_time": budget})
    return sc.model_copy(update={"solver": solver})


def grid_size(t_end: float, n_points: int | None, dt: float | None) -> float:
    """Number of output samples (a float: a tiny dt gives an enormous or infinite count)."""
    if dt is not None:
        n = t_end / dt
        return float(round(n) + 1) if math.isfinite(n) else math.inf
    return float(601 if n_points is None else n_points)


def check_output(output: Any, sc: Scenario, settings: Settings, loc: Loc = ("body",)) -> dict[str, Any]:
    """The grid keywords of :func:`model.simulate`, within the sample limit; the series to keep."""
    n_points, dt, series = output.n_points, output.dt, output.series
    if n_points is not None and dt is not None:
        fail(
            [*loc, "output"],
            "give output.n_points or output.dt, not both",
            {"n_points": n_points, "dt": dt},
        )
    if dt is not None and not math.isfinite(dt):
        fail([*loc, "output", "dt"], f"dt = {dt!r} is not a finite number", dt)
    n = grid_size(sc.t_end, n_points, dt)
    if n > settings.max_samples:
        field = "dt" if dt is not None else "n_points"
        fail(
            [*loc, "output", field],
            f"{field} = {dt if dt is not None else n_points!r} gives {n:.4g} samples, past the server's "
            f"limit of {settings.max_samples}; allowed range 2 .. {settings.max_samples} samples",
            dt if dt is not None else n_points,
            "limit_exceeded",
            maximum=settings.max_samples,
        )
    if n < 2:
        fail([*loc, "output", "dt"], f"dt = {dt!r} is longer than t_end = {sc.t_end:g} s", dt)
    if series is not None:
        known = [k for k in SERIES if k != "t"]
        for j, s in enumerate(series):
            if s not in known and s != "t":
                fail(
                    [*loc, "output", "series", j],
                    f"series[{j}] = {s!r} is not a series; allowed: {', '.join(known)}",
                    s,
                )
    return {"n_points": n_points, "dt": dt, "series": series}


def _guess_model(loc: Sequence[Any]) -> type[BaseModel] | None:
    loc = list(loc)
    if "params" in loc:
        return ServoParams
    if "scenario" in loc:
        return _scenario_model(loc[loc.index("scenario") + 1 :])
    return None


def install_handlers(app: FastAPI) -> None:
    """422 for client input (validation and model errors), 503/429 for overload."""

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        model = getattr(exc, "model", None)
        items = [complete(dict(e), model or _guess_model(e.get("loc", ()))) for e in exc.errors()]
        return JSONResponse({"detail": items}, status_code=422)

    @app.exception_handler(ModelError)
    async def _model(request: Request, exc: ModelError) -> JSONResponse:
        msg = str(exc).strip() or "the model cannot run these inputs"
        item = error_item(["body"], msg, None, "model_error")
        return JSONResponse({"detail": [item]}, status_code=422)

    @app.exception_handler(StreamOver)
    async def _stream_over(request: Request, exc: StreamOver) -> Response:
        return Response(status_code=204)

    @app.exception_handler(Overloaded)
    async def _overloaded(request: Request, exc: Overloaded) -> JSONResponse:
        item = error_item([], str(exc), None, "overloaded")
        return JSONResponse(
            {"detail": [item]},
            status_code=exc.status,
            headers={"Retry-After": str(exc.retry_after)},
        )
