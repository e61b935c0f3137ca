"""The model commands of the CLI: formats, columns, exit codes, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.model.frf import closed_loop_frf, log_grid, open_loop_frf
from pipeline.model.params import TABLE1, Gains, GearPair


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_modes_csv_columns(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "model", "modes", "--g1", "5", "--g2", "5", "--format", "csv")
    assert rc == 0
    header = out.splitlines()[0].split(",")
    assert header[:4] == ["mode", "f_damped_hz", "f_natural_hz", "damping_ratio"]
    assert header[4:16] == [f"psi{i}_abs" for i in range(1, 7)] + [f"psi{i}_deg" for i in range(1, 7)]
    assert len(out.splitlines()) == 1 + 6


def test_modes_json_closed_loop(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "model", "modes", "--loop", "closed", "--kp", "2", "--format", "json")
    rows = json.loads(out)
    assert rc == 0
    assert len(rows) == 8
    assert [r["kind"] for r in rows].count("oscillating") == 6


def test_frf_csv_matches_library(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_file = tmp_path / "frf.csv"
    rc, _, err = run(capsys, "model", "frf", "--g1", "3", "--g2", "4", "--response", "ol", "--points", "50",
                     "--f-min", "1", "--f-max", "100", "--out", str(out_file))
    assert rc == 0
    assert "wrote" in err
    lines = out_file.read_text().splitlines()
    assert lines[0] == "f_hz,w1_T6_re,w1_T6_im,w3_T6_re,w3_T6_im,w6_T6_re,w6_T6_im"
    data = np.loadtxt(out_file, delimiter=",", skiprows=1)
    ref = open_loop_frf(TABLE1, GearPair(3, 4), log_grid(1, 100, 50))
    np.testing.assert_array_equal(data[:, 0], ref.freq)
    np.testing.assert_array_equal(data[:, 3] + 1j * data[:, 4], ref["w3_T6"])


def test_frf_dr_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "model", "frf", "--response", "dr", "--points", "10", "--ki", "100")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "f_hz,G4_DR_re,G4_DR_im,G6_DR_re,G6_DR_im"
    assert len(lines) == 11
    row = [float(x) for x in lines[5].split(",")]
    ref = closed_loop_frf(TABLE1, GearPair(5, 5), Gains(ki=100.0), np.array([row[0]]), "dr")
    assert row[3] + 1j * row[4] == pytest.approx(ref["G6_DR"][0], rel=1e-12)


def test_requirements_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    req = tmp_path / "req.toml"
    req.write_text("G6_RST_peak_max = 1.4\nG4_RST_peak_max = 1.6\n")
    rc, out, _ = run(capsys, "model", "requirements", "--requirements", str(req), "--format", "json")
    doc = json.loads(out)
    assert rc == 0
    for key in ("G6_RST_peak", "G4_RST_peak", "G6_RST_bandwidth_hz", "G6_DR_band_low_hz",
                "G6_DR_band_high_hz", "G6_DR_band_width_hz", "G6_DR_peak"):
        assert isinstance(doc[key], float)
    r = doc["requirements"]["G6_RST_peak_max"]
    assert r["limit"] == 1.4
    assert r["pass"] is True
    assert r["margin"] == pytest.approx(1.4 - doc["G6_RST_peak"])
    assert doc["pass"] is True


@pytest.mark.parametrize(("args", "needle"), [
    (["model", "modes", "--g1", "9"], "gear"),
    (["model", "modes", "--kp", "abc"], "--kp"),
    (["model", "modes", "--params", "/no/such.toml"], "/no/such.toml"),
    (["model", "frf", "--g1", "R"], "k_GB1"),
    (["model", "frf", "--f-min", "0"], "f_min"),
    (["model", "requirements", "--tf", "0"], "--tf: expected a number > 0"),
    (["model", "requirements", "--format", "xml"], "--format"),
])
def test_bad_input_is_one_line_exit_2(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    rc, _, err = run(capsys, *args)
    assert rc == 2
    assert err.startswith("error: ")
    assert needle in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_console_script_exit_code(tmp_path: Path) -> None:
    bad = tmp_path / "bench.toml"
    bad.write_text("I9 = 1\n")
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "model", "modes", "--params", str(bad)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {bad}: unknown parameter 'I9'; expected one of " + \
        proc.stderr.split("expected one of ")[1].strip()
    assert "Traceback" not in proc.stderr


def test_requirements_table_exits_1_when_not_met_with_relative_margins(capsys: pytest.CaptureFixture[str]) -> None:
    """Table 3 on Table 1 misses G6_RST_peak (1.327 against 1.3): exit 1, and every margin relative."""
    rc, out, _ = run(capsys, "model", "requirements")
    assert rc == 1
    assert "NOT MET: G6_RST_peak, G4_RST_peak" in out
    [row] = [line.split() for line in out.splitlines() if line.strip().startswith("G6_RST_peak <=")]
    value, margin_rel = float(row[3]), float(row[4])
    assert margin_rel == pytest.approx((1.3 - value) / 1.3, abs=1e-5)      # the value is printed to 6 digits
    rc, out, _ = run(capsys, "model", "requirements", "--format", "json")
    assert rc == 1
    assert json.loads(out)["pass"] is False
