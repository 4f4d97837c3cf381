"""Sweeps, Monte Carlo, static curves and the whole-system linearisation."""

import math

import numpy as np
import pytest

from model import Scenario, ServoParams
from model.linearize import linearize
from model.static import CURVES, static_curve
from model.sweeps import apply_case, grid_cases, monte_carlo_cases, run_study

P = ServoParams()


def test_grid_and_hold_n():
    cases = grid_cases({"V": ["25 mL", "50 mL"], "d1": ["0.75 mm", "1 mm", "1.25 mm"]})
    assert len(cases) == 6
    q = apply_case(P, {"d1": 0.5e-3}, hold=["n"])
    assert q.n == pytest.approx(P.n) and q.d2 == pytest.approx(0.7e-3, rel=1e-3)
    with pytest.raises(ValueError, match="not a parameter"):
        grid_cases({"nope": [1]})


def test_monte_carlo_reproducible_and_within_tolerance():
    tol = {"p1": {"dist": "uniform", "half_width": "10 kPa"}, "T2": {"dist": "normal", "sigma": "5 K"}}
    a = monte_carlo_cases(P, tol, 200, seed=1)
    assert a == monte_carlo_cases(P, tol, 200, seed=1)
    p1 = np.array([c["p1"] for c in a])
    assert np.all(np.abs(p1 - P.p1) <= 10e3) and np.ptp(p1) > 15e3
    t2 = np.array([c["T2"] for c in a])
    assert np.std(t2) == pytest.approx(5.0, rel=0.2)


def test_run_study_rows_and_failed_case():
    # d1 = 0.25 mm with n held runs under Eq. 3 as printed; with the bore limit 80 deg is out of reach
    bore = ServoParams(nozzle_area="bore_limited")
    rows = run_study(bore, Scenario(t_end=2.0), [{"d1": 1e-3}, {"d1": 0.25e-3}], hold=["n"])
    assert rows[0]["ok"] and rows[0]["p2.settling_time_2pct"] == pytest.approx(0.632, rel=0.05)
    assert not rows[1]["ok"] and "cannot be held" in rows[1]["error"]
    assert [r["case"] for r in rows] == [0, 1]


def test_run_study_on_a_pool_gives_the_rows_of_one_process():
    """The pool (batched, chunked) gives the same rows in the same order as one case at a time."""
    from model.sweeps import run_case

    sc = Scenario(t_end=1.0)
    cases = grid_cases({"d1": ["0.25 mm", "0.75 mm", "1 mm"], "V": ["25 mL", "50 mL"]})
    one_by_one = [run_case((P.model_dump(), c, sc.model_dump(), ("n",), False)) for c in cases]
    for k, row in enumerate(one_by_one):
        row["case"] = k
    assert run_study(P, sc, cases, hold=["n"]) == one_by_one
    assert run_study(P, sc, cases, hold=["n"], workers=2) == one_by_one
    assert run_study(P, sc, cases, hold=["n"], map=map) == one_by_one  # a caller's own map


def test_pool_helpers():
    from model.batch import batch_size, batches, pool_map, run_batch

    assert pool_map(abs, [-3, 1, -2], workers=2) == [3, 1, 2]
    assert pool_map(abs, [-3], workers=4) == [3]  # one item: no pool
    assert batch_size(10_000, 4) == 256 and batch_size(40, 4) == 2 and batch_size(0, 4) == 1
    assert batches(list(range(7)), 3) == [[0, 1, 2], [3, 4, 5], [6]]
    # an invalid scenario fails every case of its batch, with a row each, and does not raise
    rows = run_batch((P.model_dump(), [{"d1": 1e-3}, {"V": 5e-5}], {"kind": "nope"}, (), False))
    assert [r["ok"] for r in rows] == [False, False] and rows[1]["V"] == 5e-5 and rows[0]["error"]


@pytest.mark.parametrize("name", CURVES)
def test_static_curves(name):
    c = static_curve(name, P)
    lengths = {len(v) for v in c.columns.values()}
    assert len(lengths) == 1 and all(np.all(np.isfinite(v)) for v in c.columns.values())
    assert set(c.units) == set(c.columns)


def test_linearisation_stable_before_peak_unstable_after():
    lo = linearize(P, math.radians(50))
    assert np.all(lo.poles().real < 0)
    assert lo.poles().real.min() < -3000  # the smoothed friction's fast pole
    hi = linearize(P, math.radians(80))
    assert np.any(hi.poles().real > 0)  # past the holding-pressure peak
    assert hi.eq8["tau"] == pytest.approx(0.15, abs=0.01)


def test_linearisation_matches_small_step():
    """The linear model's static gain d(theta)/d(i) equals the static chain's slope."""
    from model.actuator import static_opening
    from model.flow import static_pressure
    from model.torque_motor import gap

    lin = linearize(P, math.radians(50))
    num, den = lin.transfer_function("theta")
    dc = num[-1] / den[-1]
    h = 1e-5
    chain = [static_opening(static_pressure(gap(lin.current + s, P), P), P) for s in (-h, h)]
    assert dc == pytest.approx((chain[1] - chain[0]) / (2 * h), rel=0.02)
    bode = lin.bode("theta")
    assert bode["mag_db"].shape == bode["w"].shape
    m = lin.margins()
    assert m["phase_margin_deg"] is not None and m["phase_margin_deg"] > 0


@pytest.mark.parametrize("case", [{"d1": float("inf")}, {"d1": -1e-3}, {"V": "abc"}])
def test_bad_case_raises_the_field_named_validation_error(case):
    from pydantic import ValidationError

    with pytest.raises(ValidationError) as e:
        apply_case(P, case)
    assert e.value.errors()[0]["loc"] == (next(iter(case)),)
    with pytest.raises(ValidationError, match="d2"):
        apply_case(P, {"d1": 4e-3}, hold=["n"])  # n held: d2 = 44.8 mm, past its range


def test_a_case_still_moving_is_extended_until_it_settles():
    """d1 = 0.5 mm with n held is still creeping at 3 s (the plate still moving): the study runs
    it again at 6 s, where it settles, and the row says how long it ran."""
    from model.batch import run_cases

    (slow, quick) = run_cases(
        ServoParams(),
        [{"d1": 0.5e-3}, {"d1": 1e-3}],
        Scenario(kind="feedforward_step", t_end=3.0),
        hold=("n",),
    )
    assert slow["t_end"] == 6.0 and slow["theta.settled"] and slow["p2.settled"]
    assert slow["p2.settling_time_2pct"] == pytest.approx(2.524, abs=0.005)
    assert quick["t_end"] == 3.0 and quick["p2.settling_time_2pct"] == pytest.approx(0.632, abs=0.005)


def _fresh_tables():
    """Empty every table cache, so that the next run builds its tables from nothing."""
    from model import system

    for f in (system._tables_of, system._linkage_tables, system._feed_forward, system._holding_at):
        f.cache_clear()


def test_a_batch_gives_the_rows_of_each_case_run_alone():
    """A batch reuses the mechanics' tables across cases that change only the flow (a Monte
    Carlo of p1, T2, d1) or V and d1 with n held (a map): every row equals, bit for bit, the row
    of that case run alone with every table built afresh."""
    from model.batch import run_cases

    sc = Scenario(kind="angle_step", target="80 deg", t_end=1.0)
    tol = {
        "p1": {"dist": "uniform", "half_width": "10 kPa"},
        "T2": {"dist": "normal", "sigma": "5 K"},
        "d1": {"dist": "uniform", "half_width": "0.02 mm"},
    }
    for cases, hold in (
        (monte_carlo_cases(P, tol, 6, seed=3), ()),
        (grid_cases({"V": ["25 mL", "125 mL"], "d1": ["0.75 mm", "1.25 mm"]}), ("n",)),
    ):
        alone = []
        for c in cases:
            _fresh_tables()
            alone.append(run_cases(P, [c], sc, hold)[0])
        _fresh_tables()
        assert run_cases(P, cases, sc, hold) == alone


def test_tables_cached_on_the_mechanics_equal_tables_built_afresh():
    from model import system

    for p in (P, ServoParams(p1=210e3, T2=460.0), ServoParams(d1=0.9e-3), ServoParams(ky=2000.0)):
        cached = system._tables_of(p, True)
        _fresh_tables()
        fresh = system._tables_of(p, True)
        assert all(np.array_equal(a, b) for a, b in zip(cached, fresh, strict=True))


def test_run_array_gives_the_numbers_of_run_cases():
    from model.batch import ARRAY_COLUMNS, run_array, run_cases
    from model.metrics import REASONS

    sc = Scenario(kind="angle_step", target="80 deg", t_end=1.0)
    values = np.array([[0.75e-3, 50e-6], [1.0e-3, 25e-6], [4e-3, 50e-6]])  # the last: d2 out of range
    ok, out = run_array(P, ["d1", "V"], values, sc, ("n",))
    rows = run_cases(P, [{"d1": d, "V": v} for d, v in values.tolist()], sc, ("n",))
    assert ok.tolist() == [r["ok"] for r in rows] == [True, True, False]
    assert np.isnan(out[2]).all()
    for k in (0, 1):
        for c, name in enumerate(ARRAY_COLUMNS):
            want = rows[k][name]
            if name.endswith(".reason"):
                want = None if want is None else REASONS.index(want)
            assert (np.isnan(out[k, c]) and want is None) or out[k, c] == want, name


def test_the_tables_cache_keys_on_the_fields_read():
    from model.memo import by_reads

    calls = []

    @by_reads()
    def load(p):
        calls.append(1)
        return p.a1 if p.load_model == "angle_dependent" else p.a2

    assert load(P) == load(ServoParams(p1=200e3)) == P.a1 and len(calls) == 1  # p1 not read
    assert load(ServoParams(a1=P.a1 * 2)) == P.a1 * 2 and len(calls) == 2
    held = ServoParams(load_model="held_at_target")
    assert load(held) == P.a2 and load(held.model_copy(update={"a1": 1.0})) == P.a2  # a1 unread there
    assert len(calls) == 3
