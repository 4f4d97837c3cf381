"""Request and response schemas of the API (pydantic).

The request models for parameters and scenarios are generated from the model's own classes
(:class:`model.ServoParams`, :class:`model.Scenario` and its parts), so that a field added to the
model appears in the API and its OpenAPI schema without a second list to keep in step. Every
physical field accepts an SI number or a string with a unit (``"0.75 mm"``); the schema says so
(``anyOf: number | string``) and carries ``unit``, ``display_unit`` and the allowed range. The
requests are checked again by the model classes themselves, which are the one place a range is
enforced (see :mod:`server.validation`).
"""

from __future__ import annotations

import types
import typing
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, PlainValidator, WithJsonSchema, create_model

from model import Scenario, ServoParams
from model.metrics import REASONS
from model.params import PRESETS, field_meta
from model.sensitivity import OutputName

_CACHE: dict[type[BaseModel], type[BaseModel]] = {}


def _number_or_text(v: Any) -> float | str:
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise ValueError(f"expected a number (SI) or a string with a unit, got {type(v).__name__}")
    if isinstance(v, str) and len(v) > 200:
        raise ValueError("a unit string is at most 200 characters")
    if isinstance(v, int):
        try:
            return float(v)
        except OverflowError:
            raise ValueError(f"{v} is too large to be a number") from None
    return v


Number = Annotated[
    float | str,
    PlainValidator(_number_or_text),
    WithJsonSchema({"anyOf": [{"type": "number"}, {"type": "string", "maxLength": 200}]}),
]


def _object_or_text(model: type[BaseModel]) -> Any:
    """An object of ``model``'s fields or its one-string form, passed on as given: the model
    validates it once, so that a bad one gives one error naming it (not one per form)."""

    def check(v: Any) -> Any:
        if isinstance(v, dict) or (isinstance(v, str) and len(v) <= 200):
            return v
        raise ValueError(f"expected an object or a string of at most 200 characters, got {type(v).__name__}")

    schema = {"anyOf": [input_model(model).model_json_schema(), {"type": "string", "maxLength": 200}]}
    return Annotated[dict[str, Any] | str, PlainValidator(check), WithJsonSchema(schema)]


def _input_type(ann: Any) -> Any:
    """The request-side type of a model field: floats also take unit strings, models recurse."""
    origin = typing.get_origin(ann)
    if ann is float:
        return Number
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        if getattr(ann, "COMPACT_TEXT", False):  # also written as one string (a fault: 'kind=size@T')
            return _object_or_text(ann)
        return input_model(ann)
    if origin in (Union, types.UnionType):
        return Union[tuple(_input_type(a) for a in typing.get_args(ann))]  # noqa: UP007
    if origin is list:
        (arg,) = typing.get_args(ann)
        return list[_input_type(arg)]  # type: ignore[misc]
    if origin is dict:
        k, v = typing.get_args(ann)
        return dict[k, _input_type(v)]  # type: ignore[valid-type,misc]
    return ann


def input_model(model: type[BaseModel], name: str | None = None) -> type[BaseModel]:
    """A request model with the fields of ``model``, all optional (unset = the model's default)."""
    if model in _CACHE:
        return _CACHE[model]
    fields: dict[str, Any] = {}
    for fname, f in model.model_fields.items():
        meta = field_meta(model, fname)
        fields[fname] = (
            _input_type(f.annotation) | None,
            Field(None, description=f.description, json_schema_extra=meta or None),
        )
    out = create_model(  # type: ignore[call-overload]
        name or f"{model.__name__}In",
        __config__=ConfigDict(extra="forbid"),
        __doc__=(model.__doc__ or "").strip().splitlines()[0] + " Unset fields take the model's default.",
        **fields,
    )
    _CACHE[model] = out
    return out


if TYPE_CHECKING:  # the generated models, as a type checker can see them
    ParamsIn = BaseModel
    ScenarioIn = BaseModel
    ControllerIn = BaseModel
    PresetName = str
    Reason = str
else:
    ParamsIn = input_model(ServoParams, "ParamsIn")
    ScenarioIn = input_model(Scenario, "ScenarioIn")
    ControllerIn = input_model(Scenario.model_fields["controller"].annotation)
    PresetName = Literal[tuple(PRESETS)]
    Reason = Literal[tuple(REASONS)]


class Output(BaseModel):
    """The output grid and the series to return."""

    model_config = ConfigDict(extra="forbid")
    n_points: int | None = Field(
        None,
        ge=2,
        description="Number of samples over 0..t_end (default 601); limited by the server.",
    )
    dt: float | None = Field(None, gt=0, description="Output step (s), instead of n_points.")
    series: list[str] | None = Field(
        None, description="Series to return (default: all); see GET /api/params for the names."
    )


class SimulateRequest(BaseModel):
    """One simulation: a preset, parameter overrides, a scenario and the output grid."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "params": {"d1": "0.75 mm"},
                    "scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 3},
                }
            ]
        },
    )
    preset: PresetName = Field("paper", description="Base parameter set: " + ", ".join(PRESETS))
    params: ParamsIn = Field(default_factory=ParamsIn, description="Overrides of the preset.")
    scenario: ScenarioIn = Field(default_factory=ScenarioIn, description="What the run does.")
    output: Output = Field(default_factory=Output)


Pace = Annotated[
    Literal["max"] | Annotated[float, Field(gt=0, le=1000)],
    Field(description="'max' (as fast as the integrator goes) or a real-time factor (1 = real time)."),
]


class StreamRequest(SimulateRequest):
    """A simulation streamed as Server-Sent Events."""

    pace: Pace = "max"
    chunk: int = Field(50, ge=1, le=10_000, description="Largest number of samples per `sample` event.")


class StaticRequest(BaseModel):
    """A static curve of the given parameters."""

    model_config = ConfigDict(extra="forbid")
    preset: PresetName = "paper"
    params: ParamsIn = Field(default_factory=ParamsIn)
    n_points: int | None = Field(None, ge=2, le=10_001, description="Points of the curve.")


class LinearizeRequest(BaseModel):
    """An operating point (plate opening) to linearise about, and the Bode frequencies."""

    model_config = ConfigDict(extra="forbid")
    preset: PresetName = "paper"
    params: ParamsIn = Field(default_factory=ParamsIn)
    theta: Number = Field("45 deg", description="Operating point: plate opening (rad or '45 deg').")
    controller: ControllerIn | None = Field(
        None, description="Gains for the loop margins (default: the model's controller)."
    )
    w_min: float = Field(0.1, gt=0, le=1e6, description="Lowest Bode angular frequency (rad/s).")
    w_max: float = Field(1e4, gt=0, le=1e7, description="Highest Bode angular frequency (rad/s).")
    n_w: int = Field(200, ge=2, le=5000, description="Number of Bode frequencies (log-spaced).")


# --- jobs --------------------------------------------------------------------------------------


JobPriority = Literal["interactive", "batch"]


class _JobBase(BaseModel):
    model_config = ConfigDict(extra="forbid")
    preset: PresetName = "paper"
    params: ParamsIn = Field(default_factory=ParamsIn, description="The base of every case.")
    scenario: ScenarioIn = Field(default_factory=ScenarioIn)
    hold: list[Literal["n"]] = Field(
        default_factory=list, description="['n'] keeps the throttling ratio n by scaling d2."
    )
    with_series: bool = Field(False, description="Keep each case's time series (601 samples) too.")
    priority: JobPriority = Field(
        "batch",
        description="'interactive' jobs (a map or a fit from the dashboard) run ahead of 'batch' jobs: "
        "a batch job gives way between its batches.",
    )


class SweepJob(_JobBase):
    """A sweep of one parameter, or a grid of several."""

    kind: Literal["sweep"]
    vary: dict[str, list[Number]] = Field(
        ...,
        description="Values per parameter, e.g. {'d1': ['0.5 mm', '0.75 mm']}; several make a grid.",
    )


class Tolerance(BaseModel):
    model_config = ConfigDict(extra="forbid")
    dist: Literal["uniform", "normal"] = "uniform"
    half_width: Number | None = Field(None, description="Half width of a uniform draw (a difference).")
    sigma: Number | None = Field(None, description="Standard deviation of a normal draw (a difference).")


class MonteCarloJob(_JobBase):
    """Random draws of parameters about the base."""

    kind: Literal["monte_carlo"]
    samples: int = Field(
        ..., ge=1, description="Number of draws; with sensitivity, N base samples (N(2D+2) runs)."
    )
    seed: int = Field(0, ge=0, le=2**63 - 1)
    tolerances: dict[str, Tolerance]
    sensitivity: list[OutputName] | None = Field(
        None,
        min_length=1,
        description="Sobol indices (first-order and total, SALib) of these outputs: the cases "
        "follow Saltelli's scheme, N(2D+2) runs for samples = N and D tolerances (the 202 states "
        "the runs); the results carry a 'sensitivity' table.",
    )


class CasesJob(_JobBase):
    """An explicit list of cases (parameter overrides on the base)."""

    kind: Literal["cases"]
    cases: list[dict[str, Number]] = Field(..., min_length=1)


class FitJob(_JobBase):
    """Fit parameters to test data: one computation, which starts again from the beginning if the
    server restarts while it runs (hold and with_series do not apply)."""

    kind: Literal["fit"]
    data: str = Field(
        ...,
        description="The test data as CSV text, units in the headers ('t [s],p2 [Pa],theta [rad]'): "
        "t plus any of p2, y, theta, current; or current and p2; or p2 and theta (static curves).",
    )
    free: list[str] = Field(..., min_length=1, description="Parameters to fit, e.g. ['C1', 'Fc', 'By'].")


class StabilityMapJob(_JobBase):
    """A stability map: a grid of parameters or gains, each case classified (settles,
    limit_cycle with its amplitude, saturates, still_moving, on_stop, cannot_hold with the
    reason) with its settling time. The scenario defaults to the closed-loop step to 80 deg."""

    kind: Literal["stability_map"]
    vary: dict[str, list[Number]] = Field(
        ...,
        description="Values per parameter or gain (controller.kp, controller.ki, controller.kd), e.g. "
        "{'V': ['25 mL', '125 mL'], 'd1': ['0.5 mm', '1 mm']}.",
    )


JobRequest = Annotated[
    SweepJob | MonteCarloJob | CasesJob | StabilityMapJob | FitJob, Field(discriminator="kind")
]

JobState = Literal["queued", "running", "done", "failed", "cancelled"]


class Progress(BaseModel):
    done: int
    total: int
    failed: int = Field(0, description="Cases that finished with ok = false (their row says why).")


class JobOut(BaseModel):
    id: str
    kind: str
    state: JobState
    priority: JobPriority = "batch"
    progress: Progress
    created: float | None = None
    started: float | None = None
    finished: float | None = None
    error: str | None = None
    note: str | None = Field(
        None,
        description="What happened to the job on the way, e.g. 'resumed after a server restart: 40 of "
        "100 cases were done' or 'restarted after a server restart' (a single computation).",
    )
    server: str | None = Field(
        None, description="The id of the server that holds the job's lease now (none when not running)."
    )
    on_restart: str | None = Field(
        None,
        description="What a server restart does to the job: a job of cases resumes the cases without "
        "a row; a job that is one computation (a fit) starts again from the beginning.",
    )
    links: dict[str, str] = Field(default_factory=dict)


class JobList(BaseModel):
    total: int = Field(description="Jobs that match the filter (all pages).")
    limit: int
    offset: int
    jobs: list[JobOut] = Field(description="One page of jobs, newest first.")


class JobAccepted(BaseModel):
    id: str
    state: JobState
    runs: int | None = Field(None, description="The runs the job will make (a Monte Carlo's N(2D+2)).")
    links: dict[str, str] = Field(default_factory=dict)


class JobResults(BaseModel):
    format_version: int = Field(description="Version of the export layout (see docs/api.md).")
    model_version: int = Field(description="Version of what the model computes (model.MODEL_VERSION).")
    id: str
    state: JobState
    progress: Progress
    rows: list[dict[str, Any]] = Field(
        description="One row per finished case, in case order: the case's values, ok, error and "
        "the metrics flattened as 'p2.settling_time_2pct'. A fit has one row: its result."
    )
    result: dict[str, Any] | None = Field(
        None, description="A fit's result (estimates, correlation, rms_pct, identifiable, warnings)."
    )
    sensitivity: dict[str, Any] | None = Field(
        None,
        description="A Monte Carlo's Sobol indices by output (S1, ST, their confidence, the ranking by "
        "ST, the runs used and left out), once the job is done; else a reason.",
    )


# --- responses ---------------------------------------------------------------------------------


class ErrorItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str
    input: Any = None
    ctx: dict[str, Any] = Field(default_factory=dict)


class ErrorOut(BaseModel):
    """FastAPI's error shape; ``msg`` names the field, the value and the allowed range."""

    detail: list[ErrorItem]


class Health(BaseModel):
    """Liveness. With a token set (``APU_SERVO_API_TOKEN``), a request without a credential sees
    only ``status``; the rest (versions, job counts, runs, problems) needs the token or the login
    cookie."""

    status: Literal["ok", "degraded"] = Field(
        description="'degraded' while a part cannot work (the job store): 'problems' says why."
    )
    problems: list[str] | None = Field(None, description="What is degraded, and why.")
    version: str | None = None
    versions: dict[str, str] | None = None
    jobs: dict[str, int] | None = None
    dask: bool | None = None
    live_sessions: int | None = Field(None, description="Open live websocket sessions.")
    runs: int | None = Field(None, description="Simulations running now.")
    solver_path: Literal["compiled", "scipy"] | None = Field(
        None,
        description="The path the default solver runs on now: 'scipy' while the compiled path is "
        "compiling (a first start), then 'compiled'.",
    )


class ParamsOut(BaseModel):
    parameters: list[dict[str, Any]] = Field(
        description="Every parameter: name, default (SI), unit, display_unit, display_scale and "
        "display_offset (display = si * scale + offset), range, group, description; choices of a "
        "choice field."
    )
    groups: list[str] = Field(description="The parameters' groups, in the order they are shown.")
    presets: dict[str, dict[str, Any]]
    series: dict[str, dict[str, Any]] = Field(
        description="Every series: unit, display_unit, description, display_scale, display_offset "
        "and, for a gauge display unit, gauge_reference (the parameter it is relative to)."
    )
    scenario_schema: dict[str, Any]
    controller: list[dict[str, Any]] = Field(description="The closed-loop controller's fields.")
    scenario_kinds: list[str]
    versions: dict[str, int] = Field(
        description="format_version and model_version: a share link or session carries them"
    )
    solver_methods: list[str]
    static_curves: list[str]
    paper_studies: dict[str, dict[str, Any]] = Field(
        description="The paper's Section 4.2 studies: values (SI), hold and reference per parameter."
    )


class StepMetricsOut(BaseModel):
    """One series' step metrics (MATLAB stepinfo's convention), and whether it settled."""

    initial_value: float
    final_value: float
    rise_time: float | None
    settling_time_2pct: float | None = Field(description="Null when the series did not settle.")
    settling_time_5pct: float | None = Field(description="Null when the series did not settle.")
    t63: float | None
    overshoot_pct: float | None
    undershoot_pct: float | None
    peak: float
    peak_time: float
    settled: bool
    reason: Reason | None = Field(
        description="Why the series did not settle (model.metrics.REASONS), null when it did."
    )
    detail: dict[str, float | None] | None = Field(
        description="limit_cycle: min, max, amplitude, period; still_moving and saturated: rate."
    )


class SimulateOut(BaseModel):
    format_version: int = Field(description="Version of the export layout (see docs/api.md).")
    model_version: int = Field(description="Version of what the model computes (model.MODEL_VERSION).")
    params: dict[str, Any]
    scenario: dict[str, Any]
    units: dict[str, str]
    display_units: dict[str, str]
    series: dict[str, list[float | None]]
    metrics: dict[str, StepMetricsOut]
    events: list[dict[str, Any]]
    stats: dict[str, Any] = Field(default_factory=dict)
    solver_path: Literal["compiled", "scipy"] | None = Field(
        None,
        description="The path that computed the run: 'compiled' (numba, the default), or 'scipy' (the "
        "reference path: a scipy method asked for, or LSODA while the compiled path is still compiling "
        "on a first start).",
    )
    run: str | None = Field(
        None,
        description="The run's reference in the server's cache of recent runs (keyed by params and "
        "scenario): what the dashboard's 3D scene is told to show.",
    )


class StaticOut(BaseModel):
    format_version: int = Field(description="Version of the export layout (see docs/api.md).")
    model_version: int = Field(description="Version of what the model computes (model.MODEL_VERSION).")
    name: str
    units: dict[str, str]
    columns: dict[str, list[float | None]]
    notes: dict[str, Any]


class LinearizeOut(BaseModel):
    theta: float
    current: float
    p2: float
    states: list[str]
    outputs: list[str]
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]]
    poles: dict[str, list[float]]
    transfer_function_theta: dict[str, list[float]]
    eq8: dict[str, Any]
    time_constant: float | None = Field(None, description="-1 / the slowest real pole (s).")
    dc_gain_theta: float | None = Field(None, description="d theta / d current at the point (rad/A).")
    bode: dict[str, dict[str, list[float | None]]]
    margins: dict[str, float | int | bool | None] = Field(
        description="The angle loop's margins and its Nyquist check (model.stability.loop_margins)."
    )
