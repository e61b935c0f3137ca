"""Stage ``steps``: step metrics of the step tests -> ``processed/NAME/steps.json``."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.atomic import write_text_atomic
from pipeline.io.store import read_test_record
from pipeline.io.tables import to_json
from pipeline.signals.conditioning import TestRecord
from pipeline.signals.stepinfo import disturbance_info, stepinfo
from pipeline.stages.common import StageResult, find_excitation

STEP_KINDS = ("rst_step", "step_disturbance")


def step_metrics(rec: TestRecord, *, settling_band: float = 0.02) -> dict[str, Any]:
    """Step metrics of θ̇6 (and every other mapped speed) for one step test."""
    ref = find_excitation(rec.entry, "w_ref", "step")
    if ref is None:
        msg = f"test {rec.test_id!r}: no step excitation of 'w_ref' in the manifest entry"
        raise ConfigError(msg)
    t = rec.time()
    t_ref = float(ref["t_step_s"])
    dist = find_excitation(rec.entry, "T1", "step") if rec.kind == "step_disturbance" else None
    t_end = float(dist["t_step_s"]) if dist else math.inf
    window = t < t_end
    target = float(ref["initial"]) + float(ref["height"])
    out: dict[str, Any] = {"test_id": rec.test_id, "kind": rec.kind, "t_step_s": t_ref, "signals": {}}
    for name in ("w6", "w1", "w3", "w6_drive"):
        if name not in rec.signals:
            continue
        y = rec.signals[name].values
        info = stepinfo(t[window] - t_ref, y[window], settling_band=settling_band,
                        target=target if name in ("w6", "w6_drive") else None)
        out["signals"][name] = asdict(info)
    if dist:
        band = settling_band * abs(float(ref["height"]))
        y = rec.signals["w6"].values
        out["disturbance"] = {"t_step_s": float(dist["t_step_s"]), "height": float(dist["height"]),
                              **asdict(disturbance_info(t - float(dist["t_step_s"]), y, band=band))}
    return out


def steps_campaign(processed: Path, *, settling_band: float = 0.02) -> tuple[StageResult, Path | None]:
    """Metrics of every step test of an ingested campaign, written to ``steps.json``."""
    processed = Path(processed)
    res = StageResult()
    results = {}
    for path in sorted((processed / "tests").glob("*.h5")):
        try:
            rec = read_test_record(path)
            if rec.kind not in STEP_KINDS:
                res.skipped.append(rec.test_id)
                continue
            results[rec.test_id] = step_metrics(rec, settling_band=settling_band)
        except BenchcalError as err:
            res.failed[path.stem] = str(err)
    if not results:
        return res, None
    out = write_text_atomic(processed / "steps.json", to_json({"settling_band": settling_band, "tests": results}))
    for tid in results:
        res.written[tid] = out
    return res, out
