"""Many cases in one call: the batch form of :func:`model.sweeps.run_case`.

A sweep or Monte Carlo case costs about a millisecond of integration on the compiled path, so the
per-case overheads around it matter: validating the base parameters and the scenario again for
every case, and (on a cluster) one task per case. :func:`run_cases` validates the base and the
scenario once per batch and returns exactly the rows :func:`~model.sweeps.run_case` returns,
case by case, so a job can hand a worker hundreds of cases per task.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .params import ServoParams, error_line
from .scenario import Scenario
from .sweeps import apply_case, flat_metrics
from .system import ModelError, simulate


def run_cases(
    base: Mapping[str, Any] | ServoParams,
    cases: Sequence[Mapping[str, Any]],
    scenario: Mapping[str, Any] | Scenario,
    hold: Sequence[str] = (),
    with_series: bool = False,
) -> list[dict[str, Any]]:
    """One row per case, as :func:`model.sweeps.run_case` gives (never raises for a bad case).

    ``base`` and ``scenario`` are validated once (plain dicts pickle to any worker).
    """
    base_p = base if isinstance(base, ServoParams) else ServoParams(**base)
    sc = scenario if isinstance(scenario, Scenario) else Scenario(**scenario)
    rows = []
    for case in cases:
        row: dict[str, Any] = {**case}
        try:
            params = apply_case(base_p, case, hold)
            row.update({"d2": params.d2, "n": params.n} if "n" in hold else {})
            r = simulate(params, sc)
            row.update(ok=True, error=None, **flat_metrics(r))
            if with_series:
                row["series"] = {"t": r.t.tolist(), **{k: v.tolist() for k, v in r.series.items()}}
        except (ModelError, ValueError) as exc:
            row.update(ok=False, error=error_line(exc))
        rows.append(row)
    return rows
