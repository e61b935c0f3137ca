"""Stages ``modal``, ``sensitivity``, ``tune`` and ``reproduce``: the model analyses and the calibration."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io.atomic import write_text_atomic
from pipeline.io.config import load_params, load_requirements, read_toml
from pipeline.io.results import save_figure, write_arrays_h5, write_csv_rows, write_json
from pipeline.model.frf import make_plant
from pipeline.model.modal import MODE_COLUMNS
from pipeline.model.params import Gains, GearPair, all_forward_pairs
from pipeline.model.requirements import METRICS, requirement_metrics
from pipeline.report import figures
from pipeline.tune.analysis import FAMILY_VALUES, default_sweep, modal_table, sensitivity_family
from pipeline.tune.grid import GAIN_NAMES, TuneResult, grid_from_mapping, tune
from pipeline.tune.parallel import dask_evaluator, process_evaluator
from pipeline.tune.timecheck import delayed_step_check

MODAL_COLUMNS = ["g1", "g2", "loop", *MODE_COLUMNS, "paired_open_mode", "mac"]


def parse_gears(text: str | None) -> list[GearPair]:
    """``all`` (36 forward pairs), a comma list of ``g1:g2``, or None (the default sweeps)."""
    if text is None:
        return default_sweep()
    if text.strip().lower() == "all":
        return list(all_forward_pairs())
    return [GearPair.parse(p.strip()) for p in text.split(",") if p.strip()]


def tune_stage(*, params_file: Path | None, requirements_file: Path | None, grid_file: Path | None,
               gears: str | None, mode: str, dask: str | None, workers: int | None, out: Path | None
               ) -> tuple[TuneResult, dict[str, Any]]:
    """Run the calibration and its time-domain checks; write ``tuning.json`` (+ map) to ``out``."""
    params = load_params(params_file)
    req = load_requirements(requirements_file)
    grid = grid_from_mapping(read_toml(grid_file), source=str(grid_file)) if grid_file else None
    pairs = parse_gears(gears) if gears else ([GearPair(5, 5)] if mode == "single" else list(all_forward_pairs()))
    ev = dask_evaluator(dask) if dask else process_evaluator(workers)
    res = tune(params, pairs, mode=mode, requirements=req, grid=grid, evaluator=ev)
    checks = {}
    for label, g in res.gains.items():
        # the robust set is checked on 5th/5th (the paper's case) when it is among the pairs
        gp = GearPair.parse(label) if label != "robust" else (GearPair(5, 5) if GearPair(5, 5) in pairs else pairs[0])
        tc = delayed_step_check(params, gp, Gains(*g))
        checks[label] = {"gears": str(gp), **tc.as_dict()}
    doc = {"mode": mode, "pairs": [str(p) for p in pairs], "feasible": res.feasible, "binding": res.binding,
           "notes": res.notes, "gains": {k: dict(zip(GAIN_NAMES, map(float, v), strict=True)) for k, v in res.gains.items()},
           "metrics": res.metrics, "margins_rel": res.margins, "worst_margin": res.worst_margin,
           "requirements": asdict(req), "grid": {k: asdict(a) for k, a in res.grid.items()},
           "evaluations": res.n_evaluated, "time_domain_check": checks}
    if out is not None:
        write_json(out / "tuning.json", doc)
        # the feasible region, for maps: every grid set and its worst relative margin over the pairs
        write_arrays_h5(out / "tuning_grid.h5", {"gains": res.grid_sets, "worst_margin": res.grid_worst},
                        {"columns": "kp, ki, kd, tf", "pairs": ", ".join(str(p) for p in pairs), "mode": mode})
        first = next(iter(res.gains.values()))
        save_figure(figures.tuning_map_figure(res.grid_sets, res.grid_worst, first,
                                              f"{mode}: worst margin over {len(pairs)} gear pair(s)"),
                    out / "tuning_map.svg")
    return res, doc


def modal_stage(*, params_file: Path | None, gears: str | None, gains: Gains, out: Path | None) -> list[dict]:
    """Modal tables of the chosen pairs; with ``out``, a CSV and the sweep figures."""
    rows = modal_table(load_params(params_file), parse_gears(gears), gains)
    if out is not None:
        write_csv_rows(out / "modal.csv", rows, MODAL_COLUMNS)
        if gears is None:
            for loop in ("open", "closed"):
                for sweep, fixed in (("g2", "g1"), ("g1", "g2")):
                    save_figure(figures.modal_sweep_figure(rows, sweep, fixed, loop),
                                out / f"modal_{loop}_{sweep}_sweep.svg")
    return rows


def sensitivity_stage(*, params_file: Path | None, out: Path) -> dict[str, dict[str, list[float]]]:
    """Families of Fig. 18-23 with their metrics: figures, ``sensitivity.json`` and the curves
    (``sensitivity.h5``: ``<parameter>/{freq, values, G6_RST, G4_RST, G6_DR, G4_DR}``) in ``out``."""
    params = load_params(params_file)
    doc: dict[str, dict[str, Any]] = {}
    arrays: dict[str, np.ndarray] = {}
    for parameter in FAMILY_VALUES:
        fam = sensitivity_family(params, parameter)
        doc[parameter] = {"values": fam.values, **{k: fam.metrics[k].tolist() for k in METRICS}}
        arrays[f"{parameter}/freq"] = fam.freq
        arrays[f"{parameter}/values"] = np.array([str(v) for v in fam.values], dtype=object)
        arrays.update({f"{parameter}/{name}": c for name, c in fam.curves.items()})
        save_figure(figures.family_figure(fam, f"closed-loop FRFs against {figures.LABELS[parameter]} "
                                               "(others: 5th/5th, Table 3)"), out / f"sensitivity_{parameter}.svg")
    write_json(out / "sensitivity.json", doc)
    write_arrays_h5(out / "sensitivity.h5", arrays, {"benchcal_file": "sensitivity"})
    return doc


#: Quantitative statements of the paper and where they come from.
PAPER: list[dict[str, Any]] = [
    {"quantity": "G6_RST peak with Table 3 gains (5th/5th)", "paper": "<= 1.3 (Table 2, met by Table 3)", "key": "G6_RST_peak", "limit": 1.3},
    {"quantity": "G4_RST peak with Table 3 gains", "paper": "<= 1.5 (Table 2, met by Table 3)", "key": "G4_RST_peak", "limit": 1.5},
    {"quantity": "G6_RST -3 dB bandwidth [Hz]", "paper": ">= 2 (Table 2, met by Table 3)", "key": "G6_RST_bandwidth_hz", "limit": 2.0},
    {"quantity": "G6_DR half-power band width [Hz]", "paper": "<= 4 (Table 2, met by Table 3)", "key": "G6_DR_band_width_hz", "limit": 4.0},
    {"quantity": "G6_DR peak [(rad/s)/(N m)]", "paper": "<= 0.25 (Table 2, met by Table 3)", "key": "G6_DR_peak", "limit": 0.25},
    {"quantity": "reference step: overshoot of theta6' [%]", "paper": 5.6, "key": "step.overshoot_pct"},
    {"quantity": "reference step: rise time of theta6' [s]", "paper": 0.2, "key": "step.rise_time"},
    {"quantity": "reference step: settling time of theta6' [s]", "paper": 0.4, "key": "step.settling_time"},
    {"quantity": "T1 step: deviation of theta6' [% of the speed; here a 20 N m step at 30 rad/s, the paper gives "
                 "neither]", "paper": 16.0, "key": "dist.peak_deviation_pct"},
    {"quantity": "T1 step: rejected after [s]", "paper": 1.0, "key": "dist.recovery_time"},
    {"quantity": "brake-disk mode (closed loop, 5th/5th) [Hz]", "paper": "~60", "key": "mode.brake"},
    {"quantity": "first (low) closed-loop resonance [Hz]", "paper": "~2", "key": "mode.low"},
]


def reproduce_stage(*, params_file: Path | None, out: Path) -> list[dict[str, Any]]:
    """The model's versions of the paper's figures and a table of its numbers beside the paper's."""
    params = load_params(params_file)
    gains = Gains()
    rows = modal_stage(params_file=params_file, gears=None, gains=gains, out=out)
    sensitivity_stage(params_file=params_file, out=out)
    tc = delayed_step_check(params, GearPair(5, 5), gains)
    save_figure(figures.step_figure(tc.t, tc.omega6, tc.omega4_reduced, tc.T6,
                                    "reference step, then a T1 step 2 s later (5th/5th, Table 3)"), out / "fig24_step.svg")
    m = requirement_metrics(make_plant(params, GearPair(5, 5)), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    cl = [r for r in rows if r["loop"] == "closed" and r["g1"] == "5" and r["g2"] == "5" and r["kind"] == "oscillating"]
    values = {k: float(m[k][0]) for k in METRICS}
    values.update({"step." + k: v for k, v in tc.as_dict()["w6"].items()})
    values.update({"dist." + k: v for k, v in tc.as_dict()["w6_disturbance"].items()})
    values["mode.low"] = cl[0]["f_damped_hz"]
    values["mode.brake"] = min(cl, key=lambda r: abs(r["f_damped_hz"] - 60.0))["f_damped_hz"]
    table = []
    for item in PAPER:
        v = values[item["key"]]
        p = item["paper"]
        if isinstance(p, float | int):
            diff = f"{v - p:+.3g}"
            agree = "agrees" if abs(v - p) <= 0.15 * abs(p) else "DISAGREES"
        elif "limit" in item:
            ok = v <= item["limit"] if "<=" in str(p) else v >= item["limit"]
            diff = f"{v - item['limit']:+.3g} vs the limit"
            agree = "agrees" if ok else "DISAGREES: the model misses the limit"
        else:
            ref = float(str(p).strip("~"))
            diff = f"{v - ref:+.3g}"
            agree = "agrees" if abs(v - ref) <= 0.25 * ref else "DISAGREES"
        table.append({"quantity": item["quantity"], "paper": str(p), "model": v, "difference": diff, "verdict": agree})
    write_csv_rows(out / "comparison.csv", table, ["quantity", "paper", "model", "difference", "verdict"])
    lines = ["# The paper's numbers against this model", "",
             "Table 1 parameters, Table 3 gains, 5th/5th; the model is Eq. (1) as written (docs/model.md), "
             "not adjusted to the paper.", "", "| quantity | paper | model | difference | verdict |", "|---|---|---|---|---|"]
    lines += [f"| {r['quantity']} | {r['paper']} | {r['model']:.4g} | {r['difference']} | {r['verdict']} |"
              for r in table]
    write_text_atomic(out / "comparison.md", "\n".join(lines) + "\n")
    return table
