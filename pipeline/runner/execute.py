"""Running the stages of one campaign or of many: up-to-date decisions, state, lock, local or Dask.

A stage is up to date when its fingerprint (the stage's name, the tool version, its settings and the
SHA-256 of every input file) equals the one recorded when it last completed and every output it recorded
still has the content it wrote.  The state is written after each completed stage, so an interrupted run
loses at most the stage it was in; that stage's outputs are written file by file atomically, so the
previous ones stay intact until each is replaced.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.benchfile import DEFAULT_BENCH
from pipeline.io.campaign import CampaignStore
from pipeline.io.catalogue import DeclaredStore, flow_of
from pipeline.io.fingerprint import (
    HashCache,
    PathKeys,
    absolute,
    campaign_lock,
    content_digests,
    digest,
    intact,
    prune,
    read_state,
    remove_stale_temporaries,
    write_state,
)
from pipeline.parallel import Executor, share_cores
from pipeline.process import apply_process_defaults
from pipeline.runner.plan import STAGE_NAMES, STAGES, RunSettings, Stage, needs, settings_doc
from pipeline.stages.base import Progress, StageOutcome

StageProgress = Callable[[str], Progress | None]
#: Statuses of a stage in a run.
RAN, UP_TO_DATE, FAILED, BLOCKED, NOT_SELECTED = "ran", "up to date", "FAILED", "blocked", "not selected"
#: A stage left out of a campaign on a described bench: it models the paper's bench only so far.
PAPER_ONLY = "paper's bench only"


@dataclass
class StageRecord:
    """What happened to one stage of one campaign."""

    stage: str
    status: str
    seconds: float = 0.0
    note: str = ""
    failed: dict[str, str] = field(default_factory=dict)


@dataclass
class CampaignResult:
    """The stages of one campaign, or the error that stopped it before any stage."""

    campaign: str
    stages: list[StageRecord] = field(default_factory=list)
    error: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Nothing failed: no campaign error, no failed stage and no failed test."""
        return self.error is None and all(s.status != FAILED and not s.failed for s in self.stages)

    @property
    def nothing_to_do(self) -> bool:
        """Every stage was up to date (or not selected) and the campaign had no error: the run did no stage work."""
        return self.error is None and all(s.status in (UP_TO_DATE, NOT_SELECTED, PAPER_ONLY) for s in self.stages)


def stage_inputs(stage: Stage, c: CampaignStore, s: RunSettings) -> list[Path]:
    """The files whose content decides whether ``stage`` is up to date: what it reads and uses."""
    return [p for a in (*stage.reads, *stage.uses) for p in c.files(a)] + stage.extra_inputs(s)


def stage_owned(stage: Stage, c: CampaignStore) -> list[Path]:
    """The folders and files ``stage`` owns (what it writes)."""
    return [p for a in stage.writes for p in c.owned(a)]


def fingerprint(stage: Stage, c: CampaignStore, s: RunSettings, keys: PathKeys, hashes: HashCache) -> str:
    """SHA-256 of the stage's name, the tool version, its settings and its inputs' content."""
    inputs = sorted(content_digests(stage_inputs(stage, c, s), keys, hashes).items())
    return digest({"stage": stage.name, "tool": __version__, "settings": stage.fingerprint(s),
                   "inputs": [list(i) for i in inputs]})


def _run_stage(stage: Stage, c: CampaignStore, s: RunSettings, progress: Progress | None) -> StageOutcome:
    try:
        settings = stage.settings(s)    # None: the stage's own defaults
        view: Any = DeclaredStore(c, flow_of(stage.name))   # the stage reads and writes what its flow declares
        return stage.run(view, settings, progress) if settings is not None else stage.run(view, progress=progress)
    except BenchcalError:
        raise
    except OSError as err:      # the file system refused: a read-only or full disk, a file where a folder goes
        msg = f"stage {stage.name}: {err.filename or ''}: {err.strerror or err}"
        raise BenchcalError(msg) from None
    except Exception as err:
        where = traceback.extract_tb(err.__traceback__)[-1]
        msg = (f"internal error in stage {stage.name}: {type(err).__name__}: {err} "
               f"({Path(where.filename).name}:{where.lineno})")
        raise BenchcalError(msg) from None


def run_campaign(raw: Path, processed_root: Path, reports_root: Path, settings: RunSettings | None = None, *,
                 force: bool = False, only: tuple[str, ...] | None = None,
                 stage_progress: StageProgress | None = None) -> CampaignResult:
    """Run the stages of one campaign in order, skipping what is up to date.

    Never raises for a bad campaign: its error is in the result.
    """
    settings = settings or RunSettings()
    c = CampaignStore.at(Path(raw), Path(processed_root), Path(reports_root))
    result = CampaignResult(c.name)
    if not c.is_raw_campaign():
        result.error = f"{c.raw}: not a campaign folder (no campaign.toml)"
        return result
    try:
        with campaign_lock(c.lock_path, f"campaign {c.name!r}"):
            _run_locked(c, settings, force, only, stage_progress, result)
    except BenchcalError as err:
        result.error = str(err)
    except OSError as err:       # the processed or report folder cannot be written
        result.error = f"{err.filename or c.processed}: {err.strerror or err}"
    return result


def _run_locked(c: CampaignStore, settings: RunSettings, force: bool, only: tuple[str, ...] | None,
                stage_progress: StageProgress | None, result: CampaignResult) -> None:
    for folder in (c.processed, c.report):
        remove_stale_temporaries(folder)
    state, warning = read_state(c.state_path)
    if warning:
        result.warnings.append(warning)
    hashes = HashCache(state.get("hashes"))
    stages_state: dict[str, Any] = state.get("stages", {})
    paths = PathKeys({"raw": c.raw, "processed": c.processed, "report": c.report})
    fatal: set[str] = set()
    bench = c.bench_model()

    def save() -> None:
        write_state(c.state_path, {"tool_version": __version__, "stages": stages_state,
                                          "hashes": hashes.entries})

    for stage in STAGES:
        if only is not None and stage.name not in only:
            result.stages.append(StageRecord(stage.name, NOT_SELECTED))
            continue
        if bench != DEFAULT_BENCH and not stage.any_bench:
            result.stages.append(StageRecord(stage.name, PAPER_ONLY, note=f"the campaign's bench is {bench!r}"))
            continue
        blocked = [n for n in needs(stage) if n in fatal]
        if blocked:
            fatal.add(stage.name)
            result.stages.append(StageRecord(stage.name, BLOCKED, note=f"needs {blocked[0]}, which failed"))
            continue
        if stage.name == "report":
            _write_run_json(c, result)
        t0 = time.perf_counter()
        fp = fingerprint(stage, c, settings, paths, hashes)
        prev = stages_state.get(stage.name, {})
        if not force and prev.get("fingerprint") == fp and intact(prev.get("outputs", {}), stage_owned(stage, c),
                                                                  paths, hashes):
            result.stages.append(StageRecord(stage.name, UP_TO_DATE, time.perf_counter() - t0, prev.get("note", ""),
                                             dict(prev.get("failed", {}))))
            continue
        progress = stage_progress(stage.name) if stage_progress else None
        try:
            out = _run_stage(stage, c, settings, progress)
        except BenchcalError as err:
            # a failed stage keeps its previous outputs (nothing written is lost) but is not up to date:
            # it reruns next time, and the stages that need it are blocked now
            fatal.add(stage.name)
            stages_state.pop(stage.name, None)
            save()
            result.stages.append(StageRecord(stage.name, FAILED, time.perf_counter() - t0, str(err)))
            continue
        if progress:
            progress("done", 1, 1)
        prune(stage_owned(stage, c), out.files)
        outputs = content_digests(out.files, paths, hashes)
        stages_state[stage.name] = {"fingerprint": fp, "outputs": outputs, "failed": out.failed, "note": out.note,
                                    "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        save()
        result.stages.append(StageRecord(stage.name, RAN, time.perf_counter() - t0, out.note, dict(out.failed)))
    _write_run_json(c, result)
    save()


def _write_run_json(c: CampaignStore, result: CampaignResult) -> None:
    """What this run did so far (``processed/NAME/run.json``): the report lists its failures."""
    failed = {f"{r.stage} {tid}": err for r in result.stages for tid, err in r.failed.items()}
    failed.update({r.stage: r.note for r in result.stages if r.status in (FAILED, BLOCKED)})
    c.save_run({"campaign": c.name, "tool_version": __version__, "stages": [asdict(r) for r in result.stages],
                "failed": failed})


def _task(args: tuple[str, str, str, dict[str, Any], bool, tuple[str, ...] | None]) -> CampaignResult:
    raw, processed, reports, sdoc, force, only = args
    settings = RunSettings(**{**sdoc, "requirements": Path(sdoc["requirements"]) if sdoc["requirements"] else None})
    return run_campaign(Path(raw), Path(processed), Path(reports), settings, force=force, only=only)


def _worker_start(processes: int) -> None:
    """A campaign worker process of ``run --jobs``: the command's process defaults, and its share of the cores."""
    apply_process_defaults()
    share_cores(processes)


def run_campaigns(raws: list[Path], processed_root: Path, reports_root: Path, settings: RunSettings | None = None,
                  *, force: bool = False, only: tuple[str, ...] | None = None, jobs: int = 1,
                  dask: str | None = None, dask_timeout: float = 10.0, stage_progress: StageProgress | None = None,
                  on_done: Callable[[CampaignResult], None] | None = None) -> list[CampaignResult]:
    """Run many campaigns, serially, over local processes or on a Dask cluster.

    Run many campaigns: one after the other (``jobs`` 1), over ``jobs`` local processes, or as tasks on the Dask
    cluster at ``dask`` (an address or a scheduler file).  Results in the order of ``raws``.
    """
    settings = settings or RunSettings()
    if only is not None:
        unknown = [n for n in only if n not in STAGE_NAMES]
        if unknown:
            msg = f"--only: unknown stage {unknown[0]!r}; expected some of {', '.join(STAGE_NAMES)}"
            raise ConfigError(msg)
    names = [Path(r).name for r in raws]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        msg = f"campaign {sorted(dup)[0]!r} given twice (campaigns are named by their folder)"
        raise ConfigError(msg)
    parallel = dask is not None or (jobs > 1 and len(raws) > 1)
    if parallel and settings.tune_workers is None:
        settings = replace(settings, tune_workers=1)
    args = [(absolute(r), absolute(processed_root), absolute(reports_root), settings_doc(settings), force, only)
            for r in raws]
    if not parallel:
        results: list[CampaignResult] = []
        for a in args:
            results.append(run_campaign(Path(a[0]), Path(a[1]), Path(a[2]), settings, force=force, only=only,
                                        stage_progress=stage_progress))
            if on_done:
                on_done(results[-1])
        return results
    # each campaign in a fresh interpreter (or a Dask task) of its own, with its share of the cores
    executor = Executor(jobs=jobs, dask=dask, dask_timeout=dask_timeout, fresh=True, initializer=_worker_start,
                        initargs=(min(jobs, len(raws)),))
    return executor.map(_task, [(a,) for a in args], done=(lambda i, r: on_done(r)) if on_done else None)


def summary_rows(results: list[CampaignResult]) -> list[dict[str, Any]]:
    """The run's summary table: a row per campaign error and per stage (status, seconds, note)."""
    rows: list[dict[str, Any]] = []
    for r in results:
        if r.error:
            rows.append({"campaign": r.campaign, "stage": "-", "status": FAILED, "seconds": 0.0, "note": r.error})
        for s in r.stages:
            note = s.note + (f"; {len(s.failed)} test(s) failed" if s.failed else "")
            rows.append({"campaign": r.campaign, "stage": s.stage, "status": s.status, "seconds": s.seconds,
                         "note": note})
    return rows


def failure_lines(results: list[CampaignResult]) -> list[str]:
    """One line per failed test of every stage of every campaign."""
    return [f"FAILED  {r.campaign} {s.stage} {tid}: {err}" for r in results for s in r.stages
            for tid, err in s.failed.items()]
