"""What sets each edge of a validity band: said as the real cause, and the figure shades what the table states."""

from __future__ import annotations

import numpy as np

from pipeline.signals.spectral import band_reasons, validity_band


def test_each_edge_names_its_cause() -> None:
    freq = np.arange(0.0, 101.0, 0.5)                          # 0.5 Hz bins
    coh = np.full(freq.size, 0.99)
    coh[freq > 60.0] = 0.5                                     # the coherence falls above 60 Hz
    # an excitation from 5 Hz: the band starts there, and the coherence ends it
    _, lo, hi = validity_band(freq, coh, 0.9, 5.0, 90.0)
    assert (lo, hi) == (5.0, 60.0)
    low, high = band_reasons(freq, coh, 0.9, (lo, hi), 5.0, 90.0)
    assert low == "the excitation's band (from 5 Hz)"
    assert high == "the coherence, below 0.9 (0.5 at 60.5 Hz)"
    # no excitation limit: the lowest bins are too far apart to join (0.5 -> 1 -> ... 3.5 -> 4 Hz)
    _, lo, hi = validity_band(freq, coh, 0.9)
    low, _ = band_reasons(freq, coh, 0.9, (lo, hi))
    assert lo == 3.5                                           # 4/3.5 < 1.15 < 3.5/3
    assert low == "the frequency resolution (the next bin, 3 Hz, is more than 1.15 times below 3.5 Hz)"
    # the excitation's top and the last bin
    full = np.full(freq.size, 0.99)
    _, lo, hi = validity_band(freq, full, 0.9, 5.0, 80.0)
    assert band_reasons(freq, full, 0.9, (lo, hi), 5.0, 80.0)[1] == "the excitation's band (to 80 Hz)"
    _, lo, hi = validity_band(freq, full, 0.9, 5.0)
    assert band_reasons(freq, full, 0.9, (lo, hi), 5.0)[1] == "the highest bin of the estimate"
    assert band_reasons(freq, full, 0.9, (float("nan"), float("nan"))) == ("no valid bin", "no valid bin")


def test_the_figure_shades_only_the_valid_bins_inside_the_stated_band() -> None:
    from pipeline.report.figures import bode_figure

    f = np.geomspace(0.1, 100.0, 400)
    H = 1.0 / (1.0 + 1j * f / 2.0)
    valid = (f > 0.5) & (f < 40.0) | (f > 60.0)               # a second valid group outside the band
    fig = bode_figure(f, H, H, np.where(valid, 0.99, 0.1), valid, (0.5, 40.0), 0.9, "G6_DR", "(rad/s)/(N m)")
    (runs,) = [c for c in fig.axes[0].collections if c.get_gid() == "valid-runs"]
    spans = [(float(p.vertices[:, 0].min()), float(p.vertices[:, 0].max())) for p in runs.get_paths()]
    assert len(spans) == 1
    assert spans[0][0] >= 0.5
    assert spans[0][1] <= 40.0


def test_the_edges_exactly() -> None:
    """Each branch at its boundary: a grid's lowest bin, a grid that does not start at 0 Hz, a bin exactly at
    the excitation's edge or at the threshold, a gap at the top, a band half undefined."""
    nan = float("nan")
    assert band_reasons(np.array([0.0, 0.5, 1.0]), np.ones(3), 0.9, (nan, 1.0)) == ("no valid bin", "no valid bin")
    assert band_reasons(np.array([0.0, 0.5]), np.ones(2), 0.9, (0.5, 0.5)) == (
        "the lowest bin (the frequency resolution, 0.5 Hz)", "the highest bin of the estimate")
    assert band_reasons(np.array([2.0, 2.5]), np.ones(2), 0.9, (2.0, 2.5))[0] == (
        "the lowest bin (the frequency resolution, 0.5 Hz)")
    assert band_reasons(np.array([2.0]), np.ones(1), 0.9, (2.0, 2.0))[0] == (
        "the lowest bin (the frequency resolution, nan Hz)")
    # a grid from 1 Hz: the bin below the band is a real bin, whose coherence is low
    f = np.arange(1.0, 50.0)
    coh = np.ones(f.size)
    coh[0] = 0.5
    assert band_reasons(f, coh, 0.9, (2.0, 49.0))[0] == "the coherence, below 0.9 (0.5 at 1 Hz)"
    # a bin below 1 Hz but above 0: still a bin
    f = np.arange(0.0, 10.0, 0.5)
    coh = np.ones(f.size)
    coh[1] = 0.5
    assert band_reasons(f, coh, 0.9, (1.0, 9.5))[0] == "the coherence, below 0.9 (0.5 at 0.5 Hz)"
    # the excitation's edge exactly on the bin below (high) the band: the coherence decides, not the edge
    coh = np.ones(f.size)
    coh[[3, 16]] = 0.5
    assert band_reasons(f, coh, 0.9, (2.0, 7.5), 1.5, 8.0) == (
        "the coherence, below 0.9 (0.5 at 1.5 Hz)", "the coherence, below 0.9 (0.5 at 8 Hz)")
    # a bin exactly at the threshold is valid: what parts it from the band is the resolution
    f = np.arange(0.0, 30.0, 1.0)
    coh = np.ones(f.size)
    coh[6] = 0.9
    assert band_reasons(f, coh, 0.9, (7.0, 29.0))[0] == (
        "the frequency resolution (the next bin, 6 Hz, is more than 1.15 times below 7 Hz)")
    # a gap at the top: the band's last bin is too far from the next
    f = np.array([8.0, 8.5, 9.0, 9.5, 10.0, 10.5, 11.0, 20.0])
    _, lo, hi = validity_band(f, np.ones(f.size), 0.9)
    assert hi == 11.0
    assert band_reasons(f, np.ones(f.size), 0.9, (lo, hi))[1] == (
        "the frequency resolution (the next bin, 20 Hz, is more than 1.15 times above 11 Hz)")
