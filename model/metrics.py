"""Step-response metrics, with MATLAB ``stepinfo``'s convention for a non-zero initial value.

Every level and band is a fraction of the change ``|final - initial|``, never of ``|final|``: on p2
in Pa absolute the two differ by about 25 %. The final value is the last sample. A settling time is
``None`` when the signal leaves its band within the last 5 % of the run (not settled). Times are
measured from the step (``t_step``, 0 by default) and crossing times are interpolated linearly
between samples.

The paper's "response time" (0.632 s at the baseline) is ``settling_time_2pct`` of p2.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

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
)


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
    k, crossed, settled, s_max, s_min = _scan(t, y, _LEVELS, _BANDS)
    peak, peak_time = float(y[k]), float(t[k] - t_step)
    if scale <= 1e-12 * max(1.0, abs(y_final)):
        return StepMetrics(y_init, y_final, None, 0.0, 0.0, None, 0.0, 0.0, peak, peak_time)
    t10, t63, t90 = (_opt(c) for c in crossed)
    return StepMetrics(
        initial_value=y_init,
        final_value=y_final,
        rise_time=None if t10 is None or t90 is None else t90 - t10,
        settling_time_2pct=_opt(settled[0]),
        settling_time_5pct=_opt(settled[1]),
        t63=None if t63 is None else t63 - t_step,
        overshoot_pct=float(max(0.0, (s_max - 1.0) * 100.0)),
        undershoot_pct=float(max(0.0, -s_min * 100.0)),
        peak=peak,
        peak_time=peak_time,
    )
