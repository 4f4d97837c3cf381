"""The report's simulated cases: one run, and the paper's one-parameter studies about a base."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from model import ModelError, Scenario, ServoParams, SimResult, simulate
from model.batch import pool_map
from model.sweeps import apply_case


@dataclass
class Case:
    """One simulated case of a study: its label, parameters and result (or why it could not run)."""

    label: str
    params: ServoParams
    value: float
    result: SimResult | None = None
    error: str | None = None
    substitute: SimResult | None = None  # what the plot shows when the scenario cannot run
    substitute_label: str = ""


@dataclass
class Study:
    name: str
    title: str
    cases: list[Case] = field(default_factory=list)


def run(p: ServoParams, sc: Scenario, n_points: int) -> SimResult:
    return simulate(p, sc, n_points=n_points)


def _task(args: tuple[dict[str, Any], dict[str, Any], int]) -> tuple[SimResult | None, str | None]:
    """Worker: simulate one case from plain dicts (picklable); never raises for a model error."""
    pd, sd, n_points = args
    try:
        return run(ServoParams(**pd), Scenario(**sd), n_points), None
    except ModelError as exc:
        return None, str(exc)


def map_runs(
    jobs: Sequence[tuple[ServoParams, Scenario]], n_points: int, workers: int
) -> list[tuple[SimResult | None, str | None]]:
    """Simulate every ``(params, scenario)`` on ``workers`` processes, in order."""
    tasks = [(p.model_dump(), s.model_dump(), n_points) for p, s in jobs]
    return pool_map(_task, tasks, workers)


def sweep_study(
    base: ServoParams,
    name: str,
    values: Sequence[float],
    label: Callable[[float], str],
    hold: Sequence[str],
    n_points: int,
    workers: int,
    scenario: Scenario,
) -> Study:
    """One parameter at a time about ``base`` with the open-loop step, as the paper's studies."""
    st = Study(name, name)
    params = [apply_case(base, {name: v}, hold) for v in values]
    outs = map_runs([(p, scenario) for p in params], n_points, workers)
    for v, p, (res, err) in zip(values, params, outs, strict=True):
        st.cases.append(Case(label(v), p, v, res, err))
    return st
