"""FRFs against independent evaluations: python-control and a plain per-frequency solve."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings

from pipeline.model.frf import (
    closed_loop_frf,
    closed_loop_from_plant,
    freqresp,
    freqresp_certified,
    log_grid,
    make_plant,
    modal_form,
    open_loop_frf,
    pid_response,
)
from pipeline.model.params import TABLE1, TABLE3, BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import closed_loop, open_loop
from tests.strategies import bench_params, gain_sets, gear_pairs

FREQ = log_grid(0.1, 300.0, 600)


def solve_loop(A: np.ndarray, B: np.ndarray, C: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """The plain reference: one numpy solve per frequency."""
    n = A.shape[0]
    return np.stack([C @ np.linalg.solve(2j * np.pi * f * np.eye(n) - A, B) for f in freq], axis=-1)


def refined_solve(A: np.ndarray, B: np.ndarray, C: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """A more accurate reference: the per-frequency solve with iterative refinement, residuals in long double.

    Deep in an anti-resonance a plain solve loses relative accuracy (its error is relative to the largest
    element of the solution, not to the small one); two refinement steps recover it.
    """
    n = A.shape[0]
    out = []
    Bl = B.astype(np.clongdouble)
    for f in freq:
        Z = 2j * np.pi * f * np.eye(n) - A
        X = np.linalg.solve(Z, B)
        for _ in range(2):
            r = (Bl - Z.astype(np.clongdouble) @ X.astype(np.clongdouble)).astype(complex)
            X = X + np.linalg.solve(Z, r)
        out.append(C @ X)
    return np.stack(out, axis=-1)


def assert_frf_close(H: np.ndarray, ref: np.ndarray, *, glob: float = 1e-9, elem: float | None = 1e-6) -> None:
    """1e-9 relative to each FRF's largest magnitude, and 1e-6 relative element by element.

    The element-wise check covers elements down to -100 dB of their FRF's peak; deeper ones are covered by
    the first check (the evaluator certifies them to 1e-11 of the peak; see docs/model.md).

    An FRF that is zero in exact arithmetic (e.g. from alpha_ref when Kd = 0) is round-off in every
    evaluation; it is held to 1e-9 of the largest FRF of the set instead.
    """
    peak = np.abs(ref).max(axis=-1, keepdims=True)
    peak = np.maximum(peak, 1e-8 * peak.max())
    err = np.abs(H - ref)
    assert np.all(err <= glob * peak), f"max error / peak = {np.max(err / peak):.3g}"
    if elem is None:
        return
    deep = np.abs(ref) > 1e-5 * peak       # elements above -100 dB of their FRF's peak
    rel = np.where(deep, err / np.where(deep, np.abs(ref), 1.0), 0.0)
    assert np.all(rel <= elem), f"max element-wise relative error = {rel.max():.3g}"


def control_frf(A: np.ndarray, B: np.ndarray, C: np.ndarray, freq: np.ndarray) -> np.ndarray:
    sys = control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])))
    return control.frequency_response(sys, 2 * np.pi * freq, squeeze=False).complex


@settings(deadline=None, max_examples=25)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets)
def test_closed_loop_state_space_frf_matches_python_control(p: BenchParameters, gears: GearPair,
                                                            g: Gains) -> None:
    ss = closed_loop(p, gears, g).select_outputs(("omega4", "omega6"))
    H = freqresp(ss.A, ss.B, ss.C, ss.D, FREQ)
    assert_frf_close(H, refined_solve(ss.A, ss.B, ss.C, FREQ))
    # python-control (a plain per-frequency solve) itself loses accuracy on stiff cases (a 1 ms derivative
    # filter puts a pole near -3e4 rad/s): held to 1e-8 of the peak
    assert_frf_close(H, control_frf(ss.A, ss.B, ss.C, FREQ), glob=1e-8, elem=None)


@settings(deadline=None, max_examples=25)
@given(p=bench_params(), gears=gear_pairs)
def test_open_loop_frf_matches_solve(p: BenchParameters, gears: GearPair) -> None:
    frf = open_loop_frf(p, gears, FREQ)
    ss = open_loop(p, gears).select_outputs(("omega1", "omega3", "omega6"))
    assert frf.outputs == ("w1_T6", "w3_T6", "w6_T6")
    assert_frf_close(frf.H, refined_solve(ss.A, ss.B[:, 1:], ss.C, FREQ))
    assert_frf_close(frf.H, control_frf(ss.A, ss.B[:, 1:], ss.C, FREQ), glob=1e-8, elem=None)


@settings(deadline=None, max_examples=25)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets)
def test_eq12_eq13_and_plant_algebra_agree(p: BenchParameters, gears: GearPair, g: Gains) -> None:
    """Eq. (12)-(13) on the 14-state system equal the loop closed algebraically around the plant FRF."""
    rst = closed_loop_frf(p, gears, g, FREQ, "rst")
    dr = closed_loop_frf(p, gears, g, FREQ, "dr")
    # independent: per-frequency solve on the 14-state system with the input vectors of Eq. 12-13
    ss = closed_loop(p, gears, g).select_outputs(("omega4", "omega6"))
    H = refined_solve(ss.A, ss.B, ss.C, FREQ)
    jw = 2j * np.pi * FREQ
    tau2 = stage_values(p, gears).tau2
    ref_rst = H[:, 1] / jw + H[:, 2] + H[:, 3] * jw
    ref_rst[0] *= tau2
    assert_frf_close(rst.H[:, 0], ref_rst)
    assert_frf_close(dr.H[:, 0], H[:, 0])
    plant = make_plant(p, gears)
    alg = closed_loop_from_plant(plant.evaluate(2 * np.pi * FREQ), pid_response(g, 2 * np.pi * FREQ), tau2)
    for i, name in enumerate(("G4_RST", "G6_RST")):
        assert_frf_close(alg[name], rst.H[i, 0], elem=1e-5)
    for i, name in enumerate(("G4_DR", "G6_DR")):
        assert_frf_close(alg[name], dr.H[i, 0], elem=1e-5)


@settings(deadline=None, max_examples=25)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets)
def test_rst_tends_to_one_and_dr_to_zero_at_low_frequency(p: BenchParameters, gears: GearPair,
                                                           g: Gains) -> None:
    f = np.array([1e-5, 1e-4])
    rst = closed_loop_frf(p, gears, g, f, "rst")
    dr = closed_loop_frf(p, gears, g, f, "dr")
    np.testing.assert_allclose(rst.H[:, 0, 0], 1.0, atol=1e-2)
    assert np.all(np.abs(rst.H[:, 0, 1] - 1) < np.abs(rst.H[:, 0, 0] - 1) * 50 + 1e-12)
    assert np.all(np.abs(dr.H[:, 0, 0]) < 1e-2)
    assert np.all(np.abs(dr.H[:, 0, 0]) < np.abs(dr.H[:, 0, 1]))  # falls towards DC


def test_two_dof_closed_form() -> None:
    """wall -k1- I1 -k2- I2 with proportional damping C = a K: H = omega2/T2 in closed form."""
    I1, I2, k1, k2, a = 0.3, 0.1, 2.0e4, 5.0e3, 2e-4
    M = np.diag([I1, I2])
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    C = a * K
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    B = np.array([[0.0], [0.0], [0.0], [1.0 / I2]])
    Cout = np.array([[0.0, 0.0, 0.0, 1.0]])
    f = log_grid(1.0, 200.0, 400)
    s = 2j * np.pi * f
    z1 = I1 * s**2 + a * (k1 + k2) * s + (k1 + k2)
    z2 = I2 * s**2 + a * k2 * s + k2
    z12 = a * k2 * s + k2
    closed = s * z1 / (z1 * z2 - z12**2)          # speed of I2 per torque on I2
    assert_frf_close(freqresp(A, B, Cout, np.zeros((1, 1)), f)[0, 0], closed)


def test_ill_conditioned_eigenbasis_falls_back_to_solve() -> None:
    """A nearly defective A (a perturbed Jordan block): the modal sum alone is wrong, the result is not."""
    n = 6
    A = -np.eye(n) + np.diag(np.ones(n - 1), 1)
    A[-1, 0] = 1e-13                     # eigenvalues split by 1e-13**(1/6): eigenbasis cond ~ 1e12
    B = np.ones((n, 1))
    C = np.ones((1, n))
    f = log_grid(0.01, 10.0, 200)
    ref = solve_loop(A, B, C, f)
    mf = modal_form(A, B, C, np.zeros((1, 1)))
    assert mf.cond > 1e8
    raw = mf(2 * np.pi * f)
    assert np.max(np.abs(raw - ref) / np.abs(ref)) > 1e-6         # the modal sum alone loses accuracy
    H, fallback = freqresp_certified(A, B, C, np.zeros((1, 1)), f)
    assert fallback.all()
    assert_frf_close(H, ref, glob=1e-12, elem=1e-10)


def test_table3_frf_values_are_stable() -> None:
    """Regression anchor, computed by the plain solve: G6_DR at 2 Hz for 5:5 with Table 3 gains."""
    f = np.array([2.0])
    ss = closed_loop(TABLE1, GearPair(5, 5), TABLE3).select_outputs(("omega6",))
    ref = solve_loop(ss.A, ss.B[:, :1], ss.C, f)[0, 0, 0]
    got = closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, f, "dr")["G6_DR"][0]
    assert got == pytest.approx(ref, rel=1e-12)
