"""Table 2 metrics: peaks a finer grid cannot raise, exact crossings, assessment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings

from pipeline.errors import ParameterError
from pipeline.model.frf import closed_loop_frf, make_plant
from pipeline.model.params import TABLE1, TABLE3, BenchParameters, Gains, GearPair
from pipeline.model.requirements import (
    TABLE2,
    Requirements,
    assess,
    metric_grid,
    requirement_metrics,
    requirement_metrics_each,
    worst_margin,
)
from tests.strategies import bench_params, gain_sets, gear_pairs


def gains_row(g: Gains) -> np.ndarray:
    return np.array([[g.kp, g.ki, g.kd, g.tf]])


@settings(deadline=None, max_examples=15)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets)
def test_peaks_cannot_be_raised_by_a_fine_grid(p: BenchParameters, gears: GearPair, g: Gains) -> None:
    m = requirement_metrics(make_plant(p, gears), gains_row(g))
    f = np.geomspace(0.05, 300.0, 200_000)
    rst = closed_loop_frf(p, gears, g, f, "rst")
    dr = closed_loop_frf(p, gears, g, f, "dr")
    for name, frf in (("G6_RST", rst), ("G4_RST", rst), ("G6_DR", dr)):
        dense = np.abs(frf[name]).max()
        assert m[f"{name}_peak"][0] >= dense * (1 - 1e-9), name
        assert m[f"{name}_peak"][0] <= dense * (1 + 1e-4), name   # and it is a real peak, not an overshoot


@settings(deadline=None, max_examples=15)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets)
def test_crossings_are_at_their_levels(p: BenchParameters, gears: GearPair, g: Gains) -> None:
    m = {k: v[0] for k, v in requirement_metrics(make_plant(p, gears), gains_row(g)).items()}
    bw = m["G6_RST_bandwidth_hz"]
    if math.isfinite(bw) and bw > 0.05:
        val = abs(closed_loop_frf(p, gears, g, np.array([bw]), "rst")["G6_RST"][0])
        assert val == pytest.approx(1 / math.sqrt(2), rel=1e-7)
        below = closed_loop_frf(p, gears, g, np.geomspace(0.05, bw * (1 - 1e-6), 4000), "rst")
        assert np.all(np.abs(below["G6_RST"]) >= 1 / math.sqrt(2) * (1 - 1e-6))  # the *first* crossing
    level = m["G6_DR_peak"] / math.sqrt(2)
    for edge in ("G6_DR_band_low_hz", "G6_DR_band_high_hz"):
        f = m[edge]
        if 0.05 < f < 300.0:
            val = abs(closed_loop_frf(p, gears, g, np.array([f]), "dr")["G6_DR"][0])
            assert val == pytest.approx(level, rel=1e-7), edge
    assert m["G6_DR_band_width_hz"] == pytest.approx(m["G6_DR_band_high_hz"] - m["G6_DR_band_low_hz"])
    assert m["G6_DR_band_low_hz"] < m["G6_DR_band_high_hz"]


def test_batch_equals_one_by_one() -> None:
    plant = make_plant(TABLE1, GearPair(3, 2))
    rng = np.random.default_rng(1)
    G = np.column_stack([rng.uniform(0.5, 5, 700), rng.uniform(10, 200, 700), rng.uniform(0, 2, 700),
                         rng.choice([0.01, 1.0, 100.0], 700)])
    batch = requirement_metrics(plant, G)       # crosses the 512-set chunk boundary
    for i in (0, 511, 512, 699):
        one = requirement_metrics(plant, G[i : i + 1])
        for k, v in one.items():
            assert batch[k][i] == pytest.approx(v[0], rel=1e-12), k


def test_a_plant_per_row_equals_a_call_per_plant() -> None:
    """Rows on their own plants (damping draws on three gear pairs, in mixed order, across the block
    boundary; every fifth with the DMF mode overdamped, so that its grid holds one modal frequency fewer):
    each row's metrics are those of its own one-set call."""
    rng = np.random.default_rng(3)
    pairs = [GearPair(5, 5), GearPair(1, 1), GearPair(3, 4)]
    plants, rows = [], []
    for i in range(150):
        p = TABLE1.with_values(**{n: getattr(TABLE1, n) * float(np.exp(0.3 * rng.standard_normal()))
                                  for n in ("c1", "c3", "c5", "c_GB2")})
        if i % 5 == 0:
            p = p.with_values(c_DMF=100.0 * p.c_DMF)
        plants.append(make_plant(p, pairs[i % 3]))
        rows.append([rng.uniform(0.5, 5), rng.uniform(10, 200), rng.uniform(0, 0.05), rng.choice([0.002, 0.01])])
    G = np.array(rows)
    assert len({metric_grid(pl).size for pl in plants}) == 2
    each = requirement_metrics_each(plants, G)
    for i, plant in enumerate(plants):
        one = requirement_metrics(plant, G[i : i + 1])
        for k, v in one.items():
            assert each[k][i] == pytest.approx(v[0], rel=1e-13, abs=0.0), (i, k)
    with pytest.raises(ParameterError, match="one row per plant"):
        requirement_metrics_each(plants[:2], G[:3])


def test_table3_on_table1_model_values() -> None:
    """The model's own numbers for the paper's gains (see docs/model.md for the comparison with Table 2)."""
    m = requirement_metrics(make_plant(TABLE1, GearPair(5, 5)), gains_row(TABLE3))
    a = {x.metric: x for x in assess(m)}
    assert m["G6_RST_bandwidth_hz"][0] == pytest.approx(2.3808, abs=1e-3)
    assert m["G6_DR_peak"][0] == pytest.approx(0.22144, abs=1e-4)
    assert bool(a["G6_DR_peak"].passed[0])
    assert bool(a["G6_RST_bandwidth_hz"].passed[0])
    # the model puts both RST peaks slightly above Table 2's limits: reported, not hidden
    assert not bool(a["G6_RST_peak"].passed[0])
    assert not bool(a["G4_RST_peak"].passed[0])


def test_assess_margins_and_signs() -> None:
    req = Requirements(G6_RST_peak_max=2.0, G6_RST_bandwidth_hz_min=1.0)
    metrics = {"G6_RST_peak": np.array([1.5, 2.5]), "G4_RST_peak": np.array([1.0, 1.0]),
               "G6_RST_bandwidth_hz": np.array([3.0, 0.5]), "G6_DR_band_width_hz": np.array([1.0, 1.0]),
               "G6_DR_peak": np.array([0.1, 0.1])}
    a = {x.metric: x for x in assess(metrics, req)}
    np.testing.assert_allclose(a["G6_RST_peak"].margin, [0.5, -0.5])
    np.testing.assert_allclose(a["G6_RST_bandwidth_hz"].margin, [2.0, -0.5])
    np.testing.assert_array_equal(a["G6_RST_peak"].passed, [True, False])
    np.testing.assert_allclose(worst_margin(list(a.values())), [0.25, -0.5])
    assert TABLE2.limits()[0] == ("G6_RST_peak", "max", 1.3)


def test_bad_gain_arrays() -> None:
    plant = make_plant(TABLE1, GearPair(5, 5))
    with pytest.raises(ParameterError, match=r"\(n, 4\)"):
        requirement_metrics(plant, np.ones((2, 3)))
    with pytest.raises(ParameterError, match="tf > 0"):
        requirement_metrics(plant, [[1.0, 1.0, 1.0, 0.0]])


def test_the_metric_table_is_what_the_requirements_the_evaluation_and_the_docs_use() -> None:
    """One declaration (METRIC_TABLE): the requirement keys and Table 2's values, the evaluated metrics, the
    time-domain metrics, the units, the limit lines of a figure and the table in docs/model.md follow it."""
    from dataclasses import fields
    from pathlib import Path

    from pipeline.model.requirements import METRIC_TABLE, METRIC_UNITS, METRICS, Requirements, limit_lines
    from pipeline.tune.stepresp import TIME_METRICS

    keys = [m.key for m in METRIC_TABLE if m.key]
    assert [f.name for f in fields(Requirements)] == keys
    assert {f.name: f.default for f in fields(Requirements)} == {m.key: m.table2 for m in METRIC_TABLE if m.key}
    plant = make_plant(TABLE1, GearPair(5, 5))
    values = requirement_metrics(plant, np.array([[TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf]]))
    assert tuple(values) == METRICS
    assert TIME_METRICS == tuple(m.name for m in METRIC_TABLE if m.time_domain)
    assert set(METRIC_UNITS) == {m.name for m in METRIC_TABLE}
    assert limit_lines("G6_RST", {}) == [(1.3, "peak limit", "limit"), (pytest.approx(2**-0.5), "-3 dB (bandwidth)",
                                                                         "-3dB")]
    assert limit_lines("G6_DR", {"G6_DR_peak_max": 0.3}) == [(0.3, "peak limit", "limit")]
    assert limit_lines("G4_DR", {}) == []
    doc = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()
    for m in METRIC_TABLE:
        none = "–"  # noqa: RUF001 - the en dash of no requirement
        req = none if m.kind is None else (f"`{m.key}` = {m.table2:g}" if m.table2 is not None
                                           else f"`{m.key}` (optional, no default)")
        assert f"| `{m.name}` | {m.unit} | {m.curve} | {m.measured} | {req} |" in doc, m.name
