"""The drive model (:mod:`pipeline.model.drive`): its loop against independent builds, and its reference numbers.

The closed loop through a drive is computed three ways that share nothing but the open-loop bench: the
open loop's FRF closed algebraically (:func:`closed_loop_frf`, the path of the requirement metrics), the
augmented state space (:func:`close_loop_with_drive`, the path of the time responses and the modes), and
python-control's interconnection of transfer functions (the delay as a Padé approximant of high order).
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import closed_loop_frf, freqresp, loop_terms, make_plant
from pipeline.model.params import TABLE1, TABLE3, GearPair, stage_values
from pipeline.model.requirements import requirement_metrics
from pipeline.model.statespace import close_loop_with_drive, closed_loop, open_loop

GEARS = GearPair("5", "5")
F = np.geomspace(0.2, 250.0, 400)


def _control_loop(drive: Drive, pade_order: int = 10) -> control.StateSpace:
    """The closed loop as python-control builds it from blocks: inputs [omega_ref, T1], outputs [omega4, omega6]."""
    ol = open_loop(TABLE1, GEARS).select_outputs(("omega4", "omega6"))
    s = control.tf("s")
    g = TABLE3
    plant = control.ss(ol.A, ol.B, ol.C, ol.D, inputs=["T1", "T6"], outputs=["w4", "w6"], name="plant")
    deriv = g.kd * s / (g.tf * s + 1)
    r = 1 / (drive.reference_filter_s * s + 1)
    integral_ref = g.ki / s * (r if drive.reference_integrates == "filtered" else 1)
    c_ref = (drive.setpoint_weight_p * g.kp + drive.setpoint_weight_d * deriv) * r + integral_ref
    c_fb = (g.kp + g.ki / s + deriv) / (drive.speed_filter_s * s + 1)
    act = 1 / (drive.torque_lag_s * s + 1)
    if drive.delay_s:
        num, den = control.pade(drive.delay_s, pade_order)
        act = act * control.tf(num, den)
    blocks = [plant,
              control.tf2ss(c_ref, inputs="wref", outputs="u_ref", name="cref"),
              control.tf2ss(c_fb, inputs="w6", outputs="u_fb", name="cfb"),
              control.summing_junction(inputs=["u_ref", "-u_fb"], output="u", name="sum"),
              control.tf2ss(act, inputs="u", outputs="T6", name="act")]
    return control.interconnect(blocks, inputs=["wref", "T1"], outputs=["w4", "w6"])


def _ours(drive: Drive) -> np.ndarray:
    """(4, k): G4_RST/tau2, G6_RST, G4_DR, G6_DR from closed_loop_frf (the algebraic path)."""
    tau2 = stage_values(TABLE1, GEARS).tau2
    rst = closed_loop_frf(TABLE1, GEARS, TABLE3, F, "rst", drive).H[:, 0]
    dr = closed_loop_frf(TABLE1, GEARS, TABLE3, F, "dr", drive).H[:, 0]
    return np.stack([rst[0] / tau2, rst[1], dr[0], dr[1]])


def _theirs(sys: control.StateSpace) -> np.ndarray:
    H = sys(2j * np.pi * F)                          # (outputs, inputs, k)
    return np.stack([H[0, 0], H[1, 0], H[0, 1], H[1, 1]])


LTI_DRIVES = [
    Drive(torque_lag_s=0.002),
    Drive(speed_filter_s=0.001, setpoint_weight_p=0.0),
    Drive(torque_lag_s=0.003, speed_filter_s=0.0005, setpoint_weight_p=0.5, setpoint_weight_d=0.0,
          reference_filter_s=0.02),
    Drive(reference_filter_s=0.01, reference_integrates="raw", setpoint_weight_d=0.0),
]


@pytest.mark.parametrize("drive", LTI_DRIVES, ids=lambda d: d.describe())
def test_the_loop_through_a_drive_equals_python_controls_and_the_state_space(drive: Drive) -> None:
    ours, theirs = _ours(drive), _theirs(_control_loop(drive))
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-9 * np.abs(theirs).max())
    # the augmented state space (the time responses' and the modes' path): omega_ref enters as
    # [theta_ref, omega_ref, alpha_ref] = [1/(jw), 1, jw] omega_ref
    ss = close_loop_with_drive(open_loop(TABLE1, GEARS), TABLE3, drive).select_outputs(("omega4", "omega6"))
    jw = 2j * np.pi * F
    H = freqresp(ss.A, ss.B, ss.C, ss.D, F)
    rst = np.einsum("oif,if->of", H[:, 1:], np.stack([1 / jw, np.ones_like(jw), jw]))
    np.testing.assert_allclose(np.stack([rst[0], rst[1], H[0, 0], H[1, 0]]), theirs, rtol=1e-6,
                               atol=1e-9 * np.abs(theirs).max())


def test_a_delay_is_exact_in_the_frequency_domain_and_a_pade_approximant_in_the_state_space() -> None:
    """Against a Padé approximant of order 10, which is exact to far below 1e-6 while omega delay < 1.5."""
    drive = Drive(torque_lag_s=0.001, delay_s=0.001)
    band = 2 * np.pi * F * drive.delay_s < 1.5
    ours, theirs = _ours(drive)[:, band], _theirs(_control_loop(drive))[:, band]
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-9 * np.abs(theirs).max())
    # the state space holds the delay as a Pade approximant of order 6: python-control's of the same order
    ss = close_loop_with_drive(open_loop(TABLE1, GEARS), TABLE3, drive).select_outputs(("omega4", "omega6"))
    H = freqresp(ss.A, ss.B[:, :1], ss.C, ss.D[:, :1], F)[:, 0]
    pade6 = _theirs(_control_loop(drive, pade_order=6))
    np.testing.assert_allclose(H, pade6[2:], rtol=1e-6, atol=1e-9 * np.abs(pade6).max())


def test_the_ideal_drive_is_eq_6_exactly() -> None:
    """No drive and the ideal one are the same computation; the algebraic path agrees with Eq. 9's state space."""
    for response in ("rst", "dr"):
        a = closed_loop_frf(TABLE1, GEARS, TABLE3, F, response).H
        b = closed_loop_frf(TABLE1, GEARS, TABLE3, F, response, IDEAL).H
        np.testing.assert_array_equal(a, b)
    c_fb, c_ref = loop_terms(TABLE3, 2 * np.pi * F, IDEAL)
    np.testing.assert_array_equal(c_fb, c_ref)
    assert closed_loop(TABLE1, GEARS, TABLE3, drive=IDEAL).A.shape == (14, 14)
    np.testing.assert_array_equal(closed_loop(TABLE1, GEARS, TABLE3, drive=IDEAL).A,
                                  closed_loop(TABLE1, GEARS, TABLE3).A)
    # the algebra with the ideal drive's terms forced through the drive path: Eq. 9 to 1e-9
    nearly = Drive(setpoint_weight_p=1.0 - 1e-15)
    assert not nearly.ideal
    np.testing.assert_allclose(_ours(nearly), _ours(IDEAL), rtol=1e-9, atol=1e-12)


def test_a_two_millisecond_torque_lag_moves_the_verdict_at_5_5() -> None:
    """The issue's independent numbers: Table 1, 5:5, Table 3 gains, G4_RST peak 1.529 -> about 1.41 (now
    below its 1.5 limit) and G6_RST peak 1.327 -> about 1.35."""
    g = np.array([[TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf]])
    ideal = requirement_metrics(make_plant(TABLE1, GEARS), g)
    lag = requirement_metrics(make_plant(TABLE1, GEARS, Drive(torque_lag_s=0.002)), g)
    assert ideal["G4_RST_peak"][0] == pytest.approx(1.529, abs=1e-3)
    assert ideal["G6_RST_peak"][0] == pytest.approx(1.327, abs=1e-3)
    assert lag["G4_RST_peak"][0] == pytest.approx(1.41, rel=5e-3)
    assert lag["G6_RST_peak"][0] == pytest.approx(1.35, rel=5e-3)
    # the metrics' refined peaks agree with a dense FRF of the same loop (which can only fall short of them)
    f = np.geomspace(0.5, 100, 20001)
    rst = closed_loop_frf(TABLE1, GEARS, TABLE3, f, "rst", Drive(torque_lag_s=0.002)).H[:, 0]
    for row, name in ((1, "G6_RST_peak"), (0, "G4_RST_peak")):
        dense = np.abs(rst[row]).max()
        assert dense <= lag[name][0] * (1 + 1e-9)
        assert dense == pytest.approx(lag[name][0], rel=1e-4)


@pytest.mark.parametrize(("table", "match"), [
    ({"torque_lag": 0.002}, "unknown drive key 'torque_lag'"),
    ({"sample_time_s": -0.001}, "'sample_time_s': expected a finite number of seconds >= 0"),
    ({"torque_lag_s": -0.001}, "'torque_lag_s': expected a finite number of seconds >= 0"),
    ({"torque_lag_s": "2 ms"}, "'torque_lag_s'"),
    ({"setpoint_weight_p": 1.5}, r"'setpoint_weight_p': expected a number in \[0, 1\]"),
    ({"reference_integrates": "both"}, "'reference_integrates'"),
])
def test_a_bad_drive_table_is_refused_by_its_key(table: dict, match: str) -> None:
    with pytest.raises(ParameterError, match=match) as err:
        Drive.from_mapping(table, source="drive.toml")
    assert str(err.value).startswith("drive.toml: ")
    assert "\n" not in str(err.value)


def test_a_drive_round_trips_and_describes_itself() -> None:
    d = Drive(torque_lag_s=0.002, setpoint_weight_p=0.0)
    assert Drive.from_mapping(d.to_mapping()) == d
    assert d.describe() == "torque_lag_s = 0.002, setpoint_weight_p = 0"
    assert IDEAL.to_mapping() == {}
    assert IDEAL.describe() == "ideal (Eq. 6)"


@pytest.mark.parametrize("drive", [IDEAL, *LTI_DRIVES[:3], Drive(torque_lag_s=0.001, delay_s=0.001)],
                         ids=lambda d: d.describe())
def test_the_step_response_equals_scipys_discrete_simulation_of_the_blocks(drive: Drive) -> None:
    """Fig. 24 through the drive against scipy's ``cont2discrete`` (zero-order hold, exact for steps) and
    ``dlsim`` of python-control's interconnection of the blocks, to 1e-6 of the step (a delay as the same
    Padé approximant of order 6 on both sides; a badly scaled form of it once made the response overflow)."""
    from scipy.signal import cont2discrete, dlsim

    from pipeline.model.timeresp import StepScenario, step_response

    sc = StepScenario(fs=1000.0, delay=1.0, after=1.0)
    ours = step_response(TABLE1, GEARS, TABLE3, drive, sc)
    from scipy.linalg import matrix_balance

    sys = control.ss(_control_loop(drive, pade_order=6))
    assert np.all(np.isfinite(ours.omega6))
    _, (scale, _) = matrix_balance(sys.A, permute=False, separate=True)    # their realisation, balanced
    A, B, C = sys.A * scale[None, :] / scale[:, None], sys.B / scale[:, None], sys.C * scale[None, :]
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, sys.D), 1.0 / sc.fs, method="zoh")
    u = np.zeros((ours.t.size, 2))
    u[:, 0] = sc.step
    u[ours.t >= ours.t_disturbance - 1e-12, 1] = sc.torque_step
    _, y, _ = dlsim((Ad, Bd, Cd, Dd, 1.0 / sc.fs), u)
    np.testing.assert_allclose(ours.omega6, y[:, 1], atol=1e-6 * sc.step)


def test_the_fig_24_numbers_of_the_issue() -> None:
    """Independent reference numbers: Table 3 (Kp 1.5) overshoots 24.8 %; with the Kp 7.5 of Fig. 27's
    caption 5.1 % and 0.40 s settling (2 %), 5.6 % with a 2 ms torque lag; rise 0.17 s from 0 to 100 %,
    0.13 s from 10 to 90 %."""
    from pipeline.model.params import Gains
    from pipeline.model.timeresp import step_metrics, step_response

    m15 = step_metrics(step_response(TABLE1, GEARS, TABLE3))
    assert m15["overshoot_pct"] == pytest.approx(24.8, abs=0.05)
    k75 = Gains(7.5, TABLE3.ki, TABLE3.kd, TABLE3.tf)
    r = step_response(TABLE1, GEARS, k75)
    m = step_metrics(r)
    assert m["overshoot_pct"] == pytest.approx(5.1, abs=0.05)
    assert m["settling_time_s"] == pytest.approx(0.40, abs=0.005)
    assert m["rise_time_s"] == pytest.approx(0.13, abs=0.005)
    assert step_metrics(r, rise="0-100")["rise_time_s"] == pytest.approx(0.17, abs=0.005)
    lag = step_metrics(step_response(TABLE1, GEARS, k75, Drive(torque_lag_s=0.002)))
    assert lag["overshoot_pct"] == pytest.approx(5.6, abs=0.05)
    # the tuner's closed-form step metrics (pipeline.tune.stepresp), another computation, agree
    from pipeline.tune.stepresp import time_metrics

    tm = time_metrics(TABLE1, GEARS, np.array([[7.5, TABLE3.ki, TABLE3.kd, TABLE3.tf]]))
    assert tm["step_overshoot_pct"][0] == pytest.approx(m["overshoot_pct"], abs=0.01)
    assert tm["step_settling_time_s"][0] == pytest.approx(m["settling_time_s"], abs=2e-3)


def test_model_step_and_requirements_take_a_drive_file(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json

    from pipeline.cli import main

    f = tmp_path / "drive.toml"
    f.write_text("[drive]\ntorque_lag_s = 0.002\n")
    assert main(["model", "step", "--kp", "7.5", "--drive", str(f), "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["drive"] == {"torque_lag_s": 0.002}
    assert doc["metrics"]["overshoot_pct"]["value"] == pytest.approx(5.62, abs=0.01)
    assert "10% to 90%" in doc["metrics"]["rise_time_s"]["definition"]
    # the bench file's own [drive] section, when no --drive is given
    bench = tmp_path / "bench.toml"
    bench.write_text("I1 = 0.195\n[drive]\ntorque_lag_s = 0.002\n")
    assert main(["model", "requirements", "--params", str(bench), "--format", "json"]) == 1   # G6_RST still fails
    doc = json.loads(capsys.readouterr().out)
    g4 = next(v for k, v in doc.items() if isinstance(v, dict) and "G4_RST_peak_max" in v)["G4_RST_peak_max"]
    assert g4["value"] == pytest.approx(1.406, abs=1e-3)
    assert g4["pass"] is True                                          # met through the lagged drive
    # a sampled loop: the HiL runs at its rate, and says so in one line otherwise
    f.write_text("[drive]\nsample_time_s = 0.001\n")
    assert main(["model", "frf", "--drive", str(f), "--response", "rst", "--f-max", "10"]) == 0
    capsys.readouterr()
    hil = ["hil", "simulate", "--maneuver", "tip-in", "--drive", str(f), "--out", str(tmp_path / "h")]
    assert main([*hil, "--rate", "2000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "a sampled drive (sample_time_s = 0.001) runs the HiL at its own rate: give --rate 1000" in err
    assert main(hil) == 0


def test_the_time_metrics_through_a_drive_equal_the_closed_form_and_the_bench_simulation() -> None:
    """The tuner's time metrics through a drive are simulated set by set; for a drive that is Eq. 6 to
    1e-12 they equal the closed form, and the bench simulator (synth's, validate's) through a lagged drive
    follows the exact step response to its half-sample input hold."""
    from pipeline.model.params import Gains
    from pipeline.model.timeresp import StepScenario, step_response
    from pipeline.signals.benchtest import simulate_test
    from pipeline.tune.stepresp import time_metrics

    g = np.array([[7.5, TABLE3.ki, TABLE3.kd, TABLE3.tf], [TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf]])
    closed = time_metrics(TABLE1, GEARS, g)
    simulated = time_metrics(TABLE1, GEARS, g, drive=Drive(setpoint_weight_p=1 - 1e-12))
    for k, v in closed.items():
        np.testing.assert_allclose(simulated[k], v, rtol=1e-7, err_msg=k)
    drive = Drive(torque_lag_s=0.002, speed_filter_s=0.001)
    gains = Gains(7.5, TABLE3.ki, TABLE3.kd, TABLE3.tf)
    fs = 2000.0
    t = np.arange(0.0, 2.5, 1 / fs)
    sim = simulate_test(TABLE1, GEARS, t, np.zeros(t.size), omega_ref=np.where(t >= 0.5, 30.0, 20.0), gains=gains,
                        drive=drive)
    r = step_response(TABLE1, GEARS, gains, drive, StepScenario(fs=fs, delay=1.9, after=0.0))
    k0 = int(0.5 * fs)
    np.testing.assert_allclose(sim.omega[k0:k0 + r.omega6.size, 5] - 20.0, r.omega6, atol=2e-4)
    with pytest.raises(ParameterError, match="backlash with a drive model"):
        simulate_test(TABLE1, GEARS, t, np.zeros(t.size), omega_ref=np.full(t.size, 20.0), gains=gains,
                      drive=drive, backlash=0.001)


def test_tuning_through_a_drive_and_the_verdicts_against_its_lag() -> None:
    """The grid is evaluated through the drive (serially and over workers alike), the document names it, and
    the verdict over the torque-lag range flips where the margins change sign."""
    from pipeline.model.requirements import TABLE2
    from pipeline.parallel import Executor
    from pipeline.runner.parallel import grid_evaluator
    from pipeline.tune.calibration import LAG_RANGE_S, calibrate, lag_sensitivity
    from pipeline.tune.grid import DEFAULT_GRID, evaluate_pairs, grid_sets, relative_margins

    drive = Drive(torque_lag_s=0.002)
    sets = grid_sets(DEFAULT_GRID)[::997][:64]
    serial = evaluate_pairs(TABLE1, [GEARS], sets, TABLE2, drive=drive)
    direct = relative_margins(requirement_metrics(make_plant(TABLE1, GEARS, drive), sets), TABLE2)
    np.testing.assert_array_equal(serial[0], direct)
    assert not np.array_equal(serial, evaluate_pairs(TABLE1, [GEARS], sets, TABLE2))
    parallel = grid_evaluator(Executor(jobs=2))(TABLE1, [GEARS, GearPair("3", "4")], sets, TABLE2, drive=drive)
    np.testing.assert_array_equal(parallel[0], serial[0])
    cal = calibrate(TABLE1, [GEARS], mode="single", requirements=TABLE2, drive=drive, current={"5:5": TABLE3})
    assert cal.doc["drive"] == {"torque_lag_s": 0.002}
    lag = cal.doc["drive_lag"]
    assert lag["lags_s"] == list(LAG_RANGE_S)
    cur = lag["pairs"]["5:5"]["current"]
    # Table 3 at 5:5 fails with and without the lag (G6_RST over its limit): no flip
    assert cur["flips_at_s"] == []
    assert all(w < 0 for w in cur["worst_margin"])
    rec = lag["pairs"]["5:5"]["recommended"]
    assert rec["at_configured"] >= 0
    flips = [x for x, w in zip(lag["lags_s"], rec["worst_margin"], strict=True) if w < 0]
    assert rec["flips_at_s"] == flips
    again = lag_sensitivity(TABLE1, {"5:5": cal.result.gains["5:5"]}, {}, TABLE2, drive)
    assert again["pairs"]["5:5"]["recommended"] == rec


@pytest.mark.slow
def test_a_campaign_through_a_drive_names_it_everywhere(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """synth --drive simulates the closed-loop tests through the drive and keeps it in bench.toml; the run's
    tune, validate and recommendation use it and say so, with the verdicts against the torque lag."""
    import json

    from pipeline.cli import main

    drive = tmp_path / "drive.toml"
    drive.write_text("torque_lag_s = 0.002\n")
    raw = tmp_path / "raw" / "c"
    assert main(["synth", str(raw), "--duration", "10", "--drive", str(drive)]) == 0
    assert "[drive]\ntorque_lag_s = 0.002" in (raw / "bench.toml").read_text()
    capsys.readouterr()
    main(["run", str(raw), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"), "--fit-starts", "3"])
    out = capsys.readouterr().out
    assert "through a drive with torque_lag_s = 0.002" in out
    tuning = json.loads((tmp_path / "p" / "c" / "tuning" / "tuning.json").read_text())
    assert tuning["drive"] == {"torque_lag_s": 0.002}
    assert tuning["drive_lag"]["configured_lag_s"] == 0.002
    rec = json.loads((tmp_path / "p" / "c" / "recommendation.json").read_text())
    assert rec["drive"] == {"torque_lag_s": 0.002}
    assert rec["pairs"][0]["drive_lag"]["lags_s"][0] == 0.0
    validation = json.loads((tmp_path / "p" / "c" / "validation.json").read_text())
    assert validation["drive"] == {"torque_lag_s": 0.002}
    g6 = next(r for r in validation["requirements"] if r["metric"] == "G6_RST_peak")
    # the 10 s chirp's valid band does not hold the RST peak: the model's value, through the drive, which the
    # fit (through the drive too) has identified close to Table 1's 1.353 with this lag
    assert g6["source"] == "model"
    assert g6["model"] == pytest.approx(1.353, abs=0.01)
    html = (tmp_path / "r" / "c" / "index.html").read_text()
    assert "against the drive&#x27;s torque lag" in html or "against the drive's torque lag" in html


def test_the_modes_through_a_drive_keep_the_benchs_and_name_the_delays() -> None:
    """A drive's lag adds a real pole; its delay's Padé approximant adds poles of its own, named ``delay``, and
    the bench's six oscillating closed-loop modes stay (shifted by the drive)."""
    from pipeline.model.modal import closed_loop_modes

    ideal = closed_loop_modes(TABLE1, GEARS, TABLE3)
    lag = closed_loop_modes(TABLE1, GEARS, TABLE3, Drive(torque_lag_s=0.002))
    delayed = closed_loop_modes(TABLE1, GEARS, TABLE3, Drive(delay_s=0.001))
    osc = [[m for m in ms if m.kind == "oscillating"] for ms in (ideal, lag, delayed)]
    assert [len(o) for o in osc] == [6, 6, 6]
    assert len(lag) == len(ideal) + 1                                # the lag's real pole, near -1/0.002
    assert any(m.kind == "real" and abs(abs(m.eigenvalue) - 500.0) < 100.0 for m in lag)
    assert sum(m.kind == "delay" for m in delayed) == 4             # 6 poles: 2 real, 2 pairs
    assert all(m.f_natural_hz > 500.0 for m in delayed if m.kind == "delay")
    # a 1 ms delay takes damping from the first closed-loop mode
    assert osc[2][0].damping_ratio < osc[0][0].damping_ratio


@pytest.mark.slow
def test_the_fit_through_the_campaigns_drive_finds_the_damping_that_the_ideal_drive_misses(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A campaign synthesised through a 3 ms torque lag: fitted with its drive (bench.toml [drive]) every
    coefficient the fit calls identifiable has an interval that covers Table 1, and those it identifies to
    within 10 % are; fitted as if the drive were ideal, the closed-loop chirps cannot be explained (a cost a
    hundred times larger)."""
    import h5py

    from pipeline.cli import main
    from pipeline.identify.fit import precise

    drive = tmp_path / "drive.toml"
    drive.write_text("torque_lag_s = 0.003\n")
    raw = tmp_path / "raw"
    assert main(["synth", str(raw / "known"), "--drive", str(drive)]) == 0
    text = (raw / "known" / "bench.toml").read_text()
    (raw / "ideal").mkdir()
    for f in (raw / "known").iterdir():
        (raw / "ideal" / f.name).write_bytes(f.read_bytes())
    (raw / "ideal" / "bench.toml").write_text(text[:text.index("[drive]")])
    costs = {}
    for name in ("known", "ideal"):
        main(["run", str(raw / name), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"),
              "--only", "ingest,frf,fit", "--fit-starts", "4"])
        with h5py.File(tmp_path / "p" / name / "model" / "fit.h5") as f:
            free = [s.strip() for s in str(f.attrs["free"]).split(",")]
            values, ident = f["values"][...], f["identifiable"][...]
            lo, hi = f["ci_low"][...], f["ci_high"][...]
            costs[name] = float(f.attrs["cost"])
        if name == "known":
            truth = np.array([getattr(TABLE1, n) for n in free])
            assert ident.sum() >= 6
            near = precise(values, lo, hi, ident)                  # identified to within 10 %
            assert near.sum() >= 6
            np.testing.assert_array_less(np.abs(values[near] / truth[near] - 1), 0.10)
            assert np.all((lo[ident] <= truth[ident]) & (truth[ident] <= hi[ident]))
    capsys.readouterr()
    assert costs["ideal"] > 100 * costs["known"]
    # the lag estimated beside the damping from the chirps of the campaign that does not declare it
    assert main(["fit", str(tmp_path / "p" / "ideal"), "--drive-params", "torque_lag_s"]) == 0
    with h5py.File(tmp_path / "p" / "ideal" / "model" / "fit.h5") as f:
        free = [s.strip() for s in str(f.attrs["free"]).split(",")]
        values, ident = f["values"][...], f["identifiable"][...]
        lo, hi = f["ci_low"][...], f["ci_high"][...]
        cost = float(f.attrs["cost"])
    truth = np.array([0.003 if n == "torque_lag_s" else getattr(TABLE1, n) for n in free])
    lag = free.index("torque_lag_s")
    assert ident[lag]
    assert lo[lag] <= 0.003 <= hi[lag]
    assert abs(values[lag] / 0.003 - 1) < 0.01
    assert ident.sum() >= 7
    near = precise(values, lo, hi, ident)
    assert near.sum() >= 6
    np.testing.assert_array_less(np.abs(values[near] / truth[near] - 1), 0.10)
    assert np.all((lo[ident] <= truth[ident]) & (truth[ident] <= hi[ident]))
    assert cost < 1.5 * costs["known"]
    identified = (tmp_path / "p" / "ideal" / "model" / "identified.toml").read_text()
    assert "# torque_lag_s: identified from the closed-loop chirps, 95 % interval" in identified
    from pipeline.io.campaign import CampaignStore

    store = CampaignStore.of_processed(tmp_path / "p" / "ideal")
    assert store.drive().torque_lag_s == pytest.approx(values[lag])       # the later stages' drive
    assert store.prior_drive().ideal                                       # the tests' declared drive
    out = capsys.readouterr().out
    assert "torque_lag_s" in out


def _lagged_frfs(drive: Drive, pairs: tuple[GearPair, ...] = (GearPair(5, 5),), seed: int = 1) -> list:
    """Every chirp FRF of ``pairs`` through ``drive``, with a log-normal error of coherence 0.98 over 20
    segments, declared as measured through the ideal drive (the lab does not know its drive)."""
    from pipeline.identify.fit import FitData
    from pipeline.model.responses import CHIRP_FRFS, model_response

    rng = np.random.default_rng(seed)
    f = np.geomspace(1.0, 80.0, 200)
    coh = np.full(f.size, 0.98)
    out = []
    for g in pairs:
        for kind, c in CHIRP_FRFS.items():
            gains = TABLE3 if c.loop == "closed" else None
            H = model_response(TABLE1, c.loop, c.input, c.outputs, g, gains, f, drive)
            for n, h in zip(c.names, H, strict=True):
                e = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) * np.sqrt((1 - coh) / (40 * coh))
                out.append(FitData(test_id=f"{kind}_{g.g1}_{g.g2}", name=n, gears=g, gains=gains, freq=f,
                                   H=h * np.exp(e), coherence=coh, chain=np.ones(f.size, complex)))
    return out


def test_the_fit_estimates_the_drives_lag_and_delay_with_intervals_that_cover_them() -> None:
    from pipeline.identify.fit import fit_damping

    truth = Drive(torque_lag_s=0.003, delay_s=0.0008)
    data = _lagged_frfs(truth)
    res = fit_damping(data, TABLE1, ("c5", "c_DMF", "torque_lag_s", "delay_s"), n_starts=3)
    for name in ("torque_lag_s", "delay_s"):
        i = res.free.index(name)
        assert res.identifiable[i], name
        assert res.ci_low[i] <= getattr(truth, name) <= res.ci_high[i], (name, res.values[i])
        assert res.values[i] == pytest.approx(getattr(truth, name), rel=0.05)
    assert res.drive.torque_lag_s == res.values[2]
    assert res.drive.delay_s == res.values[3]
    # the drive's columns of the Jacobian are the residuals' change (the bench's stay analytic)
    from pipeline.identify.fit import Objective

    fun = Objective(data, TABLE1, res.free)
    theta = np.log(res.values)
    J = fun.jac(theta)
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-6
        np.testing.assert_allclose(J[:, i], (fun(theta + h) - fun(theta - h)) / 2e-6, rtol=1e-4,
                                   atol=1e-6 * np.abs(J[:, i]).max())


def test_a_drive_parameter_needs_a_closed_loop_frf_and_a_known_name(tmp_path: Path) -> None:
    from pipeline.errors import ConfigError
    from pipeline.identify.fit import fit_damping
    from pipeline.stages.fit import FitSettings

    open_only = [d for d in _lagged_frfs(IDEAL) if d.loop == "open"]
    with pytest.raises(ParameterError, match="'torque_lag_s': only a closed-loop FRF"):
        fit_damping(open_only, TABLE1, ("c5", "torque_lag_s"), n_starts=1)
    with pytest.raises(ConfigError, match="--drive-params: expected some of torque_lag_s"):
        FitSettings(drive_params=("lag",))
    with pytest.raises(ConfigError, match="already in --free"):
        FitSettings(free=("c5", "delay_s"), drive_params=("delay_s",))
