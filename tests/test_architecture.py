"""The architecture holds: file access only in io/, pure cores, stages that do not import each other, small
stage modules and functions, one table of FRFs, CLI choices from the library's tables."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
import tomli_w

from pipeline.cli.common import Estimator, Maneuver, TuneMode
from pipeline.hil.models import EngineParams
from pipeline.hil.simulate import MANEUVER_NAMES, maneuvers
from pipeline.identify.fit import KNOWN_FRFS
from pipeline.model.responses import CHIRP_FRFS
from pipeline.signals.frfest import FRF_ESTIMATORS
from pipeline.stages.tune import TUNE_MODES
from tests.stagecalls import fit_stage, frf_campaign, ingest_campaign, store, validate_campaign

PACKAGE = Path(__file__).resolve().parents[1] / "pipeline"
#: Calls on paths that read, write, list or stat files.
FILE_METHODS = {"read_text", "write_text", "read_bytes", "write_bytes", "glob", "rglob", "iterdir", "is_file",
                "is_dir", "exists", "stat", "mkdir", "unlink", "rmdir", "touch", "open", "rename"}
#: Modules that touch files or formats; only io/ imports them.
FILE_MODULES = {"h5py", "shutil", "tempfile", "hashlib", "fcntl", "csv", "tomllib", "tomli_w", "mcap", "asammdf",
                "pandas", "mcap_ros2", "mcap_protobuf"}
CORES = ("model", "signals", "identify", "tune", "validate", "hil")


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _file_access(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        where = f"{path.name}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Call):
            fn = node.func
            if isinstance(fn, ast.Name) and fn.id == "open":
                out.append(f"{where}: open()")
            if isinstance(fn, ast.Attribute) and fn.attr in FILE_METHODS:
                out.append(f"{where}: .{fn.attr}()")
            if isinstance(fn, ast.Attribute) and fn.attr in ("load", "loads") and \
                    isinstance(fn.value, ast.Name) and fn.value.id == "json":
                out.append(f"{where}: json.{fn.attr}")
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            out += [f"{where}: import {n}" for n in names if n.split(".")[0] in FILE_MODULES]
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div) and (
                isinstance(node.right, ast.JoinedStr)
                or (isinstance(node.right, ast.Constant) and isinstance(node.right.value, str))):
            out.append(f"{where}: a path spelled as '/ \"...\"'")
    return out


def test_no_file_access_outside_io() -> None:
    found = [hit for p in _modules() if p.relative_to(PACKAGE).parts[0] != "io" for hit in _file_access(p)]
    assert found == []


def test_the_check_sees_file_access(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text('import h5py\nfrom pathlib import Path\np = Path("x") / "tests"\nopen(p)\np.glob("*")\n'
                   'import json\njson.loads("1")\n')
    assert len(_file_access(bad)) == 5


def test_no_stage_imports_another_stage() -> None:
    for p in sorted((PACKAGE / "stages").glob("*.py")):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                mod = node.module
                if mod == "pipeline.stages":
                    pytest.fail(f"{p.name} imports stages {[a.name for a in node.names]}")
                if mod.startswith("pipeline.stages.") and mod != "pipeline.stages.base":
                    pytest.fail(f"{p.name} imports {mod}")


def test_cores_import_no_io_plotting_cli_or_cluster_library() -> None:
    code = ("import sys\n" + "".join(f"import pipeline.{c}\n" for c in CORES)
            + "".join(f"import pipeline.{c}.{m.stem}\n" for c in CORES for m in sorted((PACKAGE / c).glob('*.py'))
                      if m.stem != "__init__")
            + "print(sorted({m.split('.')[0] for m in sys.modules}))")
    loaded = set(json.loads(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                           text=True).stdout.replace("'", '"')))
    assert loaded.isdisjoint({"matplotlib", "h5py", "mcap", "typer", "dask", "distributed", "asammdf", "pandas"})


#: Counts the page faults of three 64 MB arrays allocated and freed in turn (printed as JSON).
_FAULTS = ("import json, resource\nimport numpy as np\nout = []\nfor _ in range(3):\n"
           "    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n    a = np.ones(8_000_000)\n    del a\n"
           "    out.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)\nprint(json.dumps(out))\n")

#: What the process defaults touch, removed from the environment the subprocesses below start with.
_TUNED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMPY_MADVISE_HUGEPAGE",
          "BENCHCAL_PROCESS_DEFAULTS")


def _untuned_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in _TUNED and not k.startswith("MALLOC_")}


def _has_mallopt() -> bool:
    import ctypes

    return hasattr(ctypes.CDLL(None), "mallopt")


def test_importing_the_package_changes_nothing_in_the_process() -> None:
    """Every module of the package imported: the environment is as it was, and malloc hands freed memory back
    (each 64 MB array is faulted in afresh, the default), so a program that imports the library keeps its own."""
    code = ("import os, pkgutil, importlib, json\nbefore = dict(os.environ)\nimport pipeline\n"
            "for m in pkgutil.walk_packages(pipeline.__path__, 'pipeline.'):\n"
            "    if not m.name.endswith('__main__'):\n        importlib.import_module(m.name)\n"
            "print(json.dumps(sorted(set(os.environ.items()) ^ set(before.items()))))\n" + _FAULTS)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=_untuned_env()).stdout.splitlines()
    assert json.loads(out[0]) == []
    first, *again = json.loads(out[1])
    if _has_mallopt():
        assert min(again) * 2 > first            # mapped fresh each time: nothing tuned malloc


def test_the_command_sets_its_process_defaults_before_numpy_and_yields_to_the_user() -> None:
    """The console script (``pipeline.cli:run``) before numpy: one BLAS thread, no madvised huge pages; what the
    user set wins, and ``BENCHCAL_PROCESS_DEFAULTS=0`` leaves the process alone."""
    code = ("import atexit, json, os, sys\nfrom pipeline.cli import run\n"
            "def report():\n    import numpy as np\n"
            "    print(json.dumps([os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('NUMPY_MADVISE_HUGEPAGE'),"
            " bool(np._core.multiarray._get_madvise_hugepage())]))\n"
            "atexit.register(report)\nsys.argv = ['benchcal', 'version']\nrun()\n")

    def command(**extra: str) -> list[object]:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env=_untuned_env() | extra)
        assert proc.returncode == 0, proc.stderr
        return list(json.loads(proc.stdout.splitlines()[-1]))

    assert command() == ["1", "0", False]
    assert command(OPENBLAS_NUM_THREADS="2", NUMPY_MADVISE_HUGEPAGE="1") == ["2", "1", True]
    assert command(BENCHCAL_PROCESS_DEFAULTS="0")[:2] == [None, None]


def test_freed_arrays_are_reused_not_faulted_in_again() -> None:
    """After the process defaults a freed 64 MB array's memory serves the next one (glibc's malloc keeps it):
    the first is faulted in page by page, the next two not; where the user tunes malloc, it is left alone."""
    if not _has_mallopt():
        pytest.skip("not glibc: no mallopt")
    code = "from pipeline.process import apply_process_defaults\napply_process_defaults()\n" + _FAULTS
    env = _untuned_env()
    first, *again = json.loads(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                              text=True, env=env).stdout)
    assert max(again) * 20 < first              # 64 MB: some 15 600 faults of 4 KB pages, then none
    env["MALLOC_MMAP_THRESHOLD_"] = str(128 * 1024)
    user = json.loads(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                                     env=env).stdout)
    assert min(user) * 2 > first                # mapped fresh each time, as the user asked


def test_sizes_say_the_split_happened() -> None:
    """A stage module at most 150 lines, a CLI module at most 300, and no function anywhere over 60 lines of
    code (its signature and body; the docstring, which numpydoc makes long on purpose, is not counted)."""
    for p in sorted((PACKAGE / "stages").glob("*.py")):
        assert len(p.read_text().splitlines()) <= 150, p.name
    for p in sorted((PACKAGE / "cli").glob("*.py")):
        assert len(p.read_text().splitlines()) <= 300, p.name
    for p in _modules():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert _code_lines(node) <= 60, f"{p.relative_to(PACKAGE)}: {node.name}"


def _code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """A function's lines, its docstring's left out."""
    lines = node.end_lineno - node.lineno + 1
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        lines -= first.end_lineno - first.lineno + 1
    return lines


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports anywhere (top level, inside functions, for type checking).

    ``from a.b import c`` is an import of ``a.b.c`` when that is a module, else of ``a.b``; the implicit import
    of a module's parent packages is not an edge (it holds for every module and says nothing of its design).
    """
    names = {}
    for p in package.rglob("*.py"):
        parts = list(p.relative_to(package.parent).with_suffix("").parts)
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    graph: dict[str, set[str]] = {m: set() for m in names}
    for mod, p in names.items():
        here = mod.split(".") if p.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = ".".join([*here[:len(here) - node.level + 1], node.module or ""]).strip(".") \
                    if node.level else node.module or ""
                for alias in node.names:
                    target = f"{base}.{alias.name}" if f"{base}.{alias.name}" in names else base
                    if target in names and target != mod:
                        graph[mod].add(target)
            elif isinstance(node, ast.Import):
                graph[mod] |= {a.name for a in node.names if a.name in names and a.name != mod}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_the_import_graph_has_no_circle() -> None:
    assert cycles(import_graph(PACKAGE)) == []


def test_the_circle_check_sees_a_circle(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .. import a\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    graph = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.sub.b"}
    assert graph["pkg.sub.b"] == {"pkg.a"}
    assert cycles(graph) == [["pkg.a", "pkg.sub.b"]]


def test_cli_choices_are_the_library_tables() -> None:
    assert tuple(e.value for e in Estimator) == FRF_ESTIMATORS
    assert tuple(m.value for m in TuneMode) == TUNE_MODES
    assert tuple(m.value for m in Maneuver) == MANEUVER_NAMES
    assert tuple(maneuvers(EngineParams())) == MANEUVER_NAMES
    # the fit knows every default FRF of every chirp kind by its name
    for spec in CHIRP_FRFS.values():
        for out, name in zip(spec.outputs, spec.names, strict=True):
            assert KNOWN_FRFS[name] == (spec.loop, spec.input, out)


@pytest.mark.slow
def test_frf_pairs_reach_the_fit_and_the_validation(tmp_path: Path) -> None:
    """A campaign that names extra FRFs (``frf_pairs``) is estimated, fitted and validated with them."""
    from pipeline.stages.synth import synth_campaign

    raw = tmp_path / "raw" / "c"
    synth_campaign(raw, seed=3, duration=8.0)
    manifest = raw / "campaign.toml"
    doc = tomllib.loads(manifest.read_text())
    for t in doc["tests"]:
        if t["kind"] == "rst_chirp":
            t["frf_pairs"] = [["w_ref", "w1"]]
    manifest.write_text(tomli_w.dumps(doc))
    assert not ingest_campaign(raw, tmp_path / "processed").failed
    processed = tmp_path / "processed" / "c"
    assert not frf_campaign(processed).failed
    assert set(store(processed).load_frf("rst_chirp")) == {"G6_RST", "w1_w_ref"}
    res, _, _ = fit_stage(processed, n_starts=1, correct_estimator=False)
    assert "w1_w_ref" in {r["name"] for r in res.per_frf}
    v, path = validate_campaign(processed)
    assert "w1_w_ref" in {r["name"] for r in v.frf}
    with h5py.File(path) as f:
        assert np.all(np.isfinite(f["frf/rst_chirp/w1_w_ref/model"][...]))


def test_compare_outputs_finds_a_changed_number_and_nothing_else(tmp_path: Path) -> None:
    from benchmarks.compare_outputs import compare

    for name, value in (("a", 1.0), ("b", 1.0 + 1e-13), ("c", 1.001)):
        d = tmp_path / name
        d.mkdir()
        with h5py.File(d / "x.h5", "w") as f:
            f.attrs["tool_version"] = name
            f.create_dataset("v", data=np.array([value, 2.0]))
        (d / "y.json").write_text(json.dumps({"k": value, "seconds": len(name)}))
    assert compare(tmp_path / "a", tmp_path / "b") == []
    diffs = compare(tmp_path / "a", tmp_path / "c")
    assert len(diffs) == 2
    assert any("x.h5:v" in d for d in diffs)
    assert any("y.json/k" in d for d in diffs)


#: What a command that computes nothing must not import (each costs 0.04-0.6 s; a rerun's verdict reads
#: validation.json, not validation.h5).
HEAVY = ("matplotlib", "dask", "distributed", "mcap", "asammdf", "nptdms", "scipy.signal", "scipy.optimize",
         "scipy.linalg", "pipeline.stages.fit", "pipeline.stages.report", "h5py", "pydantic")


def heavy_imports(args: list[str], cwd: Path | None = None) -> list[str]:
    """The heavy modules that ``benchcal ARGS`` imports, run in a fresh interpreter."""
    code = ("import sys\nfrom pipeline.cli import main\nrc = main(sys.argv[1:])\n"
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=False, cwd=cwd)
    return json.loads(out.stdout.strip().splitlines()[-1].replace("'", '"'))


def test_help_imports_nothing_heavy() -> None:
    assert heavy_imports(["--help"]) == []
    assert heavy_imports(["run", "--help"]) == []


#: The stages whose product is a document: they alone build figures (through the report layer).
DOCUMENT_STAGES = ("report", "reproduce", "index")


def test_figures_are_drawn_only_in_the_report_layer() -> None:
    """A stage stores data; only the stages that write a document import the report layer, and nothing
    outside ``report/`` (and ``io``, which saves a figure it is given) imports matplotlib."""
    graph = import_graph(PACKAGE)
    for mod, targets in graph.items():
        if mod.startswith("pipeline.stages.") and mod.rsplit(".", 1)[1] not in DOCUMENT_STAGES:
            assert not [t for t in targets if t.startswith("pipeline.report")], mod
    for p in _modules():
        rel = p.relative_to(PACKAGE).parts
        if rel[0] in ("report", "io"):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                assert not [n for n in names if n.startswith("matplotlib")], p


#: The numerical cores whose public functions document their parameters and returns (numpydoc).
DOCUMENTED_CORES = ("model", "signals", "identify", "tune")


def _public_functions(path: Path) -> list[ast.FunctionDef]:
    """The public functions of a module and the public methods of its public classes (properties aside)."""
    out = []
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            out.append(node)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            out += [m for m in node.body if isinstance(m, ast.FunctionDef) and not m.name.startswith("_")
                    and not any(isinstance(d, ast.Name) and d.id == "property" for d in m.decorator_list)]
    return out


def _documented(f: ast.FunctionDef) -> bool:
    """A ``Parameters`` section (unless it takes none) and a ``Returns`` (unless it returns None)."""
    doc = (ast.get_docstring(f) or "") + "\n"
    takes = [a for a in f.args.args + f.args.kwonlyargs if a.arg not in ("self", "cls")] or f.args.kwarg
    gives = not (isinstance(f.returns, ast.Constant) and f.returns.value is None)
    return (not takes or "Parameters\n" in doc) and (not gives or "Returns\n" in doc or "Yields\n" in doc)


def test_the_cores_public_functions_document_their_parameters_and_returns() -> None:
    functions = [(p, f) for c in DOCUMENTED_CORES for p in sorted((PACKAGE / c).glob("*.py"))
                 for f in _public_functions(p)]
    missing = [f"{p.relative_to(PACKAGE)}: {f.name}" for p, f in functions if not _documented(f)]
    assert len(missing) <= 0.1 * len(functions), missing


def test_one_formatter_renders_every_table_cell() -> None:
    """The terminal's, the reports' and the CSV files' cells come from pipeline.formatting.format_value."""
    from pipeline.formatting import NO_VALUE, format_value
    from pipeline.io.tables import to_csv, to_table

    rows = [{"a": 1.23456789, "b": None, "c": float("nan"), "d": True, "e": float("inf"), "f": np.float64(0.1)}]
    cols = list(rows[0])
    assert to_table(rows, cols, digits=3).splitlines()[1].split() == ["1.23", NO_VALUE, NO_VALUE, "yes", "∞", "0.1"]
    assert to_csv(rows, cols).splitlines()[1] == "1.23456789,,nan,True,inf,0.1"
    assert [format_value(v) for v in rows[0].values()] == ["1.235", NO_VALUE, NO_VALUE, "yes", "∞", "0.1"]
    for p in _modules():
        if p.name != "formatting.py":
            tree = ast.parse(p.read_text())
            assert not [n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)
                        and n.name in ("format_value", "_fmt")], p
