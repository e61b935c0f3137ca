"""The log-format registry (pipeline/io/formats.py): every function it names exists, detection follows it, and
the CLI's help and the docs list what it declares."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.errors import FormatError
from pipeline.io.formats import BY_NAME, FORMATS, WRITABLE, LogFormat, detect_format, log_format, titles

DOCS = Path(__file__).resolve().parents[1] / "docs"

#: The parameters each role's function takes first (a writer may take keyword options after them).
ROLES = {"read": ["path", "requests", "layouts", "optional"], "inspect": ["path"], "printer": ["info"],
         "verify": ["path"], "writer": ["path", "test"]}


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.name)
def test_every_function_the_registry_names_exists_with_its_role_s_parameters(fmt: LogFormat) -> None:
    for role, params in ROLES.items():
        fn = fmt.function(role)
        if fn is None:
            assert role in ("verify", "writer"), f"{fmt.name}: no {role}"
            continue
        assert list(inspect.signature(fn).parameters)[:len(params)] == params, f"{fmt.name}.{role}"
    assert set(fmt.options) <= set(inspect.signature(fmt.function("writer") or (lambda: None)).parameters)


def test_names_and_suffixes_are_unique_and_magic_is_never_a_prefix_of_another() -> None:
    assert len(BY_NAME) == len(FORMATS)
    assert len({f.suffix for f in FORMATS}) == len(FORMATS)
    magics = [f.magic for f in FORMATS if f.magic]
    assert not [(a, b) for a in magics for b in magics if a != b and b.startswith(a)]


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.name)
def test_a_file_is_recognised_as_the_registry_declares(tmp_path: Path, fmt: LogFormat) -> None:
    path = tmp_path / f"log{fmt.suffix if fmt.magic is None else '.bin'}"
    path.write_bytes((fmt.magic or b"time_s,x\n") + b"\x00" * 16)
    assert detect_format(path) == fmt.name


def test_an_unknown_file_names_every_format(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("hello")
    with pytest.raises(FormatError) as err:
        detect_format(path)
    for f in FORMATS:
        assert (f.title if f.magic else f.suffix) in str(err.value)
    with pytest.raises(FormatError, match="expected one of mcap, hdf5"):
        log_format("xlsx")


def test_the_cli_lists_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert f"A log file: {titles()}." in text
    assert main(["synth", "--help"]) == 0
    assert f"[{'|'.join(WRITABLE)}]" in capsys.readouterr().out


def test_the_docs_describe_every_format() -> None:
    """docs/raw-format.md has a layout section per format, with its suffix, and says which synth does not write."""
    doc = (DOCS / "raw-format.md").read_text()
    headings = re.findall(r"^### (.+)$", doc.split("## Log layouts", 1)[1].split("\n## ", 1)[0], flags=re.M)
    for f in FORMATS:
        [heading] = [h for h in headings if f.title in h]
        assert f"`{f.suffix}`" in heading
        assert ("read only" in heading) == (f.writer is None)
