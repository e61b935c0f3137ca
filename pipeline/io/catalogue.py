"""The artifact catalogue and the data flow: each result kind and each stage's edges declared once.

An *artifact* is what a stage reads or writes (``docs/architecture.md``): the raw logs, the ingested tests,
the FRFs, the fit, the report.  Its entry in :data:`CATALOGUE` is the one place its name and its files are
spelled; the campaign store (:class:`pipeline.io.campaign.CampaignStore`) resolves the paths, lists the files
the runner fingerprints and the paths a stage owns from it.  :data:`FLOWS` says, for every stage of a run,
which artifacts it reads, uses and writes; the runner's stage graph (:mod:`pipeline.runner.plan`) is built
from it.  Adding a stage is a module in :mod:`pipeline.stages` and its lines here.
``tests/test_catalogue.py`` checks that the store, the graph and the docs agree with both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Artifact:
    """One result kind of a campaign.

    Attributes
    ----------
    name : str
        What the stage graph calls it.
    root : {"raw", "processed", "report"}
        The campaign folder it lives in.
    paths : tuple of str
        Its files and folders, relative to the root and ``/``-separated: ``"steps.json"`` (a file),
        ``"modal/"`` (a folder: every file under it), ``"tests/*.h5"`` (the files of a folder that match, the
        folder owned), ``""`` (the whole root).
    holds : str
        What it holds, in a few words (the docs' listing).
    load, save : str or None
        The store's methods that read and write it (``CampaignStore.<name>``), where it has them.
    """

    name: str
    root: str
    paths: tuple[str, ...]
    holds: str
    load: str | None = None
    save: str | None = None


#: Every artifact, in the order of the data flow.
CATALOGUE: tuple[Artifact, ...] = (
    Artifact("raw", "raw", ("",), "the manifest and one log per test"),
    Artifact("tests", "processed", ("tests/*.h5",), "one ingested test per HDF5 file", "load_test", "save_test"),
    Artifact("logger", "processed", ("logger.json", "bench.toml"), "what later stages need of the manifest",
             "logger_info", "save_campaign_info"),
    Artifact("frf", "processed", ("frf/*.h5",), "the FRFs of each chirp test", "load_frf", "save_frf"),
    Artifact("steps", "processed", ("steps.json",), "the step metrics", "load_steps", "save_steps"),
    Artifact("model", "processed", ("model/",), "the identified bench and the fit (identified.toml, fit.h5)",
             "load_fit", "save_fit"),
    Artifact("modal", "processed", ("modal/",), "the modes of the campaign's gear pairs", "load_modal_rows"),
    Artifact("sensitivity", "processed", ("sensitivity/",), "the FRF families over gears and gains",
             "load_sensitivity"),
    Artifact("tuning", "processed", ("tuning/",), "the calibration: gain sets, margins, curves", "load_tuning"),
    Artifact("validation", "processed", ("validation.h5", "validation.json"), "measured against the model",
             "load_validation", "save_validation"),
    Artifact("verdict", "processed", ("verdict.json",), "the verdict: requirements met, pairs a set passes",
             "load_verdict", "save_verdict"),
    Artifact("hil", "processed", ("hil/",), "the HiL manoeuvres with the current and recommended gains",
             "load_hil_compare", "save_hil_compare"),
    Artifact("recommendation", "processed", ("recommendation.json", "gains.csv", "gains.json",
                                             "current_vs_recommended.csv"),
             "per gear pair: the verdict with the drive's gains, the gains to set and what they change",
             "load_recommendation", "save_recommendation"),
    Artifact("run", "processed", ("run.json",), "what the last benchcal run did", "load_run", "save_run"),
    Artifact("report", "report", ("index.html", "report.pdf"), "the campaign's report", save="save_report"),
)

BY_NAME: dict[str, Artifact] = {a.name: a for a in CATALOGUE}

#: The artifacts' names, in the catalogue's order.
ARTIFACTS: tuple[str, ...] = tuple(BY_NAME)


def artifact(name: str) -> Artifact:
    """The artifact called ``name``; ConfigError naming the known ones otherwise."""
    if name not in BY_NAME:
        from pipeline.errors import ConfigError

        msg = f"unknown result kind {name!r}; expected one of {', '.join(ARTIFACTS)}"
        raise ConfigError(msg)
    return BY_NAME[name]


def path_of(name: str, index: int = 0) -> tuple[str, ...]:
    """The parts of an artifact's ``index``-th file (``path_of("validation", 1) == ("validation.json",)``)."""
    return tuple(p for p in artifact(name).paths[index].split("/") if p)


@dataclass(frozen=True)
class Flow:
    """One stage's edges in a run: the artifacts it reads, uses and writes.

    Attributes
    ----------
    stage : str
        The stage (its module ``pipeline.stages.<stage>``).
    reads : tuple of str
        Artifacts it needs: their files enter its fingerprint, and a failure of their writer blocks it.
    writes : tuple of str
        Artifacts it writes (each artifact has one writer), and owns: stale files of them are removed.
    uses : tuple of str
        Artifacts it shows if they are there: they order it after their writers and enter its fingerprint,
        but a failure there does not block it.
    reads_requirements : bool
        Whether the run's requirements file is one of its inputs.
    sees : tuple of str
        Artifacts it reads that do not enter its fingerprint: the report sees ``run.json``, which the runner
        writes anew every run (as an input it would put every report out of date).
    any_bench : bool
        Whether it takes a campaign on a described bench (``campaign.bench_model``, ``docs/bench-format.md``);
        the others model the paper's bench only, and a run leaves them out of such a campaign.
    """

    stage: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]
    uses: tuple[str, ...] = ()
    reads_requirements: bool = False
    sees: tuple[str, ...] = ()
    any_bench: bool = False


#: Every stage of a run, in the order they are declared (the runner orders them by their edges).
FLOWS: tuple[Flow, ...] = (
    Flow("ingest", ("raw",), ("tests", "logger"), any_bench=True),
    Flow("frf", ("tests", "logger"), ("frf",), any_bench=True),
    Flow("steps", ("tests",), ("steps",)),
    Flow("fit", ("frf", "tests", "logger"), ("model",), any_bench=True),
    Flow("modal", ("tests", "logger", "model"), ("modal",)),
    Flow("sensitivity", ("logger", "model"), ("sensitivity",)),
    Flow("tune", ("tests", "logger", "model"), ("tuning",), reads_requirements=True, any_bench=True),
    Flow("validate", ("tests", "frf", "logger", "model"), ("validation",), reads_requirements=True),
    # uses, not reads: a failed validation or calibration is part of the verdict, not a reason to have none
    Flow("verdict", (), ("verdict",), uses=("validation", "tuning")),
    Flow("hil_compare", ("logger", "model", "tuning"), ("hil",)),
    Flow("recommend", (), ("recommendation",), uses=("tuning", "validation", "hil")),
    Flow("report", ("tests", "logger"), ("report",),
         uses=("frf", "steps", "model", "modal", "sensitivity", "tuning", "validation", "verdict", "hil",
               "recommendation"),
         sees=("run",), any_bench=True),
)


def flow_of(stage: str) -> Flow:
    """The flow of ``stage``."""
    return next(f for f in FLOWS if f.stage == stage)


#: The store's members by the artifact they read or write (beyond each artifact's ``load`` and ``save``), so
#: that a stage's access can be held to its flow (:class:`DeclaredStore`).  Members not named here touch no
#: artifact (the campaign's name and folders, ``params_source``).
MEMBERS: dict[str, tuple[str, ...]] = {
    "raw": ("raw", "is_raw_campaign"),
    "tests": ("load_test", "save_test", "load_entry", "entries", "load_provenance", "iter_tests", "test_ids",
              "require_tests", "tests_dir", "test_path"),
    "logger": ("logger_info", "save_campaign_info", "prior_params", "prior_params_file", "bench_path",
               "logger_path", "described_bench"),
    "frf": ("load_frf", "save_frf", "frf_settings", "frf_segments", "frf_ids", "frf_path"),
    "steps": ("load_steps", "save_steps", "steps_path"),
    "model": ("load_fit", "save_fit", "save_bench_fit", "identified_values", "model_params", "model_params_file",
              "identified_path", "fit_path"),
    "modal": ("load_modal_rows",),
    "sensitivity": ("load_sensitivity",),
    "tuning": ("load_tuning", "load_tuning_curves", "load_tuning_grid", "tuning_path"),
    "validation": ("load_validation", "save_validation", "load_validation_arrays", "validation_path",
                   "validation_summary_path"),
    "verdict": ("load_verdict", "save_verdict", "verdict"),
    "hil": ("load_hil_compare", "save_hil_compare", "load_hil_summary"),
    "recommendation": ("load_recommendation", "save_recommendation", "gains_table_path", "recommendation"),
    "run": ("load_run", "save_run", "run_path"),
    "report": ("save_report", "has_report", "html_path", "pdf_path"),
}
#: Members that read more than their own artifact: what else they need.
_ALSO: dict[str, tuple[str, ...]] = {"model_params": ("logger",), "model_params_file": ("logger",),
                                     "verdict": ("validation", "tuning"),
                                     "recommendation": ("validation", "tuning", "hil")}


def artifacts_of(member: str) -> tuple[str, ...]:
    """The artifacts a store member touches (empty: none)."""
    own = tuple(a for a, names in MEMBERS.items() if member in names)
    return own + _ALSO.get(member, ())


class DeclaredStore:
    """A campaign store held to a stage's flow: what the stage reads, uses and writes, and nothing else.

    Reading an artifact needs it among the flow's reads, uses, sees or writes; saving needs it among the writes;
    anything else is refused, naming the stage, the member and the artifact.  The runner hands each stage
    this view, so that a stage that reads an artifact its flow does not declare (and its fingerprint would
    not see) fails at once, instead of being skipped as up to date when that artifact changes.
    """

    def __init__(self, store: object, flow: Flow) -> None:
        self._store, self._flow = store, flow
        self._readable = {*flow.reads, *flow.uses, *flow.writes, *flow.sees}

    def __getattr__(self, member: str) -> object:
        from pipeline.errors import ConfigError

        touched = artifacts_of(member)
        writing = member.startswith("save_")
        allowed = set(self._flow.writes) if writing else self._readable
        for a in touched:
            if a not in allowed:
                msg = (f"stage {self._flow.stage}: {member} {'writes' if writing else 'reads'} {a!r}, which its "
                       f"flow in pipeline/io/catalogue.py does not declare")
                raise ConfigError(msg)
        value = getattr(self._store, member)
        if member in _BY_NAME:                        # the artifact is the first argument: check that one
            allowed = set(self._flow.writes) if member == "save_doc" else self._readable

            def by_name(name: str, *args: Any) -> object:
                if name not in allowed:
                    msg = f"stage {self._flow.stage}: {member} {name!r}, an artifact its flow does not declare"
                    raise ConfigError(msg)
                return value(name, *args)
            return by_name
        return value


#: Store members that take the artifact's name as their first argument.
_BY_NAME = ("folder", "load_doc", "save_doc")
