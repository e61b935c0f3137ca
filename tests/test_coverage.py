"""The fit's 95 % intervals cover the truth over seeded campaigns (#21): a smaller version of docs/plan.md's table.

Four campaigns of ``studies.coverage`` with 10 s chirps and four starts: each its own damping draw, gear
pairs and sensor noise; every coefficient the fit calls identifiable has its interval checked.
"""

from __future__ import annotations

import pytest

from pipeline.signals.sensors import BENCH_SENSORS
from studies.coverage import draw, study, table

#: Campaign-level: `make test-fast` leaves these out.
pytestmark = pytest.mark.slow


def test_the_draws_differ_and_repeat() -> None:
    a, b = draw(1, 10.0), draw(2, 10.0)
    assert a == draw(1, 10.0)
    assert a.truth != b.truth
    assert 0.5 <= a.noise_scale <= 2.0
    plan = a.plan()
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
