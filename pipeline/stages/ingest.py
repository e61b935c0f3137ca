"""Stage ``ingest``: ``raw/NAME`` -> ``processed/NAME/tests/<test_id>.h5`` (SI signals, one time base)."""

from __future__ import annotations

import warnings
from typing import Any

from pipeline.errors import BenchcalError
from pipeline.io.campaign import CampaignStore
from pipeline.io.fingerprint import sha256_file
from pipeline.io.logs import LogWarning, log_start_time, read_signals
from pipeline.io.manifest import (
    bench_params_path,
    campaign_bench,
    check_entry,
    load_manifest,
    relative_to_campaign,
    test_log_path,
)
from pipeline.model.bench import Bench
from pipeline.parallel import Executor
from pipeline.records import TestRecord
from pipeline.signals.ingest import IngestSettings, build_record, requests_for
from pipeline.stages.base import Progress, StageOutcome


def utc_text(t: float) -> str:
    """A time [s since 1970] as ISO 8601 UTC to the second: ``2026-11-30T08:00:00Z``."""
    import datetime as dt

    return dt.datetime.fromtimestamp(t, dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def ingest_test(store: CampaignStore, doc: dict[str, Any], index: int, settings: IngestSettings,
                bench: Bench | None = None) -> tuple[TestRecord, list[str]]:
    """Read test ``index`` of the manifest through the channel map into its record; also the warnings.

    ``bench``: the described bench the campaign runs on (None: the paper's).
    """
    entry = check_entry(store.raw, doc, index, bench)
    channels: dict[str, dict[str, Any]] = doc.get("channels", {})
    path = test_log_path(store.raw, entry)
    req = requests_for(entry, channels, str(path), bench)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        raw = read_signals(path, req.fields, doc.get("topics", {}), req.optional)
    notes = [f"{path.name}: {w.message}" for w in caught if issubclass(w.category, LogWarning)]
    prov: dict[str, Any] = {"source_file": relative_to_campaign(store.raw, path), "source_sha256": sha256_file(path),
                            "warnings": notes}
    start = log_start_time(path)
    if start is not None:
        prov["log_start_utc"] = utc_text(start)
    rec = build_record(entry, channels, raw, req, settings, where=path.name, provenance=prov,
                       topics=doc.get("topics", {}))
    return rec, list(rec.provenance["warnings"])


def run(store: CampaignStore, settings: IngestSettings | None = None, progress: Progress | None = None
        ) -> StageOutcome:
    """Ingest every test of a campaign; a bad test is reported in the outcome and the others go on.

    Raises
    ------
    ConfigError
        If the manifest itself is unusable (then no test can be read).
    """
    settings = settings or IngestSettings()
    doc = load_manifest(store.raw)
    described = campaign_bench(store.raw, doc)      # a shipped description; None: the paper's bench
    bench = bench_params_path(store.raw, doc)
    info = store.save_campaign_info(doc, bench)  # the bench file and the output folder checked before any test is read
    out = StageOutcome()
    tests = doc["tests"]
    # the tests are read in forked processes (one per CPU) and written here, in the manifest's order
    results: dict[int, tuple[bool, Any]] = {}
    items = Executor().imap(lambda i: ingest_test(store, doc, i, settings, described),
                            [(i,) for i in range(len(tests))])
    for done, (i, ok, result) in enumerate(items):
        if not ok and not isinstance(result, BenchcalError):
            raise result
        results[i] = (ok, result)
        if progress:
            progress(tests[i]["id"], done + 1, len(tests))
    starts = []                                 # when each log started recording, as the file says
    for i, entry in enumerate(tests):
        ok, result = results[i]
        if not ok:
            out.failed[entry["id"]] = str(result)
            continue
        rec, notes = result
        out.written[entry["id"]] = store.save_test(rec)
        if "log_start_utc" in rec.provenance:
            starts.append(rec.provenance["log_start_utc"])
        if notes:
            out.warnings[entry["id"]] = notes
    if progress:
        progress("done", len(tests), len(tests))
    # logger.json again, with the campaign's start as its logs record it (the index's date where the manifest
    # gives none); the bench file is as written above
    store.save_campaign_info(doc, None, log_start_utc=min(starts, default=None))
    out.note = f"{len(out.written)} tests ingested"
    out.shared = {p.name: p for p in info}
    return out
