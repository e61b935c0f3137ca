"""Files built the way a careless or hostile sender would build them: nothing outside the campaign is read or
written, corrupt data never passes as data, and nothing hangs or allocates without bound.

Each case damages one thing of a small synthetic campaign (or hands a command a hostile file) and checks
what the user sees: one ``error:`` line naming the file, key or option and exit 2; or, inside a campaign,
one ``FAILED`` line naming the test and exit 1 while the other tests go on; no traceback; and no temporary
file left behind.  The kinds are those of ``docs/cli.md`` (Refusals and limits): files that point
elsewhere (HDF5 links, virtual and external datasets, symlinks), files that are not files (FIFOs, devices,
sockets, folders), names that become paths, integrity (MCAP CRCs and indexes, TDMS lead-ins, HDF5
checksums and filters), resource limits (bombs, over-declared sizes, budgets), the file system (no space,
read-only, permissions, killed runs), options and plans, processed results read back, and saturated
sensors.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import tomli_w

from pipeline.cli import main
from pipeline.stages.synth import synth_campaign

THIRDPARTY = Path(__file__).resolve().parent / "data" / "thirdparty"
IDS = ("ol_chirp", "rst_chirp", "dr_chirp", "rst_step", "step_disturbance")


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("hostile_templates")
    out = {}
    for fmt in ("mcap", "hdf5", "tdms"):
        synth_campaign(root / fmt, seed=0, duration=0.4, rate=2000.0, fmt=fmt)
        out[fmt] = root / fmt
    return out


@pytest.fixture(autouse=True)
def no_hang() -> Iterator[None]:
    """Every case ends within 60 s: a read that blocks (a FIFO) fails the test instead of hanging the run."""
    def expired(signum: int, frame: Any) -> None:
        msg = "the command hung"
        raise TimeoutError(msg)

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _campaign(templates: dict[str, Path], tmp_path: Path, fmt: str = "mcap") -> Path:
    raw = tmp_path / "raw" / "c"
    shutil.copytree(templates[fmt], raw)
    return raw


def _edit_manifest(raw: Path, edit: Callable[[dict[str, Any]], None]) -> None:
    doc = tomllib.loads((raw / "campaign.toml").read_text())
    edit(doc)
    (raw / "campaign.toml").write_text(tomli_w.dumps(doc))


def _entry(doc: dict[str, Any], tid: str) -> dict[str, Any]:
    return next(t for t in doc["tests"] if t["id"] == tid)


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out, err


def _one_error(err: str, *needles: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _one_failure(err: str, label: str, *needles: str) -> str:
    failed = [line for line in err.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1, err
    assert label in failed[0], failed[0]
    for n in needles:
        assert n in failed[0], (n, failed[0])
    return failed[0]


def _no_temporaries(root: Path) -> None:
    assert not [p for p in root.rglob(".*.tmp")], "a temporary file was left behind"


def _ingest_fails(capsys: pytest.CaptureFixture[str], raw: Path, tmp_path: Path, label: str, *needles: str) -> str:
    rc, out, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 1, (out, err)
    line = _one_failure(err, label, *needles)
    assert len([x for x in out.splitlines() if x.startswith("ok ")]) == len(IDS) - 1, out
    _no_temporaries(tmp_path)
    return line


def _secret(tmp_path: Path) -> Path:
    """A file outside the campaign that no case may read."""
    secret = tmp_path / "elsewhere" / "secret.h5"
    secret.parent.mkdir(exist_ok=True)
    with h5py.File(secret, "w") as f:
        f["data"] = np.arange(10000.0)
        f["daq/T1"] = np.zeros(10000)
    return secret


# ------------------------------------------------------------------------------ HDF5 that points elsewhere
def _h5_external_group(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:
        del f["daq"]
        f["daq"] = h5py.ExternalLink(str(secret), "/daq")


def _h5_external_dataset(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:
        del f["daq/T1"]
        f["daq/T1"] = h5py.ExternalLink(str(secret), "/data")


def _h5_unused_external(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:             # a link the channel map never reads is refused all the same
        f["notes"] = h5py.ExternalLink(str(secret), "/data")


def _h5_dangling_soft(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:
        f["daq/alias"] = h5py.SoftLink("/nowhere/at/all")


def _h5_virtual(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:
        n = f["daq/T1"].shape[0]
        layout = h5py.VirtualLayout(shape=(n,), dtype="f8")
        layout[:] = h5py.VirtualSource(str(secret), "data", shape=(10000,))[:n]
        del f["daq/T1"]
        f.create_virtual_dataset("daq/T1", layout, fillvalue=0.0)


def _h5_external_storage(log: Path, secret: Path) -> None:
    raw = secret.with_suffix(".bin")
    with h5py.File(log, "r+") as f:
        n = f["daq/T1"].shape[0]
        raw.write_bytes(np.zeros(n).tobytes())
        del f["daq/T1"]
        f.create_dataset("daq/T1", shape=(n,), dtype="f8", external=[(str(raw), 0, n * 8)])


def _h5_huge(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:
        del f["daq/T1"]
        f.create_dataset("daq/T1", shape=(10**10,), dtype="f8", chunks=(4096,))


def _h5_sparse(log: Path, secret: Path) -> None:
    with h5py.File(log, "r+") as f:              # 800 MB declared, within memory, nothing stored
        f.create_dataset("daq/blank", shape=(10**8,), dtype="f8", chunks=(65536,))


def _h5_damaged_chunk(filters: dict[str, Any]) -> Callable[[Path, Path], None]:
    def damage(log: Path, secret: Path) -> None:
        with h5py.File(log, "r+") as f:
            data = f["daq/T1"][...]
            del f["daq/T1"]
            f.create_dataset("daq/T1", data=data, chunks=(100,), **filters)
        with h5py.File(log, "r") as f:
            info = f["daq/T1"].id.get_chunk_info(1)
        blob = bytearray(log.read_bytes())
        for k in range(info.byte_offset + 8, info.byte_offset + min(info.size, 64)):
            blob[k] ^= 0x5A
        log.write_bytes(bytes(blob))
    return damage


H5_CASES = [
    ("external link (group)", _h5_external_group, "is an external link"),
    ("external link (dataset)", _h5_external_dataset, "is an external link"),
    ("external link unused", _h5_unused_external, "'notes' is an external link"),
    ("dangling soft link", _h5_dangling_soft, "does not resolve inside the file"),
    ("virtual dataset", _h5_virtual, "is a virtual dataset"),
    ("external storage", _h5_external_storage, "keeps its data in external files"),
    ("declared 80 GB", _h5_huge, "more than the memory limit"),
    ("declared, nothing stored", _h5_sparse, "a decompression bomb or a damaged header"),
    ("fletcher32 checksum", _h5_damaged_chunk({"fletcher32": True}), "is damaged"),
    ("deflate filter", _h5_damaged_chunk({"compression": "gzip"}), "is damaged"),
]


@pytest.mark.parametrize(("name", "damage", "needle"), H5_CASES, ids=[c[0] for c in H5_CASES])
def test_an_hdf5_log_that_points_elsewhere_or_lies_fails_its_test(templates: dict[str, Path], tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str], name: str,
                                                                   damage: Callable[[Path, Path], None],
                                                                   needle: str) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    damage(raw / "dr_chirp.h5", _secret(tmp_path))
    _ingest_fails(capsys, raw, tmp_path, "dr_chirp", "dr_chirp.h5", needle)


#: inspect reads a group's time dataset, not its values: the cases it must refuse before reading any
INSPECT_H5_CASES = [c for c in H5_CASES if c[0] not in ("fletcher32 checksum", "deflate filter")]


@pytest.mark.parametrize(("name", "damage", "needle"), INSPECT_H5_CASES, ids=[c[0] for c in INSPECT_H5_CASES])
def test_inspect_refuses_the_same_hdf5_in_one_line(templates: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str], name: str,
                                                   damage: Callable[[Path, Path], None], needle: str) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    damage(raw / "dr_chirp.h5", _secret(tmp_path))
    rc, _, err = _run(capsys, "inspect", str(raw / "dr_chirp.h5"))
    assert rc == 2
    _one_error(err, "dr_chirp.h5", needle)


def test_a_soft_link_inside_the_file_is_followed(templates: dict[str, Path], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    for log in raw.glob("*.h5"):
        with h5py.File(log, "r+") as f:
            f["daq/T1_alias"] = h5py.SoftLink("/daq/T1")
    _edit_manifest(raw, lambda d: d["channels"]["T1"].update(field="T1_alias"))
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 0, err


# --------------------------------------------------------------------------------------------- symlinks
def test_a_log_that_is_a_symlink_out_of_the_campaign_is_refused(templates: dict[str, Path], tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    outside = tmp_path / "elsewhere" / "rst_step.mcap"
    outside.parent.mkdir()
    shutil.move(raw / "rst_step.mcap", outside)
    (raw / "rst_step.mcap").symlink_to(outside)
    _ingest_fails(capsys, raw, tmp_path, "rst_step", "symlink", "--follow-symlinks")
    # the user's explicit flag reads it
    rc, _, err = _run(capsys, "--follow-symlinks", "ingest", str(raw), "--processed", str(tmp_path / "p2"))
    assert rc == 0, err
    os.environ.pop("BENCHCAL_FOLLOW_SYMLINKS", None)


def test_a_symlink_inside_the_campaign_is_read(templates: dict[str, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    (raw / "logs").mkdir()
    shutil.move(raw / "rst_step.mcap", raw / "logs" / "rst_step.mcap")
    (raw / "rst_step.mcap").symlink_to(Path("logs") / "rst_step.mcap")
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 0, err


@pytest.mark.parametrize(("name", "needle"), [("campaign.toml", "the manifest"), ("bench.toml", "bench_params")])
def test_a_manifest_or_bench_file_that_is_a_symlink_out_is_refused(templates: dict[str, Path], tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str], name: str,
                                                                   needle: str) -> None:
    raw = _campaign(templates, tmp_path)
    outside = tmp_path / name
    shutil.move(raw / name, outside)
    (raw / name).symlink_to(outside)
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 2
    _one_error(err, needle, "symlink")


def test_a_campaign_folder_that_is_a_symlink_needs_the_flag(templates: dict[str, Path], tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    real = _campaign(templates, tmp_path)
    (tmp_path / "link").mkdir()
    (tmp_path / "link" / "c").symlink_to(real)
    for cmd in (["ingest", str(tmp_path / "link" / "c"), "--processed", str(tmp_path / "p")],
                ["run", str(tmp_path / "link" / "c"), "--processed", str(tmp_path / "p"), "--only", "ingest"]):
        rc, _, err = _run(capsys, *cmd)
        assert rc == 2, (cmd, err)
        _one_error(err, "is a symlink", "--follow-symlinks")
    rc, _, err = _run(capsys, "--follow-symlinks", "ingest", str(tmp_path / "link" / "c"), "--processed",
                      str(tmp_path / "p"))
    os.environ.pop("BENCHCAL_FOLLOW_SYMLINKS", None)
    assert rc == 0, err


def test_a_planted_symlink_in_a_processed_folder_is_not_written_through(
        templates: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    victim = tmp_path / "victim"
    victim.mkdir()
    (tmp_path / "processed" / "c").mkdir(parents=True)
    (tmp_path / "processed" / "c" / "tests").symlink_to(victim)
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc in (1, 2)
    assert "would be written outside its output folder" in err
    assert not list(victim.iterdir()), "a file was written through the symlink"


# ---------------------------------------------------------------------------------- files that are not files
def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _socket(path: Path) -> Path:
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    s.close()
    return path


@pytest.mark.parametrize("kind", ["fifo", "socket", "folder", "devzero"])
def test_a_log_that_is_not_a_file_fails_its_test_without_blocking(templates: dict[str, Path], tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str],
                                                                   kind: str) -> None:
    raw = _campaign(templates, tmp_path)
    log = raw / "rst_step.mcap"
    log.unlink()
    if kind == "fifo":
        _fifo(log)
    elif kind == "socket":
        _socket(log)
    elif kind == "folder":
        log.mkdir()
    else:
        os.environ["BENCHCAL_FOLLOW_SYMLINKS"] = "1"           # even allowed out, a device is no log
        log.symlink_to("/dev/zero")
    try:
        needle = {"fifo": "a FIFO", "socket": "a socket", "folder": "a folder", "devzero": "a character device"}[kind]
        _ingest_fails(capsys, raw, tmp_path, "rst_step", needle)
    finally:
        os.environ.pop("BENCHCAL_FOLLOW_SYMLINKS", None)


@pytest.mark.parametrize("args", [
    ["inspect", "{fifo}"],
    ["inspect", "/dev/zero"],
    ["inspect", "{sock}"],
    ["inspect", "{tmp}"],
    ["model", "modes", "--params", "{fifo}"],
    ["model", "requirements", "--requirements", "/dev/zero"],
    ["synth", "{tmp}/s", "--plan", "{fifo}"],
    ["hil", "simulate", "--maneuver", "tip-in", "--engine", "{fifo}", "--out", "{tmp}/h"],
    ["tune", "--gears", "5:5", "--grid", "{fifo}", "--out", "{tmp}/t"],
], ids=["inspect fifo", "inspect dev-zero", "inspect socket", "inspect folder", "params fifo",
        "requirements dev-zero", "plan fifo", "engine fifo", "grid fifo"])
def test_a_file_argument_that_is_not_a_file_is_one_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         args: list[str]) -> None:
    fifo = _fifo(tmp_path / "pipe.toml")
    sock = _socket(tmp_path / "s.sock")
    argv = [a.replace("{fifo}", str(fifo)).replace("{sock}", str(sock)).replace("{tmp}", str(tmp_path))
            for a in args]
    rc, _, err = _run(capsys, *argv)
    assert rc == 2, err
    _one_error(err, "not a regular file")


def test_a_bench_file_that_is_a_fifo_is_refused(templates: dict[str, Path], tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    (raw / "bench.toml").unlink()
    _fifo(raw / "bench.toml")
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 2
    _one_error(err, "bench_params", "a FIFO")


def test_a_toml_file_too_large_is_refused_before_it_is_read(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    big = tmp_path / "big.toml"
    with big.open("wb") as fh:                 # sparse: 80 MB declared, nothing written
        fh.truncate(80 << 20)
    rc, _, err = _run(capsys, "model", "modes", "--params", str(big))
    assert rc == 2
    _one_error(err, "big.toml", "more than a TOML file of benchcal may hold")


# ------------------------------------------------------------------------------------ names that become paths
@pytest.mark.parametrize(("tid", "needle"), [
    ("../escape", "an id is a letter or digit"),
    ("a/b", "an id is a letter or digit"),
    ("a b", "an id is a letter or digit"),
    ("caf\u00e9", "an id is a letter or digit"),
    ("-rf", "an id is a letter or digit"),
    ("", "needs an 'id'"),
])
def test_a_test_id_that_is_not_a_name_is_refused(templates: dict[str, Path], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str], tid: str, needle: str) -> None:
    raw = _campaign(templates, tmp_path)
    _edit_manifest(raw, lambda d: _entry(d, "rst_step").update(id=tid))
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc in (1, 2)
    assert needle in err
    assert not (tmp_path / "escape.h5").exists()
    assert not (tmp_path / "processed" / "escape.h5").exists()


def test_test_ids_that_differ_only_in_case_are_refused(templates: dict[str, Path], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    _edit_manifest(raw, lambda d: _entry(d, "rst_step").update(id="RST_CHIRP"))
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 2
    _one_error(err, "differ only in case")


@pytest.mark.parametrize("name", ["bad name", "caf\u00e9", "-x"])
def test_a_campaign_name_that_is_not_a_name_is_refused(templates: dict[str, Path], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str], name: str) -> None:
    raw = tmp_path / "raw" / name
    shutil.copytree(templates["mcap"], raw)
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 2
    _one_error(err, "campaign name", "is not a valid name")
    assert not (tmp_path / "processed").exists() or not any((tmp_path / "processed").iterdir())


def test_a_test_name_from_the_command_line_is_not_a_path(templates: dict[str, Path], tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path)
    assert main(["ingest", str(raw), "--processed", str(tmp_path / "processed")]) == 0
    capsys.readouterr()
    rc, _, err = _run(capsys, "fit", str(tmp_path / "processed" / "c"), "--tests", "../../../etc/passwd")
    assert rc == 2
    _one_error(err)


# -------------------------------------------------------------------------------------------- MCAP integrity
def _records(blob: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of an MCAP file's top-level records."""
    out, pos = [], 8
    while pos + 9 <= len(blob):
        op, length = struct.unpack_from("<BQ", blob, pos)
        out.append((pos, op, length))
        if op == 0x02:
            break
        pos += 9 + length
    return out


def _first(blob: bytes, opcode: int) -> int:
    return next(pos for pos, op, _ in _records(blob) if op == opcode)


def _patch(path: Path, fn: Callable[[bytearray], None]) -> None:
    blob = bytearray(path.read_bytes())
    fn(blob)
    path.write_bytes(bytes(blob))


def _flip_chunk_data(blob: bytearray) -> None:
    at = _first(bytes(blob), 0x06)
    (clen,) = struct.unpack_from("<I", blob, at + 9 + 28)
    data = at + 9 + 32 + clen + 8
    for k in range(data + 200, data + 216):
        blob[k] ^= 0xFF


def _chunk_crc(blob: bytearray) -> None:
    at = _first(bytes(blob), 0x06)
    (crc,) = struct.unpack_from("<I", blob, at + 9 + 24)
    struct.pack_into("<I", blob, at + 9 + 24, crc ^ 0x1)


def _data_crc(blob: bytearray) -> None:
    struct.pack_into("<I", blob, _first(bytes(blob), 0x0F) + 9, 0xDEADBEEF)


def _chunk_index(blob: bytearray) -> None:
    at = _first(bytes(blob), 0x08)
    (off,) = struct.unpack_from("<Q", blob, at + 9 + 16)
    struct.pack_into("<Q", blob, at + 9 + 16, off + 40)


def _compression(blob: bytearray) -> None:
    at = _first(bytes(blob), 0x06)
    blob[at + 9 + 32:at + 9 + 36] = b"zzzz"


def _declared(size: int) -> Callable[[bytearray], None]:
    def patch(blob: bytearray) -> None:
        struct.pack_into("<Q", blob, _first(bytes(blob), 0x06) + 9 + 16, size)
    return patch


MCAP_CASES = [
    ("chunk bytes flipped", _flip_chunk_data, "chunk at offset"),
    ("chunk CRC", _chunk_crc, "CRC mismatch"),
    ("data section CRC", _data_crc, "data section CRC mismatch"),
    ("chunk index off", _chunk_index, "where no chunk starts"),
    ("unknown compression", _compression, "unknown compression 'zzzz'"),
    ("declares 100 GB", _declared(100 * 10**9), "more than the memory limit"),
    ("declares 1 byte", _declared(1), "chunk at offset"),
    ("declares a bomb ratio", _declared(2 * 10**9), "a decompression bomb"),
]


@pytest.mark.parametrize(("name", "patch", "needle"), MCAP_CASES, ids=[c[0] for c in MCAP_CASES])
def test_a_corrupt_mcap_fails_its_test_naming_the_chunk(templates: dict[str, Path], tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str], name: str,
                                                        patch: Callable[[bytearray], None], needle: str) -> None:
    raw = _campaign(templates, tmp_path)
    _patch(raw / "rst_chirp.mcap", patch)
    _ingest_fails(capsys, raw, tmp_path, "rst_chirp", "rst_chirp.mcap", needle)


@pytest.mark.parametrize(("name", "patch", "needle"), MCAP_CASES, ids=[c[0] for c in MCAP_CASES])
def test_inspect_says_an_mcap_is_damaged(templates: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str], name: str,
                                         patch: Callable[[bytearray], None], needle: str) -> None:
    raw = _campaign(templates, tmp_path)
    _patch(raw / "rst_chirp.mcap", patch)
    rc, out, err = _run(capsys, "inspect", str(raw / "rst_chirp.mcap"))
    assert rc == 2
    assert out == ""
    _one_error(err, "rst_chirp.mcap", needle)


def _bomb(path: Path, compression: str, size: int) -> Path:
    from mcap.writer import CompressionType, Writer

    kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
    with path.open("wb") as fh:
        w = Writer(fh, compression=kind, chunk_size=size * 2)
        w.start()
        sid = w.register_schema("b", "jsonschema", b"{}")
        cid = w.register_channel("/bomb", "json", sid)
        w.add_message(cid, log_time=0, data=b"[" + b"0," * (size // 2) + b"0]", publish_time=0)
        w.finish()
    return path


@pytest.mark.parametrize(("compression", "env", "needle"), [
    ("zstd", {}, "a decompression bomb"),                          # 4 MB from 1 kB: a ratio over 1000
    ("lz4", {"BENCHCAL_MEMORY_LIMIT_GB": "0.002"}, "more than the memory limit"),  # lz4 stops near 255:1
])
def test_a_decompression_bomb_is_refused_before_it_is_inflated(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                               monkeypatch: pytest.MonkeyPatch, compression: str,
                                                               env: dict[str, str], needle: str) -> None:
    path = _bomb(tmp_path / "bomb.mcap", compression, 4 << 20)
    assert path.stat().st_size < 40_000
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    rc, _, err = _run(capsys, "inspect", str(path))
    assert rc == 2
    _one_error(err, "bomb.mcap", needle)
    # a user who knows the file may raise the limits
    monkeypatch.setenv("BENCHCAL_MAX_COMPRESSION_RATIO", "1e6")
    monkeypatch.setenv("BENCHCAL_MEMORY_LIMIT_GB", "1")
    assert main(["inspect", str(path)]) == 0


def test_a_zstd_frame_that_inflates_past_its_chunk_is_refused(tmp_path: Path) -> None:
    import zstandard

    from pipeline.io.readers.mcapcheck import decompress_bounded

    frame = zstandard.ZstdCompressor().compress(b"\0" * 10_000_000)
    with pytest.raises(ValueError, match="its header declares 1000"):
        decompress_bounded(frame, "zstd", 1000)


def test_a_limit_set_badly_in_the_environment_is_one_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _bomb(tmp_path / "b.mcap", "zstd", 1 << 16)
    os.environ["BENCHCAL_MEMORY_LIMIT_GB"] = "lots"
    try:
        rc, _, err = _run(capsys, "inspect", str(path))
    finally:
        os.environ.pop("BENCHCAL_MEMORY_LIMIT_GB")
    assert "Traceback" not in err
    assert rc == 2
    _one_error(err, "BENCHCAL_MEMORY_LIMIT_GB", "expected a finite number > 0")


# ---------------------------------------------------------------------------------------- TDMS and MDF blocks
def _tdms_two_segments(path: Path) -> None:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    with TdmsWriter(str(path)) as w:
        for k in range(2):
            w.write_segment([RootObject(), GroupObject("daq"),
                             ChannelObject("daq", "T1", np.arange(100.0) + k,
                                           properties={"wf_increment": 1e-3, "wf_start_offset": 0.0})])


@pytest.mark.parametrize(("name", "offset", "value", "needle"), [
    ("second segment tag", "second", b"TDSx", "no 'TDSm' tag"),
    ("version", 8, struct.pack("<I", 9999), "unknown version 9999"),
    ("raw offset past its end", 20, struct.pack("<Q", 1 << 40), "past its own end"),
])
def test_a_damaged_tdms_segment_is_refused_naming_its_offset(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                             name: str, offset: int | str, value: bytes,
                                                             needle: str) -> None:
    path = tmp_path / "log.tdms"
    _tdms_two_segments(path)
    blob = bytearray(path.read_bytes())
    if offset == "second":
        (nxt,) = struct.unpack_from("<Q", blob, 12)
        at = 28 + nxt
    else:
        at = int(offset)
    blob[at:at + len(value)] = value
    path.write_bytes(bytes(blob))
    rc, _, err = _run(capsys, "inspect", str(path))
    assert rc == 2
    _one_error(err, "log.tdms", "TDMS segment at offset", needle)


def test_an_mdf_dz_block_that_declares_a_bomb_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = THIRDPARTY / "mdf" / "ASAP2_Demo_V171.mf4"
    path = tmp_path / "bomb.mf4"
    dz = b"##DZ" + b"\0" * 4 + struct.pack("<QQ", 48 + 16, 0) + b"DT" + bytes([0, 0]) + struct.pack("<I", 0) \
        + struct.pack("<QQ", 50 * 10**9, 16) + b"\0" * 16
    path.write_bytes(src.read_bytes() + dz)
    rc, _, err = _run(capsys, "inspect", str(path))
    assert rc == 2
    _one_error(err, "bomb.mf4", "MDF DZ block at offset", "more than the memory limit")


# --------------------------------------------------------------------------------------- saturated sensors
def _dr_t1(raw: Path, fn: Callable[[np.ndarray], np.ndarray], dtype: str = "f8") -> None:
    with h5py.File(raw / "dr_chirp.h5", "r+") as f:
        v = fn(f["daq/T1"][...])
        del f["daq/T1"]
        f.create_dataset("daq/T1", data=v.astype(dtype))


def _pin(v: np.ndarray, level: float) -> np.ndarray:
    out = v.copy()
    out[out.size // 4: 3 * out.size // 4] = level
    return out


def test_a_meter_pinned_one_lsb_below_its_range_is_saturated(templates: dict[str, Path], tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    lsb = 0.01
    top = 200.0
    _dr_t1(raw, lambda v: _pin(np.round(v / lsb) * lsb, top - lsb))
    _edit_manifest(raw, lambda d: d["channels"]["T1"].update(range=[-top, top], resolution=lsb))
    line = _ingest_fails(capsys, raw, tmp_path, "dr_chirp", "channel 'T1'", "saturated", "within one LSB")
    assert "(50 %)" in line
    assert "between t =" in line


def test_a_meter_held_at_its_own_extreme_is_saturated_without_a_range(templates: dict[str, Path], tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    _dr_t1(raw, lambda v: np.minimum(v, np.quantile(v, 0.6)))
    line = _ingest_fails(capsys, raw, tmp_path, "dr_chirp", "channel 'T1'", "saturated", "own extreme")
    assert "between t =" in line


def test_an_int16_adc_at_its_extreme_code_is_saturated(templates: dict[str, Path], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    _dr_t1(raw, lambda v: np.clip(np.round(v / np.abs(v).max() * 40000), -32768, 32767), dtype="i2")
    # raw ADC codes, with no range declared in N m (the synthetic map declares the meter's)
    _edit_manifest(raw, lambda d: [d["channels"]["T1"].pop(k, None) for k in ("range", "resolution")])
    _ingest_fails(capsys, raw, tmp_path, "dr_chirp", "channel 'T1'", "extreme codes -32768 or 32767")


def test_a_flat_meter_is_flat_not_saturated(templates: dict[str, Path], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    _dr_t1(raw, lambda v: np.full_like(v, 3.0))
    line = _ingest_fails(capsys, raw, tmp_path, "dr_chirp", "channel 'T1'", "is flat")
    assert "saturated" not in line


def test_a_quantised_live_meter_is_not_saturated(templates: dict[str, Path], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    raw = _campaign(templates, tmp_path, "hdf5")
    _dr_t1(raw, lambda v: np.round(v / 0.05) * 0.05)
    _edit_manifest(raw, lambda d: d["channels"]["T1"].update(range=[-1000.0, 1000.0]))
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc == 0, err


# ------------------------------------------------------------------------------------------ the file system
def _failing_replace(code: int) -> Callable[..., None]:
    def replace(src: Any, dst: Any) -> None:
        raise OSError(code, os.strerror(code), str(dst))
    return replace


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_a_refusing_file_system_is_one_error_and_nothing_half_written(templates: dict[str, Path], tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str],
                                                                      monkeypatch: pytest.MonkeyPatch,
                                                                      code: int) -> None:
    import pipeline.io.atomic as atomic

    raw = _campaign(templates, tmp_path)
    monkeypatch.setattr(atomic.os, "replace", _failing_replace(code))
    rc, _, err = _run(capsys, "model", "frf", "--g1", "5", "--g2", "5", "--out", str(tmp_path / "f.csv"))
    assert rc == 2
    _one_error(err, "f.csv", os.strerror(code))
    assert not (tmp_path / "f.csv").exists()
    _no_temporaries(tmp_path)
    rc, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "processed"))
    assert rc in (1, 2)
    assert os.strerror(code) in err
    _no_temporaries(tmp_path)


def test_a_temporary_of_a_dead_process_is_removed_by_the_next_write(tmp_path: Path) -> None:
    from pipeline.io.atomic import write_text_atomic

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True).stdout.strip()
    stale = tmp_path / f".out.txt.{dead}.abc123.tmp"
    stale.write_text("half")
    live = tmp_path / f".out.txt.{os.getppid()}.def456.tmp"        # a running process's: left alone
    live.write_text("busy")
    write_text_atomic(tmp_path / "out.txt", "whole")
    assert not stale.exists()
    assert live.exists()
    assert (tmp_path / "out.txt").read_text() == "whole"


def test_a_killed_synth_leaves_nothing_the_next_run_keeps(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "pipeline.cli", "synth", str(tmp_path / "c"), "--duration", "2", "--rate", "4000"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(300):
        if list(tmp_path.glob(".c.*.tmp")):
            break
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    assert list(tmp_path.glob(".c.*.tmp")), "the run was killed before it began its folder"
    assert not (tmp_path / "c").exists()
    assert subprocess.run([*cmd, "--duration", "0.4"], capture_output=True, check=False).returncode == 0
    assert not list(tmp_path.glob(".c.*.tmp"))
    assert (tmp_path / "c" / "campaign.toml").is_file()


# ----------------------------------------------------------------------------------------- options and plans
@pytest.mark.parametrize(("args", "needle"), [
    (["synth", "{tmp}/s", "--duration", "nan"], "--duration: expected a finite number"),
    (["synth", "{tmp}/s", "--duration", "0"], "--duration: expected a number > 0"),
    (["synth", "{tmp}/s", "--rate", "inf"], "--rate: expected a finite number"),
    (["synth", "{tmp}/s", "--rate", "-2000"], "--rate: expected a number > 0"),
    (["synth", "{tmp}/s", "--drive-rate", "0"], "--drive-rate: expected a number > 0"),
    (["synth", "{tmp}/s", "--jitter-us", "-1"], "--jitter-us: expected a number >= 0"),
    (["synth", "{tmp}/s", "--backlash", "nan"], "--backlash: expected a finite number"),
    (["synth", "{tmp}/s", "--seed", "-1"], "--seed: expected a number >= 0"),
    (["synth", "{tmp}/s", "--duration", "1e7"], "more than the memory limit"),
    (["synth", "{tmp}/s", "--rate", "1e9"], "more than the memory limit"),
    (["plan", "{tmp}/p.toml", "--budget", "nan"], "--budget: expected a finite number"),
    (["plan", "{tmp}/p.toml", "--budget", "-60"], "--budget: expected a number > 0"),
    (["plan", "{tmp}/p.toml", "--max-pairs", "0"], "--max-pairs: expected a number > 0"),
    (["ingest", "{tmp}/r", "--max-gap", "0"], "--max-gap: expected a number > 0"),
    (["fit", "{tmp}/p", "--starts", "0"], "--starts: expected a number > 0"),
    (["fit", "{tmp}/p", "--bootstrap", "-1"], "--bootstrap: expected a number >= 0"),
    (["frf", "{tmp}/p", "--max-rel-error", "nan"], "--max-rel-error: expected a finite number"),
    (["run", "{tmp}/r", "--dask-timeout", "0"], "--dask-timeout: expected a number > 0"),
    (["run", "{tmp}/r", "--fit-starts", "0"], "--fit-starts: expected a number > 0"),
    (["index", "{tmp}", "--drift-threshold", "nan"], "--drift-threshold: expected a finite number"),
    (["index", "{tmp}", "--drift-threshold", "0"], "--drift-threshold: expected a number > 0"),
    (["tune", "--gears", "5:5", "--jobs", "0"], "--jobs: expected a number > 0"),
    (["model", "frf", "--points", "0"], "--points: expected a number > 0"),
    (["model", "requirements", "--g1", "5", "--g2", "5", "--kp", "nan"], "--kp: expected a finite number"),
    (["model", "requirements", "--g1", "5", "--g2", "5", "--ki", "-75"], "--ki: expected a number >= 0"),
    (["hil", "simulate", "--maneuver", "tip-in", "--rate", "0"], "--rate: expected a number > 0"),
    (["hil", "simulate", "--maneuver", "tip-in", "--backlash", "-0.1"], "--backlash: expected a number >= 0"),
    (["hil", "simulate", "--maneuver", "tip-in", "--rate", "1e7"], "the rate must be in (0, 100000] Hz"),
    (["plan", "{tmp}/p.toml", "--noise", "T1=nan"], "noise T1: expected a torque noise >= 0"),
])
def test_an_option_out_of_range_is_one_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                                             needle: str) -> None:
    rc, _, err = _run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert rc == 2, err
    _one_error(err, needle)
    assert not (tmp_path / "s").exists()


def _plan(tmp_path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    doc = {"tests": [
        {"id": "dr_a", "kind": "dr_chirp", "g1": 3, "g2": 4, "duration_s": 1.0, "file": "dr_a.mcap",
         "gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0},
         "excitation": [{"signal": "T1", "type": "log_chirp", "f0_hz": 1.0, "f1_hz": 100.0, "t1_s": 1.0,
                         "mean": 40.0, "amplitude": 10.0},
                        {"signal": "w_ref", "type": "constant", "value": 100.0}]},
    ]}
    edit(doc)
    path = tmp_path / "plan.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


@pytest.mark.parametrize(("name", "edit", "needle"), [
    ("id a path", lambda d: d["tests"][0].update(id="../../evil"), "an id is a letter or digit"),
    ("duplicate id", lambda d: d["tests"].append(dict(d["tests"][0])), "duplicate test id 'dr_a'"),
    ("duration nan", lambda d: d["tests"][0].update(duration_s=float("nan")), "duration_s"),
    ("duration zero", lambda d: d["tests"][0].update(duration_s=0.0), "duration_s"),
    ("duration a year", lambda d: d["tests"][0].update(duration_s=3.2e7), "more than the memory limit"),
    ("amplitude inf", lambda d: d["tests"][0]["excitation"][0].update(amplitude=float("inf")), "amplitude"),
    ("amplitude negative", lambda d: d["tests"][0]["excitation"][0].update(amplitude=-1.0), "amplitude"),
    ("f1 past Nyquist", lambda d: d["tests"][0]["excitation"][0].update(f1_hz=5000.0),
     "above the Nyquist frequency"),
    ("kind", lambda d: d["tests"][0].update(kind="sine_dwell"), "unknown kind"),
    ("gear", lambda d: d["tests"][0].update(g1=9), "gear: expected one of"),
    ("no excitation", lambda d: d["tests"][0].update(excitation=[]), "excitation must be a non-empty"),
    ("excitation text", lambda d: d["tests"][0].update(excitation="chirp"), "excitation must be a non-empty"),
    ("missing key", lambda d: d["tests"][0].pop("duration_s"), "needs 'duration_s'"),
])
def test_a_bad_plan_is_one_error_before_anything_is_simulated(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                              name: str, edit: Callable[[dict[str, Any]], None],
                                                              needle: str) -> None:
    plan = _plan(tmp_path, edit)
    rc, _, err = _run(capsys, "synth", str(tmp_path / "s"), "--plan", str(plan), "--rate", "2000")
    assert rc == 2, err
    _one_error(err, "plan.toml", needle)
    assert not (tmp_path / "s").exists()
    _no_temporaries(tmp_path)


@pytest.mark.parametrize(("text", "needle"), [
    ("[kp]\nmin = nan\nmax = 2.0\nn = 5\n", "min and max must be finite numbers"),
    ("[kp]\nmin = 'a'\nmax = 2.0\nn = 5\n", "min and max must be finite numbers"),
    ("[kp]\nmin = 1.0\nmax = 2.0\nn = 2.5\n", "n an integer"),
    ("[kp]\nmin = 1.0\nmax = 2.0\nn = 100000000\n", "more than 5,000,000"),
    ("[kp]\nmin = 3.0\nmax = 2.0\nn = 5\n", "needs 0 <= min <= max"),
])
def test_a_bad_gain_grid_is_one_error_before_any_allocation(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                            text: str, needle: str) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text(text)
    rc, _, err = _run(capsys, "tune", "--gears", "5:5", "--grid", str(grid), "--out", str(tmp_path / "t"))
    assert rc == 2, err
    _one_error(err, "grid.toml", needle)
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize(("edit", "needle"), [
    ({"torque_max": [[0.0, 90.0], [1000.0, float("nan")]]}, "pairs of finite numbers"),
    ({"torque_max": [[0.0, 90.0], [1000.0, "lots"]]}, "pairs of finite numbers"),
    ({"torque_max": [[1000.0, 90.0], [500.0, 150.0]]}, "increasing rpm"),
    ({"torque_max": [[0.0, 90.0]]}, "increasing rpm"),
    ({"torque_min": [[0.0, -8.0], [1000.0, 12.0]]}, "'torque_min' (the drag map) <= 0"),
    ({"torque_max": [[-100.0, 90.0], [1000.0, 150.0]]}, "rpm >= 0"),
    ({"idle_rpm": float("nan")}, "'idle_rpm': expected a finite number"),
    ({"turbo_lag": True}, "'turbo_lag': expected a finite number"),
])
def test_a_bad_engine_map_is_one_error_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      edit: dict[str, Any], needle: str) -> None:
    engine = tmp_path / "engine.toml"
    engine.write_text(tomli_w.dumps({"preset": "gasoline", **edit}))
    rc, _, err = _run(capsys, "hil", "simulate", "--maneuver", "tip-in", "--engine", str(engine), "--out",
                      str(tmp_path / "h"))
    assert rc == 2, err
    _one_error(err, "engine.toml", needle)
    assert not (tmp_path / "h").exists()


# ----------------------------------------------------------------------------------- processed results as input
@pytest.fixture(scope="module")
def processed(templates: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The MCAP template ingested, with a hand-made calibration beside it (what ``tune`` would write)."""
    root = tmp_path_factory.mktemp("hostile_processed")
    assert main(["ingest", str(templates["mcap"]), "--processed", str(root)]) == 0
    tuning = root / "mcap" / "tuning"
    tuning.mkdir()
    g = {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}
    (tuning / "tuning.json").write_text(json.dumps({"gains": {"5:5": g}, "current": {"5:5": {"gains": g}},
                                                    "feasible": True, "worst_margin": {"5:5": 0.1}}))
    return root / "mcap"


@pytest.mark.parametrize(("name", "text", "needle"), [
    ("not json", "{half", "tuning.json: cannot read"),
    ("a list", "[1, 2]", "expected a JSON object"),
    ("gains a list", json.dumps({"gains": [1.5, 75.0]}), "key 'gains': expected a table of gear pairs"),
    ("kp text", json.dumps({"gains": {"5:5": {"kp": "x", "ki": 1.0, "kd": 0.0, "tf": 1.0}}}), "gains.5:5.kp"),
    ("tf zero", json.dumps({"gains": {"5:5": {"kp": 1.0, "ki": 1.0, "kd": 0.0, "tf": 0.0}}}), "gains.5:5.tf"),
    ("current gains missing", json.dumps({"gains": {}, "current": {"5:5": {}}}), "current.5:5.gains"),
])
def test_hil_compare_on_a_malformed_tuning_result_says_so(processed: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str], name: str, text: str,
                                                          needle: str) -> None:
    camp = tmp_path / "c"
    shutil.copytree(processed, camp)
    (camp / "tuning" / "tuning.json").write_text(text)
    rc, _, err = _run(capsys, "hil", "compare", str(camp))
    assert rc == 2, err
    _one_error(err, "tuning.json", needle)


def test_hil_compare_on_a_nan_identified_model_says_so(processed: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    camp = tmp_path / "c"
    shutil.copytree(processed, camp)
    (camp / "model").mkdir()
    (camp / "model" / "identified.toml").write_text("c1 = nan\n")
    rc, _, err = _run(capsys, "hil", "compare", str(camp))
    assert rc == 2, err
    _one_error(err, "identified.toml", "parameter 'c1': expected a finite number")


def test_a_csv_larger_than_the_memory_limit_is_refused_before_it_is_read(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str],
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "big.csv"
    with path.open("wb") as fh:                 # sparse: 2 GB declared by its size, nothing written
        fh.write(b"time_s,T1\n")
        fh.truncate(2 << 30)
    monkeypatch.setenv("BENCHCAL_MEMORY_LIMIT_GB", "1")
    rc, _, err = _run(capsys, "inspect", str(path))
    assert rc == 2
    _one_error(err, "big.csv", "more than the memory limit")


def test_a_processed_test_file_that_links_out_is_refused(processed: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    camp = tmp_path / "c"
    shutil.copytree(processed, camp)
    with h5py.File(camp / "tests" / "dr_chirp.h5", "r+") as f:
        f["extra"] = h5py.ExternalLink(str(_secret(tmp_path)), "/data")
    rc, _, err = _run(capsys, "frf", str(camp))
    assert rc == 1
    failed = [line for line in err.splitlines() if line.startswith("FAILED") and "dr_chirp" in line]
    assert len(failed) == 1, err
    assert "is an external link" in failed[0]


#: Damages of a processed campaign that the index must name as unreadable (and leave out), each with what
#: the line says.
INDEX_DAMAGES: list[tuple[str, Callable[[Path], None], str]] = [
    ("fit_truncated", lambda c: _truncate(c / "model" / "fit.h5"), "fit.h5: cannot read"),
    ("fit_nan", lambda c: _fit_values(c, np.nan), "must hold a finite value >= 0"),
    ("fit_no_values", lambda c: _fit_values(c, None), "no dataset 'values'"),
    ("tuning_not_json", lambda c: _tuning(c, "{"), "tuning.json: cannot read"),
    ("tuning_gains_text", lambda c: _tuning(c, json.dumps({"gains": {"5:5": {"kp": "x"}}})), "gains.5:5.kp"),
    ("no_logger", lambda c: (c / "logger.json").unlink(), "not a processed campaign"),
    ("identified_nan", lambda c: _identified(c, "c1 = nan\n"), "parameter 'c1': expected a finite number"),
    ("identified_cut", lambda c: _identified(c, "c1 = "), "invalid TOML"),
    ("fit_links_out", lambda c: _link_out(c / "model" / "fit.h5"), "is an external link"),
]


@pytest.mark.slow
def test_the_index_names_each_unreadable_campaign_and_goes_on(analysed: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """One good campaign beside one copy per damage of :data:`INDEX_DAMAGES` and a folder that is no campaign:
    the index holds the good one alone, names every other on its own line with its reason, and exits 1."""
    root = tmp_path / "processed"
    shutil.copytree(analysed, root / "good", ignore=shutil.ignore_patterns(".benchcal"))
    for name, damage, _ in INDEX_DAMAGES:
        shutil.copytree(analysed, root / name, ignore=shutil.ignore_patterns(".benchcal"))
        damage(root / name)
    (root / "notes").mkdir()
    rc, _, err = _run(capsys, "index", str(root), "--out", str(tmp_path / "r"))
    assert rc == 1, err
    lines = [line for line in err.splitlines() if line.startswith("unreadable")]
    assert len(lines) == len(INDEX_DAMAGES) + 1, err
    for name, _, needle in INDEX_DAMAGES:
        line = next((x for x in lines if f"{root / name}:" in x), None)
        assert line is not None, (name, err)
        assert needle in line, (name, line)
    assert any(f"{root / 'notes'}:" in x and "not a processed campaign" in x for x in lines), err
    index = json.loads((tmp_path / "r" / "index.json").read_text())
    assert len(index["campaigns"]) == 1                       # only the good one in the rows and the trends


def _link_out(path: Path) -> None:
    with h5py.File(path, "r+") as f:
        f["extra"] = h5py.ExternalLink("/etc/hostname", "/x")


def _identified(camp: Path, text: str) -> None:
    (camp / "model" / "identified.toml").write_text(text)


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:300])


def _fit_values(camp: Path, value: float | None) -> None:
    with h5py.File(camp / "model" / "fit.h5", "r+") as f:
        if value is None:
            del f["values"]
        else:
            v = f["values"][...]
            v[0] = value
            f["values"][...] = v


def _tuning(camp: Path, text: str) -> None:
    (camp / "tuning").mkdir(exist_ok=True)
    (camp / "tuning" / "tuning.json").write_text(text)


@pytest.mark.slow
def test_the_index_refuses_two_campaigns_of_one_name(analysed: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    for root in ("one", "two"):
        shutil.copytree(analysed, tmp_path / root / "c", ignore=shutil.ignore_patterns(".benchcal"))
    rc, _, err = _run(capsys, "index", str(tmp_path / "one"), str(tmp_path / "two"), "--out", str(tmp_path / "r"))
    assert rc == 2
    _one_error(err, "two campaigns named 'c'")
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_the_index_refuses_a_campaign_that_links_out_of_its_root(analysed: Path, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copytree(analysed, tmp_path / "root" / "a", ignore=shutil.ignore_patterns(".benchcal"))
    shutil.copytree(analysed, tmp_path / "elsewhere" / "b", ignore=shutil.ignore_patterns(".benchcal"))
    (tmp_path / "root" / "b").symlink_to(tmp_path / "elsewhere" / "b")
    rc, _, err = _run(capsys, "index", str(tmp_path / "root"), "--out", str(tmp_path / "r"))
    assert rc == 2
    _one_error(err, "outside", "--follow-symlinks")


# ------------------------------------------------------------------------- nothing outside the allowed roots
AUDIT_SCRIPT = r"""
import json, os, sys
log = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_APPEND)
def hook(event, args):
    if event == "open" and args and isinstance(args[0], (str, bytes)):
        path = os.fsdecode(args[0])
        os.write(log, (os.path.abspath(path) + "\n").encode())
sys.addaudithook(hook)
from pipeline.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _hostile_campaign(tmp_path: Path) -> tuple[Path, Path]:
    """A 3 s campaign whose rst_step log is a symlink out to a FIFO, with an extra HDF5 test whose data is an
    external link to a FIFO outside: were either followed, the read would block (and the hook see it)."""
    raw = tmp_path / "raw" / "c"
    synth_campaign(raw, seed=0, duration=3.0, rate=2000.0)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    _fifo(elsewhere / "secret.mcap")
    _fifo(elsewhere / "secret.h5")
    (raw / "rst_step.mcap").unlink()
    (raw / "rst_step.mcap").symlink_to(elsewhere / "secret.mcap")
    with h5py.File(raw / "evil.h5", "w") as f:
        f["daq"] = h5py.ExternalLink(str(elsewhere / "secret.h5"), "/daq")

    def edit(d: dict[str, Any]) -> None:
        d["tests"].append({**_entry(d, "rst_chirp"), "id": "evil", "file": "evil.h5"})
    _edit_manifest(raw, edit)
    return raw, elsewhere


def _allowed_roots(tmp_path: Path) -> list[Path]:
    import pipeline

    return [tmp_path / "raw" / "c", tmp_path / "processed", tmp_path / "reports", tmp_path / "home",
            Path(pipeline.__file__).resolve().parent, Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve(),
            Path(np.__file__).resolve().parents[1], Path("/proc"), Path("/sys"), Path("/dev"),
            Path("/usr/share/fonts")]       # matplotlib's font manager reads the system's fonts for the report


@pytest.mark.slow
def test_no_file_outside_the_allowed_roots_is_opened(tmp_path: Path) -> None:
    """``sys.addaudithook`` records every path the process (and its forked workers) opens during ingest,
    frf, steps, fit and report of a campaign with hostile files; none may lie outside the campaign, the
    processed and report folders, the package and the Python installation (and the kernel's /proc, /sys,
    /dev, and the system's fonts, which the report's figures are drawn with)."""
    raw, elsewhere = _hostile_campaign(tmp_path)
    log = tmp_path / "opened.txt"
    env = {**os.environ, "HOME": str(tmp_path / "home"), "MPLCONFIGDIR": str(tmp_path / "home" / "mpl"),
           "TMPDIR": str(tmp_path / "home")}
    (tmp_path / "home").mkdir()
    env.pop("BENCHCAL_FOLLOW_SYMLINKS", None)
    proc = subprocess.run([sys.executable, "-c", AUDIT_SCRIPT, str(log), "run", str(raw), "--processed",
                           str(tmp_path / "processed"), "--reports", str(tmp_path / "reports"), "--only",
                           "ingest,frf,steps,fit,report"], capture_output=True, text=True, env=env, timeout=300,
                          check=False, cwd=tmp_path / "home")
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 3, proc.stdout + proc.stderr        # two tests refused, the rest went on
    assert "rst_step" in proc.stderr
    assert "symlink" in proc.stderr
    assert "evil" in proc.stderr
    assert "is an external link" in proc.stderr
    assert (tmp_path / "reports" / "c" / "report.pdf").is_file()
    roots = _allowed_roots(tmp_path)
    opened = {Path(line) for line in log.read_text().splitlines() if line}
    assert len(opened) > 50
    def allowed(p: Path) -> bool:
        if any(p == r or r in p.parents or r in p.resolve().parents for r in roots):
            return True
        return p.is_dir() and any(p in r.parents for r in roots)      # listing a folder above a root
    outside = sorted(str(p) for p in opened if not allowed(p))
    assert not outside, outside
    assert not any(elsewhere in p.parents for p in opened)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed")
def test_no_library_opens_a_file_a_hostile_log_points_to(tmp_path: Path) -> None:
    """The same campaign under strace: no open(2) by any library (HDF5's C code included) reaches the files
    outside the campaign that a symlink and an external link point to."""
    raw, elsewhere = _hostile_campaign(tmp_path)
    trace = tmp_path / "strace.txt"
    proc = subprocess.run(["strace", "-f", "-qq", "-e", "trace=open,openat,openat2", "-o", str(trace),
                           sys.executable, "-m", "pipeline.cli", "ingest", str(raw), "--processed",
                           str(tmp_path / "processed")], capture_output=True, text=True, timeout=300, check=False)
    if "Operation not permitted" in proc.stderr and not trace.is_file():
        pytest.skip("ptrace is not permitted here")
    assert proc.returncode == 1, proc.stderr
    assert str(elsewhere) not in trace.read_text()
