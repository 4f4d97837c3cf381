"""Many cases in one call, and the one way to spread calls over worker processes.

A sweep or Monte Carlo case costs about a millisecond of integration on the compiled path, so the
per-case overheads around it matter: validating the base parameters and the scenario again for
every case, and (on a pool or a cluster) one task per case. :func:`run_cases` validates the base
and the scenario once per batch and returns exactly the rows :func:`~model.sweeps.run_case`
returns, case by case, so a worker gets hundreds of cases per task.

The pool helpers are shared by every caller that maps work onto processes (the CLI's sweep and
:func:`model.sweeps.run_study`, the validation report, the server's job runner):
:func:`batch_size` and :func:`batches` cut a list of cases into tasks, :func:`process_pool` builds
the executor, :func:`pool_map` maps a function over items in order.
"""

from __future__ import annotations

import math
import multiprocessing
import operator
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

import numpy as np

from .metrics import METRIC_NAMES, REASONS
from .params import ServoParams, error_line
from .results import METRIC_SERIES
from .scenario import COMPILED_METHOD, Scenario
from .sweeps import apply_case, flat_metrics
from .system import ModelError, load_compiled, simulate

T = TypeVar("T")
R = TypeVar("R")

BATCH_CAP = 256  # cases per task at most: a task stays well under a second


def batch_size(n_items: int, slots: int, cap: int = BATCH_CAP) -> int:
    """Items per task: about four tasks per worker slot (so that the slots stay busy to the end),
    at least 1 and at most ``cap``.

    >>> batch_size(1000, 2), batch_size(3, 4), batch_size(10**6, 8)
    (125, 1, 256)
    """
    return max(1, min(cap, n_items // (4 * max(1, slots))))


def batches(items: Sequence[T], size: int) -> list[list[T]]:
    """``items`` cut into consecutive lists of ``size`` (the last may be shorter).

    >>> batches([0, 1, 2, 3, 4], 2)
    [[0, 1], [2, 3], [4]]
    """
    return [list(items[a : a + size]) for a in range(0, len(items), size)]


def process_pool(
    workers: int,
    *,
    spawn: bool = False,
    initializer: Callable[..., object] | None = None,
    initargs: tuple[Any, ...] = (),
) -> ProcessPoolExecutor:
    """A process pool of ``workers``. ``spawn=True`` starts fresh interpreters instead of forking
    (a process with threads, such as the server, must not fork)."""
    ctx = multiprocessing.get_context("spawn") if spawn else None
    return ProcessPoolExecutor(workers, mp_context=ctx, initializer=initializer, initargs=initargs)


def pool_map(
    fn: Callable[[T], R], items: Sequence[T], workers: int = 1, *, chunksize: int | None = None
) -> list[R]:
    """``[fn(x) for x in items]``, in order: in this process when ``workers <= 1`` or there is at
    most one item, else on a :func:`process_pool` of ``workers`` whose ``map`` sends the items in
    chunks (default :func:`batch_size`). ``fn`` and the items must pickle.

    >>> pool_map(abs, [-1, 2, -3])
    [1, 2, 3]
    """
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with process_pool(workers) as pool:
        return list(pool.map(fn, items, chunksize=chunksize or batch_size(len(items), workers)))


EXTEND_UP_TO = 60.0  # s: a study extends a run still moving up to this (the server's default limit)


def simulate_until_settled(
    params: ServoParams, sc: Scenario, extend_to: float = EXTEND_UP_TO, *, series: bool = True
) -> Any:
    """:func:`simulate`, and again with t_end doubled while a metric series is ``still_moving``
    (model.metrics) and the doubled t_end stays within ``extend_to``: a study reports a case's
    settling time once the run has settled, or that it did not. The result's ``scenario.t_end``
    says how long it ran. ``series=False``: only the metrics are wanted (:func:`simulate`)."""
    r = simulate(params, sc, series=series)
    while any(m.reason == "still_moving" for m in r.metrics.values()) and 2 * sc.t_end <= extend_to:
        sc = sc.model_copy(update={"t_end": 2 * sc.t_end})
        r = simulate(params, sc, series=series)
    return r


def run_cases(
    base: Mapping[str, Any] | ServoParams,
    cases: Sequence[Mapping[str, Any]],
    scenario: Mapping[str, Any] | Scenario,
    hold: Sequence[str] = (),
    with_series: bool = False,
) -> list[dict[str, Any]]:
    """One row per case, as :func:`model.sweeps.run_case` gives (never raises for a bad case).

    ``base`` and ``scenario`` are validated once (plain dicts pickle to any worker); an invalid
    base or scenario raises. A run still moving at its end is extended
    (:func:`simulate_until_settled`); ``t_end`` in the row is how long it ran.
    """
    base_p = base if isinstance(base, ServoParams) else ServoParams(**base)
    sc = scenario if isinstance(scenario, Scenario) else Scenario(**scenario)
    if sc.solver.method == COMPILED_METHOD:
        load_compiled()
    rows = []
    for case in cases:
        row: dict[str, Any] = {**case}
        try:
            params = apply_case(base_p, case, hold)
            row.update({"d2": params.d2, "n": params.n} if "n" in hold else {})
            r = simulate_until_settled(params, sc, series=with_series)
            row.update(ok=True, error=None, t_end=r.scenario.t_end, **flat_metrics(r))
            if with_series:
                row["series"] = {"t": r.t.tolist(), **{k: v.tolist() for k, v in r.series.items()}}
        except (ModelError, ValueError) as exc:
            row.update(ok=False, error=error_line(exc))
        rows.append(row)
    return rows


ARRAY_COLUMNS = ("t_end", *(f"{s}.{k}" for s in METRIC_SERIES for k in METRIC_NAMES))


_ROW_READ = operator.itemgetter(*ARRAY_COLUMNS)
_REASON_AT = tuple(j for j, c in enumerate(ARRAY_COLUMNS) if c.endswith(".reason"))


def _numbers(row: Mapping[str, Any]) -> list[Any]:
    """A row's values of :data:`ARRAY_COLUMNS` as numbers: None as NaN, a reason as its index in
    :data:`model.metrics.REASONS` (``settled``, a bool, becomes 1.0 or 0.0 in the array)."""
    values = list(_ROW_READ(row))
    for j in _REASON_AT:
        if values[j] is not None:
            values[j] = REASONS.index(values[j])
    return [math.nan if v is None else v for v in values]


def run_array(
    base: Mapping[str, Any] | ServoParams,
    names: Sequence[str],
    values: Any,
    scenario: Mapping[str, Any] | Scenario,
    hold: Sequence[str] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`run_cases` for a batch given as arrays: case k sets ``names[j]`` to
    ``values[k, j]`` (SI). Returns ``(ok, out)``: a boolean array of the cases that ran, and
    ``out[k, c]``, case k's value of :data:`ARRAY_COLUMNS` ``[c]`` (NaN where its row has none;
    ``settled`` 1 or 0, a ``reason`` its index in :data:`model.metrics.REASONS`).

    A task of thousands of cases pickles as one base, one scenario and one 2-D array, and its
    answer as two arrays, not as a dict per case. The numbers are those of :func:`run_cases`.
    """
    block = np.asarray(values, dtype=float).reshape(-1, len(names))
    cases = [dict(zip(names, v, strict=True)) for v in block.tolist()]
    rows = run_cases(base, cases, scenario, hold)
    ok = np.array([bool(r["ok"]) for r in rows], dtype=bool)
    out = np.full((len(rows), len(ARRAY_COLUMNS)), np.nan)
    for k, r in enumerate(rows):
        if r["ok"]:
            out[k] = _numbers(r)
    return ok, out


Batch = tuple[Mapping[str, Any], Sequence[Mapping[str, Any]], Mapping[str, Any], Sequence[str], bool]


def run_batch(task: Batch) -> list[dict[str, Any]]:
    """:func:`run_cases` on one picklable ``(base, cases, scenario, hold, with_series)``; never
    raises: an invalid base or scenario gives every case a row with ``ok = False``."""
    base, cases, scenario, hold, with_series = task
    try:
        return run_cases(base, cases, scenario, hold, with_series)
    except (ModelError, ValueError) as exc:
        return [{**case, "ok": False, "error": error_line(exc)} for case in cases]
