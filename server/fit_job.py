"""The ``fit`` job kind: one computation (:func:`model.fit.fit`), ``run(spec, progress) -> JSON``.

A fit is not a list of cases: it cannot resume half way, so after a server restart it starts again
from the beginning (the job says so in ``on_restart``). Its progress is the count of model
evaluations against the fit's budget.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from model import Scenario, ServoParams
from model.fit import MAX_NFEV_PER_PARAM, fit, read_csv

from .jobs import KINDS, JobKind, register
from .serialize import jsonable

ON_RESTART = "starts again from the beginning (one computation)"


def budget(n_free: int) -> int:
    """The most model evaluations of a fit of ``n_free`` parameters: the optimiser's budget, the
    first evaluation, the central-difference Jacobian at the optimum and the two plotted runs."""
    return MAX_NFEV_PER_PARAM * (n_free + 1) + 1 + 2 * n_free + 2


def on_restart(kind: str) -> str:
    """What a server restart does to a job of this kind (a job's ``on_restart``)."""
    known = KINDS.get(kind)
    return ON_RESTART if known is not None and known.mode == "single" else "resumes the cases without a row"


def run(spec: dict[str, Any], progress: Callable[[int, int], None]) -> dict[str, Any]:
    """Fit a stored job: ``spec`` is the job's request, its ``data`` and ``free`` with the
    validated ``base`` and ``scenario`` (SI); ``progress(done, total)`` after each evaluation."""
    req = spec
    free = list(req["free"])
    total = budget(len(free))
    result = fit(
        read_csv(req["data"]),
        free,
        ServoParams(**req["base"]),
        Scenario(**req["scenario"]),
        progress=lambda nfev, _rms: progress(min(nfev, total), total),
    )
    return jsonable(result.to_dict())


register(JobKind("fit", "single", run))
