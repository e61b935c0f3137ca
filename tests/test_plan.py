"""``benchcal plan`` (#21): the predicted identifiable set and intervals against a fit of the planned campaign.

The plan's prediction shares no code path with the campaign it is checked on: the campaign is simulated
with the sensor and logger models, written as MCAP, ingested, estimated and fitted; the plan only ran the
model, the chirp's law and the sensors' noise figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.identify.plan import (
    Candidate,
    NoiseModel,
    assess,
    choose,
    counter_error,
    predict,
    welch_equivalent_segments,
)
from pipeline.io.planfile import load_plan
from pipeline.model.params import TABLE1, GearPair
from pipeline.signals.sensors import BENCH_SENSORS
from pipeline.stages.plan import parse_noise, parse_pairs, plan_campaign
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import fit_stage, frf_campaign, ingest_campaign


def test_welch_equivalent_segments_by_simulation() -> None:
    """K_eff: the variance of an H1 estimate with a deterministic input, Hann, 75 % overlap (Monte Carlo)."""
    import scipy.signal

    n, nper = 8192, 1024
    k, k_eff = welch_equivalent_segments(n, nper)
    assert k == 29
    rng = np.random.default_rng(3)
    t = np.arange(n)
    bins = np.arange(20, 400, 7)
    u = np.sum(np.cos(2 * np.pi * bins[:, None] * t / nper + rng.uniform(0, 2 * np.pi, (bins.size, 1))), axis=0)
    y = u + 0.3 * rng.standard_normal((300, n))
    kw = {"nperseg": nper, "noverlap": 768, "window": "hann"}
    _, puu = scipy.signal.welch(u, **kw)
    _, puy = scipy.signal.csd(u, y, axis=-1, **kw)
    H = puy[:, bins] / puu[bins]
    var = np.var(H.real, axis=0) + np.var(H.imag, axis=0)
    predicted = 2 * 0.3**2 / puu[bins] / k_eff                  # S_nn / (S_uu K_eff), one-sided at fs = 1
    assert np.median(var / predicted) == pytest.approx(1.0, rel=0.15)


def test_noise_model_follows_the_sensors() -> None:
    f = np.array([10.0, 20.0])
    base = NoiseModel()
    assert base.psd("T1", f) == pytest.approx(2 * (0.02**2 + 0.01**2 / 12) / 1e4)
    assert not base.psd("w_ref", f).any()
    assert not base.psd("w6", f).any()                    # a counter is simulated (noise_free), not white
    assert NoiseModel(BENCH_SENSORS.with_noise(w6=1024)).sensors.encoder("w6").counts_per_rev == 4096
    with pytest.raises(ParameterError, match="noise"):
        BENCH_SENSORS.with_noise(w7=1)


def test_counter_error_is_white_only_where_the_angle_is_random() -> None:
    """A counter's error is white only where the angle moves by random amounts of several counts per sample.

    Then it is uniform and independent from sample to sample, and central differences of white noise of
    variance q^2/12 at fs have the closed-form PSD 4 sin^2(2 pi f / fs) (fs / 2)^2 2 (q^2 / 12) / fs.  On a
    shaft at a steady speed the same counter's error is a sawtooth of the angle: its power sits in lines.
    """
    import scipy.signal

    fs, cpr = 10_000.0, 4096
    q = 2 * np.pi / cpr
    rng = np.random.default_rng(4)
    steps = 10.3 * q + 3.0 * q * rng.standard_normal(200_000)
    f, p = scipy.signal.welch(counter_error(np.cumsum(steps), cpr, fs), fs, nperseg=4096)
    sel = (f > 50) & (f < 2000)
    closed = 4 * np.sin(2 * np.pi * f[sel] / fs) ** 2 * (fs / 2) ** 2 * 2 * (q**2 / 12) / fs
    assert np.mean(p[sel]) / np.mean(closed) == pytest.approx(1.0, rel=0.05)
    _, steady = scipy.signal.welch(counter_error(np.sqrt(2.0) * 7.3 * q * np.arange(200_000), cpr, fs), fs,
                                   nperseg=4096)
    top = np.sort(steady)[::-1]
    assert top[: top.size // 100].sum() > 0.5 * top.sum()           # half the power in 1 % of the bins


def test_counter_error_of_the_plan_equals_a_direct_simulation() -> None:
    """noise_free's counter error (angles splined to the DAQ's rate, the error's own H1) against the campaign's way.

    The direct way: the test simulated at the DAQ's rate, counted by the synthetic logger's encoder, the
    speed differentiated by ingest's central differences, and the FRF estimated with and without the counter.
    On a closed-loop chirp (a near-steady shaft) the error is up to ten times below white noise of its PSD.
    """
    from pipeline.identify.plan import chirp_psd, noise_free, planned_spec
    from pipeline.signals.conditioning import differentiate
    from pipeline.signals.sensors import EM2
    from pipeline.signals.spectral import WelchSettings, default_nperseg, welch_frf
    from pipeline.synth import simulate_spec

    c = Candidate("dr_chirp", GearPair(5, 5), 20.0)
    spec, noise = planned_spec(TABLE1, c), NoiseModel()
    fs = noise.daq_rate_hz
    n = round(c.duration_s * fs)
    nper = default_nperseg(n, fs, c.f0_hz)
    nf = noise_free(TABLE1, c, spec, fs, nper, noise)
    sim = simulate_spec(TABLE1, spec, np.arange(n) / fs)
    counted = differentiate(EM2.counts(sim.theta[:, 5]) * (2 * np.pi / EM2.counts_per_rev), fs)
    ws = WelchSettings(nperseg=nper, noverlap=3 * nper // 4)
    error = counted - counted[0] + sim.omega[0, 5] - sim.omega[:, 5]
    est = welch_frf(sim.T1, [sim.omega[:, 5], sim.omega[:, 5] + error, error], fs, ws)
    H0, Hq, _ = est.frf()[:, 1 : nper // 2 + 1]
    direct = 0.5 * np.abs(np.log(Hq / H0)) ** 2
    band = (est.freq[1 : nper // 2 + 1] > 5.0) & (est.freq[1 : nper // 2 + 1] < 35.0)
    ratio = np.median(nf.counter_error[0][band]) / np.median(direct[band])
    assert ratio == pytest.approx(1.0, rel=0.5)
    assert np.median(nf.counter_psd[0][band] / est.Pyy[2, 1 : nper // 2 + 1][band]) == pytest.approx(1.0, rel=0.3)
    # the input's PSD: the log sweep's law inside the band, away from its ends (the last segments' taper)
    freq = est.freq[1 : nper // 2 + 1]
    mid = (freq > 2 * c.f0_hz) & (freq < c.f1_hz / 4)
    assert np.median(nf.input_psd[mid] / chirp_psd(c, spec, freq)[mid]) == pytest.approx(1.0, rel=0.2)
    top = (freq > 0.85 * c.f1_hz) & (freq < c.f1_hz)
    assert np.median(nf.input_psd[top] / chirp_psd(c, spec, freq)[top]) < 0.5


def test_one_gear_pair_cannot_tell_apart_dampings_on_one_inertia() -> None:
    """c2 and c_GB1/tau1^2 (c6 and c_GB2/tau2^2) act on the same inertia: one gear pair sees only the sum."""
    one = [predict(TABLE1, Candidate("ol_chirp", GearPair(5, 5), 20.0))]
    a = assess(one)
    ident = dict(zip(a.free, a.identifiable, strict=True))
    assert not ident["c2"]
    assert not ident["c_GB1"]
    assert not ident["c_GB2"]
    assert not ident["c6"]
    assert ident["c_DMF"]
    assert ident["c5"]
    two = [*one, predict(TABLE1, Candidate("ol_chirp", GearPair(3, 4), 20.0))]
    ident2 = dict(zip(assess(two).free, assess(two).identifiable, strict=True))
    assert ident2["c2"]
    assert ident2["c_GB2"]
    assert not ident2["c_GB1"]
    assert not ident2["c6"]


def test_choose_respects_budget_and_pairs() -> None:
    cands = [Candidate(k, g, 20.0) for g in (GearPair(3, 4), GearPair(5, 5), GearPair(2, 6))
             for k in ("ol_chirp", "dr_chirp")]
    plan = choose(TABLE1, cands, 40.0, max_pairs=1)
    assert plan.duration_s <= 40.0
    assert len({p.candidate.gears for p in plan.tests}) == 1
    assert set(plan.assessment.reasons) == {k for k, ok in zip(plan.assessment.free, plan.assessment.identifiable,
                                                                strict=True) if not ok}
    # a coefficient at zero in Table 1 is below the sensitivity floor, and says so
    assert "strongest coefficient's" in plan.assessment.reasons["c_GB1"] or \
        "same inertia" in plan.assessment.reasons["c_GB1"]
    assert "factor 1 either way" not in " ".join(plan.assessment.reasons.values())
    with pytest.raises(ParameterError, match="budget"):
        choose(TABLE1, cands, 0.0)


def test_parsers_name_the_option() -> None:
    assert len(parse_pairs("all")) == 36
    assert parse_pairs("3:4, 5:5") == [GearPair(3, 4), GearPair(5, 5)]
    with pytest.raises(ParameterError, match="--pairs"):
        parse_pairs("3-4")
    assert parse_noise(["T1=0.1", "w6=2048"]) == {"T1": 0.1, "w6": 2048.0}
    with pytest.raises(ParameterError, match="--noise"):
        parse_noise(["T1"])


@pytest.mark.slow
def test_planned_campaign_identifies_what_the_plan_predicts(tmp_path: Path) -> None:
    """Plan one open-loop chirp on 3:4 and one on 5:5, synthesise the plan, fit it: same set, widths within 1.5.

    The sets are compared on the coefficients the plan does not call marginal (a predicted cost rise near the
    fit's threshold, where the campaign's noise decides).
    """
    res = plan_campaign(tmp_path / "plan.toml", pairs=[GearPair(3, 4), GearPair(5, 5)], kinds=["ol_chirp"],
                        budget_s=40.0, duration_s=20.0)
    doc = load_plan(res.path)
    assert [t["id"] for t in doc["tests"]]
    assert all(t["kind"] == "ol_chirp" for t in doc["tests"])
    synth_campaign(tmp_path / "raw" / "p", seed=5, plan=doc, plan_name="plan.toml")
    assert not ingest_campaign(tmp_path / "raw" / "p", tmp_path / "processed").failed
    processed = tmp_path / "processed" / "p"
    assert not frf_campaign(processed).failed
    fit, _, _ = fit_stage(processed, n_starts=4)
    # the residuals the plan expects, counters and meters: the fit's cost at its optimum
    assert fit.cost / doc["plan"]["expected_fit_cost"] == pytest.approx(1.0, rel=0.4)
    predicted = {r["parameter"]: r for r in doc["predicted"]}
    clear = {k for k, r in predicted.items() if not r["marginal"]}
    assert len(clear) >= 7
    assert {k for k in clear if predicted[k]["identifiable"]} == \
        {k for k, ok in zip(fit.free, fit.identifiable, strict=True) if ok and k in clear}
    for i, k in enumerate(fit.free):
        if fit.identifiable[i] and k in clear:
            achieved = (fit.ci_high[i] - fit.ci_low[i]) / fit.values[i]
            assert achieved / predicted[k]["ci95_relative_width"] == pytest.approx(1.0, rel=0.5), k


def test_a_plan_predicts_the_closed_loop_tests_through_the_drive(tmp_path: Path) -> None:
    """The predicted FRFs of a closed-loop chirp are the loop's through the bench's drive (the exact delay,
    by :func:`closed_loop_frf`), its MT torque swing is that loop's, and the plan file says which drive."""
    import tomllib

    from pipeline.model.drive import Drive
    from pipeline.model.frf import closed_loop_frf
    from pipeline.model.params import TABLE3

    drive = Drive(torque_lag_s=0.003, delay_s=0.001)
    ideal = predict(TABLE1, Candidate("rst_chirp", GearPair(5, 5), 20.0))
    lagged = predict(TABLE1, Candidate("rst_chirp", GearPair(5, 5), 20.0, drive=drive))
    d = lagged.data[0]
    expect = closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, d.freq, "rst", drive)["G6_RST"]
    assert d.drive == drive
    np.testing.assert_allclose(d.H, expect, rtol=1e-9)
    top = ideal.data[0].freq[-1]
    assert np.abs(d.H[d.freq <= top][-1] / ideal.data[0].H[-1] - 1) > 0.02       # the drive shows in the band
    assert lagged.mt_swing != pytest.approx(ideal.mt_swing, rel=1e-3)
    bench = tmp_path / "bench.toml"
    from pipeline.io.config import drive_to_toml, params_to_toml

    bench.write_text(params_to_toml(TABLE1) + drive_to_toml(drive))
    res = plan_campaign(tmp_path / "plan.toml", params_file=bench, pairs=[GearPair(5, 5)], kinds=["rst_chirp"],
                        budget_s=20.0, duration_s=20.0)
    assert tomllib.loads((tmp_path / "plan.toml").read_text())["plan"]["drive"] == drive.describe()
    assert res.plan.tests[0].data[0].drive == drive
