"""Fitting the model to test data (model/fit.py): the data reader, the statistics, and two fits on
synthetic data -- one that recovers the parameters, one whose parameters only act as a ratio."""

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.fit import DataError, _statistics, fit, read_csv
from server.serialize import series_csv

TRUE = {"C1": 0.5, "Fc": 10.0, "By": 5.0}
NOISE = 0.01  # of each signal's range, as the issue asks


@pytest.fixture(scope="module")
def synthetic():
    """The paper's baseline step simulated with known C1, Fc, By, plus 1 % noise, written and read
    back as the project's own CSV (SI units in the headers)."""
    r = simulate(ServoParams(**TRUE), Scenario(), n_points=201)
    rng = np.random.default_rng(0)  # fixed: a 95 % interval misses the truth one draw in twenty
    cols = {"t": r.t}
    for s in ("p2", "y", "theta"):
        cols[s] = r[s] + rng.normal(0.0, NOISE * np.ptp(r[s]), r.t.size)
    return read_csv(series_csv(cols, {k: r.units[k] for k in cols}))


def test_synthetic_fit_recovers_the_parameters(synthetic):
    out = fit(synthetic, ["C1", "Fc", "By"]).to_dict()  # from the defaults: 0.55, 8.25 N, 2 N s/m
    est = out["estimates"]
    for name, true in TRUE.items():
        e = est[name]
        assert e["ci_low"] <= true <= e["ci_high"], (name, e)  # the truth inside the 95 % interval
    for name in ("C1", "Fc"):  # narrow: half-width under 5 % of the value
        e = est[name]
        assert (e["ci_high"] - e["ci_low"]) / 2 < 0.05 * e["value"], (name, e)
    assert out["identifiable"] is True
    assert out["rms_pct"] == pytest.approx(100 * NOISE, rel=0.2)  # the residual is the noise
    assert out["rms_pct_initial"] > out["rms_pct"]
    c = np.array(out["correlation"])
    assert c.shape == (3, 3) and np.allclose(np.diag(c), 1.0) and np.allclose(c, c.T)
    assert est["Fc"]["unit"] == "N" and est["By"]["unit"] == "N s/m"
    assert set(out["plot"]) >= {"x", "data", "initial", "fitted"}


def test_a_ratio_is_not_identifiable(synthetic):
    # in the paper's chamber (isothermal, fixed volume) dp2/dt = R T2 / V * (Q1 - Q2) and both
    # flows are proportional to C1: only C1 / V acts, so the data cannot tell C1 from V
    out = fit(synthetic, ["C1", "V"]).to_dict()
    assert out["identifiable"] is False
    assert abs(out["correlation"][0][1]) > 0.99
    assert any("C1 and V" in w for w in out["warnings"])


def test_statistics_of_a_straight_line():
    # y = a + b x: the covariance from the Jacobian is the textbook s^2 (X^T X)^-1
    x = np.linspace(0.0, 1.0, 11)
    jac = np.column_stack([np.ones_like(x), x])
    r = np.random.default_rng(0).normal(0.0, 0.1, x.size)
    cov, corr, dof, warnings = _statistics(jac, r, np.ones(2), ["a", "b"])
    s2 = r @ r / (x.size - 2)
    assert np.allclose(cov, s2 * np.linalg.inv(jac.T @ jac))
    assert dof == 9 and not warnings
    assert corr[0][1] == pytest.approx(-x.sum() / np.sqrt(x.size * (x**2).sum()))  # -0.845


def test_a_parameter_the_data_do_not_see_has_no_interval():
    jac = np.column_stack([np.linspace(0, 1, 10), np.zeros(10)])
    cov, corr, _, warnings = _statistics(jac, np.full(10, 0.1), np.ones(2), ["C1", "V"])
    assert cov is None and corr[0][1] is None
    assert "rank deficient" in warnings[0] and "V" in warnings[0]


def test_static_curve_fit_of_p2_against_current():
    # C1 cancels out of the static balance Q1 = Q2: a static curve fixes d1 but says nothing of C1
    from model.flow import static_pressure
    from model.torque_motor import gap

    p = ServoParams(d1=0.9e-3)
    i = np.linspace(0.0, p.i_max, 21)
    text = "current [mA],p2 [kPa]\n" + "\n".join(
        f"{a * 1e3},{b / 1e3}" for a, b in zip(i, static_pressure(gap(i, p), p), strict=True)
    )
    data = read_csv(text)
    assert data.kind == "static" and data.x_name == "current"
    out = fit(data, ["d1"]).to_dict()
    assert out["estimates"]["d1"]["value"] == pytest.approx(0.9e-3, rel=1e-3)
    assert fit(data, ["d1", "C1"]).to_dict()["identifiable"] is False


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("t [s],p2 [Pa]\n0,1\n1,2\n1,3\n2,4\n3,5\n", "row 4, column 't'"),
        ("t [s],p2 [Pa]\n0,1\n1,nan\n2,3\n3,4\n4,5\n", "row 3, column 'p2'"),
        ("t [s],p2 [Pa]\n0,1\n1,x\n2,3\n3,4\n4,5\n", "'x' is not a number"),
        ("t [s],p2 [Pa]\n0,1\n1,2\n", "too few points: 2 rows"),
        ("t [s],p2 [furlongs]\n0,1\n1,2\n2,3\n3,4\n4,5\n", "column 'p2': unknown unit [furlongs]"),
        ("t [s],p2 [m]\n0,1\n1,2\n2,3\n3,4\n4,5\n", "column 'p2': unknown unit [m]"),
        ("t [s],Q1 [kg/s]\n0,1\n1,2\n2,3\n3,4\n4,5\n", "missing columns"),
        ("theta [rad]\n0\n1\n2\n3\n4\n", "missing columns"),
        ("t,p2\n0,1\n", "no unit"),
        ("# only a comment\n", "no header"),
    ],
)
def test_bad_data_names_the_column_or_row(text, says):
    with pytest.raises(DataError) as info:
        read_csv(text)
    assert says in str(info.value)


def test_units_are_converted_and_other_columns_ignored():
    d = read_csv("# a comment\nt [ms],p2 [kPa gauge],v [m/s]\n0,0,1\n10,1,1\n20,2,1\n30,3,1\n40,4,1\n")
    assert d.x[1] == pytest.approx(0.01)
    assert d.signals["p2"][1] - d.signals["p2"][0] == pytest.approx(1000.0)
    assert "v" in d.warnings[0]


def test_bad_free_names():
    data = read_csv("current [A],p2 [Pa]\n0,1\n0.01,2\n0.02,3\n0.03,4\n0.04,5\n")
    with pytest.raises(ValueError, match="'friction' is not a numeric parameter"):
        fit(data, ["friction"])
    with pytest.raises(ValueError, match="'nope' is not a numeric parameter"):
        fit(data, ["nope"])
