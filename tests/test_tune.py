"""Modal pairing, brute-force tuning (serial, processes, Dask), its verification, and the CLI commands."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import ParameterError
from pipeline.model.frf import closed_loop_frf
from pipeline.model.modal import closed_loop_modes, open_loop_modes
from pipeline.model.params import TABLE1, TABLE3, GearPair
from pipeline.model.requirements import Requirements
from pipeline.parallel import Executor
from pipeline.runner.parallel import grid_evaluator
from pipeline.tune.analysis import mac, modal_table, pair_modes
from pipeline.tune.grid import Axis, evaluate_pairs, grid_from_mapping, grid_sets, tune

SMALL = {"kp": Axis(0.5, 3.0, 6), "ki": Axis(20.0, 150.0, 6), "kd": Axis(0.0, 1.5, 3, "lin"), "tf": Axis(1.0, 100.0, 2)}


def test_mac_and_the_closed_to_open_pairing() -> None:
    a = np.array([1, 2, 3 + 1j, 0, 0, 1])
    assert mac(a, 2j * a) == pytest.approx(1.0)
    assert mac(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])) == 0.0
    cl = closed_loop_modes(TABLE1, GearPair(5, 5), TABLE3)
    ol = open_loop_modes(TABLE1, GearPair(5, 5))
    pairs = pair_modes(cl, ol)
    osc = [i for i, m in enumerate(cl) if m.kind == "oscillating"]
    # the new low mode of the speed loop grows out of the rigid-body mode; the others keep their shapes
    assert pairs[osc[0]][0] == 0
    assert ol[0].kind == "rigid"
    assert [pairs[i][0] for i in osc[1:]] == [1, 2, 3, 4, 5]
    assert all(pairs[i][1] > 0.99 for i in osc)
    rows = modal_table(TABLE1, [GearPair(3, 4)], TABLE3)
    assert {r["loop"] for r in rows} == {"open", "closed"}
    assert all(r["g1"] == "3" for r in rows)


def _dense_margins(gains: np.ndarray, gears: GearPair, req: Requirements) -> dict[str, float]:
    """Independent: the 14-state FRFs on a 400k-point grid, metrics read off it directly."""
    from pipeline.model.params import Gains

    g = Gains(*gains)
    f = np.geomspace(0.05, 300.0, 400_000)
    rst = closed_loop_frf(TABLE1, gears, g, f, "rst")
    dr = np.abs(closed_loop_frf(TABLE1, gears, g, f, "dr")["G6_DR"])
    g6 = np.abs(rst["G6_RST"])
    bw = f[np.argmax(g6 < 1 / np.sqrt(2))]
    k = int(np.argmax(dr))
    above = dr >= dr[k] / np.sqrt(2)
    lo = k
    while lo > 0 and above[lo - 1]:
        lo -= 1
    hi = k
    while hi < f.size - 1 and above[hi + 1]:
        hi += 1
    vals = {"G6_RST_peak": g6.max(), "G4_RST_peak": np.abs(rst["G4_RST"]).max(), "G6_RST_bandwidth_hz": bw,
            "G6_DR_band_width_hz": f[hi] - f[lo], "G6_DR_peak": dr[k]}
    return {f"{m}_{kind}": ((lim - vals[m]) if kind == "max" else (vals[m] - lim)) / lim
            for m, kind, lim in req.limits()}


def test_single_tuning_verifies_on_a_fine_grid() -> None:
    res = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL)
    g = res.gains["5:5"]
    assert res.feasible
    assert res.worst_margin["5:5"] > 0
    assert res.worst_margin["5:5"] >= res.grid_worst.max() - 1e-12      # refinement never loses
    dense = _dense_margins(g, GearPair(5, 5), res.requirements)
    for k, v in res.margins["5:5"].items():
        assert v == pytest.approx(dense[k], abs=2e-4), k


def test_robust_scheduled_and_infeasible() -> None:
    pairs = [GearPair(5, 5), GearPair(3, 4), GearPair(6, 6)]
    rob = tune(TABLE1, pairs, mode="robust", grid=SMALL)
    sch = tune(TABLE1, pairs, mode="scheduled", grid=SMALL)
    assert len(rob.sets) == 1
    assert set(rob.assignment.values()) == {0}
    assert set(sch.gains) == {"5:5", "3:4", "6:6"}
    assert sorted(sch.assignment.values()) == [0, 1, 2]
    # a set per pair does at least as well, on every pair, as one set for all of them
    for p in sch.worst_margin:
        assert sch.worst_margin[p] >= rob.worst_margin[p] - 1e-6
    # the robust set passes every pair that some set passes, and the per-pair best is that pair's own optimum
    assert rob.feasible_pairs == ["5:5", "6:6"]
    assert all(rob.worst_margin[p] >= 0 for p in rob.feasible_pairs)
    assert sch.worst_margin["3:4"] == pytest.approx(sch.best["3:4"].worst_margin)
    impossible = Requirements(G6_RST_bandwidth_hz_min=100.0)
    res = tune(TABLE1, [GearPair(5, 5)], mode="single", grid=SMALL, requirements=impossible)
    assert not res.feasible
    assert res.binding == "G6_RST_bandwidth_hz_min"
    best_bw = res.best["5:5"].unreachable["G6_RST_bandwidth_hz_min"]
    assert best_bw < 0
    assert "G6_RST_bandwidth_hz_min at best" in res.notes[0]


def test_process_and_dask_evaluators_equal_the_serial_one() -> None:
    sets = grid_sets(SMALL)
    pairs = [GearPair(5, 5), GearPair(2, 3)]
    serial = evaluate_pairs(TABLE1, pairs, sets, Requirements())
    np.testing.assert_array_equal(grid_evaluator(Executor(jobs=2))(TABLE1, pairs, sets, Requirements()), serial)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.slow
def test_dask_evaluator_on_a_local_cluster() -> None:
    from distributed import LocalCluster

    sets = grid_sets(SMALL)
    pairs = [GearPair(5, 5), GearPair(2, 3)]
    serial = evaluate_pairs(TABLE1, pairs, sets, Requirements())
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        got = grid_evaluator(Executor.of_options(None, cluster.scheduler_address))(TABLE1, pairs, sets, Requirements())
    np.testing.assert_array_equal(got, serial)


def test_grid_file_errors() -> None:
    assert grid_from_mapping({"kp": {"min": 1, "max": 2, "n": 3}})["kp"] == Axis(1.0, 2.0, 3)
    with pytest.raises(ParameterError, match="unknown gain 'kq'"):
        grid_from_mapping({"kq": {"min": 1, "max": 2, "n": 3}})
    with pytest.raises(ParameterError, match=r"\[ki\] needs min, max and n"):
        grid_from_mapping({"ki": {"min": 1}})
    with pytest.raises(ParameterError, match="mode"):
        tune(TABLE1, [GearPair(5, 5)], mode="greedy", grid=SMALL)


@pytest.mark.slow
def test_cli_tune_modal_and_reproduce(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text("[kp]\nmin = 0.5\nmax = 3\nn = 4\n[ki]\nmin = 20\nmax = 150\nn = 4\n"
                    "[kd]\nmin = 0\nmax = 1\nn = 2\nscale = 'lin'\n[tf]\nmin = 1\nmax = 100\nn = 2\n")
    rc = main(["tune", "--mode", "single", "--gears", "5:5", "--grid", str(grid), "--jobs", "1",
               "--out", str(tmp_path / "t"), "--format", "json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert doc["feasible"]
    assert set(doc["gains"]) == {"5:5"}
    check = doc["time_domain_check"]["set 1"]
    assert check["gears"] == "5:5"
    assert 0 < check["w6"]["rise_time"] < check["w6"]["settling_time"]
    assert (tmp_path / "t" / "tuning.json").is_file()
    assert (tmp_path / "t" / "tuning_map.svg").is_file()
    import h5py

    with h5py.File(tmp_path / "t" / "tuning_grid.h5") as f:
        assert f["gains"].shape == (4 * 4 * 2 * 2, 4)
        assert f["worst_margin"].shape == (64,)
        assert f["worst_margin"][...].max() <= doc["worst_margin"]["5:5"] + 1e-12
    assert main(["modal", "--gears", "5:5,R:1", "--format", "json"]) == 2     # R in the DCT needs a 7th k_GB1
    capsys.readouterr()
    assert main(["modal", "--gears", "5:5", "--format", "json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 14
    assert main(["reproduce", "--out", str(tmp_path / "paper")]) == 0
    text = (tmp_path / "paper" / "comparison.md").read_text()
    assert "DISAGREES" in text
    assert "G6_RST peak" in text
    assert (tmp_path / "paper" / "fig24_step.svg").is_file()
    assert len(list((tmp_path / "paper").glob("sensitivity_*.svg"))) == 6
    # a page to open: the comparison with the disagreements first, and every figure beside the paper's
    from pypdf import PdfReader

    page = (tmp_path / "paper" / "index.html").read_text()
    assert page.count("<figure") == 11
    for fig in ("Fig. 7", "Fig. 13", "Fig. 18", "Fig. 23", "Fig. 24"):
        assert f"the paper&#x27;s {fig} (" in page
    body = page[page.index("<tbody>"):page.index("</tbody>")]
    assert body.count("DISAGREES") >= 5
    assert body.index("agrees") > body.rindex("DISAGREES")   # every disagreement before the first agreement
    reader = PdfReader(tmp_path / "paper" / "report.pdf")
    assert {(round(float(p.mediabox.width)), round(float(p.mediabox.height))) for p in reader.pages} <= {
        (595, 842), (842, 595)}
    assert sum(len(p.images) for p in reader.pages) == 0           # vector figures, no raster
    captions = {m for p in reader.pages for m in re.findall(r"Figure\s(\d+):", p.extract_text())}
    assert len(captions) == 11


def test_tune_s_default_folder_is_named_by_mode_so_runs_do_not_replace_each_other(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text("[kp]\nmin = 0.5\nmax = 3\nn = 3\n[ki]\nmin = 20\nmax = 150\nn = 3\n"
                    "[kd]\nmin = 0\nmax = 1\nn = 2\nscale = 'lin'\n[tf]\nmin = 1\nmax = 100\nn = 2\n")
    monkeypatch.chdir(tmp_path)
    base = ["tune", "--gears", "5:5", "--grid", str(grid), "--jobs", "1"]
    main([*base, "--mode", "single"])
    main([*base, "--max-sets", "1"])
    out = capsys.readouterr().out
    assert (tmp_path / "reports" / "tuning" / "single" / "gains.csv").is_file()
    assert (tmp_path / "reports" / "tuning" / "max-sets-1" / "gains.csv").is_file()
    assert "wrote reports/tuning/max-sets-1" in out
