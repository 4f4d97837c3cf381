"""Step-response metrics, with MATLAB ``stepinfo``'s convention for a non-zero initial value.

Every level and band is a fraction of the change ``|final - initial|``, never of ``|final|``: on p2
in Pa absolute the two differ by about 25 %. The final value is the last sample. A settling time is
``None`` when the signal leaves its band within the last 5 % of the run (not settled). Times are
measured from the step (``t_step``, 0 by default) and crossing times are interpolated linearly
between samples.

The paper's "response time" (0.632 s at the baseline) is ``settling_time_2pct`` of p2.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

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


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float | None:
    """First time the normalised signal s (0 -> 1) reaches ``level``, interpolated."""
    idx = np.nonzero(s >= level)[0]
    if idx.size == 0:
        return None
    j = int(idx[0])
    if j == 0:
        return float(t[0])
    s0, s1 = s[j - 1], s[j]
    frac = (level - s0) / (s1 - s0) if s1 != s0 else 1.0
    return float(t[j - 1] + frac * (t[j] - t[j - 1]))


def _settling(t: np.ndarray, err: np.ndarray, band: float, t_step: float) -> float | None:
    """Time after which |err| stays within ``band`` (err normalised by the change)."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if outside.size == 0:
        return 0.0
    j = int(outside[-1])
    if j >= len(t) - 1:
        return None
    # interpolate where |err| re-enters the band between samples j and j+1
    e0, e1 = abs(err[j]), abs(err[j + 1])
    frac = (e0 - band) / (e0 - e1) if e0 != e1 else 1.0
    ts = float(t[j] + frac * (t[j + 1] - t[j]))
    if ts > t[-1] - 0.05 * (t[-1] - t_step):
        return None
    return ts - t_step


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
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = t >= t_step
    t, y = t[keep], y[keep]
    y_init, y_final = float(y[0]), float(y[-1])
    change = y_final - y_init
    dev = np.abs(y - y_init)
    k = int(np.argmax(dev))
    peak, peak_time = float(y[k]), float(t[k] - t_step)
    scale = abs(change)
    if scale <= 1e-12 * max(1.0, abs(y_final)):
        return StepMetrics(y_init, y_final, None, 0.0, 0.0, None, 0.0, 0.0, peak, peak_time)
    s = (y - y_init) / change  # 0 at the start, 1 at the end
    t10 = _first_crossing(t, s, 0.1)
    t90 = _first_crossing(t, s, 0.9)
    t63 = _first_crossing(t, s, 0.632)
    return StepMetrics(
        initial_value=y_init,
        final_value=y_final,
        rise_time=None if t10 is None or t90 is None else t90 - t10,
        settling_time_2pct=_settling(t, s - 1.0, 0.02, float(t[0])),
        settling_time_5pct=_settling(t, s - 1.0, 0.05, float(t[0])),
        t63=None if t63 is None else t63 - t_step,
        overshoot_pct=float(max(0.0, (s.max() - 1.0) * 100.0)),
        undershoot_pct=float(max(0.0, -s.min() * 100.0)),
        peak=peak,
        peak_time=peak_time,
    )
