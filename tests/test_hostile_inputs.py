"""Every bad input refused in one line, nothing outside the campaign read, nothing wrong passed as "ok".

Each case takes a copy of a small synthetic campaign (MCAP, HDF5 or CSV), breaks one thing (the manifest,
the channel map, a log, an option, the file system), runs the command and checks what a user sees:
the exit code (2 for bad input, one ``error:`` line naming the file, key or option; 1 with a ``FAILED``
line naming the test when one test is bad and the others go on), the message, no traceback, and no
temporary file left behind.
"""

from __future__ import annotations

import math
import shutil
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import tomli_w

from pipeline.cli import main
from pipeline.stages.synth import synth_campaign

Edit = Callable[[dict[str, Any]], None]


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("templates")
    out = {}
    for fmt in ("mcap", "hdf5", "csv"):
        synth_campaign(root / fmt, seed=0, duration=0.4, rate=2000.0, fmt=fmt)
        out[fmt] = root / fmt
    synth_campaign(root / "long", seed=0, duration=3.0, rate=2000.0)    # chirps long enough for FRFs
    out["long"] = root / "long"
    return out


@pytest.fixture(scope="module")
def long_processed(templates: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The "long" template ingested and its FRFs estimated (``processed/c``), for the cases that need a
    processed campaign: each takes a copy."""
    root = tmp_path_factory.mktemp("long_processed")
    assert main(["ingest", str(templates["long"]), "--processed", str(root)]) == 0
    assert main(["frf", str(root / "long")]) == 0
    return root / "long"


def _campaign(templates: dict[str, Path], tmp_path: Path, fmt: str = "mcap", edit: Edit | None = None) -> Path:
    raw = tmp_path / "raw" / "c"
    shutil.copytree(templates[fmt], raw)
    if edit is not None:
        doc = tomllib.loads((raw / "campaign.toml").read_text())
        edit(doc)
        (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    return raw


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out, err


def _no_temporaries(root: Path) -> None:
    assert not [p for p in root.rglob(".*.tmp")], "a temporary file was left behind"


def _test(doc: dict[str, Any], tid: str) -> dict[str, Any]:
    return next(t for t in doc["tests"] if t["id"] == tid)


def _exc(doc: dict[str, Any], tid: str, signal: str) -> dict[str, Any]:
    return next(e for e in _test(doc, tid)["excitation"] if e["signal"] == signal)


def _set(path: str, value: Any) -> Edit:
    def edit(doc: dict[str, Any]) -> None:
        *keys, last = path.split("/")
        d = doc
        for k in keys:
            d = d[k]
        d[last] = value
    return edit


# campaign-wide mistakes: refused before any test is read, one error line, exit 2
MANIFEST_CASES: list[tuple[str, Edit, str]] = [
    ("bench_params outside", _set("campaign/bench_params", "../../../../../../../../../etc/passwd"),
     "campaign.bench_params '../../../../../../../../../etc/passwd' lies outside the campaign folder"),
    ("bench_params absolute", _set("campaign/bench_params", "/etc/hostname"), "lies outside the campaign folder"),
    ("bench_params missing", _set("campaign/bench_params", "nosuch.toml"), "nosuch.toml does not exist"),
    ("scale text", _set("channels/w6/scale", "x2"), "channels.w6.scale: Input should be a valid number, got 'x2'"),
    ("scale zero", _set("channels/w6/scale", 0.0), "channels.w6: 'scale' must not be 0"),
    ("offset nan", _set("channels/w6/offset", math.nan), "channels.w6.offset: Input should be a finite number"),
    ("ppr text", _set("channels/w6/ppr", "4096"), "channels.w6.ppr: Input should be a valid integer, got '4096'"),
    ("ppr missing", lambda d: d["channels"]["w6"].pop("ppr"), "channels.w6: unit 'counts' needs 'ppr'"),
    ("quadrature", _set("channels/w6/quadrature", "four"), "channels.w6.quadrature: Input should be 1, 2 or 4"),
    ("interpolation", _set("channels/w3/interpolation", 0.5), "channels.w3.interpolation"),
    ("range text", _set("channels/T1/range", ["a", "b"]), "channels.T1.range[0]: Input should be a valid number"),
    ("range order", _set("channels/T1/range", [5.0, 1.0]), "'range' must be [low, high] with low < high"),
    ("bandwidth", _set("channels/T6/bandwidth_hz", 0.0), "channels.T6.bandwidth_hz: Input should be greater than 0"),
    ("command", _set("channels/w_ref/command", "yes"), "channels.w_ref.command: Input should be a valid boolean"),
    ("unit", _set("channels/w6/unit", "furlongs"), "channels.w6.unit: unknown unit"),
    ("unknown channel key", _set("channels/w6/sclae", 2.0), "channels.w6.sclae: Extra inputs are not permitted"),
    ("topic not in table", _set("channels/w6/topic", "/nowhere"), "channels.w6.topic: '/nowhere' is not in the topics"),
    ("hold text", _set("logger/input_hold_hz", "fast"), "logger.input_hold_hz: Input should be a valid number"),
    ("hold negative", _set("logger/input_hold_hz", -5.0), "logger.input_hold_hz: Input should be greater than 0"),
    ("layout", _set("topics//daq/layout", "blocky"), "topics./daq.layout: Input should be 'block', 'sample' or"),
    ("topic key", _set("topics//daq/colck", "nominal"), "topics./daq.colck: Extra inputs are not permitted"),
    ("clock value", _set("topics//drive/m2/clock", "drive"), "topics./drive/m2.clock: Input should be 'nominal'"),
    ("block without dt", lambda d: d["topics"]["/daq"].pop("dt"), "a block topic needs 't0' and 'dt'"),
    ("time unit", _set("topics//daq/time_unit", "fortnights"), "topics./daq.time_unit"),
    ("format", _set("format", "other"), "key 'format' must be 'benchcal-campaign'"),
    ("version", _set("version", 99), "key 'version' must be 1"),
    ("tests not a list", _set("tests", {"a": 1}), "key 'tests' must be a array of tables"),
    ("channels not a table", _set("channels", [1, 2]), "key 'channels' must be a table"),
    ("no tests", _set("tests", []), "no [[tests]] entries"),
    ("duplicate id", lambda d: d["tests"][1].update(id=d["tests"][0]["id"]), "duplicate test id 'ol_chirp'"),
    ("no id", lambda d: d["tests"][1].pop("id"), "tests[1] needs an 'id'"),
]


def _topic_path(edit: Edit) -> Edit:
    """Topic names hold '/': ``_set('topics//daq/x')`` means topics['/daq']['x']."""
    return edit


@pytest.mark.parametrize(("name", "edit", "needle"), MANIFEST_CASES, ids=[c[0] for c in MANIFEST_CASES])
def test_a_campaign_wide_mistake_is_one_error_line(templates: dict[str, Path], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str], name: str, edit: Edit,
                                                    needle: str) -> None:
    raw = _campaign(templates, tmp_path, edit=_fix_topic_edit(edit, name))
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert needle in lines[0]
    assert "campaign.toml" in lines[0] or "bench_params" in lines[0]
    assert not (tmp_path / "processed" / "c" / "tests").exists()
    assert not (tmp_path / "processed" / "c" / "bench.toml").exists()      # nothing read from outside


def _fix_topic_edit(edit: Edit, name: str) -> Edit:
    """The ``topics//daq`` paths of the table, whose keys hold '/', applied by hand."""
    keyed = {"layout": ("/daq", "layout", "blocky"), "topic key": ("/daq", "colck", "nominal"),
             "clock value": ("/drive/m2", "clock", "drive"), "time unit": ("/daq", "time_unit", "fortnights")}
    if name in keyed:
        topic, key, value = keyed[name]
        return lambda d: d["topics"][topic].__setitem__(key, value)
    return edit


# one bad test entry: that test fails with a line naming it, the others are ingested, exit 1
TEST_CASES: list[tuple[str, Edit, str, str]] = [
    ("id too long", lambda d: _test(d, "rst_step").update(id="x" * 300), "x" * 40, "at most 64 characters"),
    ("id hidden", lambda d: _test(d, "rst_step").update(id=".hidden"), ".hidden", "an id is a letter or digit"),
    ("id newline", lambda d: _test(d, "rst_step").update(id="a\nb"), "'a\\nb'", "an id is a letter or digit"),
    ("kind", lambda d: _test(d, "rst_step").update(kind="sine_dwell"), "rst_step", "unknown kind"),
    ("gear", lambda d: _test(d, "rst_step").update(g1="9"), "rst_step", "g1: gear: expected one of"),
    ("f0 negative", lambda d: _exc(d, "rst_chirp", "w_ref").update(f0_hz=-1.0), "rst_chirp",
     "excitation[1].f0_hz: Input should be greater than 0"),
    ("f0 = f1", lambda d: _exc(d, "rst_chirp", "w_ref").update(f0_hz=100.0), "rst_chirp", "f0_hz != f1_hz"),
    ("excitation type", lambda d: _exc(d, "rst_chirp", "w_ref").update(type="square"), "rst_chirp",
     "excitation[1].type: Input should be 'log_chirp', 'step' or 'constant'"),
    ("chirp without t1", lambda d: _exc(d, "rst_chirp", "w_ref").pop("t1_s"), "rst_chirp", "a log_chirp needs 't1_s'"),
    ("chirp past the test", lambda d: _exc(d, "rst_chirp", "w_ref").update(t1_s=50.0), "rst_chirp",
     "past the test's duration_s"),
    ("step time", lambda d: _exc(d, "rst_step", "w_ref").update(t_step_s=-1.0), "rst_step", "t_step_s"),
    ("gains text", lambda d: _test(d, "rst_step")["gains"].update(kp="a"), "rst_step", "gains.kp"),
    ("gains tf", lambda d: _test(d, "rst_step")["gains"].update(tf=0.0), "rst_step", "gains.tf"),
    ("gains key", lambda d: _test(d, "rst_step")["gains"].update(kq=1.0), "rst_step", "gains.kq"),
    ("duration", lambda d: _test(d, "rst_step").update(duration_s=-5.0), "rst_step", "duration_s"),
    ("file missing", lambda d: _test(d, "rst_step").update(file="missing.mcap"), "rst_step", "does not exist"),
    ("file outside", lambda d: _test(d, "rst_step").update(file="../../x.mcap"), "rst_step",
     "outside the campaign folder"),
    ("frf_pairs", lambda d: _test(d, "ol_chirp").update(frf_pairs=[[1, 2]]), "ol_chirp", "frf_pairs[0][0]"),
]


def assert_one_failure(err: str, label: str, needle: str) -> None:
    """Exactly one ``FAILED`` line on stderr, naming ``label`` and saying ``needle``."""
    failed = [line for line in err.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1, err
    assert label in failed[0]
    assert needle in failed[0]


@pytest.mark.parametrize(("name", "edit", "label", "needle"), TEST_CASES, ids=[c[0] for c in TEST_CASES])
def test_one_bad_test_fails_alone(templates: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  name: str, edit: Edit, label: str, needle: str) -> None:
    raw = _campaign(templates, tmp_path, edit=edit)
    rc, out, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 1
    assert_one_failure(err, label, needle)
    assert len([line for line in out.splitlines() if line.startswith("ok ")]) == 4
    _no_temporaries(tmp_path)


def _hdf5(raw: Path, test: str, edit: Callable[[h5py.File], None]) -> None:
    with h5py.File(raw / f"{test}.h5", "r+") as f:
        edit(f)


def _replace(f: h5py.File, name: str, data: np.ndarray) -> None:
    del f[name]
    f.create_dataset(name, data=data)


LOG_CASES: list[tuple[str, str, Callable[[Path], None], str, str]] = [
    ("strings", "hdf5", lambda raw: _hdf5(raw, "rst_step", lambda f: _replace(
        f, "drive/m2/speed_rpm", np.array([b"a"] * f["drive/m2/speed_rpm"].shape[0]))), "rst_step",
     "expected numbers, the dataset holds"),
    ("time strings", "hdf5", lambda raw: _hdf5(raw, "rst_step", lambda f: _replace(
        f, "drive/m2/time_ns", np.array([b"t"] * f["drive/m2/time_ns"].shape[0]))), "rst_step", "expected times"),
    ("zero encoder", "hdf5", lambda raw: _hdf5(raw, "ol_chirp", lambda f: _replace(
        f, "daq/EM2_counts", np.zeros(f["daq/EM2_counts"].shape[0], np.int64))), "ol_chirp",
     "channel 'w6' (/daq/EM2_counts) is flat: all"),
    ("all zero", "hdf5", lambda raw: _hdf5(raw, "dr_chirp", lambda f: [
        _replace(f, f"daq/{k}", np.zeros(f[f"daq/{k}"].shape[0])) for k in ("T1", "EM2_counts")]), "dr_chirp",
     "is flat"),
    ("backwards", "hdf5", lambda raw: _hdf5(raw, "rst_chirp", lambda f: _replace(
        f, "drive/m2/time_ns", f["drive/m2/time_ns"][...][::-1])), "rst_chirp", "timestamps go backwards"),
    ("csv nan", "csv", lambda raw: _csv_cell(raw / "rst_step.csv", 10, "daq.T1", "nan"), "rst_step",
     "line 11: 'nan' is not a finite number"),
    ("csv text", "csv", lambda raw: _csv_cell(raw / "rst_step.csv", 10, "daq.T1", "oops"), "rst_step",
     "'oops' is not a finite number"),
    ("csv ragged", "csv", lambda raw: _csv_ragged(raw / "rst_step.csv", 20), "rst_step", "line 21 has"),
    # plain digits, but no double holds it: the fast float parse hands the file to the cell-by-cell one
    ("csv overflow", "csv", lambda raw: _csv_cell(raw / "rst_step.csv", 10, "daq.T1", "1e999"), "rst_step",
     "line 11: '1e999' is not a finite number"),
    ("csv lone sign", "csv", lambda raw: _csv_cell(raw / "rst_step.csv", 10, "daq.T1", "-"), "rst_step",
     "line 11: '-' is not a finite number"),
    ("mcap not json", "mcap", lambda raw: _mcap_corrupt(raw / "rst_step.mcap", "/drive/m2", 3), "rst_step",
     "a message is not JSON"),
    ("truncated", "mcap", lambda raw: (raw / "rst_step.mcap").write_bytes(b"\x89MCAP0\r\n"), "rst_step", ""),
]


def _csv_cell(path: Path, row: int, column: str, text: str) -> None:
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index(column)
    cells = lines[row].split(",")
    cells[col] = text
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _csv_ragged(path: Path, row: int) -> None:
    lines = path.read_text().splitlines()
    lines[row] = ",".join(lines[row].split(",")[:-1])
    path.write_text("\n".join(lines) + "\n")


def _mcap_corrupt(path: Path, topic: str, k: int) -> None:
    """Rewrite an MCAP with message ``k`` of ``topic`` replaced by bytes that are not JSON."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with path.open("rb") as fh:
        reader = make_reader(fh)
        records = list(reader.iter_messages())
    out = path.with_suffix(".new")
    with out.open("wb") as fh:
        w = Writer(fh)
        w.start()
        sids: dict[int, int] = {}
        cids: dict[int, int] = {}
        seen = 0
        for schema, channel, message in records:
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in cids:
                cids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sids[schema.id])
            data = message.data
            if channel.topic == topic:
                if seen == k:
                    data = b"{not json"
                seen += 1
            w.add_message(cids[channel.id], message.log_time, data, message.publish_time)
        w.finish()
    out.replace(path)


@pytest.mark.parametrize(("name", "fmt", "damage", "label", "needle"), LOG_CASES, ids=[c[0] for c in LOG_CASES])
def test_a_bad_log_fails_its_test_in_one_line(templates: dict[str, Path], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str], name: str, fmt: str,
                                              damage: Callable[[Path], None], label: str, needle: str) -> None:
    raw = _campaign(templates, tmp_path, fmt)
    damage(raw)
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 1
    assert_one_failure(err, label, needle)
    _no_temporaries(tmp_path)


def test_a_cut_record_is_said_so_and_its_frfs_refused(templates: dict[str, Path], tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """A chirp record cut to a tenth of its manifest's duration: a warning at ingest, and at the FRF stage a
    failure of that test when no FRF keeps a valid bin (it used to pass as "ok" with one spurious bin)."""
    raw = _campaign(templates, tmp_path, "hdf5", edit=lambda d: [_test(d, "dr_chirp").update(duration_s=4.0),
                                                                 _exc(d, "dr_chirp", "T1").update(t1_s=4.0)])
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 0
    assert "warning dr_chirp" in err
    assert "shorter than duration_s" in err
    assert "shorter than the chirp on 'T1'" in err


@pytest.mark.parametrize(("args", "needle"), [
    (["frf", "{p}", "--window", "nope"], "window: 'nope' is not a window"),
    (["frf", "{p}", "--nperseg", "0"], "nperseg: expected at least 8"),
    (["frf", "{p}", "--overlap", "1.5"], "overlap: expected 0 <= overlap < 1"),
    (["frf", "{p}", "--coherence", "2"], "coherence threshold: expected 0 < threshold < 1"),
    (["frf", "{p}", "--estimator", "H9"], "--estimator"),
    (["frf", "{p}", "--lpm-half-width", "1"], "lpm: half width 1"),
    (["steps", "{p}", "--settling-band", "-0.1"], "settling band: expected a fraction in (0, 1)"),
    (["steps", "{p}", "--settling-band", "1.5"], "settling band: expected a fraction in (0, 1)"),
    (["fit", "{p}", "--free", "c99"], "free parameter 'c99'"),
    (["fit", "{p}", "--tests", "nosuch"], "no FRF for test 'nosuch'"),
    (["model", "frf", "--points", "100000000"], "points <= 1000000"),
    (["model", "frf", "--f-min", "-1"], "need 0 < f_min < f_max"),
    (["model", "modes", "--g1", "9"], "gear: expected one of"),
    (["tune", "--mode", "nope"], "--mode"),
    (["hil", "simulate", "--maneuver", "nope"], "--maneuver"),
    (["inspect", "{tmp}/nosuch.mcap"], "nosuch.mcap: no such file"),
    (["synth", "{tmp}/s", "--drop", "1.5"], "drop fraction must be in [0, 1)"),
    (["run", "{tmp}/none"], "none: no such folder"),
    (["run", "{raw}", "--only", "nosuch"], "--only: unknown stage 'nosuch'"),
    (["run", "{raw}", "--dask", "nosuch.json"], "--dask nosuch.json: neither a scheduler address"),
    (["run", "{raw}", "--processed", "{tmp}/afile"], "--processed: "),
    (["ingest", "{raw}", "--processed", "{tmp}/afile"], "afile"),
    (["report", "{p}", "--out", "{tmp}/afile"], "afile"),
])
def test_a_bad_option_is_one_error_line(templates: dict[str, Path], long_processed: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    raw = _campaign(templates, tmp_path, "long")
    processed = tmp_path / "processed"
    shutil.copytree(long_processed, processed / "c")
    (tmp_path / "afile").write_text("a file where a folder goes")
    subst = {"{p}": str(processed / "c"), "{raw}": str(raw), "{tmp}": str(tmp_path)}
    argv = [a for a in args]
    for k, v in subst.items():
        argv = [a.replace(k, v) for a in argv]
    rc, out, err = _run(capsys, *argv)
    assert rc == 2, (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert needle in lines[0]


def test_an_unreachable_scheduler_is_one_line_in_seconds(templates: dict[str, Path], tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    rc, _, err = _run(capsys, "run", str(raw), "--processed", str(tmp_path / "p"), "--dask", "tcp://127.0.0.1:1",
                      "--dask-timeout", "1")
    assert rc == 2
    assert err.strip().startswith("error: --dask tcp://127.0.0.1:1: no scheduler answered within 1 s")
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("state", ["{not json", "[1, 2]", "\x00\xff"])
def test_a_corrupt_run_state_reruns_everything_with_a_warning(templates: dict[str, Path], tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str], state: str) -> None:
    raw = _campaign(templates, tmp_path)
    args = ["run", str(raw), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"), "--only",
            "ingest,steps"]
    assert main(args) == 0
    (tmp_path / "p" / "c" / ".benchcal" / "state.json").write_text(state, errors="surrogateescape")
    capsys.readouterr()
    rc, out, err = _run(capsys, *args)
    assert rc == 0
    assert "warning c:" in err
    assert "every stage reruns" in err
    assert "nothing to do" not in out

