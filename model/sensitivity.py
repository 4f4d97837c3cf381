"""Global sensitivity of a Monte Carlo study: Sobol first-order and total indices (SALib).

The tolerances of a Monte Carlo study (``{"p1": {"dist": "uniform", "half_width": "10 kPa"}}``,
``{"T2": {"dist": "normal", "sigma": "5 K"}}``) become SALib's problem; Saltelli's scheme
(:func:`SALib.sample.sobol.sample`, second order) needs ``N (2 D + 2)`` runs for ``N`` base
samples and ``D`` parameters (:func:`runs`). The runs come out in groups of ``2 D + 2`` per base
sample; an output that is not defined in some runs (the response time of a run that does not
settle) is analysed over the groups whose runs all have it, and the result counts the runs left
out and says so. The final angle is always defined.

Sobol's indices: ``S1`` the share of the output's variance due to the parameter alone, ``ST`` the
share it has any part in (with its interactions); the ranking by ``ST`` answers "which tolerance
matters most".
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any, Literal, get_args

import numpy as np

from .params import ServoParams
from .sweeps import _check_names, _si

# an output's name -> the study column it reads (model.sweeps.flat_metrics)
OutputName = Literal["response_time", "final_angle", "overshoot"]
OUTPUTS: dict[str, str] = {
    "response_time": "p2.settling_time_2pct",
    "final_angle": "theta.final_value",
    "overshoot": "theta.overshoot_pct",
}
if set(OUTPUTS) != set(get_args(OutputName)):
    raise RuntimeError("model.sensitivity.OUTPUTS and OutputName list different outputs")
MIN_GROUPS = 2  # base samples an analysis needs at least (the bootstrap needs several)


def runs(samples: int, n_params: int) -> int:
    """The number of runs of Saltelli's scheme: ``N (2 D + 2)``.

    >>> runs(64, 3)
    512
    """
    return samples * (2 * n_params + 2)


def problem(base: ServoParams, tolerances: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """SALib's problem of the tolerances about ``base``: uniform ``[c - hw, c + hw]``, normal
    ``[c, sigma]`` (tolerances are differences: ``"10 K"``)."""
    _check_names(tolerances)
    if not tolerances:
        raise ValueError("tolerances: a sensitivity study needs at least one parameter with a tolerance")
    names, bounds, dists = [], [], []
    for name, tol in tolerances.items():
        centre = float(getattr(base, name))
        dist = tol.get("dist", "uniform")
        if dist == "uniform":
            hw = _si(name, tol.get("half_width", 0.0), delta=True)
            bounds.append([centre - hw, centre + hw])
            dists.append("unif")
        elif dist == "normal":
            bounds.append([centre, _si(name, tol.get("sigma", 0.0), delta=True)])
            dists.append("norm")
        else:
            raise ValueError(f"tolerances.{name}.dist = {dist!r}; allowed: uniform, normal")
        if bounds[-1][1] <= bounds[-1][0] if dist == "uniform" else bounds[-1][1] <= 0:
            raise ValueError(f"tolerances.{name}: a sensitivity study needs a tolerance above zero")
        names.append(name)
    return {"num_vars": len(names), "names": names, "bounds": bounds, "dists": dists}


def saltelli_cases(
    base: ServoParams, tolerances: Mapping[str, Mapping[str, Any]], samples: int, seed: int = 0
) -> list[dict[str, float]]:
    """The ``N (2 D + 2)`` cases of Saltelli's scheme for ``samples = N`` base samples, in SALib's
    order (groups of ``2 D + 2`` per base sample)."""
    from SALib.sample import sobol

    prob = problem(base, tolerances)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SALib warns when N is not a power of 2; any N works
        x = sobol.sample(prob, samples, calc_second_order=True, seed=seed)
    return [dict(zip(prob["names"], map(float, row), strict=True)) for row in x]


def _values(rows: Sequence[Mapping[str, Any]], column: str) -> np.ndarray:
    return np.array([np.nan if (v := r.get(column)) is None or not r.get("ok") else float(v) for r in rows])


def indices(
    base: ServoParams,
    tolerances: Mapping[str, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    outputs: Sequence[str] = tuple(OUTPUTS),
    seed: int = 0,
) -> dict[str, Any]:
    """Sobol indices of each output from the rows of a study of :func:`saltelli_cases` (in case
    order). Per output: ``S1``, ``S1_conf``, ``ST``, ``ST_conf`` by parameter, the ``ranking``
    by ``ST``, ``runs_used``, ``runs_excluded`` and a ``note``; ``None`` with a ``reason`` where
    too few runs have the output."""
    prob = problem(base, tolerances)
    d = prob["num_vars"]
    step = 2 * d + 2
    if len(rows) % step:
        raise ValueError(f"rows: {len(rows)} rows are not whole groups of 2D+2 = {step}")
    out: dict[str, Any] = {"parameters": prob["names"], "runs": len(rows), "base_samples": len(rows) // step}
    for name in outputs:
        if name not in OUTPUTS:
            raise ValueError(f"outputs: {name!r} is not an output; allowed: {', '.join(OUTPUTS)}")
        out[name] = _one(prob, _values(rows, OUTPUTS[name]), step, OUTPUTS[name], seed)
    return out


def _one(prob: dict[str, Any], y: np.ndarray, step: int, column: str, seed: int) -> dict[str, Any]:
    from SALib.analyze import sobol

    groups = y.reshape(-1, step)
    keep = np.all(np.isfinite(groups), axis=1)
    excluded = int(np.sum(~np.isfinite(y)))
    res: dict[str, Any] = {
        "column": column,
        "runs_used": int(keep.sum()) * step,
        "runs_undefined": excluded,
        "runs_excluded": int((~keep).sum()) * step,
    }
    if excluded:
        res["note"] = (
            f"{excluded} runs have no {column} (they did not settle, or failed): the indices are "
            f"computed over the {int(keep.sum())} base samples whose runs all have it"
        )
    if keep.sum() < MIN_GROUPS:
        return {
            **res,
            "S1": None,
            "ST": None,
            "reason": f"fewer than {MIN_GROUPS} base samples have {column}",
        }
    yk = groups[keep].ravel()
    if np.ptp(yk) == 0.0:
        return {**res, "S1": None, "ST": None, "reason": f"{column} does not vary over the runs"}
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        # the bootstrap of the confidence intervals from a Generator: SALib seeds it only for a
        # truthy seed, so an int seed of 0 would leave it unseeded (intervals differing run to run)
        si = sobol.analyze(prob, yk, calc_second_order=True, seed=np.random.default_rng(seed))
    names = prob["names"]
    for key in ("S1", "S1_conf", "ST", "ST_conf"):
        res[key] = {n: float(v) for n, v in zip(names, si[key], strict=True)}
    res["ranking"] = sorted(names, key=lambda n: -res["ST"][n])
    return res
