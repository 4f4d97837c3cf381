"""Step metrics: MATLAB stepinfo's convention with a non-zero initial value."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.metrics import REASONS, judge, step_metrics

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


# --- the compiled scan against the definitions, sample by sample ---------------------------------
def _by_definition(t, y, t_step=0.0):
    """The metrics straight from their definitions (boolean masks over the samples)."""
    keep = t >= t_step
    t, y = t[keep], y[keep]
    y0, y1 = y[0], y[-1]
    change = y1 - y0
    if abs(change) <= 1e-12 * max(1.0, abs(y1)):
        return None
    s = (y - y0) / change

    def first(level):
        idx = np.nonzero(s >= level)[0]
        if idx.size == 0:
            return None
        j = idx[0]
        if j == 0:
            return t[0]
        if s[j] == s[j - 1]:
            return t[j]
        return t[j - 1] + (level - s[j - 1]) / (s[j] - s[j - 1]) * (t[j] - t[j - 1])

    def settle(band):
        out = np.nonzero(np.abs(s - 1) > band)[0]
        if out.size == 0:
            return 0.0
        j = out[-1]
        if j >= len(t) - 1:
            return None
        e0, e1 = abs(s[j] - 1), abs(s[j + 1] - 1)
        ts = t[j] + ((e0 - band) / (e0 - e1) if e0 != e1 else 1.0) * (t[j + 1] - t[j])
        return None if ts > t[-1] - 0.05 * (t[-1] - t[0]) else ts - t[0]

    t10, t63, t90 = first(0.1), first(0.632), first(0.9)
    return {
        "t63": None if t63 is None else t63 - t_step,
        "rise_time": None if t10 is None or t90 is None else t90 - t10,
        "settling_time_2pct": settle(0.02),
        "settling_time_5pct": settle(0.05),
        "overshoot_pct": max(0.0, (s.max() - 1) * 100),
        "undershoot_pct": max(0.0, -s.min() * 100),
        "peak": y[np.argmax(np.abs(y - y0))],
    }


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=2, max_size=40),
    st.sampled_from([0.0, 0.3, 0.5]),
    st.booleans(),
)
def test_metrics_match_their_definitions(values, t_step, rounded):
    y = np.round(values, -5) if rounded else np.asarray(values)  # ties and plateaus too
    t = np.linspace(0.0, 1.0, len(y))
    if t_step > 0 and np.count_nonzero(t >= t_step) < 2:
        return
    ref = _by_definition(t, y, t_step)
    m = step_metrics(t, y, t_step=t_step).to_dict()
    if ref is None:
        assert m["settling_time_2pct"] == 0.0 and m["rise_time"] is None
        return
    if not m["settled"]:  # not settled means null, whatever the band says
        assert m["settling_time_2pct"] is None and m["settling_time_5pct"] is None
        assert m["reason"] in REASONS
        ref = {k: v for k, v in ref.items() if not k.startswith("settling")}
    for key, want in ref.items():
        got = m[key]
        assert (got is None) == (want is None), key
        if want is not None:
            assert got == pytest.approx(want, rel=1e-9, abs=1e-12), key


# --- settled or not: the closed list of reasons on synthetic signals -------------------------------
def test_first_order_settles_with_its_closed_form_time():
    tau = 0.2
    m = step_metrics(T, 3.0 * (1 - np.exp(-T / tau)))
    assert m.settled and m.reason is None and m.detail is None
    assert m.settling_time_2pct == pytest.approx(-tau * np.log(0.02), rel=1e-3)


def test_limit_cycle_is_not_settled_and_reports_its_band():
    # a step to 1 then a sustained oscillation between 0.6 and 1.4 with a 0.8 s period
    y = np.where(T < 1.0, T, 1.0 + 0.4 * np.sin(2 * np.pi * (T - 1.0) / 0.8))
    m = step_metrics(T, y)
    assert not m.settled and m.reason == "limit_cycle"
    assert m.settling_time_2pct is None and m.settling_time_5pct is None
    assert m.detail["min"] == pytest.approx(0.6, abs=1e-3)
    assert m.detail["max"] == pytest.approx(1.4, abs=1e-3)
    assert m.detail["amplitude"] == pytest.approx(0.4, abs=1e-3)
    assert m.detail["period"] == pytest.approx(0.8, rel=1e-2)
    assert m.overshoot_pct is not None  # stepinfo's values stay


def test_ramp_still_moving_at_the_end():
    m = step_metrics(T, 2.0 * T)
    assert not m.settled and m.reason == "still_moving"
    assert m.detail["rate"] == pytest.approx(2.0, rel=1e-9)
    assert m.settling_time_2pct is None


def test_slow_creep_within_its_band_but_moving_out_of_it():
    # settles near 1, then creeps at 0.1/s: within another tenth (1 s) it leaves the 2 % band
    y = np.minimum(T / 0.5, 1.0) + 0.1 * np.maximum(T - 0.5, 0.0)
    m = step_metrics(T, y)
    assert m.reason == "still_moving" and m.settling_time_2pct is None


def test_tiny_drift_still_settles():
    y = 1 - np.exp(-T / 0.3) + 1e-4 * T  # drifts 0.01 % of the change a second
    assert step_metrics(T, y).settled


def test_a_step_that_ends_on_a_stop():
    m = step_metrics(T, np.minimum(T / 0.5, 1.0))  # flat on the stop: settled by the signal alone
    assert m.settled
    on = judge(m, on_stop=True)
    assert not on.settled and on.reason == "on_stop" and on.settling_time_2pct is None
    assert on.rise_time == m.rise_time  # the stepinfo values stay
    sat = judge(m, on_stop=True, saturated=True)
    assert sat.reason == "saturated"
    assert judge(m, saturated=True).settled  # saturated but settled at its target: fine


def test_judge_keeps_a_limit_cycle():
    y = np.where(T < 1.0, T, 1.0 + 0.4 * np.sin(2 * np.pi * (T - 1.0) / 0.8))
    assert judge(step_metrics(T, y), saturated=True, on_stop=True).reason == "limit_cycle"


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 0.5), st.floats(1e-3, 1e3), st.floats(-1e5, 1e5))
def test_first_order_settles_for_any_scale(tau, gain, offset):
    m = step_metrics(T, offset + gain * (1 - np.exp(-T / tau)))
    assert m.settled
    assert m.settling_time_2pct == pytest.approx(-tau * np.log(0.02), rel=2e-3, abs=2e-3)


def test_the_scan_compiled_and_in_python_agree():
    """Before the compile (a first start serves at once) the metrics run the scan's Python form."""
    from model.metrics import _BANDS, _LEVELS, _scan

    t = np.linspace(0, 5, 2001)
    y = 3 + 2 * (1 - np.exp(-t)) * (1 + 0.2 * np.sin(7 * t) * np.exp(-t))
    with np.errstate(divide="ignore", invalid="ignore"):
        slow = _scan.py_func(t, y, _LEVELS, _BANDS)
    fast = _scan(t, y, _LEVELS, _BANDS)
    assert slow[0] == fast[0]
    for a, b in zip(slow[1:], fast[1:], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "y_of",
    [
        lambda t: 1 - np.exp(-3 * t),  # settles
        lambda t: 1 + 0.3 * np.sin(9 * t),  # a limit cycle
        lambda t: 0.2 * t,  # still moving
    ],
    ids=["settles", "limit_cycle", "still_moving"],
)
def test_the_tail_compiled_and_in_python_agree_with_numpy(y_of):
    """The second-half analysis of ``_unsettled`` (one compiled pass) against its Python form and
    against the numpy expressions it replaced (the band exits, min and max, the period of the
    upward crossings of their middle, the least-squares slope of the last 10 %)."""
    from model.metrics import _tail

    t = np.linspace(0, 3, 601)
    y = y_of(t)
    band = 0.02
    fast, slow = _tail(t, y, band), _tail.py_func(t, y, band)
    np.testing.assert_allclose(
        np.array(fast, dtype=float), np.array(slow, dtype=float), rtol=1e-12, equal_nan=True
    )
    second, t2 = y[t >= 1.5], t[t >= 1.5]
    outside = np.abs(second - y[-1]) > band
    assert fast[0] == int(np.count_nonzero(~outside[:-1] & outside[1:]))
    assert (fast[1], fast[2]) == (second.min(), second.max())
    mid = 0.5 * (second.min() + second.max())
    up = np.nonzero((second[:-1] < mid) & (second[1:] >= mid))[0]
    if up.size >= 2:
        assert fast[3] == pytest.approx(np.mean(np.diff(t2[up])), rel=1e-12)
    else:
        assert np.isnan(fast[3])
    last = t >= t[-1] - 0.3
    assert fast[4] == pytest.approx(np.polyfit(t[last], y[last], 1)[0], rel=1e-9, abs=1e-12)
