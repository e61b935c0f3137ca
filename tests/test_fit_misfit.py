"""The fit's systematic-misfit finding (:func:`pipeline.identify.fit.systematic_misfit`, #37).

Residuals that are noise (correlated over a few bins, as a Welch estimate's are) give no finding; a smooth
departure of a size that matters gives one, over the band where it is; one too small to matter, however
significant, gives none.  On a campaign, a drive lag the fit does not know is found.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.identify.fit import MISFIT_BINS, misfit_text, systematic_misfit

F = np.linspace(1.0, 100.0, 1000)


def _noise(rng: np.random.Generator, sd: float) -> np.ndarray:
    """Complex residuals correlated over about four bins (a Hann window's spread)."""
    k = np.hanning(6)
    re, im = (np.convolve(rng.standard_normal(F.size + 5), k, mode="valid")[: F.size] for _ in range(2))
    return sd * (re + 1j * im) / np.sqrt(np.sum(k**2))


@pytest.mark.parametrize("seed", range(5))
def test_noise_alone_is_no_misfit(seed: int) -> None:
    r = _noise(np.random.default_rng(seed), 0.05)
    assert systematic_misfit(F, r, np.full(F.size, 3.0), 10) is None


def test_a_smooth_departure_is_found_where_it_is() -> None:
    r = _noise(np.random.default_rng(1), 0.02)
    bump = (F > 40.0) & (F < 55.0)
    r = r + np.where(bump, np.log(10.0) / 20.0 * 1.5, 0.0)              # 1.5 dB over 40-55 Hz
    m = systematic_misfit(F, r, np.full(F.size, 3.0), 10)
    assert m is not None
    assert 39.0 <= m["f_low_hz"] <= 42.0
    assert 53.0 <= m["f_high_hz"] <= 56.0
    assert m["rms_db"] == pytest.approx(1.5, rel=0.1)
    assert m["ratio"] > 4.0
    text = misfit_text("G6_RST", m)
    assert text.startswith("G6_RST: the model does not explain the data between 39.7 and 55.3 Hz (residuals 1.5 dB")


def test_a_phase_departure_counts_too_and_a_tiny_one_does_not() -> None:
    r = _noise(np.random.default_rng(2), 0.002)
    band = (F > 20.0) & (F < 30.0)
    assert systematic_misfit(F, r + 1j * np.where(band, np.radians(5.0), 0.0), np.full(F.size, 20.0), 10)
    # 0.2 dB: many standard deviations of this quiet noise, but below the 0.5 dB that matters
    assert systematic_misfit(F, r + np.where(band, np.log(10.0) / 20.0 * 0.2, 0.0), np.full(F.size, 20.0), 10) is None


def test_too_few_bins_say_nothing() -> None:
    f = F[: 2 * MISFIT_BINS - 1]
    assert systematic_misfit(f, np.full(f.size, 1.0 + 0j), np.ones(f.size), 10) is None


@pytest.mark.slow
def test_a_drive_lag_the_fit_does_not_know_is_found(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A campaign run through a 3 ms torque lag, fitted as if the drive were Eq. 6's: the RST chirp's fit
    is found to leave a systematic misfit; the fit stage says so, and the report's summary."""
    from pipeline.cli import main

    (tmp_path / "lag.toml").write_text("torque_lag_s = 0.003\n")
    raw = tmp_path / "raw" / "lag"
    assert main(["synth", str(raw), "--duration", "20", "--drive", str(tmp_path / "lag.toml")]) == 0
    bench = (raw / "bench.toml").read_text()
    (raw / "bench.toml").write_text(bench[: bench.index("[drive]")])   # the lab does not know its drive
    processed = tmp_path / "processed"
    assert main(["ingest", str(raw), "--processed", str(processed)]) == 0
    assert main(["frf", str(processed / "lag")]) == 0
    capsys.readouterr()
    main(["fit", str(processed / "lag"), "--starts", "4"])
    err = capsys.readouterr().err
    assert any(ln.startswith("warning rst_chirp: G6_RST: the model does not explain the data") for ln in
               err.splitlines()), err
    # the report's summary lists it among what to look at, and its fit table gives the band
    assert main(["report", str(processed / "lag"), "--out", str(tmp_path / "report")]) == 0
    page = (tmp_path / "report" / "index.html").read_text()
    found = page.find("G6_RST: the model does not explain the data between")
    assert 0 < found < page.index('id="identification"')          # in the summary's findings
    assert "note(s) on what sets" not in page          # no validation ran, so there are no notes to count
