"""A described bench identified and tuned (#38): the model side, its derivatives, the simulated chirps, the fit,
the calibration's search."""

from __future__ import annotations

import json
import tomllib
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import ConfigError
from pipeline.identify.benchid import BenchProgramme, chirp_tests, identify_bench, slow_encoders
from pipeline.identify.fit import FitData, fit_damping
from pipeline.io.benchfile import load_bench
from pipeline.model.benchdoc import parse_bench
from pipeline.model.benchfrf import (
    BenchModel,
    StageGears,
    bench_plant,
    bench_response,
    bench_response_sensitivity,
    closed_loop_frfs,
    open_loop_frf,
    rigid_speeds,
)
from pipeline.model.params import TABLE1, TABLE3, GearPair
from pipeline.model.requirements import requirement_metrics
from pipeline.model.responses import model_response
from pipeline.signals.benchchirp import BenchNoise, estimate_chirp
from pipeline.tune.grid import Axis, tune

F = np.geomspace(0.5, 400.0, 60)


def _loops(bench_name: str) -> list[tuple[str, str, object]]:
    b = load_bench(bench_name)
    speed = next(m.input for m in b.motors if m.control == "speed")
    torque = next(m.input for m in b.motors if m.control == "torque")
    return [("open", speed, None), ("closed", "w_ref", TABLE3), ("closed", torque, TABLE3)]


def test_the_paper_benchs_measured_frfs_are_eq_1s() -> None:
    """On the paper's bench described as data, every FRF a chirp measures is the Eq. 1 model's
    (``model_response``: w1/T6, w3/T6, w6/T6, G6_RST, G6_DR and G4_DR) in three gear pairs, to 1e-9 of each
    FRF's largest value (the second-order solve keeps 3e-7 of itself where w1/T6 has fallen 200 dB)."""
    bench = load_bench("paper-dct-mt")
    for g1, g2 in (("1", "1"), ("3", "4"), ("6", "R")):
        for loop, inp, gains in (("open", "T6", None), ("closed", "w_ref", TABLE3), ("closed", "T1", TABLE3)):
            outs = ("w1", "w3", "w4", "w6") if loop == "open" else ("w6",) if inp == "w_ref" else ("w4", "w6")
            ref = model_response(TABLE1, loop, inp, outs, GearPair(g1, g2), gains, F)
            got = bench_response(bench, loop, inp, tuple(f"w_I{o[1]}" for o in outs), {"g1": g1, "g2": g2}, gains, F)
            for g, r in zip(got, ref, strict=True):
                np.testing.assert_allclose(g, r, rtol=0, atol=1e-9 * np.abs(r).max())


@pytest.mark.parametrize("name", ["back-to-back", "thruster"])
def test_the_second_order_solve_is_the_state_space(name: str) -> None:
    """The fit's second-order evaluation equals :func:`open_loop_frf` and :func:`closed_loop_frfs` (state
    space, certified modal sums) on every body, the reference FRF taken back from the controlled shaft."""
    bench = load_bench(name)
    outs = tuple(f"w_{b.name}" for b in bench.bodies)
    ol = open_loop_frf(bench, F)
    rst, dr = closed_loop_frfs(bench, F, TABLE3)
    for loop, inp, gains in _loops(name):
        got = bench_response(bench, loop, inp, outs, None, gains, F)
        if loop == "open":
            want = ol.H[:, ol.inputs.index(inp)]
        elif inp == "w_ref":
            want = rst.H[:, 0] * rigid_speeds(bench)[:, None]   # back from the controlled shaft to each body
        else:
            want = dr.H[:, dr.inputs.index(inp)]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())


@pytest.mark.parametrize("name", ["paper-dct-mt", "back-to-back", "thruster"])
def test_the_analytic_derivatives_are_richardson_differences(name: str) -> None:
    """d ln H / d ln c of every damping coefficient, every encoder body and every loop, against central
    differences extrapolated (Richardson) from steps of 1e-3 and 5e-4 of the value, to 1e-5 (the differences'
    round-off at 0.5 Hz, where the rigid motion dominates)."""
    bench = load_bench(name)
    names = bench.affine_damping_names
    assert names == bench.damping_names
    bodies = [s.on for s in bench.sensors if s.kind == "encoder"]
    for loop, inp, gains in _loops(name):
        for body in bodies:
            H, dH = bench_response_sensitivity(bench, loop, inp, f"w_{body}", None, gains, F, names)
            np.testing.assert_allclose(H, bench_response(bench, loop, inp, (f"w_{body}",), None, gains, F)[0])
            for i, n in enumerate(names):
                p = float(bench.parameters[n])
                if p == 0.0:
                    continue

                def diff(h: float, n: str = n, p: float = p, body: str = body, loop: str = loop, inp: str = inp,
                         gains: object = gains) -> np.ndarray:
                    up, down = ({n: p * (1 + s * h)} for s in (1, -1))
                    return (bench_response(bench, loop, inp, (f"w_{body}",), None, gains, F, up)[0]
                            - bench_response(bench, loop, inp, (f"w_{body}",), None, gains, F, down)[0]) / (2 * h)
                fd = (4 * diff(5e-4) - diff(1e-3)) / 3
                np.testing.assert_allclose(dH[i] * p / H, fd / H, rtol=0, atol=1e-5)


def test_damping_derivatives_and_what_c_is_affine_in() -> None:
    """dC/dp is C(p = 1) - C(p = 0) for a damping made of parameters; a parameter also in a stiffness, or twice
    in one damping, has no analytic derivative."""
    text = """format = "benchcal-bench"\nversion = 1\nname = "two"\n[parameters]\nc = 2.0\nbeta = 0.01\nk = 1000.0
[[bodies]]\nname = "A"\ninertia = 0.1\ndamping = "c * c"\n[[bodies]]\nname = "B"\ninertia = 0.2\ndamping = "beta * 3"
[[couplings]]\nname = "AB"\nbetween = ["A", "B"]\nstiffness = "k"\ndamping = "beta * k"
[[motors]]\nname = "m"\nbody = "A"\ncontrol = "speed"\ninput = "T_m"\n"""
    b = parse_bench(tomllib.loads(text), "two.toml")
    assert b.damping_names == ("c", "beta", "k")
    assert b.affine_damping_names == ("beta",)
    d = b.damping_derivatives(("beta",))[0]
    np.testing.assert_allclose(d, b.mck(values={"beta": 1.0}).C - b.mck(values={"beta": 0.0}).C, rtol=1e-15)
    np.testing.assert_allclose(d, np.array([[1000.0, -1000.0], [-1000.0, 1003.0]]), rtol=1e-15)
    with pytest.raises(ConfigError, match="bench 'two': no analytic derivative for 'c'"):
        bench_response_sensitivity(b, "open", "T_m", "w_A", None, None, F, ("c",))


def test_a_noise_free_chirp_is_the_model_seen_through_its_hold_and_differences() -> None:
    """Exact speeds, no process noise: the Welch estimate of every thruster chirp is the model FRF times the
    drive's hold and the central differences.  Median over the valid bins at 10-400 Hz: 0.1 % where the
    swept motor's own body is measured, 0.5 % across the line, where the response falls steeply and the
    window's leakage from lower frequencies shows (the estimator bias the fit's second pass takes out)."""
    bench = load_bench("thruster")
    prog = BenchProgramme()
    own = {"ol_chirp": "w_J1", "rst_chirp": "w_J1", "dr_chirp": "w_J22"}
    for test in chirp_tests(bench, prog):
        e = estimate_chirp(bench, test, prog.fs, np.random.default_rng(0), noise=BenchNoise(torque_nm=0.0),
                           counted=False)
        band = (e.freq >= 10.0) & (e.freq <= 400.0)
        model = bench_response(bench, e.loop, e.input, e.outputs, None, test.gains, e.freq[band])
        ratio = e.H[:, band] / (model * e.chain[band])
        for out, r, valid in zip(e.outputs, ratio, e.valid[:, band], strict=True):
            assert valid.sum() > 1000
            assert np.median(np.abs(r[valid] - 1.0)) < (1e-3 if out == own[test.kind] else 5e-3)
        # without the central differences' sin(wT)/(wT) the 400 Hz end would be 1 % low: the chain is needed
        assert abs(np.sinc(2 * 400.0 / prog.fs) - 1.0) > 1e-2


def test_the_fit_on_the_paper_bench_as_data_is_the_eq_1_fit() -> None:
    """The same FRFs (Eq. 1's model with 2 % log-normal noise, 3:4) fitted through the description
    (``BenchModel``, the analytic Jacobian of the second-order form) and through Table 1
    (``BenchParameters``, Eq. 1's state space): the same values and intervals to 1e-5 (the local fits'
    tolerance; the two Jacobians differ in round-off)."""
    rng = np.random.default_rng(3)
    bench = load_bench("paper-dct-mt")
    truth = TABLE1.with_values(c4=1.2 * TABLE1.c4, c_SA2=0.8 * TABLE1.c_SA2, c_DMF=1.1 * TABLE1.c_DMF)
    paper, described = [], []
    for loop, inp, outs, gains in (("open", "T6", ("w1", "w3", "w6"), None), ("closed", "w_ref", ("w6",), TABLE3),
                                   ("closed", "T1", ("w6",), TABLE3)):
        H = model_response(truth, loop, inp, outs, GearPair(3, 4), gains, F)
        for o, h in zip(outs, H, strict=True):
            noisy = h * np.exp(0.02 * (rng.normal(size=F.size) + 1j * rng.normal(size=F.size)))
            common = {"test_id": f"{loop}-{inp}", "gains": gains, "freq": F, "H": noisy,
                      "coherence": np.full(F.size, 0.99), "chain": np.ones(F.size, complex), "loop": loop, "input": inp}
            paper.append(FitData(name=f"{o}/{inp}", gears=GearPair(3, 4), output=o, **common))
            described.append(FitData(name=f"{o}/{inp}", gears=(("g1", "3"), ("g2", "4")), output=f"w_I{o[1]}",
                                     **common))
    free = ("c4", "c_SA2", "c_DMF")
    ref = fit_damping(paper, TABLE1, free, n_starts=2, profile=False)
    got = fit_damping(described, BenchModel(bench), free, n_starts=2, profile=False)
    assert isinstance(got.params, BenchModel)
    np.testing.assert_allclose(got.values, ref.values, rtol=1e-5)
    np.testing.assert_allclose(got.ci_low, ref.ci_low, rtol=1e-5)
    np.testing.assert_allclose(got.ci_high, ref.ci_high, rtol=1e-5)
    assert got.cost == pytest.approx(ref.cost, rel=1e-6)
    assert [f.name for f in fields(got)] == [f.name for f in fields(ref)]
    with pytest.raises(Exception, match="the paper's bench needs a gear pair"):
        fit_damping(described, TABLE1, free, n_starts=1, profile=False)


#: A shorter programme than the default for the campaign tests (30 s sweeps to 150 Hz logged at 2 kHz, the
#: benches' first modes inside): 4 s a campaign instead of 20; over seeds 0-2 every interval covered.
_SHORT = BenchProgramme(sweep_s=30.0, f_max_hz=150.0, fs=2000.0)


@pytest.mark.slow
def test_the_back_to_back_benchs_couplings_are_recovered() -> None:
    """A synthetic campaign on the back-to-back bench (encoders counting, process noise): both coupling pairs'
    damping within 2 % with intervals that cover it; the long roll tube's, which barely twists below 400 Hz,
    not identifiable (never a confident wrong number)."""
    ident = identify_bench(load_bench("back-to-back"), _SHORT, seed=2, n_starts=2,
                           free=("C1.damping", "R5.damping", "C2.damping"))
    rows = {r["parameter"]: r for r in ident.rows()}
    for name in ("C1.damping", "C2.damping"):
        assert rows[name]["identifiable"], rows[name]
        assert rows[name]["covered"], rows[name]
        assert abs(rows[name]["error_pct"]) < 2.0
    assert not rows["R5.damping"]["identifiable"]


@pytest.mark.slow
def test_the_thrusters_damping_is_recovered() -> None:
    """The thruster (22 bodies) at 200 rad/s: the flexible element's damping to 1 %, the damping to ground of the
    two machines and the first gear's input shaft, each within its covering interval, another truth than the
    description's."""
    truth = {"c_flex": 0.3, "J22.damping": 0.2}
    prog = replace(_SHORT, noise=BenchNoise(speed_rad_s=200.0))
    ident = identify_bench(load_bench("thruster"), prog, truth=truth, seed=0, n_starts=2,
                           free=("J1.damping", "J12.damping", "J22.damping", "c_flex"))
    assert ident.notes == []
    rows = {r["parameter"]: r for r in ident.rows()}
    assert rows["c_flex"]["truth"] == 0.3
    assert all(r["identifiable"] and r["covered"] for r in rows.values()), rows
    assert abs(rows["c_flex"]["error_pct"]) < 1.0


def test_an_encoder_that_counts_too_slowly_is_said() -> None:
    """At 50 rad/s the thruster's J22 (behind 1:12) turns at 4.2 rad/s: 1.1 counts per sample at 5 kHz, a
    quantization that follows the motion (it biased J12's and J22's damping by 12 % outside their intervals in
    three seeds of three).  The campaign says so; at 200 rad/s, and on the back-to-back bench, it does not."""
    thr = load_bench("thruster")
    [line] = slow_encoders(thr, BenchProgramme())
    assert line.startswith("encoder w_load on J22 advances 1.1 counts per sample at 50 rad/s")
    assert slow_encoders(thr, BenchProgramme(noise=BenchNoise(speed_rad_s=200.0))) == []
    assert slow_encoders(load_bench("back-to-back"), BenchProgramme()) == []


def test_bad_identification_requests_are_refused() -> None:
    bench = load_bench("back-to-back")
    with pytest.raises(ConfigError, match=r"'C9\.damping' is not one of its damping coefficients"):
        identify_bench(bench, truth={"C9.damping": 1.0})
    with pytest.raises(ConfigError, match=r"damping 'C1\.damping' is -1 in the truth; expected >= 0"):
        identify_bench(bench, truth={"C1.damping": -1.0})
    zero = {n: 0.0 for n in bench.damping_names}
    with pytest.raises(ConfigError, match="every damping is 0 in the truth"):
        identify_bench(bench, truth=zero)
    no_encoder = replace(bench, sensors=tuple(s for s in bench.sensors if s.kind != "encoder"))
    with pytest.raises(ConfigError, match="no encoder to measure an FRF with"):
        identify_bench(no_encoder)


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from pipeline.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.slow
def test_bench_identify_on_the_command_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``benchcal bench identify``: the table, its summary line, the CSV and the figure it writes, the JSON."""
    csv, png = tmp_path / "id.csv", tmp_path / "fit.png"
    rc, out, err = _run(capsys, "bench", "identify", "back-to-back", "--sweep", "10", "--f-max", "100", "--fs", "1000",
                        "--seed", "1",
                        "--free", "C1.damping", "--free", "C2.damping", "--out", str(csv), "--plot", str(png))
    assert rc == 0, err
    assert out.splitlines()[0].startswith("bench back-to-back: 3 chirps, 6 FRFs, ")
    assert "C1.damping" in out
    assert "intervals cover the truth" in out.splitlines()[-1]
    assert png.read_bytes()[:4] == b"\x89PNG"
    lines = csv.read_text().splitlines()
    assert lines[0] == "parameter,truth,fitted,ci_low,ci_high,identifiable,covered,error_pct"
    assert [line.split(",")[0] for line in lines[1:]] == ["C1.damping", "C2.damping"]
    rc, out, _ = _run(capsys, "bench", "identify", "back-to-back", "--sweep", "10", "--f-max", "100", "--fs", "1000",
                      "--format", "json", "--set", "C1.damping=7", "--free", "C1.damping")
    rows = {r["parameter"]: r for r in json.loads(out)}
    assert rc == 0
    assert rows["C1.damping"]["truth"] == 7.0
    assert abs(rows["C1.damping"]["fitted"] / 7.0 - 1.0) < 0.03


@pytest.mark.parametrize(("args", "says"), [
    (("--set", "C1.damping"), "--set: expected NAME=VALUE with a damping >= 0 [N m s/rad], got 'C1.damping'"),
    (("--set", "C1.damping=-2"), "--set: expected NAME=VALUE with a damping >= 0"),
    (("--set", "C7.damping=2"), "'C7.damping' is not one of its damping coefficients"),
    (("--f-max", "3000"), "expected --f-min < --f-max < --fs/2 (2500 Hz), got 3000"),
    (("--sweep", "0"), "expected a value > 0, got 0"),
    (("--plot", "fit.txt"), "expected a .png, .svg or .pdf file, got 'fit.txt'"),
])
def test_bench_identify_refuses_bad_options(capsys: pytest.CaptureFixture[str], args: tuple[str, ...],
                                            says: str) -> None:
    rc, out, err = _run(capsys, "bench", "identify", "back-to-back", *args)
    assert rc == 2
    assert out == ""
    assert says in err
    assert len(err.strip().splitlines()) == 1


_SMALL_GRID = {"kp": Axis(0.3, 10.0, 8), "ki": Axis(5.0, 400.0, 8), "kd": Axis(0.0, 3.0, 4, "lin"),
               "tf": Axis(0.01, 100.0, 3)}


def test_the_tune_through_the_description_is_the_tune_through_table_1() -> None:
    """The calibration's search (grid, refinement, cover) on the paper's bench described as data and on
    Table 1, robust over 3:4 and 5:5 and scheduled: the same gain sets, margins and Table 2 metrics to 1e-9,
    the same binding requirement."""
    bench = BenchModel(load_bench("paper-dct-mt"))
    pairs = [GearPair(3, 4), GearPair(5, 5)]
    stages = [StageGears((("g1", "3"), ("g2", "4"))), StageGears((("g1", "5"), ("g2", "5")))]
    assert [str(s) for s in stages] == ["g1=3 g2=4", "g1=5 g2=5"]
    for mode in ("robust", "scheduled"):
        ref = tune(TABLE1, pairs, mode=mode, grid=_SMALL_GRID)
        got = tune(bench, stages, mode=mode, grid=_SMALL_GRID)
        np.testing.assert_allclose(np.array(got.sets), np.array(ref.sets), rtol=1e-12)
        for p, s in zip(pairs, stages, strict=True):
            assert got.worst_margin[str(s)] == pytest.approx(ref.worst_margin[str(p)], rel=1e-9, abs=1e-12)
            assert got.best[str(s)].binding == ref.best[str(p)].binding
            assert len(got.metrics[str(s)]) == 7      # Table 2's; the paper's tune adds its Fig. 24 step metrics
            for k, v in got.metrics[str(s)].items():
                assert v == pytest.approx(ref.metrics[str(p)][k], rel=1e-9), k
        assert got.binding == ref.binding
        assert got.feasible == ref.feasible
    with pytest.raises(ConfigError, match="not the gears of the bench tuned"):
        tune(bench, pairs, grid=_SMALL_GRID)


def test_the_thruster_is_tuned_on_its_own_loop() -> None:
    """On the thruster the chosen set's metrics are Table 2's on its plant (``bench_plant``), and no set of the
    grid has a better worst margin than the one chosen."""
    thr = load_bench("thruster")
    grid = {"kp": Axis(0.005, 0.5, 8), "ki": Axis(0.1, 10.0, 8), "kd": Axis(0.0, 0.002, 3, "lin"),
            "tf": Axis(0.0005, 0.01, 3)}
    res = tune(BenchModel(thr), [StageGears()], grid=grid)
    [chosen] = res.sets
    metrics = requirement_metrics(bench_plant(thr), chosen[None, :])
    assert res.metrics["default"] == pytest.approx({k: float(v[0]) for k, v in metrics.items()}, rel=1e-12)
    assert res.worst_margin["default"] >= res.grid_worst.max() - 1e-12


@pytest.mark.parametrize(("args", "code", "says"), [
    (("paper-dct-mt", "--gear", "g1=5", "--gear", "g2=5"), 0, "0.9729"),
    (("back-to-back", "--all-gears", "--format", "json"), 0, '"gears": "default"'),
    (("back-to-back", "--grid", "PAPER"), 1, "G6_RST_bandwidth_hz_min      no"),
])
def test_bench_tune_on_the_command_line(capsys: pytest.CaptureFixture[str], tmp_path: Path, args: tuple[str, ...],
                                        code: int, says: str) -> None:
    """``benchcal bench tune``: on the paper's bench in 5:5 the gains ``benchcal tune --gears 5:5`` gives (0.9729,
    57.97, 1.167, 3.162); on the back-to-back bench, 101 times its inertia, the paper's grid scaled to it finds
    a set that passes (exit 0), and the paper's own grid none (exit 1)."""
    if "PAPER" in args:
        grid = tmp_path / "grid.toml"
        grid.write_text('[kp]\nmin = 0.3\nmax = 10.0\nn = 20\n[ki]\nmin = 5.0\nmax = 400.0\nn = 20\n'
                        '[kd]\nmin = 0.0\nmax = 3.0\nn = 10\nscale = "lin"\n[tf]\nmin = 0.01\nmax = 100.0\nn = 5\n')
        args = tuple(str(grid) if a == "PAPER" else a for a in args)
    rc, out, _ = _run(capsys, "bench", "tune", *args)
    assert rc == code
    assert says in out


def test_bench_tune_refuses_what_it_cannot_do(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    req = tmp_path / "req.toml"
    req.write_text("step_overshoot_pct_max = 5.0\n")
    for args, says in ((("--requirements", str(req)), "time-domain limits are evaluated on the paper's bench only"),
                       (("--mode", "single"), "expected robust or scheduled")):
        rc, out, err = _run(capsys, "bench", "tune", "thruster", *args)
        assert rc == 2
        assert out == ""
        assert says in err
