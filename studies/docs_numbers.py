"""The numbers the README and docs/hil.md quote, recomputed by the commands they name (``make docs-check``).

Each claim is a sentence the doc must hold, built from what the command writes now: the README's worked
example (``benchcal tune --gears all --max-sets 6`` on Table 1, its ``--mode robust`` variant and the
overshoot requirement) and the demo campaign's recommendation (``docs/hil.md``; ``make demo`` first).  A
number that has gone stale prints the sentence the doc should say, and the exit code is 1.  It takes about
three minutes, so it is not part of ``make test``; run it after a change to the calibration or the demo.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHCAL = str(Path(sys.executable).with_name("benchcal"))


def _text(path: Path) -> str:
    """The doc's text with its line breaks as spaces (a sentence may wrap anywhere)."""
    return re.sub(r"\s+", " ", path.read_text())


def _tune(out: Path, *args: str) -> dict:
    subprocess.run([BENCHCAL, "tune", *args, "--out", str(out)], check=False, capture_output=True, cwd=out.parent)
    return json.loads((out / "recommendation.json").read_text()) | {
        "tuning": json.loads((out / "tuning.json").read_text())}


def _readme_claims(work: Path) -> list[str]:
    six = _tune(work / "six", "--gears", "all", "--max-sets", "6")
    tuning = six["tuning"]
    s = next(x for x in tuning["sets"] if "5:5" in x["pairs"])
    passes = [p for p in s["pairs"] if tuning["worst_margin"][p] >= 0]
    feasible = tuning["feasible_pairs"]
    claims = [
        f"(set {s['set']}, Kp {s['kp']:.2g} N·m/(rad/s), Ki {s['ki']:.3g} N·m/rad, Kd {s['kd']:.2g} N·m/(rad/s²), "
        f"tF {s['tf']:.3g} s, passes {' and '.join(passes)})",
        f"{len(feasible)} of the {len(tuning['pairs'])} pairs can meet Table 2 at all ({', '.join(feasible)}), and "
        f"passing all {len(feasible)} needs {tuning['cover']['size']} sets",
    ]
    best = {b["pair"]: b for b in tuning["per_pair"]}
    miss = [-best[p]["unreachable"]["G6_RST_bandwidth_hz_min"] for p in ("1:3", "1:4", "1:5", "1:6")]
    claims.append(f"miss the 2 Hz bandwidth by {min(miss) * 100:.0f}-{max(miss) * 100:.0f} % whatever the gains "
                  f"(`G6_RST_bandwidth_hz_min at best {-miss[0]:+.3g}` on 1:3)")
    robust = _tune(work / "robust", "--gears", "all", "--mode", "robust")["tuning"]
    passing = sum(w >= 0 for w in robust["worst_margin"].values())
    claims.append(f"With one set (`--mode robust`) {passing} pairs pass")
    (work / "os.toml").write_text("step_overshoot_pct_max = 10.0\n")
    over = _tune(work / "over", "--gears", "5:5", "--mode", "single", "--requirements", str(work / "os.toml"))
    best = {b["pair"]: b for b in over["tuning"]["per_pair"]}["5:5"]
    m = best["best_worst_margin"]
    claims.append(f"`no gain set meets 5:5: {best['binding']}, best margin {m:+.3g}`, an overshoot of "
                  f"{10.0 * (1.0 - m):.0f} % at best")
    return claims


def _hil_claims() -> list[str]:
    rec = json.loads((ROOT / "processed" / "demo" / "recommendation.json").read_text())
    pair = next(p for p in rec["pairs"] if p["pair"] == "5:5")
    g, cur = pair["recommended"]["gains"], pair["current"]["gains"]
    hil = pair["costs"]["hil_speed_error_rms"]
    tip_in, tip_out = hil["tip-in"], hil["tip-out"]
    return [f"(5:5, recommended Kp = {g['kp']:.4g}, Ki = {g['ki']:.4g} against Table 3's {cur['kp']:g} and "
            f"{cur['ki']:g})",
            f"RMS speed error is {tip_in['change_rel'] * 100:.0f} % larger in tip-in ({tip_in['recommended']:.3g} "
            f"against {tip_in['current']:.3g} rad/s) and {tip_out['change_rel'] * 100:.0f} % larger in tip-out"]


def main() -> int:
    """Print every claim with ok or STALE; exit 1 when one is stale."""
    if not (ROOT / "processed" / "demo" / "recommendation.json").is_file():
        subprocess.run(["make", "demo"], cwd=ROOT, check=False, capture_output=True)
    stale = 0
    with tempfile.TemporaryDirectory() as tmp:
        checks = [("README.md", c) for c in _readme_claims(Path(tmp))]
    checks += [("docs/hil.md", c) for c in _hil_claims()]
    texts: dict[str, str] = {}
    for doc, claim in checks:
        text = texts.setdefault(doc, _text(ROOT / doc))
        ok = claim in text
        stale += not ok
        print(f"{'ok   ' if ok else 'STALE'} {doc}: {claim}")
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
