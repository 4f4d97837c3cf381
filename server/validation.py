"""From requests to model objects, with errors in FastAPI's shape and the server's limits.

Every client mistake becomes a :class:`fastapi.exceptions.RequestValidationError` whose items are
``{"loc", "msg", "type", "input", "ctx"}``; ``msg`` names the field, the value and the allowed
range (the model's own messages already do; pydantic's generic ones are completed here). The
handlers in :func:`install_handlers` turn them, and :class:`model.ModelError`, into 422s.
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
from collections.abc import Sequence
from typing import Any, NoReturn

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from model import ModelError, Scenario, ServoParams
from model.params import field_meta, range_text
from model.results import SERIES

from .serialize import jsonable
from .settings import Settings

Loc = Sequence[str | int]
log = logging.getLogger("apu_servo")
MAX_ECHO_DEPTH = 8  # an echoed input nested deeper than this is cut (it is echoed, not parsed)


class ErrorResponse(JSONResponse):
    """An error body, written as ASCII JSON: any input it echoes (a lone UTF-16 surrogate, say)
    can be written, where UTF-8 would raise while the response is being sent."""

    def render(self, content: Any) -> bytes:
        return json.dumps(content, ensure_ascii=True, allow_nan=False, separators=(",", ":")).encode()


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


def _safe(v: Any, depth: int = 0) -> Any:
    if isinstance(v, BaseException):
        return str(v)
    if depth > MAX_ECHO_DEPTH and isinstance(v, (dict, list, tuple)):
        return "..."
    if isinstance(v, dict):
        return {str(k): _safe(x, depth + 1) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_safe(x, depth + 1) for x in v]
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


def _server_t_end(item: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """A t_end item quotes the range the server allows (the model's, capped at ``max_t_end``)."""
    if list(item.get("loc", ()))[-1:] != ["t_end"]:
        return item
    meta = field_meta(Scenario, "t_end")
    lo, hi = meta["minimum"], meta["maximum"]
    top = min(hi, settings.max_t_end)
    msg = str(item.get("msg", "")).replace(range_text(lo, hi, "s"), range_text(lo, top, "s"))
    if "range" not in msg:
        msg = f"{msg} (allowed range {range_text(lo, top, 's')})"
    ctx = {"unit": "s", "display_unit": "s", "minimum": lo, "maximum": top, "display_range": [lo, top]}
    return {**item, "msg": msg, "ctx": ctx}


def build_scenario(scenario: BaseModel | None, settings: Settings, loc: Loc = ("body",)) -> Scenario:
    """The scenario, with the server's wall-time budget and t_end limit applied."""
    data = scenario.model_dump(exclude_unset=True) if scenario is not None else {}
    try:
        sc = Scenario(**data)
    except ValidationError as exc:
        # the handler finds each item's model from its loc
        raise RequestError([_server_t_end(e, settings) for e in located(exc, [*loc, "scenario"])]) from None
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


# exceptions that a hostile input can raise deep in a library (a number of hundreds of digits, JSON
# nested thousands deep, text that cannot be encoded): the request's fault, answered 422
_INPUT_FAULTS = (OverflowError, RecursionError, UnicodeError)


class TotalErrors:
    """ASGI middleware: an exception that no handler answered becomes JSON in the one shape, a 422
    for the input faults (:data:`_INPUT_FAULTS`) and a 500 otherwise, as long as the response has
    not started; it is logged, not re-raised, so the server never answers in plain text or resets
    the connection."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def watch(message: dict[str, Any]) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, watch)
        except Exception as exc:
            if started:
                raise
            await _fault_response(scope, exc)(scope, receive, send)


def _fault_response(scope: dict[str, Any], exc: Exception) -> ErrorResponse:
    if isinstance(exc, _INPUT_FAULTS):
        msg = f"the request cannot be read: {type(exc).__name__}: {str(exc)[:200]}"
        return ErrorResponse({"detail": [error_item([], msg, None, "input_fault")]}, status_code=422)
    log.error("unexpected error on %s %s", scope.get("method"), scope.get("path"), exc_info=exc)
    item = error_item([], "internal error: the server could not answer this request", None, "internal")
    return ErrorResponse({"detail": [item]}, status_code=500)


def install_handlers(app: FastAPI) -> None:
    """Every error is JSON in one shape, ``{"detail": [items]}``: 422 for client input (validation
    and model errors), the HTTP errors (400, 401, 404, 405, ...) with their status, 503/429 for
    overload, and 500 for a fault of the server's own; the error path itself cannot fail on what
    it echoes (:class:`ErrorResponse`)."""

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        model = getattr(exc, "model", None)
        items = [complete(dict(e), model or _guess_model(e.get("loc", ()))) for e in exc.errors()]
        return ErrorResponse({"detail": items}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail
        if isinstance(detail, list):
            items = [
                error_item(d.get("loc", []), str(d.get("msg", "")), None, str(d.get("type", "")))
                for d in detail
            ]
        else:
            items = [error_item([], str(detail), None, f"http_{exc.status_code}")]
        return ErrorResponse({"detail": items}, status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(sqlite3.Error)
    async def _store(request: Request, exc: sqlite3.Error) -> JSONResponse:
        job = request.path_params.get("job_id")
        what = f"job {job!r}" if job else "the job store"
        msg = f"{what} cannot be read or written: {type(exc).__name__}: {exc}"
        log.error("jobs: %s", msg)
        return ErrorResponse({"detail": [error_item([], msg, None, "store_error")]}, status_code=503)

    @app.exception_handler(ModelError)
    async def _model(request: Request, exc: ModelError) -> JSONResponse:
        msg = str(exc).strip() or "the model cannot run these inputs"
        item = error_item(["body"], msg, None, "model_error")
        return ErrorResponse({"detail": [item]}, status_code=422)

    @app.exception_handler(StreamOver)
    async def _stream_over(request: Request, exc: StreamOver) -> Response:
        return Response(status_code=204)

    @app.exception_handler(Overloaded)
    async def _overloaded(request: Request, exc: Overloaded) -> JSONResponse:
        item = error_item([], str(exc), None, "overloaded")
        return ErrorResponse(
            {"detail": [item]},
            status_code=exc.status,
            headers={"Retry-After": str(exc.retry_after)},
        )
