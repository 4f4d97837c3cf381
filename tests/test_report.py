"""The reproduction report runs end to end and writes its table and plots; every published number
of Section 4.2 and the abstract stands beside the model's, under the one rule."""

from __future__ import annotations

import math

import pytest

from validation import reproduce

# the paper's figure numbers where it has one (Fig. 7 load, 8 torque motor, 9 flapper valve,
# 10 actuator, 13-16 d1, 17-20 V, 21-24 T2); names for the figures the paper does not have
EXPECTED_PNGS = {
    "fig07_load.png",
    "fig08_torque_motor.png",
    "fig09_flapper.png",
    "fig10_actuator.png",
    "fig13_16_d1.png",
    "fig17_20_V.png",
    "fig21_24_T2.png",
    "n_family.png",
    "baseline.png",
    "closed_loop.png",
    "physical_vs_paper.png",
}

# every published number of Section 4.2 and the abstract, as the page must quote it
PUBLISHED = [
    "0.632 s",
    "-27.22 %",
    "+101.27 %",
    "+355.7 %",
    "+1719.94 %",
    '"0.632 s becomes 0.316 s"',
    '"is increased by 0.632, 0.948 and 1.264 s"',
    "-0.032 s",
    "+0.048 s",
    "+0.1 s",
    "+0.168 s",
    '"a mere 0.2 s"',
]


def one_rule(published: float, model: float, kind: str) -> bool:
    """The report's rule, written out again: +-5 % of the published quantity, +-0.005 s for a
    delta under 0.1 s."""
    band = 0.005 if kind == "delta" and abs(published) < 0.1 else 0.05 * abs(published)
    return abs(model - published) <= band + 1e-12


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return out, reproduce(out, quick=True, workers=2)


@pytest.mark.validation
def test_reproduce_writes_report_and_plots(report):
    out, path = report
    assert path == out / "validation.md"
    text = path.read_text()
    # the paper-against-model table, with its columns and the headline rows
    assert "| figure | paper | model | tolerance | verdict |" in text
    for row in (
        "response time (2 % settling of p2)",
        "preload / A1",
        "F(80 deg)",
        "n-family",
        "d1 sweep",
        "V sweep",
        "T2 sweep",
        "hot test",
    ):
        assert row in text
    baseline = next(line for line in text.splitlines() if line.startswith("| response time"))
    assert "agrees" in baseline and "disagrees" not in baseline
    # every plot exists under the paper's number or its name, is a PNG, and is linked from the report
    pngs = {p.name for p in (out / "validation").glob("*.png")}
    assert pngs == EXPECTED_PNGS
    for name in EXPECTED_PNGS:
        assert (out / "validation" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"](validation/{name})" in text
    # no machine paths leak into the report
    assert str(out) not in text


@pytest.mark.validation
def test_every_published_number_is_on_the_page(report):
    text = report[1].read_text()
    assert "| case | published value | model | difference | band (the one rule) | verdict |" in text
    for quote in PUBLISHED:
        assert quote in text, quote
    # the V sentence's readings and the one compared under; the d1 inconsistency, computed
    for reading in ("1.264", "1.580", "1.896", "0.948"):
        assert reading in text
    assert "least-squares fit" in text and "0.7189 s" in text


@pytest.mark.validation
def test_the_one_rule_decides_every_row(report):
    """Recompute each Section 4.2 verdict from its published and model values."""
    from validation import checks
    from validation.paper import D1_PCT, T2_DELTA, V_INCREASE

    rows = checks.published_rows(*_runs())
    # one row per published number: baseline, 4 d1, 25 mL + 3 V, 4 T2, the abstract's span
    assert len(rows) == 1 + len(D1_PCT) + 1 + len(V_INCREASE) + len(T2_DELTA) + 1
    text = report[1].read_text()
    for r in rows:
        if r.model is None:
            assert r.verdict().startswith(("cannot run: ", "not settled", "a case did not"))
        else:
            expect = "agrees" if one_rule(r.published, r.model, r.kind) else "**disagrees**"
            assert r.verdict() == expect, r
        assert "| " + " | ".join(r.cells()) + " |" in text


_CACHE: dict[str, object] = {}


def _runs():
    """The baseline and the three studies, once (quick grid), for the rule test."""
    if "runs" not in _CACHE:
        from model import ServoParams
        from model.sweeps import PAPER_STUDIES
        from validation.figures import Baseline, Sweeps, open_loop_step
        from validation.paper import T_SWEEP
        from validation.studies import run, sweep_study

        base = ServoParams()
        r = run(base, open_loop_step(), 301)
        studies = {
            name: sweep_study(base, name, s["values"], str, list(s["hold"]), 301, 2, open_loop_step(T_SWEEP))
            for name, s in PAPER_STUDIES.items()
        }
        _CACHE["runs"] = (Baseline(r, r, r), Sweeps(studies["d1"], studies["V"], studies["T2"]))
    return _CACHE["runs"]


def test_rule_band_and_verdicts_on_fixed_values():
    """The rule on numbers chosen by hand: relative 5 %, the absolute floor for small deltas."""
    from validation.paper import Quoted, rule_tolerance

    assert rule_tolerance(-27.22, "pct") == pytest.approx(1.361)
    assert rule_tolerance(0.316, "time") == pytest.approx(0.0158)
    assert rule_tolerance(0.048, "delta") == 0.005
    assert rule_tolerance(0.168, "delta") == pytest.approx(0.0084)
    assert Quoted("x", "", 0.048, 0.052, "delta").verdict() == "agrees"
    assert Quoted("x", "", 0.048, 0.038, "delta").verdict() == "**disagrees**"
    assert Quoted("x", "", 1719.94, None, "pct", note="cannot run: why").verdict() == "cannot run: why"


def test_paper_inconsistency_is_computed():
    """The d1 series fits about 0.72 s (1 mm / d1)^2, more than 10 % above the 0.632 s baseline;
    only the reading "an increase over the 25 mL time" of the V sentence keeps t ~ V."""
    from validation.paper import d1_implied, v_readings

    f = d1_implied()
    assert f["a"] == pytest.approx(0.72, abs=0.005) and f["excess_pct"] > 10
    for r in v_readings():
        assert r["over_25"] == pytest.approx(r["law"])
        assert not math.isclose(r["over_base"], r["law"]) and not math.isclose(r["becomes"], r["law"])


def test_hot_test_band_per_branch():
    """61..63 kPa gauge: a few degrees on each side of the peak near 67 deg, none above 82.4 deg."""
    from model import ServoParams
    from validation.facts import band_branches

    br = band_branches(ServoParams(), 61.0, 63.0)
    rise, fall = br["rising"], br["falling"]
    assert rise is not None and fall is not None
    assert 50 < rise[0] < rise[1] < 67 < fall[0] < fall[1]
    assert fall[1] == pytest.approx(82.4, abs=0.1)


def test_static_checks_are_rows_beside_the_published_values():
    """The checks are data rows: the published value from PAPER, the model's, the verdict."""
    from model import ServoParams
    from validation import Check, checks
    from validation.facts import linkage_facts, n_family_facts
    from validation.paper import ALT_LINKAGE, PAPER
    from validation.render import checks_table

    base = ServoParams()
    alt = ServoParams.with_values(base, **ALT_LINKAGE)
    lf, la = linkage_facts(base), linkage_facts(alt)
    rows = [*checks.load(base, lf, la), *checks.n_family(base, n_family_facts(base))]
    assert all(isinstance(r, Check) for r in rows)
    f80, f_peak, m_preset, m_alt, n = rows[:5]
    assert f80.published == f"{PAPER['F80']} N" and f80.verdict == "agrees"
    assert f_peak.verdict == "agrees" and n.verdict == "agrees"
    # the preset's torque peak is the report's known disagreement; the alternative linkage meets it
    assert m_preset.verdict == "**disagrees**" and m_alt.verdict == "agrees"
    table = checks_table(rows)
    assert table.splitlines()[0] == "| figure | paper | model | tolerance | verdict |"
    assert len(table.splitlines()) == 2 + len(rows)


def test_held_load_rows_are_conditional_on_the_option():
    """The held-load rows run only when ServoParams has ``load_model``; both shapes render."""
    from model import ServoParams
    from validation import checks
    from validation.figures import Baseline, has_held_load, open_loop_step
    from validation.studies import run

    assert has_held_load() == ("load_model" in ServoParams.model_fields)
    r = run(ServoParams(), open_loop_step(), 301)
    absent = checks.held_load_rows(Baseline(r, r, r))
    assert len(absent) == 1 and absent[0].verdict == "not run" and "load_model" in absent[0].model
    present = checks.held_load_rows(Baseline(r, r, r, held=r))  # the row's shape, with a stand-in run
    assert [c.published for c in present] == ["0.632 s", "80 deg"]
