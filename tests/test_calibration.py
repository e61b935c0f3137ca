"""The calibration a drive engineer acts on: per-pair bests, the fewest gain sets, time-domain limits, uncertainty."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from pipeline.cli import main
from pipeline.errors import ParameterError
from pipeline.io.results import write_arrays_h5
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.model.requirements import Requirements
from pipeline.model.statespace import closed_loop
from pipeline.signals.stepinfo import disturbance_info, stepinfo
from pipeline.tune.calibration import UncertaintySettings, calibrate
from pipeline.tune.cover import min_cover
from pipeline.tune.grid import (
    Axis,
    all_margins,
    evaluate_pairs,
    grid_sets,
    round_gains,
    tune,
    widen_grid,
    worst_of,
)
from pipeline.tune.stepresp import FIG24, time_metrics
from pipeline.tune.timecheck import delayed_step_check
from pipeline.tune.uncertainty import ParameterUncertainty, margin_sigma, monte_carlo

TABLE1 = BenchParameters()
SMALL = {"kp": Axis(0.5, 3.0, 6), "ki": Axis(20.0, 150.0, 6), "kd": Axis(0.0, 1.5, 4, "lin"),
         "tf": Axis(1.0, 100.0, 3)}
PAIRS = [GearPair(5, 5), GearPair(6, 6), GearPair(6, 1), GearPair(6, 2), GearPair(5, 6), GearPair(5, 1)]


def _brute_minimum(passes: np.ndarray) -> int:
    """The fewest columns passing every coverable row, by trying every combination."""
    need = passes.any(axis=1)
    cols = np.unique(passes.T, axis=0)
    for r in range(0, len(cols) + 1):
        for comb in itertools.combinations(range(len(cols)), r):
            if (cols[list(comb)].T.any(axis=1) | ~need).all():
                return r
    msg = "unreachable"
    raise AssertionError(msg)


def test_set_cover_is_minimal_by_brute_force() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        passes = rng.random((7, 14)) < 0.22
        cover = min_cover(passes, 7)
        assert cover.minimal == len(cover.columns) == _brute_minimum(passes)
        np.testing.assert_array_equal(cover.covered, passes.any(axis=1))
    # on a real grid: six gear pairs of Table 1
    table = worst_of(evaluate_pairs(TABLE1, PAIRS, grid_sets(SMALL))) >= 0.0
    cover = min_cover(table, len(PAIRS))
    assert cover.minimal == _brute_minimum(table) == 2
    # fewer sets than a cover needs: the most pairs one set can pass, checked against every column
    one = min_cover(table, 1)
    assert len(one.columns) == 1
    assert one.covered.sum() == table.sum(axis=0).max()
    with pytest.raises(ParameterError, match="at least 1"):
        min_cover(table, 0)


def test_per_pair_table_max_sets_robust_and_scheduled() -> None:
    rob = tune(TABLE1, PAIRS, mode="robust", grid=SMALL)
    assert rob.cover_size == 2
    assert len(rob.sets) == 1
    assert set(rob.feasible_pairs) == {"5:5", "6:6", "5:6"}
    assert "needs 2 gain sets; with 1, these feasible pairs fail" in rob.notes[1]
    # every infeasible pair says which requirement no grid set meets, and by how much at best
    for label in ("6:1", "6:2", "5:1"):
        b = rob.best[label]
        assert not b.feasible
        assert b.unreachable
        for name, best in b.unreachable.items():
            assert best < 0
            assert f"{name} at best {best:+.3g}" in rob.notes[0]
    two = tune(TABLE1, PAIRS, mode="robust", max_sets=2, grid=SMALL)
    assert len(two.sets) == 2
    assert all(two.worst_margin[p] >= 0 for p in two.feasible_pairs)
    assert not two.feasible                    # the infeasible pairs still fail, with their best-passing set
    sch = tune(TABLE1, PAIRS, mode="scheduled", grid=SMALL)
    assert len(sch.sets) == len(PAIRS)
    for p in sch.worst_margin:
        # its own best, rounded to the drive's 4 digits, and the margin is the rounded set's
        np.testing.assert_array_equal(sch.gains[p], round_gains(sch.best[p].gains))
        at = all_margins(TABLE1, GearPair.parse(p), sch.gains[p][None, :], sch.requirements)
        assert sch.worst_margin[p] == np.nanmin(at)
        assert sch.worst_margin[p] == pytest.approx(sch.best[p].worst_margin, abs=1e-3)
        assert two.best[p].worst_margin >= two.worst_margin[p]      # a pair's best alone bounds its shared set
        assert sch.worst_margin[p] >= two.worst_margin[p] - 1e-3    # the local searches differ by round-off


def test_gains_are_rounded_to_the_drive_resolution() -> None:
    g = np.array([[0.97294244375, 57.9692868451714, 1.1666666666666667, 3.1622776601683795],
                  [12345.678, 0.000123456, 0.0, 100.0]])
    np.testing.assert_array_equal(round_gains(g), [[0.9729, 57.97, 1.167, 3.162], [12350.0, 0.0001235, 0.0, 100.0]])
    np.testing.assert_array_equal(round_gains(g, 2), [[0.97, 58.0, 1.2, 3.2], [12000.0, 0.00012, 0.0, 100.0]])
    assert [f"{v:.4g}" for v in round_gains(g)[0]] == ["0.9729", "57.97", "1.167", "3.162"]   # printed as stored
    with pytest.raises(ParameterError, match="at least 1 significant digit"):
        round_gains(g, 0)
    # the chosen set is the rounded one, and its margins are evaluated there: 2 digits give other margins
    coarse = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL, digits=2)
    fine = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL)
    np.testing.assert_array_equal(coarse.sets[0], round_gains(coarse.sets[0], 2))
    at = all_margins(TABLE1, GearPair(5, 5), coarse.sets[0][None, :], coarse.requirements)
    assert coarse.worst_margin["5:5"] == np.nanmin(at) != fine.worst_margin["5:5"]


def test_edges_are_flagged_and_widened() -> None:
    narrow = dict(SMALL, kp=Axis(2.0, 3.0, 3))             # the optimum (Kp ~ 1) lies below this range
    res = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=narrow)
    assert any("kp = 2 sits on the grid's lower bound" in e for e in res.edges)
    wider, changed = widen_grid(narrow, res.sets)
    assert wider["kp"].lo < 2.0
    assert wider["kp"].hi == 3.0
    assert changed
    res2 = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=narrow, widen=2)
    assert res2.notes[0].startswith("grid widened")
    assert res2.worst_margin["5:5"] > res.worst_margin["5:5"]


def _lsim_metrics(params: BenchParameters, gp: GearPair, g: np.ndarray) -> dict[str, float]:
    """The Fig. 24 metrics from scipy's lsim of the closed loop (the reference's impulse as the initial state)."""
    sys = closed_loop(params, gp, Gains(*g))
    s = FIG24
    t = np.arange(0.0, s.delay, 1.0 / 4000.0)
    u = np.column_stack([np.zeros_like(t), t, np.ones_like(t), np.zeros_like(t)])
    lti = scipy.signal.StateSpace(sys.A, sys.B, sys.C[11:12], sys.D[11:12])
    _, y, _ = scipy.signal.lsim(lti, u, t, X0=sys.B[:, 3], interp=True)
    info = stepinfo(t, y, settling_band=s.settling_band)
    td = np.arange(-0.1, s.after, 1.0 / 4000.0)
    ud = np.zeros((td.size, 4))
    ud[td >= 0, 0] = s.torque_step
    _, yd, _ = scipy.signal.lsim(lti, ud, td - td[0], interp=False)
    dist = disturbance_info(td, s.speed + s.step + yd, band=s.settling_band * s.step)
    return {"step_overshoot_pct": info.overshoot_pct, "step_rise_time_s": info.rise_time,
            "step_settling_time_s": info.settling_time, "dist_peak_deviation_pct": dist.peak_deviation_pct,
            "dist_recovery_time_s": dist.recovery_time}


def test_time_metrics_equal_an_independent_simulation() -> None:
    gains = np.array([[1.5, 75.0, 0.75, 100.0], [0.973, 58.0, 1.17, 3.16], [3.0, 200.0, 0.2, 0.05],
                      [0.5, 20.0, 0.0, 1.0]])
    for gp in (GearPair(5, 5), GearPair(2, 3)):
        got = time_metrics(TABLE1, gp, gains)
        for i, g in enumerate(gains):
            ref = _lsim_metrics(TABLE1, gp, g)
            assert got["step_overshoot_pct"][i] == pytest.approx(ref["step_overshoot_pct"], abs=0.05), (gp, g)
            assert got["step_rise_time_s"][i] == pytest.approx(ref["step_rise_time_s"], abs=2e-3)
            assert got["step_settling_time_s"][i] == pytest.approx(ref["step_settling_time_s"], abs=3e-3)
            assert got["dist_peak_deviation_pct"][i] == pytest.approx(ref["dist_peak_deviation_pct"], rel=2e-3)
            assert got["dist_recovery_time_s"][i] == pytest.approx(ref["dist_recovery_time_s"], abs=3e-3)


def test_an_overshoot_limit_is_met_in_an_independent_simulation() -> None:
    req = Requirements(G6_RST_bandwidth_hz_min=1.0, step_overshoot_pct_max=10.0)
    cal = calibrate(TABLE1, [GearPair(5, 5)], mode="single", requirements=req, grid=SMALL)
    assert cal.result.feasible
    g = cal.result.sets[0]
    check = delayed_step_check(TABLE1, GearPair(5, 5), Gains(*g))         # the ZOH simulation of the bench
    assert check.w6.overshoot_pct <= 10.0
    assert cal.doc["margins_rel"]["5:5"]["step_overshoot_pct_max"] >= 0
    # with Table 2's 2 Hz bandwidth the model cannot hold 10 %: every set that meets Table 2 overshoots more
    strict = calibrate(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL,
                       requirements=Requirements(step_overshoot_pct_max=10.0))
    assert not strict.result.feasible
    assert strict.result.best["5:5"].unreachable["step_overshoot_pct_max"] < 0
    with pytest.raises(ParameterError, match="step_overshoot_pct_max"):
        Requirements.from_mapping({"step_overshoot_pct_max": -1.0})


def _fit_arrays(names: list[str], rel: float, corr: float) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """A fit's arrays as benchcal writes them: 95 % intervals of +-``rel`` (log scale) and a uniform correlation."""
    vals = np.array([getattr(TABLE1, n) for n in names])
    sig = np.full(len(names), np.log1p(rel) / 1.96)
    R = np.full((len(names), len(names)), corr)
    np.fill_diagonal(R, 1.0)
    return ({"values": vals, "ci_low": vals * np.exp(-1.96 * sig), "ci_high": vals * np.exp(1.96 * sig),
             "correlation": R, "identifiable": np.ones(len(names), dtype=bool)}, {"free": ", ".join(names)})


def test_linearised_margin_spread_agrees_with_monte_carlo() -> None:
    arrays, attrs = _fit_arrays(["c2", "c4", "c5", "c_DMF"], rel=0.3, corr=0.3)
    unc = ParameterUncertainty.from_fit(arrays, attrs)
    assert unc is not None
    assert unc.dim == 4
    g = np.array([[1.5, 75.0, 0.75, 100.0]])
    req = Requirements(step_overshoot_pct_max=30.0)
    lin = margin_sigma(TABLE1, unc, GearPair(5, 5), g, req)[:, 0]
    mc = monte_carlo(TABLE1, unc, GearPair(5, 5), g, req, unc.offsets(300, seed=2))[:, :, 0]
    np.testing.assert_allclose(lin, mc.std(axis=0), rtol=0.2)
    assert lin.min() > 0
    inside = unc.offsets(500, seed=1, region=0.95)
    L_inv = np.linalg.inv(np.linalg.cholesky(unc.cov))
    assert np.max(np.sum((inside @ L_inv.T) ** 2, axis=1)) <= unc.k(0.95) ** 2 + 1e-9


def test_draws_evaluated_together_equal_one_at_a_time() -> None:
    """Monte Carlo and the linearised spread evaluate their parameter sets together: the margins equal
    :func:`all_margins` called at each draw, and the spread its central-difference definition, with few gain
    sets (all rows at once) and with many (a parameter set at a time)."""
    arrays, attrs = _fit_arrays(["c2", "c5", "c_DMF"], rel=0.3, corr=0.2)
    unc = ParameterUncertainty.from_fit(arrays, attrs)
    assert unc is not None
    gp, req = GearPair(5, 6), Requirements()
    offsets = unc.offsets(12, seed=4)
    few = np.array([[1.5, 75.0, 0.75, 100.0], [2.5, 40.0, 0.1, 1.0]])
    many = grid_sets(SMALL)[::9]
    mc = monte_carlo(TABLE1, unc, gp, few, req, offsets)
    assert mc.shape == (12, len(req.names()), 2)
    for i, o in enumerate(offsets):
        np.testing.assert_allclose(mc[i], all_margins(unc.at(TABLE1, o), gp, few, req), rtol=1e-12, atol=0.0)
    L = unc.factor()
    for g in (few, many):
        half = [0.5 * (all_margins(unc.at(TABLE1, L[:, j]), gp, g, req)
                       - all_margins(unc.at(TABLE1, -L[:, j]), gp, g, req)) for j in range(unc.dim)]
        want = np.sqrt(np.sum(np.nan_to_num(np.array(half), nan=0.0, posinf=0.0, neginf=0.0) ** 2, axis=0))
        np.testing.assert_allclose(margin_sigma(TABLE1, unc, gp, g, req), want, rtol=1e-9, atol=1e-15)


@pytest.mark.slow
def test_worst_case_gains_pass_every_draw_of_the_95_percent_region() -> None:
    arrays, attrs = _fit_arrays(["c2", "c5", "c_DMF"], rel=0.08, corr=0.0)
    unc = ParameterUncertainty.from_fit(arrays, attrs)
    assert unc is not None
    pair = [GearPair(5, 5)]
    point = calibrate(TABLE1, pair, mode="single", requirements=Requirements(), grid=SMALL,
                      uncertainty=UncertaintySettings(unc, draws=100))
    robust = calibrate(TABLE1, pair, mode="single", requirements=Requirements(), grid=SMALL,
                       uncertainty=UncertaintySettings(unc, draws=100, worst_case=True, verify_draws=1000))
    wc = robust.doc["uncertainty"]["worst_case"]
    assert wc["draws"] == 1000
    assert wc["worst_margin_over_draws"]["5:5"] >= 0.0
    # the point estimate's optimum is worse over the region than the worst-case optimum
    offsets = unc.offsets(1000, seed=1, region=0.95)[::3]
    at_point = monte_carlo(TABLE1, unc, pair[0], point.result.sets[0][None, :], Requirements(), offsets)
    assert np.nanmin(at_point) < wc["worst_margin_over_draws"]["5:5"]
    assert 0.0 <= point.doc["uncertainty"]["pairs"]["5:5"]["p_pass"] <= 1.0


def test_cli_tune_per_pair_outputs_exit_codes_and_the_fit(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text("[kp]\nmin = 0.5\nmax = 3\nn = 6\n[ki]\nmin = 20\nmax = 150\nn = 6\n"
                    "[kd]\nmin = 0\nmax = 1.5\nn = 4\nscale = 'lin'\n[tf]\nmin = 1\nmax = 100\nn = 3\n")
    out = tmp_path / "t"
    rc = main(["tune", "--gears", "5:5,6:6,5:6,5:1", "--grid", str(grid), "--jobs", "1", "--max-sets", "2",
               "--out", str(out)])
    text = capsys.readouterr()
    assert rc == 1                                        # 5:1 cannot pass: the verdict is "not met"
    sets = text.out.split("gain sets:\n", 1)[1].splitlines()
    assert sets[0].split()[:3] == ["set", "Kp", "[N"]
    assert [line.split()[0] for line in sets[1:3]] == ["1", "2"]
    assert "3 of 4 gear pairs pass with 2 gain set(s)" in text.out
    assert "no gain set meets 5:1: " in text.out                  # one line, with its binding requirement
    assert "G4_RST_peak_max at best" in text.out
    assert "nan" not in text.out
    assert "cannot meet every requirement" not in text.err        # not again as one long note
    with (out / "gains.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["pair"] for r in rows] == ["5:5", "6:6", "5:6", "5:1"]
    assert {r["set"] for r in rows[:3]} <= {"1", "2"}
    assert rows[3]["passed"] == "False"
    assert (rows[3]["set"], rows[3]["kp"], rows[3]["tf"]) == ("", "", "")   # no gains to load by mistake
    assert rows[3]["binding"]
    assert float(rows[3]["worst_margin"]) < 0
    assert float(rows[0]["worst_margin"]) >= 0
    doc = json.loads((out / "gains.json").read_text())
    assert doc["units"]["kp"] == "N m/(rad/s)"
    assert len(doc["rows"]) == 4
    # the damping's uncertainty from a fit file
    arrays, attrs = _fit_arrays(["c2", "c5"], rel=0.2, corr=0.0)
    fit = write_arrays_h5(tmp_path / "fit.h5", arrays, attrs)
    rc = main(["tune", "--gears", "5:5", "--mode", "single", "--grid", str(grid), "--jobs", "1", "--fit", str(fit),
               "--draws", "50", "--out", str(out)])
    text = capsys.readouterr()
    assert rc == 0
    assert "p_pass" in text.out
    assert json.loads((out / "tuning.json").read_text())["uncertainty"]["draws"] == 50
    assert main(["tune", "--gears", "5:5", "--mode", "single", "--worst-case", "--out", str(out)]) == 2
    assert "--worst-case: needs the fit's intervals" in capsys.readouterr().err
    assert main(["tune", "--gears", "5:5", "--mode", "single", "--fit", str(grid), "--out", str(out)]) == 2



def test_comparison_curves_equal_the_plant_algebra() -> None:
    """The report's current-against-recommended FRFs (the 14-state loop) equal the plant-algebra closed loop."""
    from pipeline.model.frf import closed_loop_from_plant, make_plant, pid_response
    from pipeline.model.params import TABLE1, Gains, GearPair
    from pipeline.tune.calibration import comparison_curves

    doc = {"gains": {"5:5": {"kp": 0.87, "ki": 58.0, "kd": 2.75, "tf": 5.6}},
           "current": {"5:5": {"gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}}, "3:4": {"gains": {}}}}
    arrays = comparison_curves(TABLE1, doc, points=200)
    assert {k.split("/")[0] for k in arrays} == {"5:5"}               # a pair without a recommendation is left out
    f = arrays["5:5/freq"]
    plant = make_plant(TABLE1, GearPair(5, 5))
    w = 2 * np.pi * f
    for which, g in (("current", doc["current"]["5:5"]["gains"]), ("recommended", doc["gains"]["5:5"])):
        cl = closed_loop_from_plant(plant.evaluate(w), pid_response(Gains(**g), w), plant.tau2)
        for name in ("G6_RST", "G4_RST", "G6_DR", "G4_DR"):
            np.testing.assert_allclose(arrays[f"5:5/{which}/{name}"], cl[name], rtol=1e-6)
        # the Fig. 24 scenario: 20 -> 30 rad/s at 1 s, held against the T1 step at 3 s
        t, w6 = arrays[f"5:5/{which}/step_t"], arrays[f"5:5/{which}/step_w6"]
        assert w6[t < 0.99] == pytest.approx(20.0, abs=0.05)
        assert w6[(t > 2.8) & (t < 3.0)] == pytest.approx(30.0, abs=0.05)
        assert w6[t > 5.8] == pytest.approx(30.0, abs=0.05)


def test_a_pair_no_set_meets_is_told_its_real_binding_requirement_with_a_time_limit() -> None:
    """The search leaves the time-domain margins out where a frequency-domain one fails; the pair's best is then
    judged on every requirement, so that an overshoot no set meets is named, not hidden behind a near miss."""
    req = Requirements(step_overshoot_pct_max=10.0)
    res = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL, requirements=req)
    b = res.best["5:5"]
    assert not b.feasible
    at = all_margins(TABLE1, GearPair(5, 5), b.gains[None, :], req)[:, 0]
    assert b.worst_margin == pytest.approx(float(np.nanmin(at)))
    assert b.binding == "step_overshoot_pct_max"
    assert b.worst_margin < -0.5                     # every set overshoots by 15 % and more: far from 10 %
