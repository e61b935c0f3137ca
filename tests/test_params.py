"""Bench parameters, gears, gains and their TOML files."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.errors import ConfigError, ParameterError
from pipeline.io.config import load_params, load_requirements, params_to_toml
from pipeline.model.params import TABLE1, BenchParameters, Gains, GearPair, all_forward_pairs, stage_values


def test_defaults_are_table1() -> None:
    p = BenchParameters()
    assert (p.I1, p.I2, p.I3, p.I4, p.I5, p.I6) == (0.195, 0.147, 0.123, 0.18, 0.172, 0.069)
    assert (p.c1, p.c2, p.c3, p.c4, p.c5, p.c6) == (0.2, 2.0, 0.02, 0.34, 4.0, 0.0)
    assert p.k_GB1 == (2.73e5, 7.84e5, 0.96e5, 3.78e5, 0.33e5, 1.82e5)
    assert p.tau_G1[-1] == -4.0
    assert p.tau_G2[-1] == -4.08
    assert (p.k_DMF, p.c_DMF, p.k_GB2, p.c_GB2, p.k_SA1, p.k_SA2) == (458.4, 7.5, 1.34e5, 4.0, 1.2e4, 1.5e4)
    assert hash(p) == hash(BenchParameters())


def test_stage_values() -> None:
    sv = stage_values(TABLE1, GearPair(5, "5"))
    assert sv.tau1 == pytest.approx(0.76 * 4.118)
    assert sv.tau2 == pytest.approx(0.69 * 4.222)
    assert sv.k_GB1 == 0.33e5
    assert stage_values(TABLE1, GearPair("1", "R")).tau2 == pytest.approx(-4.08 * 4.222)
    assert len(all_forward_pairs()) == 36


def test_reverse_dct_needs_seventh_stiffness() -> None:
    with pytest.raises(ParameterError, match=r"k_GB1.*R needs a 7th"):
        stage_values(TABLE1, GearPair("R", 1))
    p = BenchParameters(k_GB1=(*TABLE1.k_GB1, 2.0e5))
    assert stage_values(p, GearPair("r", 1)).k_GB1 == 2.0e5


@pytest.mark.parametrize(("text", "match"), [
    ("I3 = 0.0", "'I3'.*> 0"),
    ("c_SA1 = -0.1", "'c_SA1'.*>= 0"),
    ("k_GB2 = 'stiff'", "'k_GB2'.*expected a number"),
    ("k_GB1 = [1.0, 2.0]", "'k_GB1'.*6 values"),
    ("k_GB1 = 3.0", "'k_GB1'.*array"),
    ("tau_G2 = [1, 2, 3, 4, 5, 6]", "'tau_G2'.*7 ratios"),
    ("I7 = 1.0", "unknown parameter 'I7'"),
    ("c4 = true", "'c4'.*expected a number"),
])
def test_bad_parameter_files_name_the_key(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bench.toml"
    f.write_text(text + "\n")
    with pytest.raises(ParameterError, match=match) as info:
        load_params(f)
    assert str(f) in str(info.value)


def test_partial_file_takes_table1_for_the_rest(tmp_path: Path) -> None:
    f = tmp_path / "bench.toml"
    f.write_text("c3 = 0.5\nk_GB1 = [1e5, 2e5, 3e5, 4e5, 5e5, 6e5, 7e5]\n")
    p = load_params(f)
    assert p.c3 == 0.5
    assert p.k_GB1[-1] == 7e5
    assert p.I1 == TABLE1.I1
    assert p.c_DMF == TABLE1.c_DMF


def test_toml_round_trip(tmp_path: Path) -> None:
    p = TABLE1.with_values(c3=0.123456789012345, k_DMF=512.25)
    f = tmp_path / "p.toml"
    f.write_text(params_to_toml(p))
    assert load_params(f) == p


def test_missing_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_params(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("I1 = = 3\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_params(bad)


def test_requirements_file(tmp_path: Path) -> None:
    f = tmp_path / "req.toml"
    f.write_text("G6_DR_peak_max = 0.3\n")
    req = load_requirements(f)
    assert req.G6_DR_peak_max == 0.3
    assert req.G6_RST_peak_max == 1.3
    f.write_text("G6_DR_peak = 0.3\n")
    with pytest.raises(ParameterError, match="unknown requirement 'G6_DR_peak'"):
        load_requirements(f)
    f.write_text("G6_RST_peak_max = -1\n")
    with pytest.raises(ParameterError, match="G6_RST_peak_max"):
        load_requirements(f)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"kp": -1.0}, "'kp'"), ({"tf": 0.0}, "'tf'"), ({"ki": float("nan")}, "'ki'"),
])
def test_bad_gains(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        Gains(**kwargs)


@pytest.mark.parametrize("label", ["0", "7", "N", "", "5:5"])
def test_bad_gear(label: str) -> None:
    with pytest.raises(ParameterError, match="gear"):
        GearPair(label, "1")
