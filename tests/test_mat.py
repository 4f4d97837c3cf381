"""MAT files carry their units, the parameters and the scenario that produced them."""

import io

import numpy as np
import pytest
from scipy.io import loadmat

from model import Scenario, ServoParams, simulate
from server.serialize import result_mat


@pytest.fixture(scope="module")
def mat():
    p = ServoParams(d1=0.75e-3)
    sc = Scenario(kind="feedforward_step", target="70 deg", t_end=1.0)
    r = simulate(p, sc, n_points=51)
    return r, loadmat(io.BytesIO(result_mat(r)), squeeze_me=True, struct_as_record=False)


def test_series_and_versions(mat):
    r, m = mat
    assert np.allclose(m["t"], r.t) and np.allclose(m["p2"], r["p2"])
    assert int(m["format_version"]) >= 1 and int(m["model_version"]) >= 1


def test_units_struct(mat):
    _, m = mat
    u = m["units"]
    assert u.t == "s" and u.p2 == "Pa" and u.theta == "rad" and u.current == "A"
    assert m["display_units"].p2 == "kPa gauge" and m["display_units"].theta == "deg"


def test_params_and_scenario_structs(mat):
    _, m = mat
    assert m["params"].d1 == pytest.approx(0.75e-3) and m["params"].friction == "smooth"
    assert m["param_units"].d1 == "m" and m["param_units"].T2 == "K"
    assert np.isnan(m["params"].T0)  # a null parameter (the supply follows T2) is NaN
    sc = m["scenario"]
    assert sc.kind == "feedforward_step" and sc.target == pytest.approx(np.deg2rad(70))
    assert sc.t_end == 1.0 and sc.controller.kp > 0 and sc.solver.atol.p2 == 1.0
    assert m["metrics"].p2.settling_time_2pct > 0
