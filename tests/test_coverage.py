"""The fit's 95 % intervals cover the truth over seeded campaigns (#21): a smaller version of docs/plan.md's table.

Four campaigns of ``studies.coverage`` with 10 s chirps and four starts: each its own damping draw, gear
pairs and sensor noise; every coefficient the fit calls identifiable has its interval checked.
"""

from __future__ import annotations

import pytest

from pipeline.signals.sensors import BENCH_SENSORS
from studies.coverage import class_table, draw, study, table

#: Campaign-level: `make test-fast` leaves these out.
pytestmark = pytest.mark.slow


def test_the_draws_differ_and_repeat() -> None:
    a, b = draw(1, 10.0), draw(2, 10.0)
    assert a == draw(1, 10.0)
    assert a.truth != b.truth
    assert a.noise_class == 2
    assert 0.9 * 2 <= a.noise_scale <= 1.1 * 2
    assert 0.0 <= a.ripple_nm <= 0.5
    assert [draw(s, 10.0).noise_class for s in (3, 4, 5)] == [1, 2, 3]
    assert [draw(s, 10.0).fmt for s in (4, 5, 6, 7)] == ["mcap", "hdf5", "csv", "tdms"]
    assert {draw(s, 10.0).rate_hz for s in (1, 2)} == {10_000.0, 20_000.0}
    plan = a.plan()
    assert plan["process"] == {"ripple_nm": a.ripple_nm, "broadband_nm": 0.5 * a.ripple_nm}
    assert [t["kind"] for t in plan["tests"]] == ["ol_chirp", "rst_chirp", "dr_chirp"]
    assert plan["tests"][0]["g1"] == a.open_pair.g1
    assert plan["noise"]["T1"] == pytest.approx(BENCH_SENSORS.t1.noise_rms * a.noise_scale)
    assert plan["noise"]["w6"] == round(BENCH_SENSORS.em2.ppr / a.noise_scale)


def test_intervals_cover_the_truth_over_seeded_campaigns() -> None:
    rows = study([1, 2, 3, 4], duration_s=10.0, n_starts=4)
    assert len(rows) >= 16                       # four or more identifiable coefficients a campaign
    covered = sum(r["covered"] for r in rows)
    assert covered / len(rows) >= 0.9, table(rows)
    assert "| **all** |" in table(rows)
    classes = class_table(rows).splitlines()[2:]
    assert [c.split("|")[1].strip() for c in classes] == ["1x sensors", "2x sensors", "3x sensors"]


def test_a_harsh_campaign_whose_coefficient_traded_against_a_zero_is_covered() -> None:
    """Campaign 8 of the study (sensors 2.8 times noisier, 0.41 N m rms of ripple): its fit drives c_GB2 to
    zero against a prior of 4 and moves c5 20 % up to make up for it.  Its interval, with c_GB2 free on the
    linear scale, covers the truth (it was 6 % wide and missed by 3 half-widths); every coefficient
    identified to within 10 % is."""
    import numpy as np

    from pipeline.identify.fit import precise

    rows = study([8], duration_s=20.0, n_starts=12)
    assert rows
    for r in rows:
        assert r["covered"], r
        if precise(np.array([r["value"]]), np.array([r["ci_low"]]), np.array([r["ci_high"]]), np.array([True]))[0]:
            assert abs(r["value"] / r["truth"] - 1.0) < 0.10, r


def test_table_1_on_gears_3_4_is_recovered_to_three_percent() -> None:
    """Table 1's damping, all three chirps on 3:4 for 60 s, the default process noise: every coefficient
    the fit identifies covers the truth and is within 3 % of it (the issue's c4 and c5 biases at this
    pair, found by another generator, are not there on this one)."""
    from pathlib import Path
    from tempfile import TemporaryDirectory

    from pipeline.model.params import TABLE1, GearPair
    from studies.coverage import Campaign, run_campaign

    c = Campaign(2, TABLE1, GearPair(3, 4), GearPair(3, 4), 1.0, 60.0, 1, 0.1, "mcap", 10_000.0)
    with TemporaryDirectory() as tmp:
        rows = run_campaign(c, Path(tmp), 12)
    assert {r["parameter"] for r in rows} >= {"c1", "c4", "c5", "c_DMF"}
    for r in rows:
        assert r["covered"], r
        assert abs(r["value"] / r["truth"] - 1.0) < 0.03, r
