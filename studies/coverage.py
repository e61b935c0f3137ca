"""Coverage of the damping fit's 95 % intervals over seeded synthetic campaigns (#21, #37).

Each campaign draws its own truth and bench: every damping coefficient of Table 1 scaled by a factor
log-uniform in [0.3, 3] (Table 1's zeros stay zero, and are never identifiable), an open-loop gear pair and a
closed-loop one out of the 36, a noise class (seed mod 3: the sensors' noise 1, 2 or 3 times the bench's,
each within +-10 %: torque noise times it, encoder lines divided by it), the motors' unmeasured torque ripple
uniform in [0, 0.5] N m rms with a broadband part half of it (process noise,
:mod:`pipeline.signals.disturbance`), a log format (MCAP, HDF5, CSV, TDMS in turn) and a DAQ rate (10 or
20 kHz).  It runs the three chirps of the paper's programme (``ol_chirp`` on the open-loop pair,
``rst_chirp`` and ``dr_chirp`` on the closed-loop one, the default bands and amplitudes) for ``duration``
seconds each, and goes through the tool as a lab would: ``synth`` (the campaign as plan.toml would describe
it), ``ingest``, ``frf`` and ``fit`` with their defaults.  The campaign declares Table 1 (the simulation's
truth is not in it), so the fit starts from Table 1.

For every coefficient the fit calls identifiable, the study records whether its 95 % interval holds the
truth.  ``python -m studies.coverage --campaigns 24`` prints the coverage table that ``docs/plan.md`` shows
(about 15 s a campaign here); ``tests/test_coverage.py`` holds a smaller version.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.identify.fit import precise
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import params_to_toml
from pipeline.model.params import DAMPING_KEYS, TABLE1, BenchParameters, GearPair
from pipeline.signals.frfest import FrfSettings
from pipeline.signals.sensors import BENCH_SENSORS
from pipeline.stages import fit, frf, ingest
from pipeline.stages.synth import synth_campaign
from pipeline.synth import DEFAULT_CHIRPS, chirp_test, spec_entry


@dataclass(frozen=True)
class Campaign:
    """One seeded campaign of the study: its truth, gear pairs, noise, format and rate."""

    seed: int
    truth: BenchParameters
    open_pair: GearPair
    closed_pair: GearPair
    noise_scale: float
    duration_s: float
    noise_class: int = 1
    ripple_nm: float = 0.0
    fmt: str = "mcap"
    rate_hz: float = 10_000.0

    def plan(self) -> dict:
        """The campaign as a plan document (``benchcal synth --plan``): its tests, sensors' and process noise."""
        tests = []
        for kind in DEFAULT_CHIRPS:
            f0, f1, amplitude = DEFAULT_CHIRPS[kind]
            pair = self.open_pair if kind == "ol_chirp" else self.closed_pair
            spec = chirp_test(self.truth, kind, kind, pair, self.duration_s, f0=f0, f1=f1, amplitude=amplitude)
            tests.append(spec_entry(spec) | {"file": f"{kind}.mcap"})
        s, b = self.noise_scale, BENCH_SENSORS
        noise = {"T1": b.t1.noise_rms * s, "T6": b.t6.noise_rms * s, "w1": max(1, round(b.em1.ppr / s)),
                 "w3": max(1, round(b.ed.ppr / s)), "w6": max(1, round(b.em2.ppr / s))}
        process = {"ripple_nm": self.ripple_nm, "broadband_nm": 0.5 * self.ripple_nm}
        return {"tests": tests, "noise": noise | {"daq_rate_hz": self.rate_hz}, "process": process}


#: The formats the campaigns are written in, in turn (seed mod 4), and the DAQ rates (seed mod 2).
FORMATS = ("mcap", "hdf5", "csv", "tdms")
RATES_HZ = (10_000.0, 20_000.0)


def draw(seed: int, duration_s: float) -> Campaign:
    """The campaign of ``seed``: its damping, gear pairs, noise, format and rate, drawn from ``seed`` alone."""
    rng = np.random.default_rng(seed)
    factors = np.exp(rng.uniform(np.log(0.3), np.log(3.0), len(DAMPING_KEYS)))
    truth = TABLE1.with_values(**{k: getattr(TABLE1, k) * f for k, f in zip(DAMPING_KEYS, factors, strict=True)})
    pairs = [GearPair(int(a), int(b)) for a, b in rng.integers(1, 7, size=(2, 2))]
    noise_class = seed % 3 + 1
    return Campaign(seed, truth, pairs[0], pairs[1], noise_class * float(rng.uniform(0.9, 1.1)), duration_s,
                    noise_class=noise_class, ripple_nm=round(float(rng.uniform(0.0, 0.5)), 3),
                    fmt=FORMATS[seed % len(FORMATS)], rate_hz=RATES_HZ[seed % len(RATES_HZ)])


def run_campaign(c: Campaign, root: Path, n_starts: int = 12) -> list[dict]:
    """Simulate, ingest, estimate and fit one campaign; a row per identifiable coefficient."""
    bench = root / f"bench_{c.seed}.toml"
    bench.write_text(params_to_toml(c.truth))
    raw = root / "raw" / f"c{c.seed}"
    synth_campaign(raw, params_file=bench, seed=c.seed, plan=c.plan(), plan_name=f"campaign {c.seed}", fmt=c.fmt,
                   rate=c.rate_hz)
    (raw / "bench.toml").write_text(params_to_toml(TABLE1))   # the lab does not know the truth: Table 1
    ingested = ingest.run(CampaignStore.at(raw, root / "processed"))
    if ingested.failed:
        msg = f"campaign {c.seed}: ingest failed: {ingested.note}"
        raise RuntimeError(msg)
    store = CampaignStore.of_processed(root / "processed" / f"c{c.seed}", None)
    frf.run(store, frf.FrfStageSettings(FrfSettings(), None))
    res = fit.run(store, fit.FitSettings(n_starts=n_starts)).value.result
    rows = []
    for i, k in enumerate(res.free):
        if not res.identifiable[i]:
            continue
        true = float(getattr(c.truth, k))
        rows.append({"seed": c.seed, "parameter": k, "truth": true, "value": float(res.values[i]),
                     "z": float(np.log(res.values[i] / true) / res.log_sigma[i]),
                     "ci_low": float(res.ci_low[i]), "ci_high": float(res.ci_high[i]),
                     "covered": bool(res.ci_low[i] <= true <= res.ci_high[i]),
                     "pairs": f"{c.open_pair.g1}:{c.open_pair.g2} / {c.closed_pair.g1}:{c.closed_pair.g2}",
                     "noise_scale": c.noise_scale, "noise_class": c.noise_class, "ripple_nm": c.ripple_nm,
                     "format": c.fmt, "rate_hz": c.rate_hz})
    return rows


def study(seeds: list[int], duration_s: float = 20.0, n_starts: int = 12,
          progress: Callable[[str], None] | None = None) -> list[dict]:
    """The rows of :func:`run_campaign` over the campaigns of ``seeds``, in a temporary folder."""
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="benchcal-coverage-") as tmp:
        for seed in seeds:
            try:
                got = run_campaign(draw(seed, duration_s), Path(tmp), n_starts)
            except RuntimeError as e:               # a campaign the tool refuses: said, and the others go on
                if progress:
                    progress(str(e))
                continue
            rows += got
            if progress:
                progress(f"campaign {seed}: {sum(r['covered'] for r in got)} of {len(got)} intervals cover the truth")
    return rows


def table(rows: list[dict]) -> str:
    """The coverage per coefficient and overall, as markdown.

    With the median relative width of the intervals, the RMS of each estimate's error in its own standard
    deviations (about 1 where the intervals are honest), and the worst miss in half-widths of its interval.
    """
    out = ["| coefficient | identified in | covered | coverage | median 95 % width | RMS error / sigma | worst miss |",
           "|---|---|---|---|---|---|---|"]
    for k in [*DAMPING_KEYS, None]:
        sel = [r for r in rows if k is None or r["parameter"] == k]
        if not sel:
            continue
        hits = sum(r["covered"] for r in sel)
        width = np.median([(r["ci_high"] - r["ci_low"]) / r["truth"] for r in sel])
        miss = [abs(np.log(r["value"] / r["truth"])) / abs(np.log(r["ci_high" if r["value"] < r["truth"] else "ci_low"]
                                                                    / r["value"])) for r in sel if not r["covered"]]
        worst = f"{max(miss):.2f} × half-width" if miss else "–"  # noqa: RUF001 - an en dash for "none"
        name = "**all**" if k is None else k
        rms_z = float(np.sqrt(np.mean([r["z"] ** 2 for r in sel])))
        out.append(f"| {name} | {len(sel)} | {hits} | {100 * hits / len(sel):.0f} % | {100 * width:.2g} % "
                   f"| {rms_z:.2f} | {worst} |")
    return "\n".join(out)


def class_table(rows: list[dict]) -> str:
    """Coverage and accuracy per noise class, as markdown: the issue's targets are 90 % and 97 % in each."""
    out = ["| noise class | campaigns | ripple [N m rms] | identifiable | covered | within 10 % | RMS error / sigma "
           "| identified to 10 % | of those within 10 % | within 3 % |", "|---|---|---|---|---|---|---|---|---|---|"]
    for k in sorted({r["noise_class"] for r in rows}):
        sel = [r for r in rows if r["noise_class"] == k]
        seeds = sorted({r["seed"] for r in sel})
        ripple = [r["ripple_nm"] for r in sel]
        err = np.array([abs(r["value"] / r["truth"] - 1.0) for r in sel])
        v, lo, hi = (np.array([r[c] for r in sel]) for c in ("value", "ci_low", "ci_high"))
        near = precise(v, lo, hi, np.ones(len(sel), bool))
        hits = sum(r["covered"] for r in sel)
        rms_z = float(np.sqrt(np.mean([r["z"] ** 2 for r in sel])))
        share = (f"{100 * np.mean(err[near] <= 0.10):.0f} % | {100 * np.mean(err[near] <= 0.03):.0f} %"
                 if near.any() else "– | –")  # noqa: RUF001 - an en dash for "none"
        out.append(f"| {k}x sensors | {len(seeds)} | {min(ripple):.2f}-{max(ripple):.2f} | {len(sel)} "
                   f"| {hits} ({100 * hits / len(sel):.0f} %) | {100 * np.mean(err <= 0.10):.0f} % | {rms_z:.2f} "
                   f"| {int(near.sum())} | {share} |")
    return "\n".join(out)


def tables(rows: list[dict]) -> str:
    """The per-class table, then one per-coefficient table per noise class and the overall one."""
    parts = [class_table(rows)]
    for k in sorted({r["noise_class"] for r in rows}):
        parts.append(f"Noise class {k}x:\n\n" + table([r for r in rows if r["noise_class"] == k]))
    parts.append("All classes:\n\n" + table(rows))
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    """Run the study and print its table (progress on stderr)."""
    ap = argparse.ArgumentParser(prog="python -m studies.coverage", description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--campaigns", type=int, default=24, help="number of seeded campaigns (seeds 1..N)")
    ap.add_argument("--duration", type=float, default=20.0, help="each chirp's duration [s]")
    ap.add_argument("--starts", type=int, default=12, help="the fit's random starts")
    ap.add_argument("--rows", type=Path, help="also write every row (one per identified coefficient) as JSON here")
    a = ap.parse_args(argv)
    rows = study(list(range(1, a.campaigns + 1)), a.duration, a.starts, progress=lambda m: print(m, file=sys.stderr))
    if a.rows is not None:
        a.rows.write_text(json.dumps(rows, indent=1))
    print(tables(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
