"""Stage ``fit``: ``processed/NAME/frf`` -> ``processed/NAME/model/identified.toml`` and ``fit.h5``."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.errors import ConfigError
from pipeline.identify.fit import FitData, FitResult, bootstrap, fit_damping, model_of
from pipeline.io.atomic import write_text_atomic
from pipeline.io.config import params_to_toml
from pipeline.io.results import read_h5_attrs, write_arrays_h5
from pipeline.io.store import read_test_entry, read_test_record
from pipeline.model.params import DAMPING_KEYS, BenchParameters, GearPair, entry_gains
from pipeline.stages.frf import (
    MeasurementChain,
    campaign_params,
    estimator_bias,
    read_frf,
)


def load_fit_data(processed: Path, tests: list[str] | None = None) -> list[FitData]:
    """Every FRF of the campaign's chirp tests (or of ``tests``), restricted to its valid bins."""
    processed = Path(processed)
    files = sorted((processed / "frf").glob("*.h5"))
    if tests:
        missing = set(tests) - {f.stem for f in files}
        if missing:
            msg = f"{processed}: no FRF for test {sorted(missing)[0]!r} (run 'benchcal frf' first)"
            raise ConfigError(msg)
        files = [f for f in files if f.stem in tests]
    if not files:
        msg = f"{processed}: no FRFs (run 'benchcal frf' first)"
        raise ConfigError(msg)
    chain_of = MeasurementChain.of_campaign(processed)
    out = []
    for f in files:
        entry = read_test_entry(processed / "tests" / f"{f.stem}.h5")
        gains = entry_gains(entry)
        settings = json.loads(read_h5_attrs(f).get("settings_json", "{}"))
        reach = 2 * int(settings["lpm"]["half_width"]) + 1 if settings.get("estimator") == "lpm" else 10
        for name, x in read_frf(f).items():
            lo, hi = x["band"]
            sel = x["valid"] & (x["freq"] >= lo) & (x["freq"] <= hi)
            fr = x["freq"][sel]
            chain = chain_of.response(fr, x["input"], x["output"])
            out.append(FitData(test_id=f.stem, name=name, gears=GearPair(entry["g1"], entry["g2"]), gains=gains,
                               freq=fr, H=x["H"][sel], coherence=x["coherence"][sel], chain=chain,
                               correlated_bins=reach))
    return out


def with_estimator_bias(processed: Path, data: list[FitData], params: BenchParameters) -> tuple[list[FitData], list[np.ndarray]]:
    """The fit data with each model seen through the FRF estimator too (:func:`estimator_bias` at
    ``params``): the chain of every FRF times the estimator's own bias on its bins."""
    hold = MeasurementChain.of_campaign(processed).hold_hz
    cache: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    out, factors = [], []
    for d in data:
        if d.test_id not in cache:
            attrs = read_h5_attrs(processed / "frf" / f"{d.test_id}.h5")
            rec = read_test_record(processed / "tests" / f"{d.test_id}.h5")
            cache[d.test_id] = estimator_bias(rec, params, json.loads(attrs["settings_json"]), hold)
        freq, b = cache[d.test_id][d.name]
        k = np.clip(np.searchsorted(freq, d.freq), 0, freq.size - 1)
        if not np.allclose(freq[k], d.freq, rtol=1e-12, atol=0.0):
            msg = f"test {d.test_id!r}: the FRF's bins are not those of its settings (rerun 'benchcal frf')"
            raise ConfigError(msg)
        factors.append(b[k])
        out.append(replace(d, chain=d.chain * b[k]))
    return out, factors


def fit_stage(processed: Path, *, free: tuple[str, ...] = DAMPING_KEYS, tests: list[str] | None = None,
              n_starts: int = 12, seed: int = 0, n_bootstrap: int = 0, correct_estimator: bool = True
              ) -> tuple[FitResult, Path, np.ndarray | None]:
    """Fit the campaign and write ``model/identified.toml`` and ``model/fit.h5`` (with the bootstrap
    resamples when ``n_bootstrap`` > 0).

    With ``correct_estimator`` (the default) the first fit's optimum is used to simulate every chirp test
    and estimate its FRFs the way the measured ones were (:func:`estimator_bias`); the fit is then
    repeated from that optimum with each model seen through the estimator as well, as the paper fits
    simulated against experimental FRFs.  This removes the Welch bias at lightly damped modes.
    """
    processed = Path(processed)
    data = load_fit_data(processed, tests)
    base = campaign_params(processed)
    res = fit_damping(data, base, free, n_starts=n_starts, seed=seed, profile=not correct_estimator)
    factors: list[np.ndarray] = []
    if correct_estimator:
        data, factors = with_estimator_bias(processed, data, res.params)
        first = res
        res = fit_damping(data, base, free, start=dict(zip(res.free, map(float, res.values), strict=True)),
                          n_starts=1, seed=seed)
        res = replace(res, n_evaluations=res.n_evaluations + first.n_evaluations, starts=first.starts + res.starts)
    boot = bootstrap(data, res, n_bootstrap, seed=seed) if n_bootstrap else None
    out = processed / "model"
    toml = write_text_atomic(out / "identified.toml", params_to_toml(res.params))
    arrays: dict[str, np.ndarray] = {"values": res.values, "ci_low": res.ci_low, "ci_high": res.ci_high,
                                     "correlation": res.correlation, "identifiable": res.identifiable,
                                     "sensitivity": res.sensitivity, "profile": res.profile}
    if boot is not None:
        arrays["bootstrap"] = boot
    for i, d in enumerate(data):
        arrays[f"frf/{d.test_id}/{d.name}/freq"] = d.freq
        arrays[f"frf/{d.test_id}/{d.name}/measured"] = d.H
        arrays[f"frf/{d.test_id}/{d.name}/fitted"] = model_of(res.params, d)
        if factors:
            arrays[f"frf/{d.test_id}/{d.name}/estimator_bias"] = factors[i]
    write_arrays_h5(out / "fit.h5", arrays, {"free": ", ".join(res.free), "cost": res.cost,
                                            "n_residuals": res.n_residuals, "n_evaluations": res.n_evaluations,
                                            "per_frf_json": json.dumps(res.per_frf),
                                            "starts_json": json.dumps(res.starts),
                                            "estimator_bias": "corrected at the first fit's optimum"
                                            if correct_estimator else "not corrected"})
    return res, toml, boot
