"""Process noise (:mod:`pipeline.signals.disturbance`) and the torque meters' full scale (#37).

The unmeasured torques are checked for what they claim (each part's rms, the ripple's lines at the orders
of each rotor's speed, the load below its corner), and their path into the bench against python-control's
interconnection of the open loop and the PID with the torques summed at the motors' inputs, simulated by
scipy's zero-order hold: the two share nothing but the open-loop matrices.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.model.drive import Drive
from pipeline.model.params import TABLE1, TABLE3, GearPair
from pipeline.model.statespace import open_loop
from pipeline.signals.benchtest import simulate_test
from pipeline.signals.disturbance import QUIET, ProcessNoise
from pipeline.signals.sensors import BENCH_SENSORS

GEARS = GearPair("5", "5")
FS = 2000.0


def _spectrum(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    X = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    return np.fft.rfftfreq(x.size, 1.0 / fs), X


def test_each_part_has_its_rms_and_its_frequencies() -> None:
    t = np.arange(200_000) / 10_000.0
    speeds = (30.0, 20.0)                               # rad/s: 4.77 and 3.18 rev/s
    ripple = ProcessNoise(ripple_nm=0.3, broadband_nm=0.0, load_nm=0.0).torques(t, speeds, np.random.default_rng(1))
    assert np.sqrt(np.mean(ripple**2, axis=0)) == pytest.approx([0.3, 0.3], rel=0.01)
    for j, w in enumerate(speeds):
        f, X = _spectrum(ripple[:, j], 10_000.0)
        lines = np.sort(f[np.argsort(X)[-3:]])           # the three strongest bins
        np.testing.assert_allclose(lines, np.array([1.0, 24.0, 48.0]) * w / (2 * np.pi), atol=0.06)
    broad = ProcessNoise(ripple_nm=0.0, broadband_nm=0.2, load_nm=0.0).torques(t, speeds, np.random.default_rng(2))
    assert np.sqrt(np.mean(broad**2, axis=0)) == pytest.approx([0.2, 0.2], rel=1e-9)
    f, X = _spectrum(broad[:, 0], 10_000.0)
    assert np.sum(X[f > 1500.0] ** 2) < 0.02 * np.sum(X**2)          # 2nd order below 500 Hz
    assert not np.allclose(broad[:, 0], broad[:, 1])                  # each motor its own
    load = ProcessNoise(ripple_nm=0.0, broadband_nm=0.0, load_nm=0.15).torques(t, speeds, np.random.default_rng(3))
    assert np.all(load[:, 0] == 0.0)                                  # on M2 only
    assert np.sqrt(np.mean(load[:, 1] ** 2)) == pytest.approx(0.15, rel=1e-9)
    f, X = _spectrum(load[:, 1], 10_000.0)
    assert np.sum(X[f < 5.0] ** 2) > 0.7 * np.sum(X**2)              # slow: below its 1 Hz corner mostly


def test_a_quiet_bench_draws_nothing() -> None:
    rng = np.random.default_rng(4)
    state = rng.bit_generator.state
    assert np.all(QUIET.torques(np.arange(100) / 1e3, (1.0, 1.0), rng) == 0.0)
    assert rng.bit_generator.state == state
    assert QUIET.quiet
    assert not ProcessNoise().quiet


@pytest.mark.parametrize(("values", "key"), [
    ({"ripple_nm": -0.1}, "ripple_nm"), ({"load_nm": float("nan")}, "load_nm"), ({"broadband_hz": 0}, "broadband_hz"),
    ({"ripple_orders": [0.0]}, "ripple_orders"), ({"ripple_nm": True}, "ripple_nm"), ({"rippel_nm": 0.1}, "rippel_nm"),
])
def test_bad_levels_are_refused_by_name(values: dict, key: str) -> None:
    with pytest.raises(ParameterError, match=key):
        ProcessNoise.from_mapping(values, "plan.toml")


def test_the_table_round_trips() -> None:
    p = ProcessNoise(ripple_nm=0.4, ripple_orders=(2.0, 6.0), load_hz=0.5)
    assert ProcessNoise.from_mapping(p.to_mapping(), "x") == p


def _control_disturbance_loop() -> control.StateSpace:
    """python-control's closed loop, inputs the unmeasured torques [d1, d6] at the motors, output omega6."""
    ol = open_loop(TABLE1, GEARS).select_outputs(("omega6",))
    s = control.tf("s")
    g = TABLE3
    plant = control.ss(ol.A, ol.B, ol.C, ol.D, inputs=["T1p", "T6p"], outputs=["w6"], name="plant")
    pid = g.kp + g.ki / s + g.kd * s / (g.tf * s + 1)
    blocks = [plant, control.tf2ss(-pid, inputs="w6", outputs="T6", name="pid"),
              control.summing_junction(inputs=["T6", "d6"], output="T6p", name="m2"),
              control.summing_junction(inputs=["d1"], output="T1p", name="m1")]
    return control.interconnect(blocks, inputs=["d1", "d6"], outputs=["w6"])


def test_the_torques_act_on_the_motors_as_python_control_builds_it() -> None:
    """The closed loop's speed change under the unmeasured torques equals that of python-control's loop
    (the torques summed into the plant's motor inputs), both held over each sample, to 1e-8 of its rms (the
    difference of two runs at 20 rad/s)."""
    from scipy.linalg import matrix_balance
    from scipy.signal import cont2discrete, dlsim

    t = np.arange(int(4 * FS)) / FS
    w_ref = np.full(t.size, 20.0)
    noise = ProcessNoise(ripple_nm=0.5, broadband_nm=0.2, broadband_hz=200.0, load_nm=0.3)
    quiet = simulate_test(TABLE1, GEARS, t, 100.0, omega_ref=w_ref, gains=TABLE3)
    noisy = simulate_test(TABLE1, GEARS, t, 100.0, omega_ref=w_ref, gains=TABLE3, process=noise,
                          rng=np.random.default_rng(7))
    assert np.all(noisy.T1 == quiet.T1)                               # the meters do not see them
    d = noise.torques(t, (quiet.omega[0, 0], quiet.omega[0, 5]), np.random.default_rng(7))
    sys = control.ss(_control_disturbance_loop())
    _, (scale, _) = matrix_balance(sys.A, permute=False, separate=True)
    A, B, C = sys.A * scale[None, :] / scale[:, None], sys.B / scale[:, None], sys.C * scale[None, :]
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, sys.D), 1.0 / FS, method="zoh")
    _, y, _ = dlsim((Ad, Bd, Cd, Dd, 1.0 / FS), d)
    delta = noisy.omega[:, 5] - quiet.omega[:, 5]
    assert np.sqrt(np.mean(delta**2)) > 1e-4                          # it moves the speed
    np.testing.assert_allclose(delta, y[:, 0], rtol=0, atol=1e-8 * np.sqrt(np.mean(delta**2)))
    # the drive's torque (what the T2 meter and the drive log) carries the rejection of them
    assert not np.allclose(noisy.T6, quiet.T6)


@pytest.mark.parametrize("drive", [Drive(torque_lag_s=0.002), Drive(sample_time_s=0.001, delay_s=0.0005)],
                         ids=["lag", "sampled"])
def test_through_a_drive_the_response_is_linear_in_the_level(drive: Drive) -> None:
    t = np.arange(int(2 * FS)) / FS
    w_ref = np.full(t.size, 20.0)

    def delta(level: float) -> np.ndarray:
        p = ProcessNoise(ripple_nm=0.2 * level, broadband_nm=0.1 * level, load_nm=0.1 * level)
        run = simulate_test(TABLE1, GEARS, t, 100.0, omega_ref=w_ref, gains=TABLE3, drive=drive, process=p,
                            rng=np.random.default_rng(3))
        return run.omega[:, 5] - simulate_test(TABLE1, GEARS, t, 100.0, omega_ref=w_ref, gains=TABLE3,
                                               drive=drive).omega[:, 5]

    one = delta(1.0)
    assert np.sqrt(np.mean(one**2)) > 1e-4
    np.testing.assert_allclose(delta(2.0), 2.0 * one, rtol=0, atol=1e-8 * np.max(np.abs(one)))


def test_the_process_noise_needs_a_generator() -> None:
    t = np.arange(100) / FS
    with pytest.raises(ParameterError, match="rng"):
        simulate_test(TABLE1, GEARS, t, 100.0, omega_ref=np.full(100, 20.0), gains=TABLE3, process=ProcessNoise())


def test_with_backlash_the_torques_enter_every_regime() -> None:
    """Backlash and process noise together: with a clearance too small to open (the preload keeps the teeth
    in contact), the response equals the linear one with the same torques."""
    t = np.arange(int(FS)) / FS
    kw = {"omega_ref": np.full(t.size, 20.0), "gains": TABLE3, "process": ProcessNoise(ripple_nm=0.3)}
    lin = simulate_test(TABLE1, GEARS, t, 100.0, rng=np.random.default_rng(2), **kw)  # type: ignore[arg-type]
    tight = simulate_test(TABLE1, GEARS, t, 100.0, rng=np.random.default_rng(2), backlash=1e-9,
                          **kw)  # type: ignore[arg-type]
    assert np.all(tight.contact == 1)
    np.testing.assert_allclose(tight.omega, lin.omega, rtol=0, atol=1e-6)


def test_a_meter_reads_its_extreme_code_beyond_its_full_scale() -> None:
    meter = BENCH_SENSORS.with_full_scale(T1=50.0).t1
    y = meter.measure(np.linspace(0.0, 80.0, 1000), 1e-4, np.random.default_rng(0))
    assert y.max() == 50.0 - meter.resolution
    assert np.sum(y == y.max()) > 300
    assert BENCH_SENSORS.t1.full_scale_nm == 500.0
    with pytest.raises(ParameterError, match="T6"):
        BENCH_SENSORS.with_full_scale(T6=-1.0)
    with pytest.raises(ParameterError, match="T3"):
        BENCH_SENSORS.with_full_scale(T3=100.0)


def _counts(folder: Path, test: str) -> np.ndarray:
    from pipeline.io.logs import read_signals
    from pipeline.io.manifest import load_manifest

    m = load_manifest(folder)
    entry = next(e for e in m["tests"] if e["id"] == test)
    got = read_signals(folder / entry["file"], {"/daq": ["EM2_counts"]}, m["topics"])
    return np.asarray(got[("/daq", "EM2_counts")].values)


def test_two_seeds_differ_in_their_speeds_and_a_quiet_bench_does_not(tmp_path: Path) -> None:
    """The issue's finding: the speeds of two seeds were identical to the last digit.

    On a quiet bench the angles of two seeds are still the same, but each test's counters are zeroed at an
    angle of their own (``Encoder.phase``), so the counts differ, by at most one count: the same
    quantization error in every seed's FRFs looked like a bias of the fit (``docs/plan.md``).
    """
    from pipeline.stages.synth import synth_campaign
    from pipeline.synth import chirp_test, spec_entry

    spec = chirp_test(TABLE1, "rst", "rst_chirp", GEARS, 2.0, f0=1.0, f1=50.0, amplitude=1.0)
    plan = {"tests": [spec_entry(spec) | {"file": "rst.csv"}]}
    for name, seed, process in (("a", 1, None), ("b", 2, None), ("qa", 1, QUIET), ("qb", 2, QUIET)):
        synth_campaign(tmp_path / name, seed=seed, plan=plan, fmt="csv", process=process)
    assert not np.array_equal(_counts(tmp_path / "a", "rst"), _counts(tmp_path / "b", "rst"))
    qa, qb = _counts(tmp_path / "qa", "rst"), _counts(tmp_path / "qb", "rst")
    assert not np.array_equal(qa, qb)
    assert np.max(np.abs(qa - qb)) == 1


@pytest.mark.parametrize("layout", ["declared range", "volts", "no range"])
def test_a_campaign_that_saturates_a_meter_is_never_silent(layout: str, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """``synth --t1-full-scale`` below the DR chirp's torque (85-115 N m): ingest refuses that test by its
    channel, from the declared range (in N m or in the ADC's volts) or, with none declared, from the
    channel's own extreme code; the other tests go on."""
    import tomllib

    import tomli_w

    from pipeline.cli import main

    raw = tmp_path / "raw" / "sat"
    args = ["synth", str(raw), "--duration", "4", "--t1-full-scale", "110", "--format", "hdf5"]
    assert main([*args, *(["--torque-volts"] if layout == "volts" else [])]) == 0
    if layout == "no range":
        doc = tomllib.loads((raw / "campaign.toml").read_text())
        del doc["channels"]["T1"]["range"]
        (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    capsys.readouterr()
    rc = main(["ingest", str(raw), "--processed", str(tmp_path / "processed")])
    err = capsys.readouterr().err
    assert rc != 0
    line = next(ln for ln in err.splitlines() if "dr_chirp" in ln and "saturated" in ln)
    assert "channel 'T1'" in line
    assert ("own extreme" in line) == (layout == "no range")
    assert (tmp_path / "processed" / "sat" / "tests" / "rst_chirp.h5").is_file()


def test_a_meter_beyond_its_full_scale_for_the_whole_test_is_saturated_not_flat(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--t1-full-scale 50`` under M1's constant 100 N m: the meter reads its extreme code throughout, so
    that the channel is flat.  Where the test needs T1 (the DR chirp) it is refused as saturated; where it
    does not (the RST chirp), a warning says so."""
    from pipeline.cli import main

    raw = tmp_path / "raw" / "flat"
    assert main(["synth", str(raw), "--duration", "4", "--t1-full-scale", "50"]) == 0
    capsys.readouterr()
    assert main(["ingest", str(raw), "--processed", str(tmp_path / "processed")]) == 1
    err = capsys.readouterr().err
    failed = next(ln for ln in err.splitlines() if ln.startswith("FAILED  dr_chirp"))
    assert "saturated: all 40000 samples are 49.99, at the end of its range [-50, 50]" in failed
    assert "not connected" not in failed
    assert any(ln.startswith("warning rst_chirp") and "saturated" in ln for ln in err.splitlines())


def test_the_plan_allows_for_the_process_noise_and_keeps_it(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`benchcal plan --ripple`: a noisier bench predicts wider intervals, and the plan file keeps its
    [process] table, which `synth --plan` then simulates."""
    import tomllib

    from pipeline.cli import main

    widths = {}
    for name, extra in (("quiet", ["--ripple", "0", "--broadband", "0", "--load", "0"]),
                        ("rough", ["--ripple", "0.5", "--broadband", "0.3"])):
        path = tmp_path / f"{name}.toml"
        assert main(["plan", str(path), "--pairs", "5:5", "--kinds", "dr_chirp", "--budget", "20", "--duration", "20",
                     *extra]) == 0
        doc = tomllib.loads(path.read_text())
        widths[name] = {r["parameter"]: r.get("ci95_relative_width") for r in doc["predicted"]}
        widths[name]["process"] = doc["process"]
    capsys.readouterr()
    assert widths["quiet"]["process"]["ripple_nm"] == 0.0
    assert widths["rough"]["process"]["ripple_nm"] == 0.5
    assert widths["rough"]["process"]["load_nm"] == 0.1                 # the default, kept
    assert widths["rough"]["c_DMF"] > 1.2 * widths["quiet"]["c_DMF"]
    assert main(["synth", str(tmp_path / "raw"), "--plan", str(tmp_path / "rough.toml")]) == 0
    manifest = tomllib.loads((tmp_path / "raw" / "campaign.toml").read_text())
    assert manifest["campaign"]["process_noise"]["ripple_nm"] == 0.5


def test_the_plans_spectrum_of_the_torques_is_what_synth_draws() -> None:
    """plan.disturbance_psd against scipy's Welch PSD of ProcessNoise.torques: the broadband and load shapes
    within 10 % over 0.3 Hz to 1.5 times the broadband corner (averaged over 16 bins; above it the digital
    filter falls faster than the analogue shape the plan takes, where the PSD is 5 times down already),
    and each ripple line's power (ripple^2 / 3) within 5 %."""
    import scipy.signal

    from pipeline.identify.plan import disturbance_psd

    fs, n = 2000.0, 2_000_000
    t = np.arange(n) / fs
    smooth = ProcessNoise(ripple_nm=0.0, broadband_nm=0.2, broadband_hz=100.0, load_nm=0.1, load_hz=1.0)
    d = smooth.torques(t, (30.0, 20.0), np.random.default_rng(5))
    f, p = scipy.signal.welch(d[:, 1], fs, nperseg=2**14)
    band = (f > 0.3) & (f < 150.0)
    k = np.ones(16) / 16.0
    np.testing.assert_allclose(np.convolve(p[band], k, "valid"),
                               np.convolve(disturbance_psd(smooth, 6, 20.0, f[band]), k, "valid"), rtol=0.10)
    lines = ProcessNoise(ripple_nm=0.3, broadband_nm=0.0, load_nm=0.0)
    d = lines.torques(t[:400_000], (30.0, 20.0), np.random.default_rng(6))
    f, p = scipy.signal.welch(d[:, 0], fs, nperseg=2**15)
    model = disturbance_psd(lines, 1, 30.0, f[1:])
    df = f[1] - f[0]
    for order in lines.ripple_orders:
        near = np.abs(f - order * 30.0 / (2 * np.pi)) < 4 * df
        assert np.sum(p[near]) * df == pytest.approx(0.3**2 / 3, rel=0.05)
        assert np.sum(model[near[1:]]) * df == pytest.approx(0.3**2 / 3, rel=1e-9)
