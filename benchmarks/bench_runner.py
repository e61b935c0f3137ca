"""The campaign runner: raw logs to report, a rerun with nothing changed, a one-pair campaign in another
logger's layout, 8 campaigns over 1 and 2 processes."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import check
from pipeline.io.planfile import load_plan
from pipeline.model.params import GearPair
from pipeline.runner.execute import run_campaigns
from pipeline.runner.plan import RunSettings
from pipeline.stages.plan import plan_campaign
from pipeline.stages.synth import synth_campaign

#: How another logger writes (tests/test_bench_logs.py): TDMS, jittery and drifting stamps, 1 % of the
#: samples dropped, the speed reference logged on the DAQ, torque in ADC volts.
OTHER_LOGGER = {"fmt": "tdms", "stamp_jitter_ns": 2000.0, "drive_clock_ppm": 30.0, "drop_fraction": 0.01,
                "reference_on_daq": True, "torque_volts": True}


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> int:
    """Run; return the number of missed targets."""
    missed = 0
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        synth_campaign(root / "raw" / "default", seed=0)
        settings = RunSettings(tune_workers=None)
        results: list = []
        full = _timed(lambda: results.extend(run_campaigns([root / "raw" / "default"], root / "processed",
                                                           root / "reports", settings)))
        assert results[0].ok, results[0]
        for s in results[0].stages:
            print(f"    {s.stage:<12} {s.seconds:7.2f} s  {s.note}")
        missed += check("default campaign, raw logs to report [s]", full, 25.0, higher_is_better=False, unit=" s")
        seconds = {s.stage: s.seconds for s in results[0].stages}
        missed += check("the fit stage of the default campaign [s]", seconds["fit"], 5.0, higher_is_better=False,
                        unit=" s")
        missed += check("the report stage of the default campaign [s]", seconds["report"], 3.0,
                        higher_is_better=False, unit=" s")
        cmd = [sys.executable, "-m", "pipeline.cli", "run", str(root / "raw" / "default"),
               "--processed", str(root / "processed"), "--reports", str(root / "reports")]
        # exit 1 is the verdict (the drive's Table 3 gains miss Table 2 on the model), not a failure
        again = min(_timed(lambda: subprocess.run(cmd, check=False, capture_output=True)) for _ in range(3))
        numpy = min(_timed(lambda: subprocess.run([sys.executable, "-c", "import numpy"], check=True))
                    for _ in range(3))
        helps = min(_timed(lambda: subprocess.run([sys.executable, "-m", "pipeline.cli", "--help"], check=True,
                                                  capture_output=True)) for _ in range(3))
        print(f"    no-op run {again:.2f} s, `python -c 'import numpy'` {numpy:.2f} s, --help {helps:.2f} s "
              "(best of 3 each)")
        missed += check("second `benchcal run`, nothing changed (whole process) [s]", again, 1.0,
                        higher_is_better=False, unit=" s")
        missed += check("  the same, over `python -c 'import numpy'`", again / numpy, 3.0, higher_is_better=False,
                        unit="x")
        missed += check("`benchcal --help` (whole process) [s]", helps, 0.5, higher_is_better=False, unit=" s")

        missed += _one_pair(root)

        raws = []
        for i in range(8):
            synth_campaign(root / "batch" / f"c{i}", seed=10 + i, duration=10.0)
            raws.append(root / "batch" / f"c{i}")
        one = _timed(lambda: run_campaigns(raws, root / "p1", root / "r1", RunSettings(), jobs=1))
        two = _timed(lambda: run_campaigns(raws, root / "p2", root / "r2", RunSettings(), jobs=2))
        print(f"    8 campaigns: --jobs 1 {one:.1f} s, --jobs 2 {two:.1f} s")
        missed += check("8 campaigns: speed-up of --jobs 2 over --jobs 1", one / two, 1.5)
        shutil.rmtree(root / "p1", ignore_errors=True)
    return missed


def _one_pair(root: Path) -> int:
    """A one-pair campaign (the plan's three 60 s chirps on 5:6 at 10 kHz) as another logger writes it, raw
    logs to report; return the number of missed targets."""
    plan = plan_campaign(root / "plan.toml", pairs=[GearPair(5, 6)], kinds=["ol_chirp", "rst_chirp", "dr_chirp"],
                         budget_s=180.0, duration_s=60.0)
    raw = root / "raw" / "one_pair"
    synth_campaign(raw, seed=1, plan=load_plan(plan.path), plan_name="plan.toml", **OTHER_LOGGER)
    results: list = []
    took = _timed(lambda: results.extend(run_campaigns([raw], root / "processed", root / "reports", RunSettings())))
    assert results[0].ok, results[0]
    print("    one pair, " + ", ".join(f"{s.stage} {s.seconds:.1f} s" for s in results[0].stages))
    return check("one-pair 60 s campaign (TDMS, jittery), raw logs to report [s]", took, 60.0,
                 higher_is_better=False, unit=" s")
