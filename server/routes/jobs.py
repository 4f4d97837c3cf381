"""Batch jobs: POST /api/jobs, GET /api/jobs/{id}, GET /api/jobs/{id}/results, DELETE /api/jobs/{id}."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Depends, HTTPException, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import ValidationError

from model import ServoParams
from model.scenario import Controller
from model.stability import GAIN_NAMES
from model.stability import grid as map_grid
from model.sweeps import apply_case, grid_cases, monte_carlo_cases

from ..deps import SettingsDep, require_token
from ..schemas import (
    CasesJob,
    ErrorOut,
    JobAccepted,
    JobOut,
    JobRequest,
    JobResults,
    MonteCarloJob,
    ScenarioIn,
    StabilityMapJob,
    SweepJob,
)
from ..serialize import rows_csv, stamped
from ..settings import Settings
from ..validation import build_params, build_scenario, fail, raise_from

router = APIRouter(tags=["jobs"], dependencies=[Depends(require_token)])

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
        "progress": {"done": job["done"], "total": job["total"], "failed": job["failed"]},
        "created": job["created"],
        "started": job["started"],
        "finished": job["finished"],
        "error": job["error"],
        "links": _links(job["id"]),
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
    try:
        cases = monte_carlo_cases(
            base,
            {k: t.model_dump(exclude_none=True) for k, t in req.tolerances.items()},
            req.samples,
            req.seed,
        )
    except ValueError as exc:
        raise_from(exc, ["body", "tolerances"])
    return cases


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
    responses={422: {"model": ErrorOut}, 401: {"model": ErrorOut}},
    summary="Submit a sweep, a Monte Carlo, a list of cases or a stability map",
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
    )
    runner.wake()
    return JSONResponse(
        {"id": job_id, "state": "queued", "links": _links(job_id)},
        status_code=202,
        headers={"Location": f"/api/jobs/{job_id}"},
    )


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
    if format == "csv":
        return Response(
            rows_csv(rows),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="job-{job_id}.csv"'},
        )
    out = _out(job)
    body = {"id": job_id, "state": out["state"], "progress": out["progress"], "rows": rows}
    return JSONResponse(stamped(body))


@router.delete("/api/jobs/{job_id}", response_model=JobOut, responses=NOT_FOUND, summary="Cancel a job")
def cancel(request: Request, job_id: str) -> dict[str, Any]:
    """Cancels a queued or running job (finished rows stay readable); a finished job is left as it is."""
    _get(request, job_id)
    _runner(request).cancel(job_id)
    return _out(_get(request, job_id))
