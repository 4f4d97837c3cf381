"""Step metrics: MATLAB stepinfo's convention with a non-zero initial value."""

import numpy as np
import pytest

from model.metrics import step_metrics

T = np.linspace(0.0, 10.0, 20001)


def test_first_order_from_a_nonzero_initial_value():
    tau = 0.5
    y = 101_325 + 62_000 * (1 - np.exp(-T / tau))
    m = step_metrics(T, y)
    assert m.t63 == pytest.approx(tau, rel=1e-3)
    assert m.settling_time_2pct == pytest.approx(-tau * np.log(0.02), rel=1e-3)
    assert m.settling_time_5pct == pytest.approx(-tau * np.log(0.05), rel=1e-3)
    assert m.rise_time == pytest.approx(tau * np.log(9), rel=1e-3)
    assert m.overshoot_pct == 0 and m.undershoot_pct == 0
    # bands are fractions of the change, not of the final value (which would be ~4x wider here)
    wrong = -tau * np.log(0.02 * y[-1] / 62_000)
    assert abs(m.settling_time_2pct - wrong) > 0.4


def test_second_order_overshoot_and_peak():
    zeta, wn = 0.3, 5.0
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * T))
    m = step_metrics(T, y)
    assert m.overshoot_pct == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-3)
    assert m.peak_time == pytest.approx(np.pi / wd, rel=1e-3)
    assert m.peak == pytest.approx(1 + m.overshoot_pct / 100, rel=1e-4)


def test_falling_step_and_undershoot():
    y = 5 - 3 * (1 - np.exp(-T)) + 0.5 * np.exp(-((T - 0.1) ** 2) / 0.001)  # a bump against the step
    m = step_metrics(T, y)
    assert m.final_value == pytest.approx(2.0, abs=1e-3)
    assert m.undershoot_pct > 0


def test_not_settled_within_last_5pct_is_none():
    y = 1 - np.exp(-T / 50.0)  # still rising at the end: it enters its 2 % band in the last 5 %
    m = step_metrics(T, y)
    assert m.settling_time_2pct is None


def test_step_time_offset():
    y = np.where(T < 1.0, 0.0, 1 - np.exp(-(T - 1.0)))
    m = step_metrics(T, y, t_step=1.0)
    assert m.t63 == pytest.approx(1.0, rel=1e-3)


def test_flat_signal():
    m = step_metrics(T, np.full_like(T, 3.0))
    assert m.final_value == 3.0 and m.settling_time_2pct == 0.0 and m.rise_time is None
