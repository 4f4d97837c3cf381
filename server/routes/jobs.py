"""Batch jobs: POST /api/jobs, GET /api/jobs, GET /api/jobs/{id}, GET /api/jobs/{id}/results,
DELETE /api/jobs/{id}.

The 202 of ``POST /api/jobs`` carries OpenAPI links to the job's state, results and cancel (the
job id in its body): a client, or schemathesis' stateful mode, follows them."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import ValidationError

from model import ServoParams
from model.scenario import Controller
from model.sensitivity import indices, runs, saltelli_cases
from model.stability import GAIN_NAMES
from model.stability import grid as map_grid
from model.sweeps import apply_case, grid_cases, monte_carlo_cases

from .. import fit_job
from ..deps import SettingsDep
from ..schemas import (
    CasesJob,
    ErrorOut,
    FitJob,
    JobAccepted,
    JobList,
    JobOut,
    JobRequest,
    JobResults,
    JobState,
    MonteCarloJob,
    ScenarioIn,
    StabilityMapJob,
    SweepJob,
)
from ..serialize import jsonable, rows_csv, stamped
from ..settings import Settings
from ..validation import build_params, build_scenario, fail, raise_from

router = APIRouter(tags=["jobs"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": ErrorOut, "description": "No job with this id."}}


def _runner(request: Request) -> Any:
    """The job runner, or a 503 that says why there are no jobs (the rest of the API serves)."""
    runner = request.app.state.jobs
    if runner is None or runner.unavailable is not None:
        why = "the server is starting" if runner is None else runner.unavailable
        raise HTTPException(503, f"jobs are unavailable: {why}")
    return runner


def _links(job_id: str) -> dict[str, str]:
    return {"self": f"/api/jobs/{job_id}", "results": f"/api/jobs/{job_id}/results"}


def _out(job: dict[str, Any]) -> dict[str, Any]:
    return {
        "id": job["id"],
        "kind": job["kind"],
        "state": job["state"],
        "priority": job["priority"],
        "progress": {"done": job["done"], "total": job["total"], "failed": job["failed"]},
        "created": job["created"],
        "started": job["started"],
        "finished": job["finished"],
        "error": job["error"],
        "note": job["note"],
        "server": job["owner"],
        "on_restart": fit_job.on_restart(job["kind"]),
        "links": _links(job["id"]),
    }


def _op(name: str, method: str) -> str:
    """FastAPI's operationId of a route of this router (its default: name, path, method)."""
    paths = {
        "job_state": "/api/jobs/{job_id}",
        "job_results": "/api/jobs/{job_id}/results",
        "cancel": "/api/jobs/{job_id}",
    }
    return f"{name}{paths[name]}_{method}".replace("/", "_").replace("{", "_").replace("}", "_")


# OpenAPI links of the 202: from the job id in its body to the job's state, results and cancel
JOB_LINKS = {
    name: {
        "operationId": _op(route, method),
        "parameters": {"job_id": "$response.body#/id"},
        "description": text,
    }
    for name, route, method, text in [
        ("GetJob", "job_state", "get", "The job's state and progress."),
        ("GetJobResults", "job_results", "get", "The job's results so far."),
        ("CancelJob", "cancel", "delete", "Cancel the job."),
    ]
}


def _get(request: Request, job_id: str) -> dict[str, Any]:
    job = _runner(request).store.get(job_id)
    if job is None:
        raise HTTPException(404, f"job {job_id!r} is not known")
    return job


def _limit(n: int, loc: list[Any], what: str, settings: Settings, input: Any = None) -> None:
    if n > settings.max_cases:
        fail(
            loc,
            f"{what} = {n} cases is past the server's limit; allowed range 1 .. {settings.max_cases} cases",
            input if input is not None else n,
            "limit_exceeded",
            maximum=settings.max_cases,
        )


def _expand_sweep(req: SweepJob, base: ServoParams, settings: Settings) -> list[dict[str, Any]]:
    """A grid: every name a parameter, every value within its range, the grid within the limit."""
    if not req.vary:
        fail(
            ["body", "vary"],
            "vary needs at least one parameter, e.g. {'d1': ['0.5 mm', '1 mm']}",
            {},
        )
    n = math.prod(len(v) for v in req.vary.values())
    _limit(n, ["body", "vary"], "the grid", settings, {k: len(v) for k, v in req.vary.items()})
    for name, values in req.vary.items():
        if name not in ServoParams.model_fields:
            fail(
                ["body", "vary", name],
                f"vary.{name} is not a parameter (see GET /api/params)",
                name,
            )
        if not values:
            fail(["body", "vary", name], f"vary.{name} has no values", values)
        for j, v in enumerate(values):
            try:
                ServoParams.with_values(base, **{name: v})
            except ValidationError as exc:
                raise_from(exc, ["body", "vary", name, j], ServoParams)
    try:
        return grid_cases(req.vary)
    except ValueError as exc:
        raise_from(exc, ["body", "vary"])


def _expand_monte_carlo(req: MonteCarloJob, base: ServoParams, settings: Settings) -> list[dict[str, Any]]:
    """Samples about the base: within the limit, every tolerance on a numeric parameter."""
    _limit(req.samples, ["body", "samples"], "samples", settings)
    for name in req.tolerances:
        if name not in ServoParams.model_fields or not isinstance(getattr(base, name), float):
            fail(
                ["body", "tolerances", name],
                f"tolerances.{name} is not a numeric parameter",
                name,
            )
    tolerances = {k: t.model_dump(exclude_none=True) for k, t in req.tolerances.items()}
    if req.sensitivity:
        n = runs(req.samples, len(req.tolerances))
        _limit(
            n,
            ["body", "samples"],
            f"samples = {req.samples} base samples with {len(req.tolerances)} tolerances make N(2D+2)",
            settings,
        )
    try:
        if req.sensitivity:
            return saltelli_cases(base, tolerances, req.samples, req.seed)
        return monte_carlo_cases(base, tolerances, req.samples, req.seed)
    except ValueError as exc:
        raise_from(exc, ["body", "tolerances"])


def _expand_cases(req: CasesJob, base: ServoParams, settings: Settings) -> list[dict[str, Any]]:
    """A list of cases: within the limit, each override a parameter, each case valid (in SI)."""
    _limit(len(req.cases), ["body", "cases"], "cases", settings, len(req.cases))
    out = []
    for j, case in enumerate(req.cases):
        for name in case:
            if name not in ServoParams.model_fields:
                fail(["body", "cases", j, name], f"cases[{j}].{name} is not a parameter", name)
        try:
            p = apply_case(base, case, req.hold)
        except ValidationError as exc:
            raise_from(exc, ["body", "cases", j], ServoParams)
        out.append({k: getattr(p, k) for k in case})
    return out


def _submit_fit(request: Request, req: FitJob, base: ServoParams, sc: Any) -> JSONResponse:
    """A fit job: the data and the free names checked now (422 naming the row, column or name),
    then one computation queued; its progress counts model evaluations."""
    from model.fit import DataError, check, read_csv

    try:
        data = read_csv(req.data)
    except DataError as exc:
        fail(["body", "data"], str(exc), None)
    try:
        check(data, req.free, base)
    except DataError as exc:
        fail(["body", "data"], str(exc), None)
    except ValueError as exc:
        fail(["body", "free"], str(exc), req.free)
    runner = _runner(request)
    spec = {**req.model_dump(mode="json"), "base": base.model_dump(), "scenario": sc.model_dump()}
    job_id = runner.store.create("fit", spec, spec["base"], spec["scenario"], priority=req.priority)
    runner.wake()
    return _accepted(job_id)


def _accepted(job_id: str, n_runs: int | None = None) -> JSONResponse:
    return JSONResponse(
        {"id": job_id, "state": "queued", "runs": n_runs, "links": _links(job_id)},
        status_code=202,
        headers={"Location": f"/api/jobs/{job_id}"},
    )


def _expand_stability_map(
    req: StabilityMapJob, base: ServoParams, settings: Settings
) -> list[dict[str, Any]]:
    """A map's grid: each name a parameter or a gain, each value within its range, within the limit."""
    if not req.vary:
        fail(["body", "vary"], "vary needs at least one parameter, e.g. {'V': ['25 mL', '125 mL']}", {})
    n = math.prod(len(v) for v in req.vary.values())
    _limit(n, ["body", "vary"], "the grid", settings, {k: len(v) for k, v in req.vary.items()})
    for name, values in req.vary.items():
        if name not in ServoParams.model_fields and name not in GAIN_NAMES:
            fail(
                ["body", "vary", name],
                f"vary.{name} is not a parameter nor a gain ({', '.join(GAIN_NAMES)})",
                name,
            )
        if not values:
            fail(["body", "vary", name], f"vary.{name} has no values", values)
        for j, v in enumerate(values):
            try:
                if name in GAIN_NAMES:
                    Controller(**{name.split(".", 1)[1]: v})
                else:
                    ServoParams.with_values(base, **{name: v})
            except ValidationError as exc:
                raise_from(exc, ["body", "vary", name, j], Controller if name in GAIN_NAMES else ServoParams)
    try:
        return map_grid(req.vary)
    except ValueError as exc:
        raise_from(exc, ["body", "vary"])


def _map_scenario(req: StabilityMapJob) -> ScenarioIn:
    """The map's scenario: the closed-loop step (angle_step, 80 deg by default) unless it names a kind."""
    given = req.scenario.model_dump(exclude_unset=True)
    return ScenarioIn(**{"kind": "angle_step", **given})


def _expand(
    req: SweepJob | MonteCarloJob | CasesJob | StabilityMapJob, base: ServoParams, settings: Settings
) -> list[dict[str, Any]]:
    """The job's cases as SI overrides, each value checked against its range."""
    if isinstance(req, StabilityMapJob):
        return _expand_stability_map(req, base, settings)
    if isinstance(req, SweepJob):
        return _expand_sweep(req, base, settings)
    if isinstance(req, MonteCarloJob):
        return _expand_monte_carlo(req, base, settings)
    return _expand_cases(req, base, settings)


@router.post(
    "/api/jobs",
    status_code=202,
    response_model=JobAccepted,
    responses={
        202: {"links": JOB_LINKS},
        400: {"model": ErrorOut, "description": "The body cannot be decoded (not UTF-8, nested too deep)."},
        422: {"model": ErrorOut},
        401: {"model": ErrorOut},
        503: {"model": ErrorOut, "description": "Jobs are unavailable (the job store): the reason."},
    },
    summary="Submit a sweep, a Monte Carlo, a list of cases, a stability map or a fit",
)
def submit(
    request: Request,
    settings: SettingsDep,
    req: Annotated[
        JobRequest,
        Body(
            openapi_examples={
                "sweep": {
                    "value": {
                        "kind": "sweep",
                        "vary": {"d1": ["0.5 mm", "0.75 mm", "1 mm"]},
                        "hold": ["n"],
                    }
                },
                "monte_carlo": {
                    "value": {
                        "kind": "monte_carlo",
                        "samples": 20,
                        "seed": 0,
                        "tolerances": {
                            "p1": {"dist": "uniform", "half_width": "10 kPa"},
                            "T2": {"dist": "normal", "sigma": "5 K"},
                        },
                    }
                },
                "cases": {"value": {"kind": "cases", "cases": [{"d1": "0.75 mm"}, {"V": "25 mL"}]}},
                "fit": {
                    "value": {
                        "kind": "fit",
                        "free": ["d1"],
                        "data": "current [mA],p2 [kPa gauge]\n"
                        "0,39.65\n5,43.03\n10,46.54\n15,50.15\n20,53.8\n",
                    }
                },
                "stability_map": {
                    "value": {
                        "kind": "stability_map",
                        "vary": {"V": ["25 mL", "75 mL", "125 mL"], "d1": ["0.5 mm", "1 mm"]},
                        "hold": ["n"],
                    }
                },
            }
        ),
    ],
) -> JSONResponse:
    """Answers 202 with the job id and a Location header; the cases run in the background and
    their rows persist as they finish."""
    base = build_params(req.preset, req.params)
    sc = build_scenario(_map_scenario(req) if isinstance(req, StabilityMapJob) else req.scenario, settings)
    if isinstance(req, FitJob):
        return _submit_fit(request, req, base, sc)
    cases = _expand(req, base, settings)
    most = 10 * settings.max_samples // 601
    if req.with_series and len(cases) > most:
        fail(
            ["body", "with_series"],
            f"with_series on {len(cases)} cases keeps {len(cases) * 601} samples, past the server's "
            f"limit of {10 * settings.max_samples}; allowed with at most {most} cases",
            True,
            "limit_exceeded",
        )
    runner = _runner(request)
    job_id = runner.store.create(
        req.kind,
        req.model_dump(mode="json"),
        base.model_dump(),
        sc.model_dump(),
        list(req.hold),
        req.with_series,
        cases,
        priority=req.priority,
    )
    runner.wake()
    return _accepted(job_id, len(cases))


@router.get(
    "/api/jobs",
    response_model=JobList,
    responses={422: {"model": ErrorOut}, 401: {"model": ErrorOut}},
    summary="List jobs, newest first",
)
def list_jobs(
    request: Request,
    state: Annotated[
        list[JobState] | None, Query(description="Only jobs in these states (repeat the parameter).")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000, description="Jobs per page.")] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9, description="Jobs to skip (newest first).")] = 0,
) -> dict[str, Any]:
    """One page of job summaries, newest first, with the number of jobs that match (``total``)."""
    total, jobs = _runner(request).store.list_jobs(list(state or []), limit, offset)
    return {"total": total, "limit": limit, "offset": offset, "jobs": [_out(j) for j in jobs]}


@router.get("/api/jobs/{job_id}", response_model=JobOut, responses=NOT_FOUND, summary="State and progress")
def job_state(request: Request, job_id: str) -> dict[str, Any]:
    return _out(_get(request, job_id))


@router.get(
    "/api/jobs/{job_id}/results",
    response_model=JobResults,
    responses={**NOT_FOUND, 200: {"content": {"text/csv": {}}}},
    summary="The table of metrics per finished case",
)
def job_results(
    request: Request,
    job_id: str,
    format: Literal["json", "csv"] = "json",
    series: Annotated[bool, Query(description="Include each case's series (jobs with with_series).")] = False,
) -> Response:
    """One row per finished case, in case order (``case`` is its index); a running job gives the
    rows so far. Both carry the format and model versions (JSON: ``format_version`` and
    ``model_version``; CSV: a first comment line, then a header row and one row per case)."""
    job = _get(request, job_id)
    rows = _runner(request).store.rows(job_id, with_series=series and format == "json")
    if job["kind"] == "fit":
        return _fit_results(job, rows, format)
    if format == "csv":
        return Response(
            rows_csv(rows),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="job-{job_id}.csv"'},
        )
    out = _out(job)
    body = {"id": job_id, "state": out["state"], "progress": out["progress"], "rows": rows}
    if job["kind"] == "monte_carlo":
        body["sensitivity"] = _sensitivity(request, job, rows)
    return JSONResponse(stamped(body))


def _sensitivity(request: Request, job: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """A Monte Carlo's Sobol indices from its rows, once it is done (else a reason); None for a
    Monte Carlo without the sensitivity option."""
    spec = _runner(request).store.load(job["id"]) or {}
    req = spec.get("request", {})
    if not req.get("sensitivity"):
        return None
    if job["state"] != "done":
        return {"reason": f"the indices need every run: the job is {job['state']}"}
    tolerances = {k: {a: v for a, v in t.items() if v is not None} for k, t in req["tolerances"].items()}
    try:
        return jsonable(
            indices(
                ServoParams(**spec["base"]), tolerances, rows, req["sensitivity"], seed=req.get("seed", 0)
            )
        )
    except ValueError as exc:
        return {"reason": str(exc)}


def _fit_results(job: dict[str, Any], rows: list[dict[str, Any]], format: str) -> Response:
    """A fit's one row is its result (``result``); its CSV is the table of estimates."""
    result = rows[0].get("result") if rows else None
    if format == "csv":
        est = (result or {}).get("estimates", {})
        table = [
            {"case": j, "parameter": k, **{c: e[c] for c in ("value", "ci_low", "ci_high", "unit")}}
            for j, (k, e) in enumerate(est.items())
        ]
        return Response(
            rows_csv(table),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="job-{job["id"]}.csv"'},
        )
    out = _out(job)
    body = {
        "id": job["id"],
        "state": out["state"],
        "progress": out["progress"],
        "rows": rows,
        "result": result,
    }
    return JSONResponse(stamped(body))


@router.delete("/api/jobs/{job_id}", response_model=JobOut, responses=NOT_FOUND, summary="Cancel a job")
def cancel(request: Request, job_id: str) -> dict[str, Any]:
    """Cancels a queued or running job (finished rows stay readable); a finished job is left as it is."""
    _get(request, job_id)
    _runner(request).cancel(job_id)
    return _out(_get(request, job_id))
