"""A described bench's campaign on disk (#38): ``bench synth`` writes its logs, ``run`` ingests them and
estimates their FRFs against the description's model; the stages that model the paper's bench only say so."""

from __future__ import annotations

import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import ConfigError
from pipeline.identify.benchid import BenchProgramme, chirp_tests
from pipeline.io.benchfile import load_bench
from pipeline.model.benchfrf import bench_response
from pipeline.signals.benchchirp import chirp_chain, estimate_chirp
from pipeline.signals.spectral import WelchSettings
from pipeline.stages.synth_bench import synth_bench_campaign
from tests.stagecalls import frf_campaign, ingest_campaign

#: A short programme: 30 s sweeps to 150 Hz at 2 kHz.
SHORT = BenchProgramme(sweep_s=30.0, f_max_hz=150.0, fs=2000.0)


def _frfs(path: Path) -> dict[str, dict[str, np.ndarray]]:
    with h5py.File(path) as f:
        return {k: {n: f[k][n][...] for n in ("H", "model", "valid")} | {"freq": f["freq"][...]}
                for k in f if isinstance(f[k], h5py.Group)}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The back-to-back bench's short programme as an HDF5 campaign, ingested and estimated (Welch at 50 %
    overlap, as the in-memory estimate is): ``processed/b2b``."""
    from dataclasses import replace

    from pipeline.signals.frfest import FrfSettings
    from pipeline.stages import frf
    from pipeline.stages.frf import FrfStageSettings

    root = tmp_path_factory.mktemp("bench_campaign")
    synth_bench_campaign(root / "raw" / "b2b", load_bench("back-to-back"), SHORT, seed=3)
    assert not ingest_campaign(root / "raw" / "b2b", root / "processed").failed
    from pipeline.io.campaign import CampaignStore

    store = CampaignStore.of_processed(root / "processed" / "b2b")
    n = 4096                         # default_nperseg of a 31 s record at 2 kHz from 1 Hz
    est = replace(FrfSettings(), welch=WelchSettings(nperseg=n, noverlap=n // 2))
    out = frf.run(store, FrfStageSettings(estimate=est))
    assert not out.failed, out.failed
    return root / "processed" / "b2b"


def test_the_logged_campaigns_frfs_are_the_simulated_ones(campaign: Path) -> None:
    """What the DAQ logged, read back, converted and differenced by ingest, gives the FRFs of the in-memory
    simulation of the same tests to round-off (the counts are the same counts; w_ref goes through rpm), and the
    model stored beside each is the description's seen through the drives' hold and the differences."""
    bench = load_bench("back-to-back")
    rng = np.random.default_rng(3)
    for test in chirp_tests(bench, SHORT):
        mem = estimate_chirp(bench, test, SHORT.fs, rng, None, SHORT.noise)
        got = _frfs(campaign / "frf" / f"{test.test_id}.h5")
        assert sorted(got) == sorted(f"{o}_{mem.input}" for o in mem.outputs)
        for i, o in enumerate(mem.outputs):
            g = got[f"{o}_{mem.input}"]
            np.testing.assert_allclose(g["H"], mem.H[i], rtol=0, atol=1e-9 * np.abs(mem.H[i]).max())
            assert (g["valid"] == mem.valid[i]).all()
            f = g["freq"][1:]
            want = bench_response(bench, mem.loop, mem.input, (o,), {}, test.gains, f)[0] * chirp_chain(f, SHORT.fs)
            np.testing.assert_allclose(g["model"][1:], want, rtol=1e-12)
            assert np.isnan(g["model"][0])
            # and the estimate lies on it: within 1-2 % where the torque chirp drives the bench (the reference
            # chirp's 9 bins lie where the loop barely moves the roll, 5-15 % off at coherence 0.9)
            v = g["valid"]
            assert v.sum() > 5
            err = np.median(np.abs(g["H"][v] / g["model"][v] - 1.0))
            assert err < (0.02 if test.kind == "ol_chirp" else 0.10), (test.test_id, o, err)


def test_bench_synth_and_run_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``benchcal bench synth`` writes the campaign (its manifest names the bench, maps each encoder's counts to
    its body's speed); ``benchcal run`` ingests it and estimates its FRFs, and says which stages model the
    paper's bench only; a paper-only stage called by itself refuses the campaign in one line."""
    raw = tmp_path / "raw" / "tb"
    rc = main(["bench", "synth", "thruster", str(raw), "--sweep", "8", "--f-min", "2", "--f-max", "100",
               "--fs", "1000", "--format", "csv", "--speed", "200", "--set", "J12.damping=0.02"])
    assert rc == 0
    out = capsys.readouterr().out
    assert f"next: benchcal run {raw}" in out
    doc = tomllib.loads((raw / "campaign.toml").read_text())
    assert doc["campaign"]["bench_model"] == "thruster"
    assert doc["campaign"]["truth"] == {"J12.damping": 0.02}
    assert doc["channels"]["w_J22"] == {"topic": "/daq", "field": "w_load_counts", "unit": "counts", "ppr": 2048,
                                        "quadrature": 4}
    assert doc["channels"]["T_drive"] == {"topic": "/daq", "field": "T_drive_set_nm", "unit": "N*m", "command": True}
    assert [t["kind"] for t in doc["tests"]] == ["ol_chirp", "rst_chirp", "dr_chirp"]
    assert all(t["file"].endswith(".csv") for t in doc["tests"])
    rc = main(["run", str(raw), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"),
               "--only", "ingest,frf,steps,modal,tune,validate,verdict,hil_compare,recommend,report"])
    text = capsys.readouterr()
    assert rc == 1, text.err                       # Table 3's gains, the tests', miss Table 2 on the thruster
    assert "not met: tb: requirements with the tests' gains in its fixed gears: " in text.err
    assert "tb: ingest, frf, tune, report finished; steps, modal, validate" in text.err + text.out
    assert "model the paper's bench only so far (the campaign's bench is 'thruster')" in text.err + text.out
    assert sorted(p.name for p in (tmp_path / "p" / "tb" / "frf").iterdir()) == \
        ["dr_chirp_default.h5", "ol_chirp_default.h5", "rst_chirp_default.h5"]
    assert main(["validate", str(tmp_path / "p" / "tb")]) == 2
    err = capsys.readouterr().err
    assert "runs on the described bench 'thruster': this stage models the paper's bench (Eq. 1) only" in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert main(["fit", str(tmp_path / "p" / "tb"), "--free", "c_flex,J99.damping"]) == 2
    assert "--free: 'J99.damping' is not a damping coefficient of bench 'thruster'" in capsys.readouterr().err


def test_the_fit_recovers_a_described_benchs_damping_from_its_logs(tmp_path: Path) -> None:
    """The back-to-back bench logged with its first coupling's damping at 7.5 (the description says 5): the
    fit of the campaign's FRF files, from the description's values, recovers both couplings with intervals
    that cover the truth, calls a roll segment the encoders do not see unidentifiable, and keeps its value;
    ``model/identified.toml`` says so and ``fit.h5`` reads back as any fit."""
    import shutil

    from pipeline.io.campaign import CampaignStore
    from pipeline.stages import fit

    raw = tmp_path / "raw" / "b"
    synth_bench_campaign(raw, load_bench("back-to-back"), SHORT, truth={"C1.damping": 7.5}, seed=4)
    assert not ingest_campaign(raw, tmp_path / "p").failed
    store = CampaignStore.of_processed(tmp_path / "p" / "b")
    assert not frf_campaign(store.processed).failed
    out = fit.run(store, fit.FitSettings(free=("C1.damping", "C2.damping", "R5.damping"), n_starts=3))
    res = out.value.result
    got = dict(zip(res.free, zip(res.values, res.ci_low, res.ci_high, res.identifiable, strict=True), strict=True))
    for name, truth in (("C1.damping", 7.5), ("C2.damping", 5.0)):
        value, lo, hi, ok = got[name]
        assert ok, name
        assert lo <= truth <= hi, (name, lo, truth, hi)
        assert abs(value / truth - 1) < 0.02, (name, value)
    assert not got["R5.damping"][3]
    doc = tomllib.loads(store.identified_path.read_text())
    assert doc["bench_model"] == "back-to-back"
    assert doc["values"]["R5.damping"] == 8.07                  # kept at the description's
    assert doc["values"]["C1.damping"] == pytest.approx(got["C1.damping"][0])
    assert "# R5.damping: not identifiable by these tests; the description's value is kept" in \
        store.identified_path.read_text()
    arrays, attrs = store.load_fit()
    assert attrs["bench"] == "back-to-back"
    assert arrays["values"].shape == (3,)
    assert "frf/ol_chirp_default/w_IM_T_drive/dense_model" in arrays
    shutil.rmtree(store.processed / "frf")
    with pytest.raises(ConfigError, match="no FRFs"):
        fit.run(store, fit.FitSettings(free=("C1.damping",)))


@pytest.mark.parametrize(("change", "says"), [
    (("gears", {"g9": "1"}), "tests[0] ('ol_chirp_default').gears: bench 'back-to-back': no stage 'g9'"),
    (("kind", "rst_step"), "tests[0] ('ol_chirp_default').kind: unknown kind (a described bench's campaign runs "
                           "chirps); expected one of ol_chirp, rst_chirp, dr_chirp"),
])
def test_a_bad_entry_of_a_described_campaign_fails_alone(tmp_path: Path, change: tuple[str, object],
                                                         says: str) -> None:
    """A careless manifest: an entry whose gears name a stage the bench lacks, or a kind a described bench
    does not run, fails that test with a one-line error naming the key; the other tests are ingested."""
    import tomli_w

    raw = tmp_path / "raw" / "b"
    synth_bench_campaign(raw, load_bench("back-to-back"), BenchProgramme(sweep_s=4.0, f_max_hz=100.0, fs=1000.0))
    doc = tomllib.loads((raw / "campaign.toml").read_text())
    doc["tests"][0][change[0]] = change[1]
    (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    out = ingest_campaign(raw, tmp_path / "p")
    assert list(out.failed) == ["ol_chirp_default"]
    assert says in out.failed["ol_chirp_default"]
    assert sorted(out.written) == ["dr_chirp_default", "rst_chirp_default"]


def test_a_processed_campaign_names_its_bench_never_a_path(campaign: Path, tmp_path: Path) -> None:
    """``logger.json``'s bench is a shipped description's name: a path put there (a careless or hostile
    edit) is refused in one line before any file it names is read."""
    import json
    import shutil

    from pipeline.io.campaign import CampaignStore

    work = tmp_path / "b2b"
    shutil.copytree(campaign, work)
    (tmp_path / "evil.toml").write_text("not a bench")
    doc = json.loads((work / "logger.json").read_text())
    doc["campaign"]["bench_model"] = str(tmp_path / "evil.toml")
    (work / "logger.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"campaign.bench_model: expected a shipped bench description, got '/"):
        CampaignStore.of_processed(work).described_bench()


def test_the_tune_gives_gains_that_meet_table_2_on_the_fitted_bench(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The run's tune on a described bench: the paper's grid moved to the bench's inertia (the paper's own at
    5:5 unchanged), a set that meets Table 2 on the fitted bench (checked again from the metrics and the
    limits), the tests' gains (Table 3's, the paper bench's) judged and failed, and the closing lines that
    say both; exit code 1 (a requirement is not met with the gains the tests ran with)."""
    import json

    from pipeline.model.benchfrf import BenchModel, StageGears, bench_plant, rigid_inertia
    from pipeline.model.requirements import assess, requirement_metrics
    from pipeline.tune.benchtune import REFERENCE_GEARS, scaled_grid
    from pipeline.tune.grid import DEFAULT_GRID

    paper, b2b = load_bench("paper-dct-mt"), load_bench("back-to-back")
    same = scaled_grid(BenchModel(paper), [StageGears(tuple(REFERENCE_GEARS.items()))], paper)
    for k, a in DEFAULT_GRID.items():
        assert same[k].lo == pytest.approx(a.lo, rel=1e-12)
        assert same[k].hi == pytest.approx(a.hi, rel=1e-12)
    moved = scaled_grid(BenchModel(b2b), [StageGears(())], paper)
    ratio = rigid_inertia(b2b) / rigid_inertia(paper, REFERENCE_GEARS)
    assert ratio == pytest.approx(101.07, rel=1e-3)              # 52.5 kg m^2 against 0.520
    assert moved["kp"].hi == pytest.approx(DEFAULT_GRID["kp"].hi * ratio)
    assert moved["tf"] == DEFAULT_GRID["tf"]
    raw = tmp_path / "raw" / "b"
    synth_bench_campaign(raw, b2b, SHORT, seed=5)
    rc = main(["run", str(raw), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"),
               "--only", "ingest,frf,fit,tune,report", "--fit-free", "C1.damping,C2.damping", "--fit-starts", "2"])
    text = capsys.readouterr()
    assert rc == 1, text.err
    from pipeline.io.campaign import CampaignStore

    _, attrs = CampaignStore.of_processed(tmp_path / "p" / "b").load_fit()
    assert attrs["free"] == "C1.damping, C2.damping"              # the run's --fit-free
    doc = json.loads((tmp_path / "p" / "b" / "tuning" / "tuning.json").read_text())
    [sel] = doc["selections"]
    assert doc["plant"] == "the fitted values"
    assert sel["passes"]
    g = np.array([[sel["gains"][k] for k in ("kp", "ki", "kd", "tf")]])
    fitted = CampaignStore.of_processed(tmp_path / "p" / "b").identified_values()
    got = requirement_metrics(bench_plant(b2b, None, fitted), g)
    for a in assess(got):
        assert np.all(a.margin >= 0), (a.metric, a.kind)
    assert not sel["current"]["passes"]
    assert "G6_RST_bandwidth_hz_min" in sel["current"]["failing"]
    assert "b: its fixed gears set on the drive: Kp " in text.out
    assert "b: its fixed gears with the tests' gains: " in text.out
    assert "not met: b: requirements with the tests' gains in its fixed gears: " in text.err

    # one answer: the gains the closing line gives are the report's, and tuning.json's
    from pypdf import PdfReader

    from pipeline.validate.recommend import gains_text

    said = gains_text(sel["gains"])
    assert f"b: its fixed gears set on the drive: {said} (every requirement met" in text.out
    html = (tmp_path / "r" / "b" / "index.html").read_text()
    for key in ("summary", "tests", "frf", "identification", "tuning"):
        assert f'id="{key}"' in html, key
    assert said.replace("^", "&#94;") in html or said in html
    pdf = PdfReader(tmp_path / "r" / "b" / "report.pdf")
    assert len(pdf.pages) >= 5
    assert "gains to set" in pdf.pages[0].extract_text()
    assert f"b: report {tmp_path / 'r' / 'b' / 'index.html'} (and report.pdf beside it)" in text.out

def test_another_loggers_campaign_of_a_described_bench(tmp_path: Path) -> None:
    """Written as another logger would: one CSV per test with its own column names, each body's angle in
    degrees (an interpolating encoder's, not counts), the torque command as ADC volts (the map's scale and
    offset) and the reference in rpm, on a manifest written by hand. Ingest and frf give the FRFs of the
    in-memory simulation of the same exact angles (estimated alike) to 1e-5 of their peak (the CSV's digits)."""
    from dataclasses import replace

    import tomli_w

    from pipeline.benchsynth import test_entry
    from pipeline.io.rawlog import write_test
    from pipeline.records import RawTest, Topic
    from pipeline.signals.benchchirp import chirp_input, simulate_angles
    from pipeline.signals.frfest import FrfSettings
    from pipeline.stages import frf
    from pipeline.stages.frf import FrfStageSettings

    bench, prog = load_bench("back-to-back"), BenchProgramme(sweep_s=12.0, f_max_hz=100.0, fs=1000.0)
    raw = tmp_path / "raw" / "other"
    raw.mkdir(parents=True)
    scale, offset = 25.0, -2.5                                          # N m = V * 25 - 2.5
    entries = []
    rng = np.random.default_rng(7)
    for test in chirp_tests(bench, prog):
        u, angles, _ = simulate_angles(bench, test, prog.fs, rng, None, prog.noise)
        _, swept = chirp_input(bench, test.kind)
        cols = {"SRM_deg": np.degrees(angles["w_load"]), "IM_deg": np.degrees(angles["w_drive"]),
                "cmd_V": (u - offset) / scale if swept != "w_ref" else np.zeros(u.size),
                "ref_rpm": u * 60 / (2 * np.pi) if swept == "w_ref" else np.zeros(u.size)}
        t_ns = 1_700_000_000_000_000_000 + np.arange(u.size, dtype=np.int64) * 1_000_000
        topic = Topic("/bench", "other.Sample", "sample", cols, dict.fromkeys(cols, "-"), t_ns, t_ns)
        path = write_test(raw, RawTest(entry={"id": test.test_id}, topics=(topic,), simulation=None), fmt="csv")
        entries.append(test_entry(bench, test, prog) | {"file": path.name})
    manifest = {"format": "benchcal-campaign", "version": 1,
                "campaign": {"name": "other", "bench_model": "back-to-back"},
                "logger": {"input_hold_hz": prog.fs * 8},
                "topics": {"/bench": {"layout": "columns", "prefix": "bench", "time": "time_s", "time_unit": "s"}},
                "channels": {"w_SRM": {"topic": "/bench", "field": "SRM_deg", "unit": "deg"},
                             "w_IM": {"topic": "/bench", "field": "IM_deg", "unit": "deg"},
                             "T_drive": {"topic": "/bench", "field": "cmd_V", "unit": "N*m", "scale": scale,
                                         "offset": offset, "command": True},
                             "T_load": {"topic": "/bench", "field": "cmd_V", "unit": "N*m", "scale": scale,
                                        "offset": offset, "command": True},
                             "w_ref": {"topic": "/bench", "field": "ref_rpm", "unit": "rpm", "command": True}},
                "tests": entries}
    (raw / "campaign.toml").write_text(tomli_w.dumps(manifest))
    out = ingest_campaign(raw, tmp_path / "p")
    assert not out.failed, out.failed
    from pipeline.io.campaign import CampaignStore

    store = CampaignStore.of_processed(tmp_path / "p" / "other")
    n = 2048                                          # default_nperseg of a 13 s record at 1 kHz from 1 Hz
    est = replace(FrfSettings(), welch=WelchSettings(nperseg=n, noverlap=n // 2))
    assert not frf.run(store, FrfStageSettings(estimate=est)).failed
    rng = np.random.default_rng(7)
    for test in chirp_tests(bench, prog):
        mem = estimate_chirp(bench, test, prog.fs, rng, None, prog.noise, counted=False)
        got = _frfs(store.processed / "frf" / f"{test.test_id}.h5")
        for i, o in enumerate(mem.outputs):
            # to the CSV's 15 digits: of an angle of 37 000 degrees after 13 s at 50 rad/s, 2e-6 of the swing
            np.testing.assert_allclose(got[f"{o}_{mem.input}"]["H"], mem.H[i], rtol=0,
                                       atol=1e-5 * np.abs(mem.H[i]).max())


def test_an_lpm_estimate_is_fitted_and_its_bias_said_to_be_left(campaign: Path, tmp_path: Path) -> None:
    """The FRFs estimated by the local polynomial method: the fit takes them (their residuals correlated over
    the method's window), says that their estimator's bias is not corrected, and still finds C2."""
    import shutil
    from dataclasses import replace

    from pipeline.io.campaign import CampaignStore
    from pipeline.signals.frfest import FrfSettings
    from pipeline.stages import fit, frf
    from pipeline.stages.frf import FrfStageSettings

    work = tmp_path / "b2b"
    shutil.copytree(campaign, work)
    store = CampaignStore.of_processed(work)
    assert not frf.run(store, FrfStageSettings(estimate=replace(FrfSettings(), estimator="lpm"))).failed
    out = fit.run(store, fit.FitSettings(free=("C2.damping",), n_starts=1))
    assert any("lpm estimates; the estimator's bias is measured for Welch's only" in n
               for n in out.warnings["campaign"])
    res = out.value.result
    assert res.identifiable[0]
    assert res.ci_low[0] <= 5.0 <= res.ci_high[0]
    assert {d.correlated_bins for d in out.value.data} == {2 * FrfSettings().lpm_half_width + 1}


@pytest.mark.slow
def test_the_default_fit_holds_what_the_tests_do_not_see(tmp_path: Path) -> None:
    """The thruster's campaign fitted with no --free: the coefficients whose sensitivity at the description's
    values is below the fit's floor are held there (said in the notes and in identified.toml), the others
    fitted; the flexible element's damping, which the encoders see best, comes out covered."""
    from pipeline.io.campaign import CampaignStore
    from pipeline.signals.benchchirp import BenchNoise
    from pipeline.stages import fit

    bench = load_bench("thruster")
    prog = BenchProgramme(sweep_s=20.0, f_max_hz=150.0, fs=2000.0, noise=BenchNoise(speed_rad_s=200.0))
    raw = tmp_path / "raw" / "t"
    synth_bench_campaign(raw, bench, prog, seed=1)
    assert not ingest_campaign(raw, tmp_path / "p").failed
    store = CampaignStore.of_processed(tmp_path / "p" / "t")
    assert not frf_campaign(store.processed).failed
    out = fit.run(store, fit.FitSettings(n_starts=2))
    res, held = out.value.result, out.value.held
    assert len(held) >= 10
    assert set(held) | set(res.free) == set(bench.damping_names)
    assert {"c_flex", "J1.damping", "J12.damping", "J22.damping"} <= set(res.free)
    assert any("held at the description's values: these tests do not see them there" in n
               for n in out.warnings["campaign"])
    i = res.free.index("c_flex")
    assert res.identifiable[i]
    assert res.ci_low[i] <= 0.24 <= res.ci_high[i]
    text = store.identified_path.read_text()
    assert f"# {held[0]}: not seen by these tests at the description's values (not fitted)" in text
    assert store.load_fit()[1]["held"] == ", ".join(held)          # the report names them from here
