"""The stages ``benchcal run`` drives, in dependency order: what each reads, owns, and does.

Each stage is a thin call of a stage function of :mod:`pipeline.stages`.  ``inputs`` lists the files whose
content decides whether the stage is up to date; ``owns`` the folders and files it writes, of which it
removes what it did not write this time (the outputs of a test that left the campaign or now fails), so
that no stale result feeds the next stage.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.fingerprint import files_under
from pipeline.io.store import read_test_entry
from pipeline.model.params import TABLE3, Gains, GearPair, entry_gains

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Campaign:
    """Where one campaign's raw logs, processed results and report live."""

    name: str
    raw: Path
    processed: Path
    report: Path

    @classmethod
    def at(cls, raw: Path, processed_root: Path, reports_root: Path) -> Campaign:
        """The campaign of the raw folder ``raw`` (its name is the folder's name)."""
        raw = Path(raw)
        return cls(raw.name, raw, Path(processed_root) / raw.name, Path(reports_root) / raw.name)


@dataclass(frozen=True)
class RunSettings:
    """Settings of a run (part of every stage's fingerprint where the stage uses them)."""

    requirements: Path | None = None
    tune_mode: str = "scheduled"
    fit_starts: int = 12
    tune_workers: int | None = 1

    def __post_init__(self) -> None:
        if self.tune_mode not in ("single", "robust", "scheduled"):
            msg = f"--tune-mode: expected single, robust or scheduled, got {self.tune_mode!r}"
            raise ConfigError(msg)
        if self.requirements is not None and not Path(self.requirements).is_file():
            msg = f"--requirements: {self.requirements} does not exist"
            raise ConfigError(msg)


@dataclass
class Outcome:
    """What a stage did: files written, tests that failed, and a note for the summary."""

    written: list[Path] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    note: str = ""


@dataclass(frozen=True)
class Stage:
    """One stage of the run."""

    name: str
    needs: tuple[str, ...]
    inputs: Callable[[Campaign, RunSettings], list[Path]]
    owns: Callable[[Campaign], list[Path]]
    run: Callable[[Campaign, RunSettings, Progress | None], Outcome]
    settings: Callable[[RunSettings], dict[str, Any]] = lambda s: {}


def _tests(c: Campaign) -> list[Path]:
    return files_under(c.processed / "tests", "*.h5")


def _logger(c: Campaign) -> list[Path]:
    return [p for p in (c.processed / "logger.json", c.processed / "bench.toml") if p.is_file()]


def model_params_file(c: Campaign) -> Path | None:
    """The identified parameters when the fit has run, else the campaign's bench file, else None (Table 1)."""
    for p in (c.processed / "model" / "identified.toml", c.processed / "bench.toml"):
        if p.is_file():
            return p
    return None


def _params(c: Campaign) -> list[Path]:
    p = model_params_file(c)
    return [p] if p else []


def _requirements(s: RunSettings) -> list[Path]:
    return [Path(s.requirements)] if s.requirements else []


def campaign_pairs(c: Campaign) -> tuple[list[GearPair], list[GearPair], Gains]:
    """Every gear pair of the campaign's tests, those of its closed-loop tests, and the gains the drive ran
    with (the first closed-loop test's; Table 3 without one)."""
    pairs: list[GearPair] = []
    closed: list[GearPair] = []
    gains = None
    for p in _tests(c):
        e = read_test_entry(p)
        g = GearPair(e["g1"], e["g2"])
        if g not in pairs:
            pairs.append(g)
        test_gains = entry_gains(e)
        if test_gains is not None:
            if g not in closed:
                closed.append(g)
            gains = gains or test_gains
    return pairs, closed, gains or TABLE3


def _written(res: Any) -> list[Path]:
    return [Path(p) for p in dict.fromkeys(res.written.values())]


def _ingest(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.ingest import ingest_campaign  # noqa: PLC0415

    res = ingest_campaign(c.raw, c.processed.parent, progress=progress)
    written = _written(res) + _logger(c)
    return Outcome(written, dict(res.failed), f"{len(res.written)} tests ingested")


def _frf(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.frf import frf_campaign  # noqa: PLC0415

    res = frf_campaign(c.processed, progress=progress)
    return Outcome(_written(res), dict(res.failed), f"{len(res.written)} FRF files")


def _steps(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.steps import steps_campaign  # noqa: PLC0415

    res, out = steps_campaign(c.processed)
    return Outcome([out] if out else [], dict(res.failed),
                   f"{len(res.written)} step tests" if out else "no step test")


def _fit(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.fit import fit_stage  # noqa: PLC0415

    if not files_under(c.processed / "frf", "*.h5"):
        return Outcome(note="no FRF (no chirp test): nothing to fit")
    res, toml, _ = fit_stage(c.processed, n_starts=s.fit_starts)
    n_id = int(res.identifiable.sum())
    return Outcome([toml, c.processed / "model" / "fit.h5"], {},
                   f"{n_id} of {len(res.free)} parameters identifiable, cost {res.cost:.4g}")


def _modal(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.tune import modal_stage  # noqa: PLC0415

    pairs, _, gains = campaign_pairs(c)
    if not pairs:
        return Outcome(note="no test: no gear pair to analyse")
    out = c.processed / "modal"
    rows = modal_stage(params_file=model_params_file(c), gears=",".join(str(p) for p in pairs), gains=gains,
                       out=out)
    return Outcome([out / "modal.csv"], {}, f"{len(rows)} modes over {len(pairs)} gear pair(s)")


def _sensitivity(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.tune import sensitivity_stage  # noqa: PLC0415

    out = c.processed / "sensitivity"
    doc = sensitivity_stage(params_file=model_params_file(c), out=out)
    return Outcome(files_under(out), {}, f"{len(doc)} families")


def _tune(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.tune import tune_stage  # noqa: PLC0415

    _, closed, _ = campaign_pairs(c)
    if not closed:
        return Outcome(note="no closed-loop test: nothing to tune")
    mode = "scheduled" if s.tune_mode == "single" and len(closed) > 1 else s.tune_mode
    out = c.processed / "tuning"
    res, _ = tune_stage(params_file=model_params_file(c), requirements_file=s.requirements, grid_file=None,
                        gears=",".join(str(p) for p in closed), mode=mode, dask=None, workers=s.tune_workers,
                        out=out)
    return Outcome(files_under(out), {}, ("feasible" if res.feasible else "NOT feasible") + f" ({mode})")


def _validate(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.validate import validate_campaign  # noqa: PLC0415

    v, out = validate_campaign(c.processed, requirements_file=s.requirements)
    bad = sorted({r["metric"] for r in v.requirements if not r["passed"]})
    return Outcome([out], dict(v.failed), "every requirement passed" if v.passed else
                   "requirements failed: " + ", ".join(bad))


def _report(c: Campaign, s: RunSettings, progress: Progress | None) -> Outcome:
    from pipeline.stages.report import report_campaign  # noqa: PLC0415

    r = report_campaign(c.processed, c.report)
    return Outcome([r.html, r.pdf], {}, f"{r.figures} figures, {r.pages} PDF pages")


def _report_inputs(c: Campaign, s: RunSettings) -> list[Path]:
    return [p for p in files_under(c.processed) if p.name != "run.json"]


STAGES: tuple[Stage, ...] = (
    Stage("ingest", (), lambda c, s: files_under(c.raw),
          lambda c: [c.processed / "tests", c.processed / "bench.toml", c.processed / "logger.json"], _ingest),
    Stage("frf", ("ingest",), lambda c, s: _tests(c) + _logger(c), lambda c: [c.processed / "frf"], _frf),
    Stage("steps", ("ingest",), lambda c, s: _tests(c), lambda c: [c.processed / "steps.json"], _steps),
    Stage("fit", ("frf",), lambda c, s: files_under(c.processed / "frf", "*.h5") + _tests(c) + _logger(c),
          lambda c: [c.processed / "model"], _fit, lambda s: {"starts": s.fit_starts}),
    Stage("modal", ("ingest",), lambda c, s: _params(c) + _tests(c), lambda c: [c.processed / "modal"], _modal),
    Stage("sensitivity", ("ingest",), lambda c, s: _params(c), lambda c: [c.processed / "sensitivity"],
          _sensitivity),
    Stage("tune", ("ingest",), lambda c, s: _params(c) + _tests(c) + _requirements(s),
          lambda c: [c.processed / "tuning"], _tune, lambda s: {"mode": s.tune_mode}),
    Stage("validate", ("frf",), lambda c, s: _tests(c) + files_under(c.processed / "frf", "*.h5") + _params(c)
          + _logger(c) + _requirements(s), lambda c: [c.processed / "validation.h5"], _validate),
    Stage("report", ("ingest",), _report_inputs, lambda c: [c.report / "index.html", c.report / "report.pdf"],
          _report),
)
STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)


def settings_doc(s: RunSettings) -> dict[str, Any]:
    """The run settings as plain data."""
    d = asdict(s)
    d["requirements"] = str(s.requirements) if s.requirements else None
    return d
