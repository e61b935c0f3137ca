"""``benchcal plan``: a bench parameter file and the lab's gear pairs -> a test plan (``plan.toml``).

The method is :mod:`pipeline.identify.plan` (the Fisher information of the fit's weighted residuals over
each candidate's predicted valid band, chosen greedily); ``docs/plan.md`` states it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import ParameterError
from pipeline.identify.plan import PLAN_KINDS, Candidate, NoiseModel, Plan, choose, plan_document
from pipeline.io.config import load_drive, load_params
from pipeline.io.planfile import save_plan
from pipeline.model.drive import IDEAL
from pipeline.model.params import Gains, GearPair
from pipeline.signals.disturbance import ProcessNoise
from pipeline.signals.sensors import BENCH_SENSORS
from pipeline.stages.base import Progress

#: Every gear pair of the bench: DCT 1-6 x MT 1-6.
ALL_PAIRS = tuple(GearPair(a, b) for a in range(1, 7) for b in range(1, 7))


def parse_pairs(text: str) -> list[GearPair]:
    """``all`` or a comma list such as ``3:4,5:5`` (DCT:MT gears)."""
    if text.strip().lower() == "all":
        return list(ALL_PAIRS)
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            g1, g2 = (int(x) for x in part.split(":"))
            pair = GearPair(g1, g2)
        except (ValueError, ParameterError):
            msg = f"--pairs: expected 'all' or gear pairs such as 3:4,5:5 (gears 1-6), got {part!r}"
            raise ParameterError(msg) from None
        out.append(pair)
    if not out:
        msg = "--pairs: no gear pair given"
        raise ParameterError(msg)
    return list(dict.fromkeys(out))


def parse_noise(items: list[str]) -> dict[str, float]:
    """``T1=0.05`` (a torque meter's noise [N m rms]) or ``w6=2048`` (an encoder's pulses per revolution)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            msg = f"--noise: expected SIGNAL=VALUE such as T1=0.05 or w6=2048, got {item!r}"
            raise ParameterError(msg)
    return out


@dataclass(frozen=True)
class PlanResult:
    """The plan, its document and the file written."""

    path: Path
    plan: Plan
    document: dict[str, Any]


def plan_campaign(out: Path, *, params_file: Path | None = None, pairs: list[GearPair], kinds: list[str],
                  budget_s: float, duration_s: float = 60.0, max_pairs: int | None = None,
                  noise: dict[str, float] | None = None, gains: Gains | None = None,
                  progress: Progress | None = None, drive_file: Path | None = None,
                  process: ProcessNoise | None = None) -> PlanResult:
    """Plan a campaign over ``pairs`` x ``kinds`` within ``budget_s`` and write it to ``out``.

    The closed-loop tests run through the drive of ``drive_file``, else the parameter file's ``[drive]``,
    else the ideal drive of Eq. 6 (:mod:`pipeline.model.drive`).  ``process``: the motors' unmeasured
    torques the prediction allows for (default those ``synth`` simulates); the plan file keeps them as its
    ``[process]``.
    """
    bad = [k for k in kinds if k not in PLAN_KINDS]
    if bad or not kinds:
        msg = f"--kinds: expected some of {', '.join(PLAN_KINDS)}, got {', '.join(bad) or 'none'}"
        raise ParameterError(msg)
    if max_pairs is not None and max_pairs < 1:
        msg = f"--max-pairs: expected at least 1, got {max_pairs}"
        raise ParameterError(msg)
    params = load_params(params_file)
    drive = load_drive(drive_file, params_file)
    model = NoiseModel(BENCH_SENSORS.with_noise(**(noise or {})), process=process or ProcessNoise())
    cands = [Candidate(k, g, duration_s, gains=gains if k != "ol_chirp" else None,
                       drive=drive if k != "ol_chirp" else IDEAL)
             for g in pairs for k in kinds]
    plan = choose(params, cands, budget_s, noise=model, max_pairs=max_pairs, progress=progress)
    settings = {"params": str(params_file) if params_file else "Table 1", "pairs": [f"{g.g1}:{g.g2}" for g in pairs],
                "kinds": list(kinds), "max_pairs": max_pairs or len(pairs), "test_duration_s": duration_s,
                "drive": drive.describe()}
    doc = plan_document(params, plan, settings)
    return PlanResult(save_plan(out, doc), plan, doc)
