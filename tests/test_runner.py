"""The campaign runner: every stage from raw logs to report, incremental, interruptible, isolated, batch
over local processes and over a real Dask cluster."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.io.fingerprint import campaign_lock
from pipeline.runner.execute import BLOCKED, FAILED, RAN, UP_TO_DATE, run_campaign, run_campaigns
from pipeline.runner.plan import STAGE_NAMES, RunSettings
from pipeline.stages.synth import synth_campaign

#: What every full run writes (relative to processed/NAME, and to reports/NAME).
OUTPUTS = ("tests/ol_chirp.h5", "tests/rst_step.h5", "frf/rst_chirp.h5", "steps.json", "model/identified.toml",
           "model/fit.h5", "modal/modal.csv", "sensitivity/sensitivity.h5", "tuning/tuning.json",
           "tuning/tuning_grid.h5", "validation.h5", "recommendation.json", "gains.csv", "gains.json", "run.json")

#: Campaign-level: `make test-fast` leaves these out.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short synthetic campaign (10 s chirps)."""
    root = tmp_path_factory.mktemp("runner_raw")
    synth_campaign(root / "c", seed=5, duration=10.0)
    return root / "c"


@pytest.fixture(scope="module")
def reference(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """One uninterrupted run of ``raw``: (processed/c, reports/c)."""
    root = tmp_path_factory.mktemp("runner_ref")
    [r] = run_campaigns([raw], root / "processed", root / "reports", FAST)
    assert r.ok, r
    assert [s.status for s in r.stages] == [RAN] * len(STAGE_NAMES)
    return root / "processed" / "c", root / "reports" / "c"


#: The runner's tests test the runner: three fit starts instead of twelve (the fit's tests test the fit).
FAST = RunSettings(fit_starts=3)
STARTS = ["--fit-starts", "3"]


def _h5_equal(a: Path, b: Path) -> None:
    with h5py.File(a) as fa, h5py.File(b) as fb:
        names_a, names_b = [], []
        fa.visit(names_a.append)
        fb.visit(names_b.append)
        assert names_a == names_b, a
        for n in names_a:
            if isinstance(fa[n], h5py.Dataset):
                x, y = fa[n][...], fb[n][...]
                assert x.dtype == y.dtype, (a, n)
                assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), (a, n)
        assert {k: str(v) for k, v in fa.attrs.items()} == {k: str(v) for k, v in fb.attrs.items()}, a


def assert_same_outputs(p1: Path, p2: Path, r1: Path | None, r2: Path | None,
                        under: tuple[str, ...] | None = None) -> None:
    """Every result file of two runs has the same content (HDF5 by dataset and attribute, text exactly);
    the reports (if given) have the same sections and figures.  ``under``: only the results whose path
    starts with one of these."""
    def listing(root: Path) -> list[Path]:
        return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file() and ".benchcal" not in p.parts
                      and (under is None or str(p.relative_to(root)).startswith(under)))

    files1, files2 = listing(p1), listing(p2)
    assert files1
    assert files1 == files2
    for rel in files1:
        a, b = p1 / rel, p2 / rel
        if rel.suffix == ".h5":
            _h5_equal(a, b)
        elif rel.name != "run.json":          # run.json holds the run's timings
            assert a.read_bytes() == b.read_bytes(), rel
    if r1 is None or r2 is None:
        return
    h1, h2 = (r / "index.html" for r in (r1, r2))
    for needle in ("<section", "<figure", "<td"):
        assert h1.read_text().count(needle) == h2.read_text().count(needle), needle


def test_full_run_then_nothing_to_do(raw: Path, reference: tuple[Path, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    processed, report = reference
    for rel in OUTPUTS:
        assert (processed / rel).is_file(), rel
    assert (report / "index.html").is_file()
    assert (report / "report.pdf").is_file()
    run = json.loads((processed / "run.json").read_text())
    assert [s["stage"] for s in run["stages"]] == list(STAGE_NAMES)
    assert not run["failed"]
    # a second run with nothing changed does no stage work and says so
    mtimes = {p: p.stat().st_mtime_ns for p in processed.rglob("*.h5")}
    rc = main(["run", str(raw), "--processed", str(processed.parent), "--reports", str(report.parent), *STARTS])
    out, err = capsys.readouterr()
    assert rc == 1                             # all ran; the drive's Table 3 gains miss Table 2 on the model
    assert "not met: c: requirements with the drive's gains: " in err
    assert "nothing to do: every stage is up to date" in out
    assert out.count(f" {UP_TO_DATE} ") == len(STAGE_NAMES)
    # the closing lines: the verdict per pair, the gains to set with units and where they are, the report
    assert "c: 5:5 with the drive's gains: " in out
    # each requirement the verdict failed, with its value, its limit and where the value is from
    from pipeline.formatting import format_value

    failed = json.loads((processed / "verdict.json").read_text())["failed"]
    assert failed
    for q in failed:
        assert (f"{q['metric']} {format_value(q['value'])} {'>' if q['kind'] == 'max' else '<'} limit "
                f"{format_value(q['limit'])} ({q['source']})") in out, q
    [line] = [x for x in out.splitlines() if x.startswith("c: 5:5 set on the drive: ")]
    with (processed / "gains.csv").open() as f:
        row = next(r for r in csv.DictReader(f) if r["pair"] == "5:5")
    said = re.search(r"Kp (\S+) N m/\(rad/s\), Ki (\S+) N m/rad, Kd (\S+) N m/\(rad/s\^2\), tF (\S+) s", line)
    assert said is not None, line
    assert [float(v) for v in said.groups()] == [float(row[k]) for k in ("kp", "ki", "kd", "tf")], line
    assert f"c: gains table: {processed / 'gains.csv'} (units" in out
    assert f"c: report {report / 'index.html'}" in out
    assert "c: next: " in out
    assert "c: ok" not in out + err
    assert {p: p.stat().st_mtime_ns for p in processed.rglob("*.h5")} == mtimes


def test_a_no_op_run_imports_no_stage_and_no_heavy_library(raw: Path, reference: tuple[Path, Path]) -> None:
    from tests.test_architecture import heavy_imports

    processed, report = reference
    assert heavy_imports(["run", str(raw), "--processed", str(processed.parent), "--reports", str(report.parent),
                          *STARTS]) == []


def test_a_change_reruns_what_depends_on_it(raw: Path, reference: tuple[Path, Path], tmp_path: Path) -> None:
    processed, report = reference
    p2, r2 = tmp_path / "processed", tmp_path / "reports"
    shutil.copytree(processed, p2 / "c")
    shutil.copytree(report, r2 / "c")
    # a changed output is noticed: the frf file of one test edited by hand
    with h5py.File(p2 / "c" / "frf" / "rst_chirp.h5", "r+") as f:
        f["G6_RST/H"][0] = 0
    r = run_campaign(raw, p2, r2, FAST, only=("ingest", "frf", "steps"))
    assert [s.status for s in r.stages[:3]] == [UP_TO_DATE, RAN, UP_TO_DATE]
    _h5_equal(p2 / "c" / "frf" / "rst_chirp.h5", processed / "frf" / "rst_chirp.h5")
    # the FRFs were rewritten with the same content, so the fit (whose inputs they are) is still up to date
    r = run_campaign(raw, p2, r2, FAST, only=("fit",))
    assert r.stages[STAGE_NAMES.index("fit")].status == UP_TO_DATE
    # --force reruns a stage that is up to date
    r = run_campaign(raw, p2, r2, FAST, only=("steps",), force=True)
    assert r.stages[STAGE_NAMES.index("steps")].status == RAN
    # a different setting (the requirements) reruns tune and validate only
    req = tmp_path / "req.toml"
    req.write_text("G6_RST_peak_max = 1.4\n")
    rc = main(["run", str(raw), "--processed", str(p2), "--reports", str(r2), *STARTS, "--requirements", str(req),
               "--only", "tune,validate"])
    state = json.loads((p2 / "c" / "run.json").read_text())
    statuses = {s["stage"]: s["status"] for s in state["stages"]}
    assert statuses["tune"] == RAN
    assert statuses["validate"] == RAN
    assert rc in (0, 1)


def test_killed_run_continues_to_the_same_outputs(raw: Path, reference: tuple[Path, Path], tmp_path: Path) -> None:
    processed, report = reference
    cmd = [sys.executable, "-m", "pipeline.cli", "run", str(raw), "--processed", str(tmp_path / "processed"),
           "--reports", str(tmp_path / "reports"), *STARTS]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = tmp_path / "processed" / "c" / ".benchcal" / "state.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if state.is_file() and '"fit"' in state.read_text():
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    os.kill(proc.pid, signal.SIGKILL)            # no clean-up at all: the harshest interruption
    proc.wait()
    assert not (tmp_path / "processed" / "c" / "validation.h5").exists()
    r = run_campaign(raw, tmp_path / "processed", tmp_path / "reports", FAST)
    assert r.ok
    status = {s.stage: s.status for s in r.stages}
    assert status["ingest"] == status["frf"] == status["fit"] == UP_TO_DATE
    assert status["validate"] == status["report"] == RAN
    assert not list((tmp_path / "processed").rglob(".*.tmp"))
    assert_same_outputs(processed, tmp_path / "processed" / "c", report, tmp_path / "reports" / "c")


def test_lock_keeps_a_second_run_off(raw: Path, tmp_path: Path) -> None:
    with campaign_lock(tmp_path / "processed" / "c" / ".benchcal" / "lock", "test"):
        r = run_campaign(raw, tmp_path / "processed", tmp_path / "reports")
    assert not r.ok
    assert "another benchcal run holds" in r.error
    assert f"pid {os.getpid()}" in r.error


def test_failures_are_isolated(raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A campaign with a bad manifest, one with a missing log: the rest goes on, the report says why."""
    bad = tmp_path / "raw" / "bad"
    bad.mkdir(parents=True)
    (bad / "campaign.toml").write_text("[campaign\n")
    part = tmp_path / "raw" / "part"
    shutil.copytree(raw, part)
    (part / "rst_step.mcap").unlink()
    rc = main(["run", str(bad), str(part), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"),
               "--only", "ingest,frf,steps,validate,report"])
    captured = capsys.readouterr()
    assert rc == 3                             # a campaign failed: that outranks any verdict
    assert "bad: finished with failures" in captured.err
    assert "FAILED  part ingest rst_step" in captured.err
    [b, p] = json.loads((tmp_path / "p" / "bad" / "run.json").read_text()), \
        json.loads((tmp_path / "p" / "part" / "run.json").read_text())
    status_b = {s["stage"]: s["status"] for s in b["stages"]}
    assert status_b["ingest"] == FAILED
    assert status_b["frf"] == BLOCKED
    assert status_b["report"] == BLOCKED
    assert "rst_step.mcap" in p["failed"]["ingest rst_step"]
    html = (tmp_path / "r" / "part" / "index.html").read_text()
    assert "ingest rst_step" in html
    assert "rst_step.mcap" in html
    assert (tmp_path / "p" / "part" / "validation.h5").is_file()


def test_dask_cluster_gives_the_local_outputs(raw: Path, reference: tuple[Path, Path], tmp_path: Path) -> None:
    """Two campaigns on a Dask cluster: the numerical stages give the local run's outputs to the last bit (the
    analyses and the report after them are the same code in either case, and are left out to save a minute)."""
    from distributed import LocalCluster

    processed, _ = reference
    other = tmp_path / "raw" / "d"
    shutil.copytree(raw, tmp_path / "raw" / "c")
    synth_campaign(other, seed=6, duration=5.0)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        rc = main(["run", str(tmp_path / "raw" / "c"), str(other), "--dask", cluster.scheduler_address, *STARTS,
                   "--only", "ingest,frf,steps,fit,validate",
                   "--processed", str(tmp_path / "processed"), "--reports", str(tmp_path / "reports")])
    assert rc == 1                             # nothing failed; a requirement is not met
    assert_same_outputs(processed, tmp_path / "processed" / "c", None, None,
                        under=("tests", "frf", "steps.json", "model", "validation.h5", "logger.json"))
    assert (tmp_path / "processed" / "d" / "validation.h5").is_file()


def test_bad_arguments(raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(raw), "--only", "fft", "--processed", str(tmp_path)]) == 2
    assert "unknown stage 'fft'" in capsys.readouterr().err
    assert main(["run", str(raw), "--tune-mode", "best", "--processed", str(tmp_path)]) == 2
    assert "--tune-mode" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "nope"), "--processed", str(tmp_path / "p")]) == 2     # bad input
    captured = capsys.readouterr()
    assert captured.err.strip() == f"error: {tmp_path / 'nope'}: no such folder"
    assert "nothing to do" not in captured.out


def test_the_gains_to_set_are_one_answer_everywhere(raw: Path, reference: tuple[Path, Path], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """The recommended gains read the same from the terminal's closing lines, the HTML, the PDF's text,
    gains.csv, the index and recommendation.json: one stored result, rendered five times."""
    import re

    from pypdf import PdfReader

    processed, report = reference
    rec = json.loads((processed / "recommendation.json").read_text())
    [pair] = [p for p in rec["pairs"] if (p.get("recommended") or {}).get("gains")]
    stored = pair["recommended"]["gains"]
    want = [stored[k] for k in ("kp", "ki", "kd", "tf")]
    assert all(float(f"{v:.4g}") == v for v in want)                 # rounded to the drive's 4 digits
    # the terminal
    main(["run", str(raw), "--processed", str(processed.parent), "--reports", str(report.parent), *STARTS])
    out, _ = capsys.readouterr()
    [line] = [x for x in out.splitlines() if x.startswith(f"c: {pair['pair']} set on the drive: ")]
    terminal = [float(v) for v in re.findall(r"(?:Kp|Ki|Kd|tF) (\S+) ", line)]
    # gains.csv
    with (processed / "gains.csv").open() as f:
        row = next(r for r in csv.DictReader(f) if r["pair"] == pair["pair"])
    table = [float(row[k]) for k in ("kp", "ki", "kd", "tf")]
    # the HTML: the row of the gains to set, by the full values it keeps for machines
    html = (report / "index.html").read_text()
    block = html[html.index("The gains to set on the drive"):]
    block = block[:block.index("</table>")]
    cells = re.findall(r'data-value="([^"]+)"', block)
    page = [float(v) for v in cells[1:5]]                             # after the set number
    # the PDF's text: each gain as printed, whole, on the first pages
    text = " ".join(p.extract_text() for p in PdfReader(report / "report.pdf").pages[:4])
    printed = [f"{v:.4g}" for v in want]
    assert all(re.search(rf"(?<![\d.]){re.escape(t)}(?![\d])", text) for t in printed), (printed, text[:2000])
    # the index
    assert main(["index", str(processed), "--reports", str(report.parent), "--out", str(tmp_path / "idx")]) in (0, 4)
    capsys.readouterr()
    with (tmp_path / "idx" / "index.csv").open() as f:
        [irow] = list(csv.DictReader(f))
    index = [float(v) for v in re.findall(r"(?:Kp|Ki|Kd|tF) ([^,;]+)", irow["recommended"])]
    assert terminal == table == page == index == want
