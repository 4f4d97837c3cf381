"""The reproduction report runs end to end and writes its table and plots."""

from __future__ import annotations

import pytest

from validation import reproduce

EXPECTED_PNGS = {
    "fig07_torque_motor.png",
    "fig08_flapper.png",
    "fig09_actuator.png",
    "fig10_load.png",
    "fig12_n_family.png",
    "fig13_16_baseline.png",
    "fig17_20_d1.png",
    "fig21_22_V.png",
    "fig23_24_T2.png",
    "closed_loop.png",
    "physical_vs_paper.png",
}


@pytest.mark.validation
def test_reproduce_writes_report_and_plots(tmp_path):
    path = reproduce(tmp_path, quick=True, workers=1)
    assert path == tmp_path / "validation.md"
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
    ):
        assert row in text
    baseline = next(line for line in text.splitlines() if line.startswith("| response time"))
    assert "agrees" in baseline and "disagrees" not in baseline
    # every plot exists, is a PNG, and is linked from the report
    pngs = {p.name for p in (tmp_path / "validation").glob("*.png")}
    assert pngs >= EXPECTED_PNGS
    for name in EXPECTED_PNGS:
        assert (tmp_path / "validation" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"](validation/{name})" in text
    # no machine paths leak into the report
    assert str(tmp_path) not in text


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
