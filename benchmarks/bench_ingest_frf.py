"""FRF stage against scipy's csd/coherence, and MCAP ingest against plain iteration (issue: ingest and FRF)."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.signal
from mcap.reader import make_reader

from benchmarks.common import best_time, check
from pipeline.signals.spectral import WelchSettings, segment_ffts, welch_frf
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import ingest_campaign


def main() -> int:
    """Run; return the number of missed targets."""
    rng = np.random.default_rng(0)
    n, fs, nper = 600_000, 10_000.0, 65536
    u = rng.normal(size=n)
    ys = [scipy.signal.lfilter([1, 0.3 * k], [1, -0.9, 0.2], u) + 0.1 * rng.normal(size=n) for k in range(3)]

    def ours() -> object:
        est = welch_frf(u, ys, fs, nperseg=nper)
        return est.frf("H1"), est.coherence()

    def baseline() -> object:
        out = []
        for y in ys:
            _, Puy = scipy.signal.csd(u, y, fs=fs, nperseg=nper)
            _, Puu = scipy.signal.welch(u, fs=fs, nperseg=nper)
            _, coh = scipy.signal.coherence(u, y, fs=fs, nperseg=nper)
            out.append((Puy / Puu, coh))
        return out

    def floor() -> object:
        return [segment_ffts(x, fs, WelchSettings(), nper) for x in (u, *ys)]

    t_ours, t_base, t_floor = best_time(ours, repeat=3), best_time(baseline, repeat=3), best_time(floor, repeat=3)
    H, C = ours()
    diff = max(max(float(np.max(np.abs(H[i] - b[0]) / np.abs(b[0]).max())),
                   float(np.max(np.abs(C[i] - b[1])))) for i, b in enumerate(baseline()))
    print(f"  1 input x 3 outputs, {n} samples, nperseg {nper}: ours {t_ours * 1e3:.1f} ms, scipy csd+coherence "
          f"{t_base * 1e3:.1f} ms, bare segment FFTs {t_floor * 1e3:.1f} ms")
    missed = check("FRF speed-up vs scipy.signal.csd + coherence per pair", t_base / t_ours, 4.0, unit="x")
    missed += check("max difference vs scipy (FRF / peak, coherence)", diff, 1e-12, higher_is_better=False)
    missed += check("time vs the bare FFT of the same segments (floor)", t_ours / t_floor, 2.5,
                    higher_is_better=False, unit="x")

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw" / "bench"
        synth_campaign(raw, seed=0)
        files = sorted(raw.glob("*.mcap"))
        size = sum(f.stat().st_size for f in files)

        def plain() -> int:
            n_msgs = 0
            for f in files:
                with open(f, "rb") as fh:
                    for _, _, msg in make_reader(fh).iter_messages(log_time_order=False):
                        json.loads(msg.data)
                        n_msgs += 1
            return n_msgs

        n_msgs = plain()
        t_plain = best_time(plain, repeat=2, min_time=0.0)
        t0 = time.perf_counter()
        res = ingest_campaign(raw, Path(tmp) / "processed")
        t_ingest = time.perf_counter() - t0
        assert not res.failed, res.failed
    print(f"  ingest of the default campaign: {size / 1e6:.1f} MB, {n_msgs} messages in {t_ingest:.2f} s "
          f"({size / 1e6 / t_ingest:.1f} MB/s, {n_msgs / t_ingest:.0f} msg/s); plain mcap + json.loads "
          f"{t_plain:.2f} s")
    missed += check("ingest time / plain iteration with json.loads", t_ingest / t_plain, 1.5,
                    higher_is_better=False, unit="x")
    return missed
