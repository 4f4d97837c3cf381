"""Step-response metrics, with MATLAB ``stepinfo``'s convention for a non-zero initial value.

Every level and band is a fraction of the change ``|final - initial|``, never of ``|final|``: on p2
in Pa absolute the two differ by about 25 %. The final value is the last sample. A settling time is
``None`` when the signal leaves its band within the last 5 % of the run (not settled). Times are
measured from the step (``t_step``, 0 by default) and crossing times are interpolated linearly
between samples.

The paper's "response time" (0.632 s at the baseline) is ``settling_time_2pct`` of p2.

Settled or not
--------------
Every metric set says whether the signal ``settled`` and, if not, the ``reason``, one of a closed
list (:data:`REASONS`; add to it only with a documented reason), with its figures in ``detail``:

``limit_cycle``
    Two or more exits from the 2 % band in the second half of the run. ``detail``: ``min``,
    ``max`` (of the signal over the second half), ``amplitude`` (half of max - min) and
    ``period`` (the mean time between upward crossings of the middle level; null with fewer than
    two).
``still_moving``
    The signal's rate over the last 10 % of the run (a least-squares slope) would carry it out of
    the 2 % band within another tenth of the run, or it enters its 2 % band only within the last
    5 % of the run (the older rule, which is the same fact seen from the band). ``detail``:
    ``rate`` (signal units per second).
``saturated``
    The current sits at a limit (0 or i_max) over the last 10 % of the run while the signal has
    not settled, or ends on a stop (the run decides: :func:`judge`).
``on_stop``
    The plate ends on an end stop while the target lies inside the travel (the run decides:
    :func:`judge`; only the kinds with a target).

The first that applies, in the order limit_cycle, saturated, still_moving, on_stop, is the reason.
A signal that has not settled has null settling times; the rise time, t63 and overshoot keep
their stepinfo definitions (the page flags them).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

METRIC_NAMES = (
    "initial_value",
    "final_value",
    "rise_time",
    "settling_time_2pct",
    "settling_time_5pct",
    "t63",
    "overshoot_pct",
    "undershoot_pct",
    "peak",
    "peak_time",
    "settled",
    "reason",
)
REASONS = ("limit_cycle", "still_moving", "saturated", "on_stop")
BAND_SETTLED = 0.02  # the band that decides whether a signal settled (fraction of the change)


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one signal's step response (SI units of the signal; times in s)."""

    initial_value: float
    final_value: float
    rise_time: float | None
    settling_time_2pct: float | None
    settling_time_5pct: float | None
    t63: float | None
    overshoot_pct: float | None
    undershoot_pct: float | None
    peak: float
    peak_time: float
    settled: bool = True
    reason: str | None = None
    detail: dict[str, float | None] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@njit(cache=True, error_model="numpy")  # a flat signal divides by zero: NaN, not an exception
def _scan(t: np.ndarray, y: np.ndarray, levels: np.ndarray, bands: np.ndarray) -> tuple:  # type: ignore[type-arg]
    """The sample work of :func:`step_metrics` in one compiled pass over ``y(t)`` (from the step).

    Returns (index of the peak deviation, the first times s reaches each level, the settling
    times of each band from t[0], max s, min s) with s = (y - y[0]) / (y[-1] - y[0]); NaN
    stands for "never" (a crossing) and "within the last 5 %" (a settling time). NaN samples are
    skipped.
    """
    n = y.shape[0]
    y0 = y[0]
    change = y[n - 1] - y0
    k_peak, dev_max = 0, -1.0
    s_max, s_min = -np.inf, np.inf
    crossed = np.full(levels.shape[0], np.nan)
    for j in range(n):
        dev = abs(y[j] - y0)
        if dev > dev_max:
            k_peak, dev_max = j, dev
        s = (y[j] - y0) / change
        s_max = max(s_max, s)
        s_min = min(s_min, s)
        for m in range(levels.shape[0]):
            if np.isnan(crossed[m]) and s >= levels[m]:
                if j == 0:
                    crossed[m] = t[0]
                else:
                    s_prev = (y[j - 1] - y0) / change
                    frac = (levels[m] - s_prev) / (s - s_prev) if s != s_prev else 1.0
                    crossed[m] = t[j - 1] + frac * (t[j] - t[j - 1])
    settled = np.zeros(bands.shape[0])  # 0: never outside its band
    for m in range(bands.shape[0]):
        band = bands[m]
        for j in range(n - 1, -1, -1):
            e0 = abs((y[j] - y0) / change - 1.0)
            if not e0 > band:
                continue
            if j >= n - 1:
                settled[m] = np.nan
                break
            # interpolate where |err| re-enters the band between samples j and j+1
            e1 = abs((y[j + 1] - y0) / change - 1.0)
            frac = (e0 - band) / (e0 - e1) if e0 != e1 else 1.0
            ts = t[j] + frac * (t[j + 1] - t[j])
            settled[m] = np.nan if ts > t[n - 1] - 0.05 * (t[n - 1] - t[0]) else ts - t[0]
            break
    return k_peak, crossed, settled, s_max, s_min


_LEVELS = np.array([0.1, 0.632, 0.9])
_BANDS = np.array([0.02, 0.05])


@njit(cache=True)
def _tail(t: np.ndarray, y: np.ndarray, band: float) -> tuple:  # type: ignore[type-arg]
    """The sample work of :func:`_unsettled` in one compiled pass over the run's second half.

    Returns (exits from the band ``|y - y[-1]| > band`` in the second half, its min, its max, the
    mean time between upward crossings of their middle (NaN with fewer than two), the
    least-squares slope of y over the last 10 % of the run (0 with fewer than two samples)).
    """
    n = y.shape[0]
    span = t[n - 1] - t[0]
    h = 0  # the second half: t >= t[0] + span / 2
    while h < n and not t[h] >= t[0] + 0.5 * span:
        h += 1
    exits = 0
    lo, hi = np.inf, -np.inf
    for j in range(h, n):
        lo = min(lo, y[j])
        hi = max(hi, y[j])
        if j > h and not abs(y[j - 1] - y[n - 1]) > band and abs(y[j] - y[n - 1]) > band:
            exits += 1
    mid = 0.5 * (lo + hi)
    first, last, ups = np.nan, np.nan, 0
    for j in range(h, n - 1):
        if y[j] < mid and y[j + 1] >= mid:
            if ups == 0:
                first = t[j]
            last = t[j]
            ups += 1
    period = (last - first) / (ups - 1) if ups >= 2 else np.nan
    m = 0  # the last 10 %: t >= t[-1] - span / 10
    tm, ym = 0.0, 0.0
    for j in range(n):
        if t[j] >= t[n - 1] - 0.1 * span:
            m += 1
            tm += t[j]
            ym += y[j]
    rate = 0.0
    if m >= 2:
        tm, ym = tm / m, ym / m
        stt, sty = 0.0, 0.0
        for j in range(n):
            if t[j] >= t[n - 1] - 0.1 * span:
                stt += (t[j] - tm) * (t[j] - tm)
                sty += (t[j] - tm) * (y[j] - ym)
        rate = sty / stt if stt > 0.0 else 0.0
    return exits, lo, hi, period, rate


def _compiled_or_python(fn: Any, *args: Any) -> tuple:  # type: ignore[type-arg]
    """``fn(*args)`` compiled once this process has it (:func:`warm_up`), else its Python form
    (the same loop, milliseconds): metrics never wait for a compile."""
    if fn.overloads:  # (cheaper to ask than .signatures)
        return fn(*args)  # type: ignore[no-any-return]
    with np.errstate(divide="ignore", invalid="ignore"):
        return fn.py_func(*args)  # type: ignore[no-any-return]


def _scan_now(t: np.ndarray, y: np.ndarray) -> tuple:  # type: ignore[type-arg]
    """:func:`_scan` of ``y(t)`` at the module's levels and bands."""
    return _compiled_or_python(_scan, t, y, _LEVELS, _BANDS)


def _tail_now(t: np.ndarray, y: np.ndarray, band: float) -> tuple:  # type: ignore[type-arg]
    """:func:`_tail` of ``y(t)``."""
    return _compiled_or_python(_tail, t, y, band)


def compiled_ready() -> bool:
    """Whether this process has :func:`_scan` and :func:`_tail` compiled (or loaded), so metrics
    take the fast pass."""
    return bool(_scan.overloads and _tail.overloads)


def warm_up() -> None:
    """Compile :func:`_scan` and :func:`_tail` (or load them from numba's disk cache)."""
    t = np.array([0.0, 1.0])
    _scan(t, t, _LEVELS, _BANDS)
    _tail(t, t, 0.02)


def _opt(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def step_metrics(t: Any, y: Any, *, t_step: float = 0.0) -> StepMetrics:
    """Metrics of the step response ``y(t)`` for a step at ``t_step``.

    Parameters
    ----------
    t, y : array_like
        Sample times (increasing) and the signal.
    t_step : float
        Time of the step; times are reported from it, and samples before it are ignored.

    Examples
    --------
    >>> t = np.linspace(0, 10, 10001)
    >>> m = step_metrics(t, 100 + 5 * (1 - np.exp(-t)))
    >>> round(m.t63, 3), round(m.settling_time_2pct, 2)
    (1.0, 3.91)
    """
    t = np.ascontiguousarray(t, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if t_step > t[0]:
        i0 = int(np.searchsorted(t, t_step, side="left"))
        t, y = t[i0:], y[i0:]
    y_init, y_final = float(y[0]), float(y[-1])
    scale = abs(y_final - y_init)
    k, crossed, settled, s_max, s_min = _scan_now(t, y)
    peak, peak_time = float(y[k]), float(t[k]) - t_step
    if scale <= 1e-12 * max(1.0, abs(y_final)):
        return StepMetrics(y_init, y_final, None, 0.0, 0.0, None, 0.0, 0.0, peak, peak_time)
    t10, t63, t90 = (None if math.isnan(c) else c for c in crossed.tolist())
    st2, st5 = settled.tolist()
    reason, detail = _unsettled(t, y, scale, late=math.isnan(st2))
    ok = reason is None
    return StepMetrics(
        y_init,
        y_final,
        None if t10 is None or t90 is None else t90 - t10,  # rise_time
        _opt(st2) if ok else None,  # settling_time_2pct
        _opt(st5) if ok else None,  # settling_time_5pct
        None if t63 is None else t63 - t_step,
        max(0.0, (float(s_max) - 1.0) * 100.0),  # overshoot_pct
        max(0.0, -float(s_min) * 100.0),  # undershoot_pct
        peak,
        peak_time,
        ok,  # settled
        reason,
        detail,
    )


def _unsettled(
    t: NDArray[np.float64], y: NDArray[np.float64], scale: float, *, late: bool
) -> tuple[str | None, dict[str, float | None] | None]:
    """The signal's own reason for not settling (limit_cycle or still_moving), or (None, None).

    ``late``: the signal enters its 2 % band only within the last 5 % of the run.
    """
    band = BAND_SETTLED * scale
    exits, lo, hi, period, rate = _tail_now(t, y, band)
    if exits >= 2:
        amplitude = 0.5 * (hi - lo)
        return "limit_cycle", {"min": lo, "max": hi, "amplitude": amplitude, "period": _opt(period)}
    if late or abs(rate) * 0.1 * (t[-1] - t[0]) > band:
        return "still_moving", {"rate": float(rate)}
    return None, None


def judge(m: StepMetrics, *, saturated: bool = False, on_stop: bool = False) -> StepMetrics:
    """``m`` with the run's reasons: the current ``saturated`` over the last 10 % of the run, or the
    plate ``on_stop`` while the target lies inside the travel (see the module docstring).

    >>> m = step_metrics(np.linspace(0, 1, 101), np.linspace(0, 1, 101) ** 0.01)
    >>> judge(m, on_stop=True).reason, judge(m, on_stop=True).settling_time_2pct
    ('on_stop', None)
    """
    if m.reason == "limit_cycle":
        return m
    if saturated and (on_stop or not m.settled):
        reason = "saturated"
    elif on_stop and m.settled:
        reason = "on_stop"
    else:
        return m
    detail = m.detail if reason == "saturated" else None
    return replace(
        m, settled=False, reason=reason, detail=detail, settling_time_2pct=None, settling_time_5pct=None
    )
