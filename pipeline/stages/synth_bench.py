"""Stage ``synth`` for a described bench: its chirp programme as a campaign folder (logs + manifest) in ``raw/NAME``.

What is simulated and how it is logged is :mod:`pipeline.benchsynth`; ``benchcal run`` then ingests, estimates
and fits it as any campaign (``docs/bench-format.md``, "A described bench's campaign").
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.benchsynth import DAQ_TOPIC, campaign_manifest, log_chirp
from pipeline.identify.benchid import BenchProgramme, chirp_tests
from pipeline.io.atomic import atomic_folder
from pipeline.io.manifest import MANIFEST_NAME, write_manifest
from pipeline.io.rawlog import SynthResult, topic_summary, topics_table, write_test
from pipeline.model.bench import Bench
from pipeline.stages.base import Progress


def synth_bench_campaign(folder: Path, bench: Bench, programme: BenchProgramme | None = None, *,
                         truth: Mapping[str, float] | None = None, seed: int = 0, fmt: str = "hdf5",
                         encoding: str = "json", force: bool = False, progress: Progress | None = None
                         ) -> SynthResult:
    """Simulate a described bench's chirp programme and write it as a campaign folder.

    The folder is assembled beside ``folder`` and moved into place once complete (as ``synth``'s).

    Parameters
    ----------
    folder : Path
        The campaign folder to create.
    bench : Bench
        The bench (the manifest names it: ``campaign.bench_model``).
    programme : BenchProgramme, optional
        The tests, their rate and the bench's noise and speed (default :class:`BenchProgramme`'s).
    truth : mapping, optional
        Damping values [N m s/rad] that replace the description's in the simulation (noted in the manifest).
    seed : int
        The seed of the noise and the counters' zero angles.
    fmt, encoding : str
        A writable log format and MCAP's message encoding.
    force : bool
        Replace a campaign already there.
    progress : Progress, optional
        Called per test.

    Returns
    -------
    SynthResult
    """
    folder = Path(folder)
    programme = programme or BenchProgramme()
    values: dict[str, Any] = dict(truth or {})
    tests = chirp_tests(bench, programme, values)
    rng = np.random.default_rng(seed)
    daq = {DAQ_TOPIC: {"layout": "block", "t0": "t0_ns", "dt": "dt_ns", "time_unit": "ns"}}   # as MCAP blocks
    with atomic_folder(folder, force=force) as tmp:
        entries, files = [], []
        topics: dict[str, dict[str, object]] = {}
        for i, test in enumerate(tests):
            if progress:
                progress(test.test_id, i, len(tests))
            raw = log_chirp(bench, test, programme, rng, values)
            path = write_test(tmp, raw, fmt=fmt, encoding=encoding)
            files.append(folder / path.name)
            entries.append({**raw.entry, "file": path.name, "topics": topic_summary(raw, fmt)})
            topics.update(topics_table(fmt, raw, daq))
        if progress:
            progress("manifest", len(tests), len(tests))
        write_manifest(tmp, campaign_manifest(folder.name, bench, programme, seed, fmt, encoding, topics, entries,
                                              values))
    return SynthResult(folder=folder, manifest=folder / MANIFEST_NAME, files=tuple(files))
