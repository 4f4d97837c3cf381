"""Parameter studies: one-at-a-time sweeps, grids, lists of cases and Monte Carlo.

A study is a list of *cases* (parameter overrides on a base); :func:`run_case` simulates one and
returns a flat row of metrics, so a study's result is a table. :func:`run_study` runs a list of
cases in batches, in this process or on a process pool (:func:`model.batch.pool_map`, the one
helper for that), or through a ``map`` the caller gives (a Dask client's).
"""

from __future__ import annotations

import itertools
import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .metrics import METRIC_NAMES
from .params import ServoParams, check_physical, error_line, field_meta
from .results import METRIC_SERIES
from .scenario import Scenario
from .system import ModelError
from .units import UnitError, to_si

# The paper's Section 4.2 studies (one home: the report, the page's Studies tab and the API read it):
# the swept parameter, its values (SI) and what is held while it varies.
PAPER_STUDIES: dict[str, dict[str, Any]] = {
    "d1": {"values": (0.25e-3, 0.5e-3, 0.75e-3, 1.0e-3, 1.25e-3), "hold": ("n",), "reference": 1.0e-3},
    "V": {"values": (25e-6, 50e-6, 75e-6, 100e-6, 125e-6), "hold": (), "reference": 50e-6},
    "T2": {
        "values": tuple(273.15 + c for c in (30.0, 80.0, 130.0, 180.0, 230.0)),
        "hold": (),
        "reference": 453.15,
    },
}


def _si(name: str, value: Any, *, delta: bool = False) -> float:
    meta = field_meta(ServoParams, name)
    if not meta:
        raise ValueError(f"{name} is not a numeric parameter")
    try:
        return to_si(value, meta["unit"], delta=delta)
    except UnitError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _check_names(names: Iterable[str]) -> None:
    for name in names:
        if name not in ServoParams.model_fields:
            raise ValueError(f"{name} is not a parameter of ServoParams")


def grid_cases(vary: Mapping[str, Sequence[Any]]) -> list[dict[str, float]]:
    """Every combination of the values in ``vary`` (one name: a one-at-a-time sweep)."""
    _check_names(vary)
    names = list(vary)
    values = [[_si(n, v) for v in vary[n]] for n in names]
    for n, vs in zip(names, values, strict=True):
        if not vs:
            raise ValueError(f"vary.{n} has no values")
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]


def monte_carlo_cases(
    base: ServoParams, tolerances: Mapping[str, Mapping[str, Any]], samples: int, seed: int = 0
) -> list[dict[str, float]]:
    """``samples`` draws about ``base``: ``{"p1": {"dist": "uniform", "half_width": "10 kPa"},
    "T2": {"dist": "normal", "sigma": "5 K"}}``. Tolerances are differences (``"10 K"``)."""
    _check_names(tolerances)
    rng = np.random.default_rng(seed)
    draws: dict[str, np.ndarray] = {}
    for name, tol in tolerances.items():
        centre = getattr(base, name)
        dist = tol.get("dist", "uniform")
        if dist == "uniform":
            hw = _si(name, tol.get("half_width", 0.0), delta=True)
            draws[name] = centre + rng.uniform(-hw, hw, samples)
        elif dist == "normal":
            sd = _si(name, tol.get("sigma", 0.0), delta=True)
            draws[name] = centre + rng.normal(0.0, sd, samples)
        else:
            raise ValueError(f"tolerances.{name}.dist = {dist!r}; allowed: uniform, normal")
    return [{n: float(v[k]) for n, v in draws.items()} for k in range(samples)]


def _with_numbers(base: ServoParams, updates: Mapping[str, float]) -> ServoParams:
    """``base`` with numeric ``updates``, each vetted by :func:`~model.params.check_physical`
    (what the fields' validators call); the rest of ``base``, valid already, is not validated
    again. A bad value raises the same :class:`pydantic.ValidationError` as the full validation."""
    try:
        vetted = {n: check_physical(ServoParams, n, float(v), parse=False) for n, v in updates.items()}
    except ValueError:
        return ServoParams.with_values(base, **updates)  # raises the full, field-named error
    return base.model_copy(update=vetted)


_PHYSICAL = frozenset(n for n in ServoParams.model_fields if field_meta(ServoParams, n))  # with units


def apply_case(base: ServoParams, case: Mapping[str, Any], hold: Sequence[str] = ()) -> ServoParams:
    """``base`` with the overrides of ``case``; ``hold=["n"]`` keeps n by scaling d2.

    Overrides that are all physical numbers (the usual sweep or Monte Carlo case) take the quick
    path of :func:`_with_numbers`; anything else (unit strings, choices) the full validation.
    """
    numeric = all(
        name in _PHYSICAL and isinstance(v, (int, float)) and not isinstance(v, bool)
        for name, v in case.items()
    )
    params = _with_numbers(base, case) if numeric else ServoParams.with_values(base, **case)
    if "n" in hold and "d2" not in case:
        params = _with_numbers(params, {"d2": params.d1**2 / (4.0 * base.n * params.lc0)})
    return params


_FLAT_KEYS = tuple((s, tuple(f"{s}.{k}" for k in METRIC_NAMES)) for s in METRIC_SERIES)
_METRIC_READ = operator.attrgetter(*METRIC_NAMES)


def flat_metrics(result: Any) -> dict[str, float | None]:
    """``{"p2.settling_time_2pct": ..., ...}`` for every metric of p2, y and theta."""
    out: dict[str, float | None] = {}
    for s, keys in _FLAT_KEYS:
        out.update(zip(keys, _METRIC_READ(result.metrics[s]), strict=True))
    return out


Task = tuple[dict[str, Any], dict[str, Any], dict[str, Any], Sequence[str], bool]


def run_case(task: Task) -> dict[str, Any]:
    """Simulate one case. ``task = (base, case, scenario, hold, with_series)`` as plain dicts, so
    that it pickles to any worker. Never raises for a bad case: the row says ``ok = False``.

    The one-case form of :func:`model.batch.run_cases`.
    """
    from .batch import run_cases

    base_d, case, scen_d, hold, with_series = task
    try:
        return run_cases(base_d, [case], scen_d, hold, with_series)[0]
    except (ModelError, ValueError) as exc:  # the base or the scenario itself is invalid
        return {**case, "ok": False, "error": error_line(exc)}


def run_study(
    base: ServoParams,
    scenario: Scenario,
    cases: Sequence[Mapping[str, Any]],
    *,
    hold: Sequence[str] = (),
    with_series: bool = False,
    workers: int = 1,
    map: Callable[..., Iterable[list[dict[str, Any]]]] | None = None,
) -> list[dict[str, Any]]:
    """Run every case and return one row per case, in order, with its ``case`` index.

    The cases go in batches (:func:`model.batch.batch_size`, as the server's jobs send them) to
    :func:`model.batch.run_batch`, mapped by :func:`model.batch.pool_map` over ``workers``
    processes (1: in this process), or by ``map`` if given (e.g. a Dask client's ``map``; it gets
    ``run_batch`` and the batches, and returns each batch's rows).
    """
    from .batch import batch_size, batches, pool_map, run_batch

    base_d, scen_d = base.model_dump(), scenario.model_dump()
    size = batch_size(len(cases), workers)
    tasks = [
        (base_d, chunk, scen_d, tuple(hold), with_series) for chunk in batches([dict(c) for c in cases], size)
    ]
    done = (
        list(map(run_batch, tasks)) if map is not None else pool_map(run_batch, tasks, workers, chunksize=1)
    )
    rows = [row for batch in done for row in batch]
    for k, row in enumerate(rows):
        row["case"] = k
    return rows
