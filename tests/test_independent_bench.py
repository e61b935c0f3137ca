"""Campaigns from another generator (:mod:`studies.independent_bench`, #37): its own simulator, noise, logger
layout and clock, described to benchcal by a channel map.  It found that the manifest's excitation times were
read on the logger's clock: a log whose stamps start at 12.5 s had its chirps simulated 12.5 s late in the
estimator-bias pass, and c5 came out 68 % high with an interval that missed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline import records
from pipeline.model.params import GearPair
from pipeline.signals.stepinfo import record_step_metrics
from studies.independent_bench import draw, run_campaign


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_another_generators_campaign_is_covered(seed: int, tmp_path: Path) -> None:
    rows, failed = run_campaign(draw(seed, duration_s=12.0), tmp_path)
    assert not failed
    assert len(rows) >= 4
    for r in rows:
        assert r["covered"], r
        if r["precise"]:
            assert abs(r["value"] / r["truth"] - 1.0) < 0.10, r


@pytest.mark.slow
def test_its_meter_beyond_full_scale_is_never_silent(tmp_path: Path) -> None:
    """Its T2 meter on a 60 N m range under the open-loop chirp's 60 N m on top of the balance torque."""
    c = replace(draw(1, duration_s=8.0), t6_full_scale=60.0, open_pair=GearPair(5, 4))
    rows, failed = run_campaign(c, tmp_path)
    assert "ol_chirp" in failed
    assert "channel 'T6'" in failed["ol_chirp"]
    assert "saturated" in failed["ol_chirp"]
    assert rows                                   # the closed-loop chirps still give a fit


def _step_record(t0: float) -> records.TestRecord:
    fs = 1000.0
    t = np.arange(3000) / fs
    w6 = 20.0 + 5.0 * (t >= 1.0) * (1.0 - np.exp(-(t - 1.0) / 0.05))
    entry = {"id": "s", "kind": "rst_step", "g1": "5", "g2": "5",
             "excitation": [{"signal": "w_ref", "type": "step", "t_step_s": 1.0, "initial": 20.0, "height": 5.0}]}
    return records.TestRecord(test_id="s", kind="rst_step", entry=entry, fs=fs, t0=t0,
                      signals={"w6": records.Channel("w6", t0, fs, w6, "rad/s", "test")}, provenance={})


def test_step_times_count_from_the_tests_first_sample() -> None:
    """A step at t_step_s = 1 s in a record whose stamps start at 12.5 s is measured as in one from 0."""
    a, b = record_step_metrics(_step_record(0.0)), record_step_metrics(_step_record(12.5))
    assert a["signals"]["w6"].keys() == b["signals"]["w6"].keys()
    for k, v in a["signals"]["w6"].items():
        assert b["signals"]["w6"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    assert a["signals"]["w6"]["rise_time"] == pytest.approx(0.05 * np.log(9.0), rel=0.05)
