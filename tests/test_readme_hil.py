"""Every HiL command of the README runs verbatim, in order, from an empty folder (with a processed campaign
holding a calibration for ``hil compare``)."""

from __future__ import annotations

import json
import shlex
import tomllib
from pathlib import Path

import pytest

from pipeline.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"


def _hil_commands() -> list[str]:
    lines = [ln.split("  #")[0].strip() for ln in README.read_text().splitlines()]
    return [ln for ln in lines if ln.startswith("benchcal hil ")]


def test_readme_hil_commands_run_verbatim_in_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    cmds = _hil_commands()
    assert len(cmds) >= 4
    assert any("--engine diesel" in c for c in cmds)
    assert any(c.startswith("benchcal hil compare") for c in cmds)
    monkeypatch.chdir(tmp_path)
    tuning = tmp_path / "processed" / "demo" / "tuning"
    tuning.mkdir(parents=True)
    gains = {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}
    (tuning / "tuning.json").write_text(json.dumps({
        "pairs": ["5:5"], "gains": {"5:5": {"kp": 3.0, "ki": 90.0, "kd": 0.0, "tf": 100.0}},
        "current": {"5:5": {"gains": gains, "margins_rel": {}}}}))
    for cmd in cmds:
        args = shlex.split(cmd)[1:]
        target = None
        if ">" in args:
            i = args.index(">")
            args, target = args[:i], args[i + 1]
        capsys.readouterr()
        assert main(args) == 0, (cmd, capsys.readouterr().err)
        if target:
            Path(target).write_text(capsys.readouterr().out)
    doc = tomllib.loads((tmp_path / "raw" / "hil" / "campaign.toml").read_text())
    assert [t["id"] for t in doc["tests"]] == ["hil_tip_out", "hil_run_up"]
    assert doc["tests"][1]["engine_kind"] == "diesel"
    assert tomllib.loads((tmp_path / "my-engine.toml").read_text())["kind"] == "diesel"
    rows = json.loads((tmp_path / "processed" / "demo" / "hil" / "hil_compare.json").read_text())["rows"]
    assert {(r["maneuver"], r["gains"]) for r in rows} == {(m, g) for m in ("tip-in", "tip-out")
                                                           for g in ("current", "recommended")}
