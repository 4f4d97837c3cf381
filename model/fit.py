"""Fitting the model to test data: parameter estimates, confidence intervals and correlations.

The data (:func:`read_csv`) is either a time series (``t`` and any of ``p2``, ``y``, ``theta``,
``current``) or a static curve (``p2`` against ``current``, or ``theta`` against ``p2``), with the
units in the headers as the project's own CSV writes them (``p2 [Pa]``; any unit of the same
dimension is converted, ``p2 [kPa gauge]`` too). :func:`fit` frees any numeric parameters of
:class:`~model.params.ServoParams` within their ranges and minimises, by
:func:`scipy.optimize.least_squares`, the residuals of every signal divided by that signal's
range in the data, so that each signal weighs the same whatever its unit.

The statistics come from the Jacobian at the optimum: the covariance
``s^2 (J^T J)^-1`` with ``s^2`` the residual variance, the 95 % intervals from Student's t, and
the correlation matrix. Two parameters whose correlation is within :data:`CORRELATED` of +-1
(or a Jacobian that is rank deficient) cannot be told apart by the data: the result says
``identifiable = False`` and names them, rather than return a confident answer.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .actuator import static_opening
from .flow import static_pressure
from .params import ServoParams, field_meta
from .results import SERIES
from .scenario import Scenario
from .system import ModelError, simulate
from .torque_motor import gap
from .units import UnitError, to_si

FloatArray = NDArray[np.float64]

TIME_SIGNALS: tuple[str, ...] = ("p2", "y", "theta", "current")
# a static curve: (abscissa, ordinate) -> its name
STATIC_CURVES: dict[tuple[str, str], str] = {
    ("current", "p2"): "p2_of_current",
    ("p2", "theta"): "theta_of_p2",
}
MIN_POINTS = 5
CORRELATED = 0.99  # |correlation| above this: the two parameters are not identifiable apart
RANK_TOL = 1e-9  # singular values of the scaled Jacobian below this times the largest: rank deficient
CONFIDENCE = 0.95
PENALTY = 10.0  # residual (in ranges) of a point whose run failed: far worse than any fit
MAX_NFEV_PER_PARAM = 40
# relative step of the finite differences: well above the integrator's tolerance (rtol 1e-6),
# so that the Jacobian is the model's slope, not the solver's noise
DIFF_STEP = 1e-3


class DataError(ValueError):
    """Test data that cannot be fitted; the message names the column or the row."""


@dataclass(frozen=True)
class FitData:
    """Test data in SI: the abscissa ``x`` (``t``, ``current`` or ``p2``) and the signals on it."""

    kind: Literal["time_series", "static"]
    x_name: str
    x: FloatArray
    signals: dict[str, FloatArray]
    units: dict[str, str]
    warnings: list[str] = field(default_factory=list)

    @property
    def n_points(self) -> int:
        return int(self.x.size)


def _header(cell: str, col: int) -> tuple[str, str]:
    """``"p2 [kPa gauge]"`` -> ``("p2", "kPa gauge")``; a column without a unit is refused."""
    text = cell.strip()
    if "[" not in text or not text.endswith("]"):
        raise DataError(
            f"column {col + 1} {text!r}: no unit; write it as the project's CSV does, e.g. 'p2 [Pa]'"
        )
    name, unit = text[:-1].split("[", 1)
    return name.strip(), unit.strip()


def _converter(name: str, unit: str) -> tuple[float, float]:
    """``(scale, offset)`` with ``si = value * scale + offset`` for a column's unit."""
    si = SERIES[name][0]
    try:
        zero = to_si(f"0 {unit}", si) if unit != si else 0.0
        one = to_si(f"1 {unit}", si) if unit != si else 1.0
    except UnitError as exc:
        raise DataError(f"column {name!r}: unknown unit [{unit}] ({exc}); the SI unit is [{si}]") from None
    return one - zero, zero


def _table(text: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header cells and the data rows with their line numbers (comments and blanks skipped)."""
    rows = [
        (k + 1, cells)
        for k, cells in enumerate(csv.reader(io.StringIO(text)))
        if cells and any(c.strip() for c in cells) and not cells[0].lstrip().startswith("#")
    ]
    if not rows:
        raise DataError("the data has no header row (e.g. 't [s],p2 [Pa]')")
    return rows[0][1], rows[1:]


def _column(rows: list[tuple[int, list[str]]], j: int, name: str) -> FloatArray:
    out = np.empty(len(rows))
    for k, (line, cells) in enumerate(rows):
        cell = cells[j].strip() if j < len(cells) else ""
        try:
            v = float(cell)
        except ValueError:
            raise DataError(f"row {line}, column {name!r}: {cell!r} is not a number") from None
        if not math.isfinite(v):
            raise DataError(f"row {line}, column {name!r}: {cell!r} is not a finite number (NaN or inf)")
        out[k] = v
    return out


def _kind(names: set[str]) -> tuple[Literal["time_series", "static"], str, list[str]]:
    if "t" in names:
        sig = [s for s in TIME_SIGNALS if s in names]
        if not sig:
            raise DataError(f"missing columns: a time series needs t and any of {', '.join(TIME_SIGNALS)}")
        return "time_series", "t", sig
    for x, y in STATIC_CURVES:
        if x in names and y in names:
            return "static", x, [y]
    raise DataError(
        f"missing columns: got {', '.join(sorted(names)) or 'none'}; need t and any of "
        f"{', '.join(TIME_SIGNALS)} (a time series), or current and p2, or p2 and theta (a static curve)"
    )


def read_csv(text: str) -> FitData:
    """Parse test data; every problem raises :class:`DataError` naming the column or the row.

    Columns other than ``t``, ``p2``, ``y``, ``theta`` and ``current`` are ignored (a warning
    says which), so a CSV the project wrote can be fitted as it is.
    """
    head, rows = _table(text)
    cols: dict[str, int] = {}
    units: dict[str, str] = {}
    ignored = []
    for j, cell in enumerate(head):
        name, unit = _header(cell, j)
        if name in cols:
            raise DataError(f"column {name!r} appears twice")
        if name in ("t", *TIME_SIGNALS):
            cols[name], units[name] = j, unit
        else:
            ignored.append(name)
    kind, x_name, sig = _kind(set(cols))
    if len(rows) < MIN_POINTS:
        raise DataError(f"too few points: {len(rows)} rows; at least {MIN_POINTS} are needed")
    data: dict[str, FloatArray] = {}
    for name in (x_name, *sig):
        scale, offset = _converter(name, units[name])
        data[name] = _column(rows, cols[name], name) * scale + offset
    x = data.pop(x_name)
    if kind == "time_series":
        steps = np.diff(x)
        if (bad := np.flatnonzero(steps <= 0)).size:
            k = int(bad[0]) + 1
            raise DataError(
                f"row {rows[k][0]}, column 't': time {x[k]:g} s does not increase (previous {x[k - 1]:g} s)"
            )
        if x[0] < 0:
            raise DataError(f"row {rows[0][0]}, column 't': time {x[0]:g} s is before the run starts (0 s)")
    for name, v in data.items():
        if np.ptp(v) == 0.0:
            raise DataError(f"column {name!r} is constant ({v[0]:g}): it carries nothing to fit")
    warnings = [f"columns ignored: {', '.join(ignored)}"] if ignored else []
    return FitData(kind, x_name, x, data, {k: SERIES[k][0] for k in (x_name, *data)}, warnings)


def model_signals(params: ServoParams, scenario: Scenario, data: FitData) -> dict[str, FloatArray]:
    """The model's values of the data's signals at the data's abscissa (SI)."""
    if data.kind == "static":
        if data.x_name == "current":
            return {"p2": np.asarray(static_pressure(gap(data.x, params), params), dtype=float)}
        return {"theta": np.asarray(static_opening(data.x, params), dtype=float)}
    t = data.x
    sc = scenario.model_copy(update={"t_end": float(t[-1])})
    grid = t if t[0] == 0.0 else np.concatenate([[0.0], t])
    r = simulate(params, sc, t_eval=grid)
    k = 0 if t[0] == 0.0 else 1
    return {s: np.asarray(r[s][k:], dtype=float) for s in data.signals}


@dataclass(frozen=True)
class FitResult:
    """Estimates, intervals and correlation of a fit, and the curves to plot."""

    names: list[str]
    values: FloatArray
    initial: FloatArray
    ci_low: list[float | None]
    ci_high: list[float | None]
    correlation: list[list[float | None]]
    rms_pct: float
    rms_pct_by_signal: dict[str, float]
    rms_pct_initial: float
    identifiable: bool
    warnings: list[str]
    nfev: int
    dof: int
    plot: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The output contract: estimates, correlation, rms_pct, identifiable, warnings (+ details)."""
        estimates = {
            n: {
                "value": float(v),
                "ci_low": lo,
                "ci_high": hi,
                "unit": field_meta(ServoParams, n).get("unit"),
                "initial": float(v0),
            }
            for n, v, lo, hi, v0 in zip(
                self.names, self.values, self.ci_low, self.ci_high, self.initial, strict=True
            )
        }
        return {
            "estimates": estimates,
            "correlation": self.correlation,
            "parameters": self.names,
            "rms_pct": self.rms_pct,
            "rms_pct_by_signal": self.rms_pct_by_signal,
            "rms_pct_initial": self.rms_pct_initial,
            "identifiable": self.identifiable,
            "warnings": self.warnings,
            "confidence": CONFIDENCE,
            "nfev": self.nfev,
            "dof": self.dof,
            "plot": self.plot,
        }


def free_bounds(free: Sequence[str], base: ServoParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Initial values and bounds (from ServoParams) of the free parameters; unknown names refused."""
    if not free:
        raise ValueError("free: name at least one parameter to fit, e.g. C1,Fc,By")
    x0, lo, hi = [], [], []
    for name in free:
        meta = field_meta(ServoParams, name) if name in ServoParams.model_fields else {}
        value = getattr(base, name, None)
        if not meta or not isinstance(value, float):
            raise ValueError(f"free: {name!r} is not a numeric parameter (see `apu-servo params`)")
        if list(free).count(name) > 1:
            raise ValueError(f"free: {name!r} is named twice")
        lo.append(meta.get("minimum", -math.inf))
        hi.append(meta.get("maximum", math.inf))
        x0.append(value)
    return np.array(x0), np.array(lo, dtype=float), np.array(hi, dtype=float)


def _scales(x0: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    return np.where(x0 != 0.0, np.abs(x0), 1e-3 * span)


class _Objective:
    """Residuals (in ranges of the data) of the scaled free parameters ``u = x / scale``."""

    def __init__(
        self,
        data: FitData,
        free: Sequence[str],
        base: ServoParams,
        scenario: Scenario,
        scale: FloatArray,
        progress: Callable[[int, float], None] | None,
    ) -> None:
        self.data, self.free, self.base, self.scenario, self.scale = data, list(free), base, scenario, scale
        self.ranges = {s: float(np.ptp(v)) for s, v in data.signals.items()}
        self.progress = progress
        self.nfev = 0
        self.failures = 0

    def params(self, u: FloatArray) -> ServoParams:
        return self.base.model_copy(update=dict(zip(self.free, map(float, u * self.scale), strict=True)))

    def signals(self, u: FloatArray) -> dict[str, FloatArray] | None:
        try:
            return model_signals(self.params(u), self.scenario, self.data)
        except (ModelError, ValueError):
            return None

    def __call__(self, u: FloatArray) -> FloatArray:
        self.nfev += 1
        sig = self.signals(u)
        if sig is None:
            self.failures += 1
            r = np.full(len(self.ranges) * self.data.n_points, PENALTY)
        else:
            r = np.concatenate([(sig[s] - self.data.signals[s]) / self.ranges[s] for s in self.ranges])
            r = np.where(np.isfinite(r), r, PENALTY)
        if self.progress is not None:
            self.progress(self.nfev, float(np.sqrt(np.mean(r**2))))
        return r

    def rms_pct(self, r: FloatArray) -> tuple[float, dict[str, float]]:
        m = self.data.n_points
        by = {
            s: 100.0 * float(np.sqrt(np.mean(r[k * m : (k + 1) * m] ** 2))) for k, s in enumerate(self.ranges)
        }
        return 100.0 * float(np.sqrt(np.mean(r**2))), by


def _jacobian(obj: _Objective, u: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Central differences of the residuals at ``u`` (one-sided at a bound)."""
    cols = []
    for k in range(u.size):
        h = DIFF_STEP * max(abs(u[k]), 1.0)
        up, dn = u.copy(), u.copy()
        up[k] = min(u[k] + h, hi[k])
        dn[k] = max(u[k] - h, lo[k])
        cols.append((obj(up) - obj(dn)) / (up[k] - dn[k]))
    return np.column_stack(cols)


def _statistics(
    jac_u: FloatArray, r: FloatArray, scale: FloatArray, names: list[str]
) -> tuple[FloatArray | None, list[list[float | None]], int, list[str]]:
    """Covariance (SI), correlation, degrees of freedom and warnings from the Jacobian at the optimum."""
    m, n = jac_u.shape
    dof = m - n
    _, sv, vt = np.linalg.svd(jac_u, full_matrices=False)
    warnings: list[str] = []
    if sv[0] == 0.0 or sv[-1] < RANK_TOL * sv[0]:
        weak = [names[k] for k in np.flatnonzero(np.abs(vt[-1]) > 0.1)]
        warnings.append(
            "the Jacobian is rank deficient: the data do not constrain "
            + ("the combination of " if len(weak) > 1 else "")
            + ", ".join(weak)
            + "; their intervals do not exist"
        )
        corr: list[list[float | None]] = [[None] * n for _ in range(n)]
        return None, corr, dof, warnings
    s2 = float(r @ r) / dof
    cov_u = s2 * (vt.T / sv**2) @ vt
    cov = cov_u * np.outer(scale, scale)
    sd = np.sqrt(np.diag(cov))
    c = cov / np.outer(sd, sd)
    np.fill_diagonal(c, 1.0)
    return cov, [[float(v) for v in row] for row in c], dof, warnings


def _correlated(corr: list[list[float | None]], names: list[str]) -> list[str]:
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            c = corr[i][j]
            if c is not None and abs(c) > CORRELATED:
                out.append(
                    f"{names[i]} and {names[j]} are correlated at {c:+.4f}: the data fix only a "
                    f"combination of them (such as a product or a ratio), not each one; fix one "
                    f"of them (--set) and free the other"
                )
    return out


def check(data: FitData, free: Sequence[str], base: ServoParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Refuse a fit that cannot run (``free`` names, too few points for them) before it runs;
    returns :func:`free_bounds`."""
    bounds = free_bounds(free, base)
    n = len(free)
    if data.n_points * len(data.signals) <= n + 1:
        raise DataError(
            f"too few points: {data.n_points} rows of {len(data.signals)} signal(s) for {n} free "
            f"parameters; need more than {n + 1} values"
        )
    return bounds


def fit(
    data: FitData,
    free: Sequence[str],
    base: ServoParams | None = None,
    scenario: Scenario | None = None,
    *,
    progress: Callable[[int, float], None] | None = None,
    max_nfev: int | None = None,
) -> FitResult:
    """Fit the parameters named in ``free`` (starting from ``base``, within their ranges) to
    ``data`` under ``scenario`` (a time series; a static curve needs none).

    ``progress(nfev, rms)`` is called after every model evaluation (``rms`` in ranges).
    """
    from scipy import stats
    from scipy.optimize import least_squares

    base = base or ServoParams()
    scenario = scenario or Scenario()
    x0, lo, hi = check(data, free, base)
    names = list(free)
    n = len(names)
    scale = _scales(x0, lo, hi)
    u0 = np.clip(x0, lo, hi) / scale
    obj = _Objective(data, names, base, scenario, scale, progress)
    r0 = obj(u0)
    res = least_squares(
        obj,
        u0,
        bounds=(lo / scale, hi / scale),
        x_scale="jac",
        diff_step=np.full(n, DIFF_STEP),
        max_nfev=max_nfev or MAX_NFEV_PER_PARAM * (n + 1),
    )
    x = res.x * scale
    jac = _jacobian(obj, res.x, lo / scale, hi / scale)
    cov, corr, dof, warnings = _statistics(jac, res.fun, scale, names)
    warnings = [*data.warnings, *warnings, *_correlated(corr, names)]
    if cov is not None:
        half = stats.t.ppf(0.5 + CONFIDENCE / 2, dof) * np.sqrt(np.diag(cov))
        ci_low: list[float | None] = [float(v) for v in x - half]
        ci_high: list[float | None] = [float(v) for v in x + half]
    else:
        ci_low = ci_high = [None] * n
    for k, name in enumerate(names):
        if np.isclose(x[k], lo[k]) or np.isclose(x[k], hi[k]):
            warnings.append(f"{name} = {x[k]:g} ends on a bound of its range ({lo[k]:g} .. {hi[k]:g})")
    if not res.success:
        warnings.append(f"the optimiser stopped before converging: {res.message}")
    if obj.failures:
        warnings.append(f"{obj.failures} model evaluations failed (penalised) during the fit")
    rms, by = obj.rms_pct(res.fun)
    fitted = obj.signals(res.x) or {}
    initial = obj.signals(u0) or {}
    plot = {
        "x_name": data.x_name,
        "units": data.units,
        "x": data.x,
        "data": data.signals,
        "initial": initial,
        "fitted": fitted,
    }
    return FitResult(
        names=names,
        values=x,
        initial=x0,
        ci_low=ci_low,
        ci_high=ci_high,
        correlation=corr,
        rms_pct=rms,
        rms_pct_by_signal=by,
        rms_pct_initial=obj.rms_pct(r0)[0],
        identifiable=cov is not None and not any("correlated" in w for w in warnings),
        warnings=warnings,
        nfev=obj.nfev,
        dof=dof,
        plot=plot,
    )
