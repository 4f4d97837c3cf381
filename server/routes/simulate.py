"""POST /api/simulate, and the same run streamed as Server-Sent Events (GET and POST).

The stream iterates :func:`model.system.iter_simulation`, the generator that :func:`model.simulate`
itself consumes, so its samples equal those of ``POST /api/simulate`` for the same inputs. Each
chunk is integrated in a worker thread (never on the event loop); a client that goes away cancels
the stream between chunks, and the run's slot is freed.
"""

from __future__ import annotations

import json
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import anyio
import numpy as np
from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic import ValidationError

from model import ModelError, Scenario, ServoParams
from model.system import Simulation, iter_simulation

from .. import warmup
from ..auth import presenter_shows
from ..deps import LimiterDep, SettingsDep, get_limiter
from ..scene import run_key
from ..schemas import ErrorOut, SimulateOut, SimulateRequest, StreamRequest
from ..serialize import F32_MEDIA_TYPE, f32_body, jsonable, result_mat, result_payload, series_csv
from ..settings import Settings
from ..validation import (
    StreamOver,
    build_params,
    build_scenario,
    check_output,
    error_item,
    fail,
    raise_from,
)

router = APIRouter(tags=["simulate"])

ERRORS: dict[int | str, dict[str, Any]] = {
    422: {
        "model": ErrorOut,
        "description": "Invalid input: the field, the value and the allowed range.",
    },
    503: {"model": ErrorOut, "description": "Too many simulations at once; retry later."},
}


@dataclass
class Prepared:
    params: ServoParams
    scenario: Scenario
    grid: dict[str, Any]
    series: list[str] | None


def prepare(req: SimulateRequest, settings: Settings, loc: tuple[str, ...] = ("body",)) -> Prepared:
    """Validate a request into model objects within the server's limits (raises 422 errors)."""
    p = build_params(req.preset, req.params, loc)
    # the compiled path's scenarios run on the scipy path until the fast path is ready (first start)
    sc = warmup.scenario_for(build_scenario(req.scenario, settings, loc))
    out = check_output(req.output, sc, settings, loc)
    series = out.pop("series")
    return Prepared(p, sc, out, series)


def run_of(req: SimulateRequest, settings: Settings) -> str:
    """The reference of a request's run (:func:`server.scene.run_key` of its parameters and
    scenario, before the first start's choice of solver path): equal for equal runs, however
    their values are spelled."""
    params = build_params(req.preset, req.params, ("body",))
    return run_key(params, build_scenario(req.scenario, settings, ("body",)))


def _shown_run(settings: Settings) -> Any:
    def of(body: dict[str, Any]) -> str | None:
        try:
            return run_of(SimulateRequest.model_validate(body), settings)
        except Exception:  # a request the presenter's page sent that does not validate runs nowhere
            return None

    return of


def _columns(chunk: dict[str, Any], names: list[str] | None) -> dict[str, Any]:
    keep = ["t", *(k for k in chunk if k != "t")] if names is None else ["t", *(k for k in names if k != "t")]
    return {k: np.asarray(chunk[k]).tolist() for k in keep}


def _keep(request: Request, r: Any) -> str | None:
    """Put the run into the app's run cache (the scene reads it there); its reference, or None."""
    cache = getattr(request.app.state, "run_cache", None)
    return None if cache is None else cache.put(r)


@router.post(
    "/api/simulate",
    response_model=SimulateOut,
    responses={
        **ERRORS,
        200: {
            "content": {
                "text/csv": {},
                "application/x-matlab-data": {},
                "application/x-ndjson": {},
                F32_MEDIA_TYPE: {},
            },
            "description": "The series, units and metrics (JSON), or a CSV / .mat / NDJSON download, "
            "or the compact float32 body (f32).",
        },
    },
    summary="Run one simulation",
)
def simulate_route(
    req: SimulateRequest,
    request: Request,
    settings: SettingsDep,
    limiter: LimiterDep,
    format: Annotated[
        Literal["json", "csv", "mat", "ndjson", "f32"],
        Query(description="json, csv, mat, ndjson or f32 (compact binary)"),
    ] = "json",
) -> Response:
    """Simulate and return the series (SI), their units and display units, and the step metrics
    of p2, y and theta. ``?format=csv`` gives one column per series with units in the header;
    ``?format=mat`` a MATLAB file with one variable per series and the structs ``metrics``,
    ``units``, ``params`` and ``scenario``;
    ``?format=ndjson`` one JSON object per sample (``{"t": ..., "p2": ...}``), SI;
    ``?format=f32`` a compact binary body (a JSON header, then little-endian float32 arrays of
    the requested series: :func:`server.serialize.f32_body`), for a page that redraws while a
    slider moves. The JSON's
    ``run`` is the reference of the run in the server's run cache, which the 3D scene shows."""
    prep = prepare(req, settings)
    # a follower's join code runs only the presenter's runs (server.auth, server.presenter)
    presenter_shows(request, lambda: run_of(req, settings), _shown_run(settings))
    with limiter.run():
        r = Simulation(prep.params, prep.scenario, **prep.grid).result()
    if format == "json":
        body = result_payload(r, prep.series)
        body["stats"] = jsonable(r.stats)
        body["solver_path"] = warmup.path_of(prep.scenario.solver.method)
        body["run"] = _keep(request, r)
        return JSONResponse(body)
    if format == "f32":
        extra = {"stats": r.stats, "run": _keep(request, r)}
        return Response(f32_body(r, prep.series, extra), media_type=F32_MEDIA_TYPE)
    names = list(r.series) if prep.series is None else [s for s in prep.series if s != "t"]
    cols = {"t": r.t, **{k: r.series[k] for k in names}}
    if format == "ndjson":
        names_t = list(cols)
        lists = [np.asarray(cols[k]).tolist() for k in names_t]
        lines = (
            json.dumps(jsonable(dict(zip(names_t, row, strict=True)))) for row in zip(*lists, strict=True)
        )
        return Response(
            "\n".join(lines) + "\n",
            media_type="application/x-ndjson",
            headers={"Content-Disposition": 'attachment; filename="simulation.ndjson"'},
        )
    if format == "csv":
        return Response(
            series_csv(cols, r.units),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="simulation.csv"'},
        )
    return Response(
        result_mat(r, names),
        media_type="application/x-matlab-data",
        headers={"Content-Disposition": 'attachment; filename="simulation.mat"'},
    )


# --- streaming ----------------------------------------------------------------------------------


@dataclass
class StreamJob:
    prep: Prepared
    sim: Simulation
    pace: float | None  # None: as fast as possible
    chunk: int
    skip: int = 0  # samples the client already has (from Last-Event-ID)


def _resume(last_event_id: str | None) -> int:
    """Samples to skip for a reconnecting EventSource; a stream that ended answers 204."""
    if last_event_id is None:
        return 0
    if last_event_id.strip() == "end":
        raise StreamOver()
    try:
        return max(0, int(last_event_id))
    except ValueError:
        return 0


def _stream_job(
    req: StreamRequest, settings: Settings, loc: tuple[str, ...], last_event_id: str | None = None
) -> StreamJob:
    skip = _resume(last_event_id)
    prep = prepare(req, settings, loc)
    pace = None if req.pace == "max" else float(req.pace)
    # a paced stream holds a run slot for t_end / pace of wall time: bound it, or a tiny pace
    # would keep the slot (and the connection) for ever
    t_end, most = prep.scenario.t_end, settings.max_stream_wall_time
    if pace is not None and t_end / pace > most:
        fail(
            [*loc, "pace"],
            f"pace = {pace:g} plays t_end = {t_end:g} s over {t_end / pace:.4g} s of wall time, past "
            f"the server's limit of {most:g} s; allowed range {t_end / most:.3g} .. 1000 (or 'max')",
            req.pace,
            "limit_exceeded",
            maximum=most,
        )
    try:
        sim = iter_simulation(prep.params, prep.scenario, **prep.grid)
    except ModelError as exc:
        fail([*loc], str(exc), None, "model_error")
    return StreamJob(prep, sim, pace, req.chunk, skip)


def _query_request(
    settings: SettingsDep,
    request: Annotated[
        str,
        Query(
            description="The JSON body of POST /api/simulate (plus optional 'pace' and 'chunk'), "
            "URL-encoded.",
            max_length=100_000,
        ),
    ] = "{}",
    pace: Annotated[
        str | None, Query(description="Overrides the request's pace: 'max' or a real-time factor.")
    ] = None,
    last_event_id: Annotated[str | None, Header(include_in_schema=False)] = None,
) -> StreamJob:
    loc = ("query", "request")
    try:
        data = json.loads(request)
    except ValueError as exc:
        fail(list(loc), f"request is not valid JSON: {exc}", request[:200], "json_invalid")
    except RecursionError:
        fail(list(loc), "request is nested too deeply to be read", request[:200], "json_invalid")
    if not isinstance(data, dict):
        fail(list(loc), "request must be a JSON object", data, "dict_type")
    if pace is not None:
        data["pace"] = pace
    try:
        req = StreamRequest.model_validate(data)
    except ValidationError as exc:
        raise_from(exc, loc)
    return _stream_job(req, settings, loc, last_event_id)


def _body_request(
    req: StreamRequest,
    settings: SettingsDep,
    last_event_id: Annotated[str | None, Header(include_in_schema=False)] = None,
) -> StreamJob:
    return _stream_job(req, settings, ("body",), last_event_id)


def _slots(request: Request) -> Iterator[None]:
    """A run slot and a per-client stream slot, held until the response is over."""
    limiter = get_limiter(request)
    client = request.client.host if request.client else "?"
    with limiter.stream(client), limiter.run():
        yield


def _next(it: Iterator[dict[str, Any]]) -> dict[str, Any] | None:
    return next(it, None)


async def _events(job: StreamJob, request: Request) -> AsyncIterator[ServerSentEvent]:
    it = iter(job.sim)
    sent = 0  # samples passed, sent or skipped
    start: float | None = None  # wall time of model time 0 (paced streams)
    while True:
        try:
            chunk = await anyio.to_thread.run_sync(_next, it)
        except ModelError as exc:
            detail = [error_item(["body"], str(exc), None, "model_error")]
            yield ServerSentEvent(event="error", raw_data=json.dumps({"detail": detail}))
            return
        if chunk is None:
            break
        cols = _columns(chunk, job.prep.series)
        n = len(cols["t"])
        for a in range(0, n, job.chunk):
            piece = {k: v[a : a + job.chunk] for k, v in cols.items()}
            m = len(piece["t"])
            if sent + m <= job.skip:  # the client has these (a reconnecting EventSource)
                sent += m
                continue
            if sent < job.skip:
                piece = {k: v[job.skip - sent :] for k, v in piece.items()}
                sent = job.skip
            if job.pace is not None:
                if start is None:
                    start = time.monotonic() - piece["t"][0] / job.pace
                wait = start + piece["t"][-1] / job.pace - time.monotonic()
                if wait > 0:
                    await anyio.sleep(wait)
            sent += len(piece["t"])
            # the id counts the samples up to this chunk: Last-Event-ID resumes after it
            yield ServerSentEvent(event="sample", id=str(sent), raw_data=json.dumps(jsonable(piece)))
    r = await anyio.to_thread.run_sync(job.sim.result)
    tail = {
        "metrics": {k: m.to_dict() for k, m in r.metrics.items()},
        "events": r.events,
        "stats": r.stats,
        "run": _keep(request, r),
    }
    yield ServerSentEvent(event="metrics", id="end", raw_data=json.dumps(jsonable(tail)))
    yield ServerSentEvent(event="end", id="end", raw_data=json.dumps({"samples": sent}))


_STREAM_DOC = """Server-Sent Events: ``sample`` events with columnar chunks ``{"t": [...], "p2": [...],
...}`` (SI) as the integrator advances, then one ``metrics`` event (metrics, events, solver
stats, and ``run``: the run's reference in the server's run cache) and an ``end`` event
``{"samples": n}``; a run that fails mid-way sends ``error`` with the usual ``detail`` list
instead. Each ``sample`` event's id is the number of samples sent so far: an EventSource that
reconnects (``Last-Event-ID``) gets the rest of the run, and one that reconnects after ``end``
(id ``end``) gets 204, which stops it. ``pace`` is ``max`` or a real-time factor."""


# the GET and POST forms of the stream differ only in where the request comes from
_STREAM_ROUTE: dict[str, Any] = {
    "response_class": EventSourceResponse,
    # a stream's errors are JSON, not events: their content type is named (FastAPI would list
    # them under the route's own media type, text/event-stream)
    "responses": {
        code: {
            "description": r["description"],
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}},
        }
        for code, r in {**ERRORS, 429: {"description": "Too many streams from this client."}}.items()
    },
    "description": _STREAM_DOC,
    "dependencies": [Depends(_slots, scope="request")],
}


@router.get("/api/simulate/stream", summary="Stream a simulation (SSE), inputs in the query", **_STREAM_ROUTE)
async def stream_get(
    request: Request,
    job: Annotated[StreamJob, Depends(_query_request)],
) -> AsyncIterator[ServerSentEvent]:
    async for ev in _events(job, request):
        yield ev


@router.post("/api/simulate/stream", summary="Stream a simulation (SSE), inputs in the body", **_STREAM_ROUTE)
async def stream_post(
    request: Request,
    job: Annotated[StreamJob, Depends(_body_request)],
) -> AsyncIterator[ServerSentEvent]:
    async for ev in _events(job, request):
        yield ev
