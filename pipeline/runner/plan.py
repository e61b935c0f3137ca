"""The stages ``benchcal run`` drives, as a graph: what each reads and writes, and the order that follows.

Every stage is a module of :mod:`pipeline.stages` with the one contract
``run(store, settings, progress) -> StageOutcome``.  A stage *reads* result kinds (the artifacts of
:mod:`pipeline.io.catalogue`): their files decide whether it is up to date, and a failed
stage blocks every stage that reads what it writes.  The report also *uses* every other result, optionally:
those order it last and enter its fingerprint, but a failure there does not block it (the report lists the
failure).  A stage owns what it writes, and removes what it did not write this time.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.fingerprint import require_file
from pipeline.stages.base import StageOutcome
from pipeline.tune import MODES as TUNE_MODES


def _stage(name: str) -> ModuleType:
    """A stage module, imported when first needed: a run that finds every stage up to date imports none."""
    return importlib.import_module(f"pipeline.stages.{name}")


@dataclass(frozen=True)
class RunSettings:
    """Settings of a run (part of every stage's fingerprint where the stage uses them)."""

    requirements: Path | None = None
    tune_mode: str = "scheduled"
    fit_starts: int = 12
    tune_workers: int | None = 1
    gain_digits: int = 4
    #: the parameters the fit frees (None: its default set)
    fit_free: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        """Check the mode and that the requirements file exists."""
        if self.tune_mode not in TUNE_MODES:
            msg = f"--tune-mode: expected one of {', '.join(TUNE_MODES)}, got {self.tune_mode!r}"
            raise ConfigError(msg)
        if self.requirements is not None:
            require_file(self.requirements, "--requirements")


@dataclass(frozen=True)
class Stage:
    """One stage of the run: its module's ``run``, the settings it takes from a run, and its edges."""

    name: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    settings: Callable[[RunSettings], Any] = lambda s: None
    uses: tuple[str, ...] = ()
    #: what the fingerprint records of the run settings (beyond the input files)
    fingerprint: Callable[[RunSettings], dict[str, Any]] = lambda s: {}
    #: whether the run's requirements file is an input of the stage
    reads_requirements: bool = False
    #: whether it takes a campaign on a described bench (the others model the paper's bench only)
    any_bench: bool = False

    @property
    def run(self) -> Callable[..., StageOutcome]:
        """The stage module's ``run`` (the module ``pipeline.stages.NAME``, imported now)."""
        fn: Callable[..., StageOutcome] = _stage(self.name).run
        return fn

    def extra_inputs(self, s: RunSettings) -> list[Path]:
        """Input files beyond the result kinds: the requirements file, for the stages that read it."""
        return [Path(s.requirements)] if s.requirements and self.reads_requirements else []


def _tune_settings(s: RunSettings) -> Any:
    import os

    from pipeline.parallel import Executor
    from pipeline.runner.parallel import grid_evaluator

    jobs = s.tune_workers if s.tune_workers is not None else os.cpu_count()
    return _stage("tune").TuneSettings(mode=s.tune_mode, requirements_file=s.requirements,
                                       evaluator=grid_evaluator(Executor(jobs=jobs)), digits=s.gain_digits)


#: The stages that take something of a run's settings: (their settings, what their fingerprint records of them).
_FROM_RUN: dict[str, tuple[Callable[[RunSettings], Any], Callable[[RunSettings], dict[str, Any]]]] = {
    "fit": (lambda s: _stage("fit").FitSettings(n_starts=s.fit_starts, **({"free": s.fit_free} if s.fit_free else {})),
            lambda s: {"starts": s.fit_starts, **({"free": list(s.fit_free)} if s.fit_free else {})}),
    "tune": (_tune_settings, lambda s: {"mode": s.tune_mode, "gain_digits": s.gain_digits}),
    "validate": (lambda s: _stage("validate").ValidateSettings(requirements_file=s.requirements), lambda s: {}),
}


def _declared() -> tuple[Stage, ...]:
    """The stages of the catalogue's data flow (:data:`pipeline.io.catalogue.FLOWS`), with their run settings."""
    from pipeline.io.catalogue import FLOWS

    out = []
    for f in FLOWS:
        hooks = _FROM_RUN.get(f.stage)
        extra: dict[str, Any] = {"settings": hooks[0], "fingerprint": hooks[1]} if hooks else {}
        out.append(Stage(f.stage, f.reads, f.writes, uses=f.uses, reads_requirements=f.reads_requirements,
                         any_bench=f.any_bench, **extra))
    return tuple(out)


_DECLARED: tuple[Stage, ...] = _declared()


def _writers(stages: tuple[Stage, ...]) -> dict[str, str]:
    """Artifact -> the one stage that writes it; ConfigError for an artifact not in the catalogue or written twice."""
    from pipeline.io.catalogue import artifact

    out: dict[str, str] = {}
    for st in stages:
        for a in (*st.reads, *st.uses):
            artifact(a)
        for a in st.writes:
            artifact(a)
            if a in out:
                msg = f"stages {out[a]!r} and {st.name!r} both write {a!r}"
                raise ConfigError(msg)
            out[a] = st.name
    return out


def needs(stage: Stage, stages: tuple[Stage, ...] = _DECLARED) -> tuple[str, ...]:
    """The stages whose outputs ``stage`` reads (a failure there blocks it)."""
    w = _writers(stages)
    return tuple(dict.fromkeys(w[a] for a in stage.reads if a in w))


def ordered(stages: tuple[Stage, ...]) -> tuple[Stage, ...]:
    """The stages in dependency order (what each reads or uses comes first), ties in declaration order.

    Raises
    ------
    ConfigError
        The graph has a cycle.
    """
    w = _writers(stages)
    before = {s.name: {w[a] for a in (*s.reads, *s.uses) if a in w and w[a] != s.name} for s in stages}
    out: list[Stage] = []
    done: set[str] = set()
    while len(out) < len(stages):
        ready = [s for s in stages if s.name not in done and before[s.name] <= done]
        if not ready:
            msg = "the stages' reads and writes form a cycle"
            raise ConfigError(msg)
        out.append(ready[0])
        done.add(ready[0].name)
    return tuple(out)


#: The stages of a run, in dependency order.
STAGES: tuple[Stage, ...] = ordered(_DECLARED)
STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)


def settings_doc(s: RunSettings) -> dict[str, Any]:
    """The run settings as plain data."""
    d = asdict(s)
    d["requirements"] = str(s.requirements) if s.requirements else None
    return d
