"""For any parameters inside their bounds, simulate returns finite series or a clear ModelError."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model import ModelError, Scenario, ServoParams, simulate
from model.params import field_meta

NUMERIC = [
    n
    for n in ServoParams.model_fields
    if (field_meta(ServoParams, n).get("maximum") is not None and not n.startswith(("a", "b", "c", "tm_")))
    or n in ("b0", "A1", "A01")
]


@st.composite
def params_in_bounds(draw):
    """A few parameters drawn anywhere in their allowed range, log-uniform where it spans decades."""
    names = draw(st.lists(st.sampled_from(NUMERIC), min_size=1, max_size=4, unique=True))
    values = {}
    for n in names:
        m = field_meta(ServoParams, n)
        lo, hi = m["minimum"], m["maximum"]
        if lo > 0 and hi / lo > 50:
            values[n] = min(max(math.exp(draw(st.floats(math.log(lo), math.log(hi)))), lo), hi)
        else:
            values[n] = draw(st.floats(lo, hi))
    return values


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params_in_bounds(), st.sampled_from(["feedforward_step", "angle_step", "current_step"]))
def test_simulate_is_finite_or_explains(values, kind):
    try:
        p = ServoParams(**values)
        sc = Scenario(kind=kind, target="70 deg", current="30 mA", t_end=0.5, solver={"max_wall_time": 10.0})
        r = simulate(p, sc, n_points=51)
    except ModelError as exc:
        assert str(exc)  # a reason, in words
        return
    for name, s in r.series.items():
        if name != "setpoint":
            assert np.all(np.isfinite(s)), name
    assert np.all((r["y"] >= 0) & (r["y"] <= p.stroke_eff + 1e-12))
