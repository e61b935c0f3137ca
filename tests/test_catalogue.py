"""The artifact catalogue (pipeline/io/catalogue.py): the store, the runner's graph and the docs agree with it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pipeline.errors import ConfigError
from pipeline.io.campaign import CampaignStore
from pipeline.io.catalogue import ARTIFACTS, CATALOGUE, Artifact
from pipeline.runner.plan import STAGES, Stage, ordered

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _table(text: str, header: str) -> list[list[str]]:
    """The rows of the Markdown table whose header line starts with ``header``, cells stripped."""
    lines = text.split(header, 1)[1].splitlines()[2:]
    rows = []
    for line in lines:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


@pytest.mark.parametrize("art", CATALOGUE, ids=lambda a: a.name)
def test_every_method_the_catalogue_names_is_the_store_s(art: Artifact) -> None:
    for method in (art.load, art.save):
        assert method is None or callable(getattr(CampaignStore, method, None)), f"{art.name}: {method}"


def test_the_stage_graph_names_only_catalogue_artifacts_and_each_is_written_once() -> None:
    written = [a for s in STAGES for a in s.writes]
    assert sorted(written) == sorted(set(written))
    assert set(written) | {"raw", "run"} == set(ARTIFACTS)          # raw is the input, run the runner's own
    assert {a for s in STAGES for a in (*s.reads, *s.uses)} <= set(ARTIFACTS)
    with pytest.raises(ConfigError, match="unknown result kind 'frfs'"):
        ordered((Stage("x", ("frfs",), ()),))


def test_the_store_lists_and_owns_what_the_catalogue_says(tmp_path: Path) -> None:
    store = CampaignStore.at(tmp_path / "raw" / "c", tmp_path / "processed", tmp_path / "reports")
    made = {"tests/a.h5", "tests/b.h5", "tests/notes.txt", "frf/a.h5", "logger.json", "steps.json",
            "model/fit.h5", "model/identified.toml", "tuning/tuning.json", "validation.json", "run.json"}
    for rel in made:
        (store.processed / rel).parent.mkdir(parents=True, exist_ok=True)
        (store.processed / rel).write_text("x")
    listed = {a: [p.relative_to(store.processed).as_posix() for p in store.files(a)] for a in ARTIFACTS
              if a not in ("raw", "report")}
    assert listed["tests"] == ["tests/a.h5", "tests/b.h5"]                  # the pattern, not every file
    assert listed["logger"] == ["logger.json"]                              # bench.toml absent
    assert listed["model"] == ["model/fit.h5", "model/identified.toml"]
    assert listed["validation"] == ["validation.json"]
    assert listed["modal"] == []
    assert store.owned("tests") == [store.tests_dir]
    assert store.owned("validation") == [store.validation_path, store.validation_summary_path]
    assert store.test_path("a") == store.processed / "tests" / "a.h5"
    assert store.frf_ids() == ["a"]


def test_the_docs_list_the_catalogue_and_the_graph() -> None:
    arch = (DOCS / "architecture.md").read_text()
    rows = _table(arch, "| artifact | where | holds |")
    assert [r[0].strip("`") for r in rows] == list(ARTIFACTS)
    for row, art in zip(rows, CATALOGUE, strict=True):
        assert row[2] == art.holds
        for spec in art.paths:
            assert Path(spec).name.replace("*", "") in row[1] if spec else row[1].endswith("NAME/`")
    stages = _table(arch, "| stage | reads | writes |")
    assert [r[0] for r in stages] == [s.name for s in STAGES]
    for row, s in zip(stages, STAGES, strict=True):
        assert re.findall(r"[a-z_]+", row[1].split(";")[0].split("(")[0]) == list(s.reads), s.name
        assert [w.strip() for w in row[2].split(",")] == list(s.writes), s.name
    layout = (DOCS / "processed-format.md").read_text().split("```", 2)[1]
    for art in CATALOGUE:
        if art.root == "processed":
            for spec in art.paths:
                assert spec.split("*")[0] in layout, spec


def test_every_report_section_needs_catalogue_artifacts_and_the_report_uses_them() -> None:
    from pipeline.report.sections import SECTIONS

    assert len({s.key for s in SECTIONS}) == len(SECTIONS)
    needed = {a for s in SECTIONS for a in s.needs}
    assert needed <= set(ARTIFACTS)
    from pipeline.io.catalogue import flow_of

    report = flow_of("report")
    # what a section shows is in the report's fingerprint, except what it only sees (run.json, which the runner
    # writes anew every run; the summary lists its failures)
    assert needed <= {*report.reads, *report.uses, *report.sees}
    assert needed - set(report.sees) <= {*report.reads, *report.uses}


def test_the_run_settings_hooks_name_stages_of_the_flow_and_one_file_documents_round_trip(tmp_path: Path) -> None:
    from pipeline.io.catalogue import FLOWS
    from pipeline.runner.plan import _FROM_RUN

    assert set(_FROM_RUN) <= {f.stage for f in FLOWS}
    assert [s.name for s in STAGES] == [f.stage for f in FLOWS]          # declared in data-flow order already
    store = CampaignStore.at(tmp_path / "raw" / "c", tmp_path / "processed", tmp_path / "reports")
    assert store.load_doc("verdict") is None
    path = store.save_doc("verdict", {"met": True, "margin": float("nan")})
    assert path == store.processed / "verdict.json"
    assert store.load_doc("verdict") == {"met": True, "margin": None}      # strict JSON: NaN as null


def test_a_stage_reads_and_writes_only_what_its_flow_declares(tmp_path: Path) -> None:
    """The runner's view of the store refuses an undeclared read or write, naming stage, member and artifact."""
    from pipeline.io.catalogue import MEMBERS, DeclaredStore, artifacts_of, flow_of

    store = CampaignStore.at(tmp_path / "raw" / "c", tmp_path / "processed", tmp_path / "reports")
    steps = DeclaredStore(store, flow_of("steps"))                       # reads tests, writes steps
    assert steps.name == "c"
    assert steps.test_ids() == []
    with pytest.raises(ConfigError, match="stage steps: load_fit reads 'model', which its flow"):
        steps.load_fit()
    with pytest.raises(ConfigError, match="stage steps: save_test writes 'tests'"):
        steps.save_test(None)
    with pytest.raises(ConfigError, match="folder 'tuning', an artifact its flow does not declare"):
        steps.folder("tuning")
    with pytest.raises(ConfigError, match="save_doc 'verdict'"):
        steps.save_doc("verdict", {})
    assert steps.load_doc("steps") is None
    assert artifacts_of("model_params") == ("model", "logger")
    members = [m for names in MEMBERS.values() for m in names]
    assert len(members) == len(set(members))
    assert {m for m in members if not hasattr(CampaignStore, m) and m not in ("raw",)} == set()
