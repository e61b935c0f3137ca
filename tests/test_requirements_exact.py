"""Table 2's metrics and limits pinned by exact cases: bands that run past the frequency grid, a bandwidth
that is never or at once reached, limits that are not positive numbers, the margins' signs and edges, the
document, the blocks of gain sets (``make mutation``; ``docs/testing.md``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pipeline.model.requirements as req
from pipeline.errors import ParameterError
from pipeline.model.frf import closed_loop_frf, make_plant
from pipeline.model.params import TABLE1, TABLE3, Gains, GearPair
from pipeline.model.requirements import (
    METRICS,
    TABLE2,
    Requirements,
    assess,
    margin,
    metric_grid,
    requirement_metrics,
    requirements_doc,
    worst_margin,
)

PLANT = make_plant(TABLE1, GearPair(5, 5))
G3 = np.array([[TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf]])
#: The model's own values for Table 3 on Table 1 at 5:5 (docs/model.md), on the default grid.
FULL = {k: float(v[0]) for k, v in requirement_metrics(PLANT, G3).items()}


def _hz(w: np.ndarray) -> np.ndarray:
    return 2.0 * np.pi * w


def test_a_half_power_band_past_the_grid_ends_at_the_grid() -> None:
    f_peak = FULL["G6_DR_band_low_hz"] + 0.5 * FULL["G6_DR_band_width_hz"]
    lo, hi = FULL["G6_DR_band_low_hz"] + 0.1, FULL["G6_DR_band_high_hz"] - 0.1     # inside the band on both sides
    assert lo < f_peak < hi
    w = _hz(np.geomspace(lo, hi, 300))
    m = requirement_metrics(PLANT, G3, omega=w)
    assert m["G6_DR_band_low_hz"][0] == pytest.approx(lo, rel=1e-15)
    assert m["G6_DR_band_high_hz"][0] == pytest.approx(hi, rel=1e-15)
    assert m["G6_DR_band_width_hz"][0] == pytest.approx(hi - lo, rel=1e-13)
    # one edge inside, the other past the grid
    w = _hz(np.geomspace(0.05, hi, 400))
    m = requirement_metrics(PLANT, G3, omega=w)
    assert m["G6_DR_band_low_hz"][0] == pytest.approx(FULL["G6_DR_band_low_hz"], rel=1e-7)
    assert m["G6_DR_band_high_hz"][0] == pytest.approx(hi, rel=1e-15)
    w = _hz(np.geomspace(lo, 300.0, 400))
    m = requirement_metrics(PLANT, G3, omega=w)
    assert m["G6_DR_band_low_hz"][0] == pytest.approx(lo, rel=1e-15)
    assert m["G6_DR_band_high_hz"][0] == pytest.approx(FULL["G6_DR_band_high_hz"], rel=1e-7)


def test_the_band_edges_are_on_the_half_power_level() -> None:
    level = FULL["G6_DR_peak"] / math.sqrt(2.0)
    f = np.array([FULL["G6_DR_band_low_hz"], FULL["G6_DR_band_high_hz"]])
    g = np.abs(closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, f, "dr")["G6_DR"])
    np.testing.assert_allclose(g, level, rtol=1e-8)
    dense = np.geomspace(0.05, 300.0, 200_001)
    mag = np.abs(closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, dense, "dr")["G6_DR"])
    assert FULL["G6_DR_peak"] == pytest.approx(mag.max(), rel=1e-9)
    assert FULL["G6_DR_peak"] >= mag.max()


def test_a_bandwidth_never_reached_in_the_grid_is_infinite_and_one_reached_at_once_is_the_grid_start() -> None:
    bw = FULL["G6_RST_bandwidth_hz"]
    never = requirement_metrics(PLANT, G3, omega=_hz(np.geomspace(0.05, 0.5 * bw, 200)))
    assert never["G6_RST_bandwidth_hz"][0] == math.inf
    start = 2.0 * bw
    assert abs(closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, np.array([start]), "rst")["G6_RST"][0]) < 2 ** -0.5
    at_once = requirement_metrics(PLANT, G3, omega=_hz(np.geomspace(start, 300.0, 200)))
    assert at_once["G6_RST_bandwidth_hz"][0] == pytest.approx(start, rel=1e-15)
    assert FULL["G6_RST_bandwidth_hz"] == pytest.approx(2.3808, abs=1e-3)
    val = abs(closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, np.array([bw]), "rst")["G6_RST"][0])
    assert val == pytest.approx(2 ** -0.5, rel=1e-8)


def test_rows_that_reach_and_do_not_reach_their_edges_are_told_apart() -> None:
    """Two gain sets on one grid: one whose bandwidth the grid never reaches and one it does; and a grid that
    cuts one set's half-power band but holds the other's."""
    fast = [0.3, 5.0, 3.0, 0.01]                     # its first crossing: 0.1336 Hz
    w = _hz(np.geomspace(0.05, 0.9 * FULL["G6_RST_bandwidth_hz"], 300))
    m = requirement_metrics(PLANT, np.array([G3[0], fast]), omega=w)
    alone = [requirement_metrics(PLANT, np.array([g]), omega=w) for g in (G3[0], fast)]
    for k in METRICS:
        np.testing.assert_array_equal(m[k], [alone[0][k][0], alone[1][k][0]], err_msg=k)
    assert m["G6_RST_bandwidth_hz"][0] == math.inf
    assert m["G6_RST_bandwidth_hz"][1] == pytest.approx(0.1335549, rel=1e-6)
    top = w[-1] / (2 * np.pi)
    high = m["G6_DR_band_high_hz"]
    assert sum(abs(h / top - 1.0) < 1e-15 for h in high) == 1                  # one band runs past the end


def test_a_bandwidth_found_between_two_grid_points() -> None:
    """A grid too coarse to see the first crossing: bisection finds it in the first bracket below -3 dB."""
    w = _hz(np.array([0.05, 0.2, 1.0, 5.0, 25.0, 125.0]))
    m = requirement_metrics(PLANT, G3, omega=w)
    assert m["G6_RST_bandwidth_hz"][0] == pytest.approx(FULL["G6_RST_bandwidth_hz"], rel=1e-7)


@pytest.mark.parametrize("grid", [[0.05, 0.09, 0.5, 1, 2, 5, 10, 50, 100, 300], [0.05, 0.11, 0.5, 1, 2, 5, 10, 50]])
def test_a_dip_below_3_db_between_grid_points_is_the_first_crossing(grid: list[float]) -> None:
    """Kp 0.3, Ki 5, Kd 3 at 5:5: |G6_RST| dips below -3 dB from 0.1336 Hz to 0.406 Hz and comes back; a
    grid whose points all lie outside the dip still finds its first crossing (the refined minimum of the grid
    is below -3 dB), not the later one the grid points show."""
    g = np.array([[0.3, 5.0, 3.0, 0.01]])
    dense = np.geomspace(0.05, 1.0, 400_000)
    mag = np.abs(closed_loop_frf(TABLE1, GearPair(5, 5), Gains(*g[0]), dense, "rst")["G6_RST"])
    first = dense[np.argmax(mag < 2 ** -0.5)]
    coarse = np.abs(closed_loop_frf(TABLE1, GearPair(5, 5), Gains(*g[0]), np.array(grid), "rst")["G6_RST"])
    assert coarse[:5].min() > 2 ** -0.5                          # no grid point before 2 Hz is below
    m = requirement_metrics(PLANT, g, omega=_hz(np.array(grid)))
    assert m["G6_RST_bandwidth_hz"][0] == pytest.approx(first, rel=1e-5)
    assert requirement_metrics(PLANT, g)["G6_RST_bandwidth_hz"][0] == pytest.approx(first, rel=1e-5)


def test_the_metric_grid_holds_the_open_loop_modes_inside_its_range() -> None:
    w = metric_grid(PLANT, f_min=1.0, f_max=200.0, points=50)
    f = w / (2.0 * np.pi)
    inside = PLANT.ol_freq_hz[(PLANT.ol_freq_hz > 1.0) & (PLANT.ol_freq_hz < 200.0)]
    assert inside.size >= 2
    for fm in inside:
        assert np.any(np.isclose(f, fm, rtol=1e-14, atol=0.0)), fm
    assert f.size == 50 + inside.size
    assert np.all(np.diff(f) > 0)
    assert f[0] == pytest.approx(1.0, rel=1e-15)
    assert f[-1] == pytest.approx(200.0, rel=1e-15)
    ol = PLANT.ol_freq_hz
    edge = metric_grid(PLANT, f_min=float(ol[0]), f_max=float(ol[-1]), points=10) / (2.0 * np.pi)
    assert edge.size == 10 + ol.size - 2                     # the modes on the range's ends are not added again
    low = metric_grid(PLANT, f_min=0.05, f_max=float(ol[1]) * 1.01, points=10) / (2.0 * np.pi)
    assert low.size == 10 + 2                                 # those above the range are left out
    default = metric_grid(PLANT) / (2.0 * np.pi)
    assert default[0] == pytest.approx(0.05, rel=1e-15)
    assert default[-1] == pytest.approx(300.0, rel=1e-15)
    assert default.size == 500 + PLANT.ol_freq_hz[(PLANT.ol_freq_hz > 0.05) & (PLANT.ol_freq_hz < 300.0)].size


def test_gain_sets_in_small_blocks_give_the_same_metrics(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(2)
    G = np.column_stack([rng.uniform(0.5, 5, 23), rng.uniform(10, 200, 23), rng.uniform(0, 2, 23),
                         rng.choice([0.01, 1.0, 100.0], 23)])
    whole = requirement_metrics(PLANT, G)
    monkeypatch.setattr(req, "_CHUNK", 5)
    blocks = requirement_metrics(PLANT, G)
    for k in METRICS:
        assert blocks[k].shape == (23,)
        np.testing.assert_allclose(blocks[k], whole[k], rtol=1e-13, atol=0.0, err_msg=k)


@pytest.mark.parametrize("bad", [0, 0.0, -1.0, math.nan, math.inf, True, "1.3"])
def test_a_limit_must_be_a_finite_positive_number(bad: object) -> None:
    with pytest.raises(ParameterError, match=r"^limits\.toml: requirement 'G6_RST_peak_max': expected a positive "):
        Requirements.from_mapping({"G6_RST_peak_max": bad}, source="limits.toml")
    with pytest.raises(ParameterError, match="requirement 'step_overshoot_pct_max': expected a positive"):
        Requirements(step_overshoot_pct_max=bad)           # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="requirement 'dist_recovery_time_s_max': expected a positive"):
        Requirements(dist_recovery_time_s_max=bad)         # type: ignore[arg-type]  (after unset ones)
    with pytest.raises(ParameterError, match=r"^requirements: requirement 'G6_DR_peak_max'"):
        Requirements.from_mapping({"G6_DR_peak_max": bad})


def test_limits_are_numbers_and_the_time_limits_optional() -> None:
    r = Requirements.from_mapping({"G6_RST_peak_max": 2, "step_overshoot_pct_max": 10})
    assert type(r.G6_RST_peak_max) is float
    assert r.G6_RST_peak_max == 2.0
    assert r.step_rise_time_s_max is None
    assert r.limits() == [("G6_RST_peak", "max", 2.0), ("G4_RST_peak", "max", 1.5),
                          ("G6_RST_bandwidth_hz", "min", 2.0), ("G6_DR_band_width_hz", "max", 4.0),
                          ("G6_DR_peak", "max", 0.25)]
    assert r.time_limits() == [("step_overshoot_pct", "max", 10.0)]
    assert r.names() == ["G6_RST_peak_max", "G4_RST_peak_max", "G6_RST_bandwidth_hz_min", "G6_DR_band_width_hz_max",
                         "G6_DR_peak_max", "step_overshoot_pct_max"]
    assert TABLE2.time_limits() == []
    with pytest.raises(ParameterError, match=r"^x: unknown requirement 'G6_RST_peek_max'; expected one of G6_RST_peak"
                                            r"_max, G4_RST_peak_max, G6_RST_bandwidth_hz_min, "):
        Requirements.from_mapping({"G6_RST_peek_max": 1.0}, source="x")


def test_margins_are_signed_in_the_metric_unit_and_relative_to_the_limit() -> None:
    assert margin(1.2, 1.5, "max") == pytest.approx(0.3, abs=1e-15)
    assert margin(2.5, 2.0, "min") == 0.5
    r = Requirements(G6_RST_peak_max=2.0, G6_RST_bandwidth_hz_min=4.0)
    metrics = {"G6_RST_peak": np.array([2.0, 3.0]), "G4_RST_peak": np.array([1.0, 1.0]),
               "G6_RST_bandwidth_hz": np.array([4.0, 1.0]), "G6_DR_band_width_hz": np.array([1.0, 1.0]),
               "G6_DR_peak": np.array([0.1, 0.1])}
    a = {x.metric: x for x in assess(metrics, r)}
    np.testing.assert_array_equal(a["G6_RST_peak"].passed, [True, False])          # on the limit: met
    np.testing.assert_array_equal(a["G6_RST_peak"].margin_rel, [0.0, -0.5])
    np.testing.assert_array_equal(a["G6_RST_bandwidth_hz"].margin_rel, [0.0, -0.75])
    np.testing.assert_array_equal(a["G6_RST_bandwidth_hz"].passed, [True, False])
    assert a["G6_RST_bandwidth_hz"].kind == "min"
    assert a["G6_RST_bandwidth_hz"].limit == 4.0
    np.testing.assert_array_equal(worst_margin(list(a.values())), [0.0, -0.75])


def test_the_requirements_document_holds_every_check() -> None:
    metrics = {"G6_RST_peak": np.array([1.2]), "G4_RST_peak": np.array([1.6]), "G6_RST_bandwidth_hz": np.array([3.0]),
               "G6_DR_band_width_hz": np.array([2.0]), "G6_DR_peak": np.array([0.2])}
    checks = assess(metrics)
    doc = requirements_doc("5:5", {"kp": 1.5}, {"G6_RST_peak": 1.2}, checks)
    assert doc["gears"] == "5:5"
    assert doc["gains"] == {"kp": 1.5}
    assert doc["G6_RST_peak"] == 1.2
    assert doc["pass"] is False
    g4 = doc["requirements"]["G4_RST_peak_max"]
    assert g4 == {"metric": "G4_RST_peak", "limit": 1.5, "value": 1.6, "margin": pytest.approx(-0.1, abs=1e-12),
                  "margin_rel": pytest.approx(-0.1 / 1.5, abs=1e-12), "pass": False}
    assert doc["requirements"]["G6_RST_bandwidth_hz_min"]["pass"] is True
    assert list(doc["requirements"]) == TABLE2.names()
    metrics["G4_RST_peak"] = np.array([1.4])
    assert requirements_doc("5:5", {}, {}, assess(metrics))["pass"] is True


@pytest.mark.parametrize(("gains", "needle"), [
    (np.ones((2, 3)), r"\(n, 4\) array of \[kp, ki, kd, tf\], got shape \(2, 3\)"),
    (np.ones((1, 2, 4)), r"got shape \(1, 2, 4\)"),
    ([[-1.0, 1.0, 1.0, 1.0]], r"^gains: kp, ki, kd must be >= 0 and tf > 0 \(finite\)$"),
    ([[1.0, 1.0, -0.1, 1.0]], "kp, ki, kd must be >= 0 and tf > 0"),
    ([[1.0, 1.0, 1.0, 0.0]], "kp, ki, kd must be >= 0 and tf > 0"),
    ([[1.0, math.nan, 1.0, 1.0]], r"\(finite\)"),
    ([[1.0, 1.0, 1.0, math.inf]], r"\(finite\)"),
])
def test_gain_sets_that_are_not_gains_are_refused(gains: object, needle: str) -> None:
    with pytest.raises(ParameterError, match=needle):
        requirement_metrics(PLANT, gains)              # type: ignore[arg-type]


def test_a_plant_per_row_needs_a_row_per_plant() -> None:
    from pipeline.model.requirements import requirement_metrics_each

    with pytest.raises(ParameterError, match=r"^gains: expected one row per plant \(2\), got 3$"):
        requirement_metrics_each([PLANT, PLANT], np.repeat(G3, 3, axis=0))


def test_one_gain_set_may_be_given_flat() -> None:
    flat = requirement_metrics(PLANT, [TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf])
    assert {k: float(v[0]) for k, v in flat.items()} == FULL
