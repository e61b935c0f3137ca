"""Mutation testing of the numerical cores (``make mutation``; ``docs/testing.md``).

mutmut (pinned in ``requirements.lock``) changes one thing in a module at a time, an operator, a
constant, a comparison, an argument, and runs the tests that exercise the changed function; a mutant
that no test notices is a change the suite would let through.  This driver runs it one core module at a
time, each with the test files that exercise it (:data:`MODULES`), in a scratch copy of the project
(``.mutation/NAME``: mutmut rewrites the sources it runs), and prints killed and surviving mutants per
module; ``--show`` prints each survivor's diff, to judge it equivalent or to write the test that kills it.

Usage::

    python -m studies.mutation                     # every module of MODULES
    python -m studies.mutation stepinfo --show     # one, with the survivors' diffs
    python -m studies.mutation --baseline          # the suite without the exact-case modules, for comparison
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / ".mutation"


@dataclass(frozen=True)
class Target:
    """A core module, the (quick) test files that exercise it, and the functions to mutate (all if empty)."""

    path: str
    tests: tuple[str, ...]
    functions: tuple[str, ...] = ()
    #: run without the exact-case modules (``tests/test_*_exact.py``): the suite as it was before them
    baseline: bool = False

    def patterns(self) -> list[str]:
        """The names mutmut gives the mutants to run (``module.x_function__mutmut_N``), as fnmatch patterns."""
        module = self.path.removesuffix(".py").replace("/", ".")
        return [f"{module}.x_{f}__mutmut_*" for f in self.functions]


#: The modules under mutation testing, each with the tests mutmut may run for it (the quick tier: a
#: mutant is judged by the tests that exercise the function it changed, among these).
MODULES: dict[str, Target] = {
    "stepinfo": Target("pipeline/signals/stepinfo.py",
                       ("tests/test_stepinfo_exact.py", "tests/test_spectral_steps.py")),
    "requirements": Target("pipeline/model/requirements.py",
                           ("tests/test_requirements_exact.py", "tests/test_requirements.py")),
    "spectral": Target("pipeline/signals/spectral.py",
                       ("tests/test_spectral_exact.py", "tests/test_spectral_steps.py", "tests/test_band_reasons.py")),
    "frf": Target("pipeline/model/frf.py", ("tests/test_frf_exact.py", "tests/test_frf.py")),
    # the fit's interval computation: the covariance, the identifiability rules, the weights
    "fit": Target("pipeline/identify/fit.py", ("tests/test_fit_intervals_exact.py", "tests/test_fit.py"),
                  ("correlated_meat", "correlated_covariance", "_uncertainty", "_given_zero", "_weights")),
    "cover": Target("pipeline/tune/cover.py", ("tests/test_cover_exact.py", "tests/test_calibration.py")),
}

CONFIG = """
[tool.mutmut]
source_paths = ["pipeline"]
also_copy = ["docs"]
only_mutate = [{path!r}]
pytest_add_cli_args_test_selection = [{tests}, "-m", "not slow"]
pytest_add_cli_args = ["-p", "no:xdist", "-q", "-x", "-p", "no:cacheprovider"]
"""


def _scratch(name: str, target: Target) -> Path:
    """A copy of the package, the tests, the docs and the project file, with mutmut's configuration for ``target``."""
    folder = WORK / (name + ("-baseline" if target.baseline else ""))
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for part in ("pipeline", "tests", "docs"):          # some tests hold the docs to the code
        shutil.copytree(ROOT / part, folder / part, ignore=ignore)
    text = (ROOT / "pyproject.toml").read_text()
    tests = ", ".join(repr(t) for t in target.tests if not (target.baseline and t.endswith("_exact.py")))
    (folder / "pyproject.toml").write_text(text + CONFIG.format(path=target.path, tests=tests))
    return folder


def _mutmut(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("mutmut")
    return subprocess.run([str(exe), *args], cwd=folder, capture_output=True, text=True, check=False)


def run_module(name: str, *, show: bool, baseline: bool = False) -> dict[str, Any]:
    """Run mutmut on one module; its counts, its survivors and the time it took."""
    from dataclasses import replace

    target = replace(MODULES[name], baseline=baseline)
    folder = _scratch(name, target)
    t0 = time.perf_counter()
    proc = _mutmut(folder, "run", *target.patterns())
    (folder / "mutmut-run.log").write_text(proc.stdout + proc.stderr)      # its progress bar, not for a screen
    seconds = time.perf_counter() - t0
    listing = _mutmut(folder, "results", "--all", "true")
    if proc.returncode != 0 and not listing.stdout.strip():
        sys.exit(f"mutation {name}: mutmut failed (see {folder / 'mutmut-run.log'})")
    status: dict[str, str] = {}
    for line in listing.stdout.splitlines():
        mutant, _, state = line.strip().rpartition(": ")
        if mutant and (not target.functions or any(fnmatch.fnmatch(mutant, p) for p in target.patterns())):
            status[mutant] = state
    counts = {k: sum(1 for v in status.values() if v == k) for k in ("killed", "survived", "no tests", "timeout")}
    survivors = [m for m, v in status.items() if v in ("survived", "no tests")]
    out: dict[str, Any] = {"module": target.path, "functions": list(target.functions), "seconds": round(seconds, 1),
                           "total": len(status), "killed": counts["killed"], "survived": counts["survived"],
                           "no_tests": counts["no tests"], "timeout": counts["timeout"], "survivors": survivors}
    if show:
        for m in survivors:
            diff = _mutmut(folder, "show", m).stdout
            print(f"--- {m}")
            print("\n".join(line for line in diff.splitlines() if line[:1] in "+-" and line[:3] not in ("+++", "---")))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the modules named (default all) and print a table; write ``.mutation/summary.json``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="*", help=f"modules to run: {', '.join(MODULES)} (default: all)")
    ap.add_argument("--show", action="store_true", help="print each surviving mutant's diff")
    ap.add_argument("--baseline", action="store_true",
                    help="without the exact-case test modules (tests/test_*_exact.py): the suite before them")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        ap.error(f"unknown module {unknown[0]!r}; expected one of {', '.join(MODULES)}")
    rows = [run_module(m, show=args.show, baseline=args.baseline) for m in (args.modules or list(MODULES))]
    WORK.mkdir(exist_ok=True)
    summary = WORK / ("baseline.json" if args.baseline else "summary.json")
    kept = json.loads(summary.read_text()) if summary.is_file() else []
    done = {r["module"] for r in rows}
    summary.write_text(json.dumps([r for r in kept if r["module"] not in done] + rows, indent=1))
    print(f"{'module':<34} {'mutants':>7} {'killed':>6} {'survived':>8} {'untested':>8} {'score':>6} {'time':>7}")
    for r in rows:
        killed = r["killed"] + r["timeout"]                 # a mutant that hangs a test is caught by its timeout
        judged = killed + r["survived"] + r["no_tests"]     # a mutant no test runs is not killed either
        score = f"{100.0 * killed / judged:.1f}" if judged else "-"
        print(f"{r['module']:<34} {r['total']:>7} {killed:>6} {r['survived']:>8} {r['no_tests']:>8} {score:>6} "
              f"{r['seconds']:>6}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
