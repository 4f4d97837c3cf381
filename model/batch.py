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

from .params import ServoParams, check_physical, error_line, field_meta
from .scenario import Scenario
from .sweeps import apply_case, flat_metrics
from .system import ModelError, simulate


def _apply_numeric(base: ServoParams, case: Mapping[str, Any], hold: Sequence[str]) -> ServoParams:
    """:func:`~model.sweeps.apply_case` for overrides that are all physical numbers: each new
    value is vetted by :func:`~model.params.check_physical` (what the fields' validators call)
    and the rest of ``base``, valid already, is not validated again."""
    vetted = {}
    for name, value in case.items():
        v = check_physical(ServoParams, name, value, parse=True)
        vetted[name] = check_physical(ServoParams, name, float(v), parse=False)
    params = base.model_copy(update=vetted)
    if "n" in hold and "d2" not in case:
        d2 = params.d1**2 / (4.0 * base.n * params.lc0)
        params = params.model_copy(update={"d2": check_physical(ServoParams, "d2", d2, parse=False)})
    return params


def _numeric(case: Mapping[str, Any]) -> bool:
    return all(
        name in ServoParams.model_fields
        and bool(field_meta(ServoParams, name))
        and isinstance(v, (int, float))
        and not isinstance(v, bool)
        for name, v in case.items()
    )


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
            params = _apply_numeric(base_p, case, hold) if _numeric(case) else apply_case(base_p, case, hold)
            row.update({"d2": params.d2, "n": params.n} if "n" in hold else {})
            r = simulate(params, sc)
            row.update(ok=True, error=None, **flat_metrics(r))
            if with_series:
                row["series"] = {"t": r.t.tolist(), **{k: v.tolist() for k, v in r.series.items()}}
        except (ModelError, ValueError) as exc:
            row.update(ok=False, error=error_line(exc))
        rows.append(row)
    return rows
