"""The FRF evaluation pinned by exact cases: the modal sum against a direct solve (with a feedthrough, far
below its largest value, on a defective matrix that forces the solve), the PID and the closed-loop algebra
against their formulas, the hold, the grids and every refusal (``make mutation``; ``docs/testing.md``)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.model import frf
from pipeline.model.frf import (
    CURVE_CHANNELS,
    FRF,
    check_freq,
    closed_loop_curve,
    closed_loop_frf,
    closed_loop_from_plant,
    freqresp,
    freqresp_certified,
    log_grid,
    make_plant,
    modal_form,
    open_loop_frf,
    pid_response,
    speed_frf,
    zoh_factor,
)
from pipeline.model.params import TABLE1, TABLE3, Gains, GearPair
from pipeline.model.statespace import closed_loop, open_loop

RNG = np.random.default_rng(21)


def _stable(n: int, n_in: int, n_out: int) -> tuple[np.ndarray, ...]:
    lam = -RNG.uniform(0.5, 5.0, n // 2) + 1j * RNG.uniform(5.0, 500.0, n // 2)
    blocks = [np.array([[z.real, z.imag], [-z.imag, z.real]]) for z in lam]
    T = RNG.standard_normal((n, n))
    A = T @ np.block([[blocks[i] if i == j else np.zeros((2, 2)) for j in range(len(blocks))]
                      for i in range(len(blocks))]) @ np.linalg.inv(T)
    return A, RNG.standard_normal((n, n_in)), RNG.standard_normal((n_out, n)), RNG.standard_normal((n_out, n_in))


def _direct(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.stack([C @ np.linalg.solve(2j * np.pi * x * np.eye(A.shape[0]) - A, B) + D for x in f], axis=-1)


def test_the_modal_sum_equals_a_direct_solve_with_a_feedthrough() -> None:
    A, B, C, D = _stable(8, 2, 3)
    f = np.geomspace(0.1, 200.0, 700)                # more than one block of 256 frequencies
    H, fallback = freqresp_certified(A, B, C, D, f)
    np.testing.assert_allclose(H, _direct(A, B, C, D, f), rtol=1e-9, atol=0.0)
    assert H.shape == (3, 2, 700)
    assert not fallback.any()
    mf = modal_form(A, B, C, D)
    np.testing.assert_allclose(mf(2 * np.pi * f), H, rtol=1e-9)
    np.testing.assert_allclose(mf(2 * np.pi * f.reshape(7, 100)).reshape(3, 2, 700), H, rtol=1e-12)


def test_an_uncertifiable_matrix_is_solved_directly() -> None:
    A = np.array([[-1.0, 1.0], [0.0, -1.0]])         # a Jordan block: no eigenbasis
    B, C, D = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    f = np.array([0.01, 0.1, 1.0])
    H, fallback = freqresp_certified(A, B, C, D, f)
    np.testing.assert_allclose(H[0, 0], 1.0 / (2j * np.pi * f + 1.0) ** 2, rtol=1e-12)
    assert fallback.all()


@pytest.mark.parametrize("failure", ["raises", "no eigenbasis"])
def test_a_matrix_the_modal_form_cannot_take_is_solved_directly(monkeypatch: pytest.MonkeyPatch,
                                                                 failure: str) -> None:
    A, B, C, D = _stable(4, 2, 2)
    f = np.array([0.3, 3.0, 30.0])

    def broken(*args: object) -> frf.ModalForm:
        if failure == "raises":
            msg = "no convergence"
            raise np.linalg.LinAlgError(msg)
        return frf.ModalForm(np.zeros(4, complex), np.zeros((2, 2, 4), complex), np.zeros((2, 2), complex), np.inf)

    monkeypatch.setattr(frf, "modal_form", broken)
    H, fallback = freqresp_certified(A, B, C, D, f)
    np.testing.assert_allclose(H, _direct(A, B, C, D, f), rtol=1e-12)
    assert fallback.dtype == bool
    assert fallback.tolist() == [True, True, True]


def test_a_channel_without_residue_is_its_feedthrough_without_a_warning() -> None:
    A, B, _, _ = _stable(4, 1, 1)
    C = np.vstack([RNG.standard_normal(4), np.zeros(4)])              # output 1 sees no state
    D = np.array([[0.0], [2.5]])
    f = np.geomspace(0.5, 50.0, 40)
    H, fallback = freqresp_certified(A, B, C, D, f)
    np.testing.assert_array_equal(H[1, 0], np.full(40, 2.5 + 0j))
    np.testing.assert_allclose(H, _direct(A, B, C, D, f), rtol=1e-9)
    assert not fallback.any()


def test_a_notch_far_below_the_peak_is_certified_to_the_peak() -> None:
    """Two modes of opposite residue cancel between them: the modal sum, checked by its own bound, falls back
    where it cannot vouch for the notch, and the result is the direct solve's everywhere."""
    A = np.diag([-0.01, -0.01000001])
    B = np.array([[1.0], [1.0]])
    C = np.array([[1.0, -1.0]])
    D = np.zeros((1, 1))
    f = np.array([1e-6, 1e-3, 1.0, 1e3])
    H, fallback = freqresp_certified(A, B, C, D, f, rtol=1e-12)
    np.testing.assert_allclose(H, _direct(A, B, C, D, f), rtol=1e-9)
    assert fallback.any()
    H2 = freqresp(A, B, C, D, f, rtol=1e-12)
    np.testing.assert_array_equal(H2, H)


def test_the_hold_and_the_grids() -> None:
    f = np.array([0.0, 250.0, 500.0, 1000.0])
    z = zoh_factor(f, 1000.0)
    np.testing.assert_allclose(z, [1.0, np.exp(-1j * np.pi / 4) * np.sinc(0.25), -1j * 2 / np.pi, 0.0],
                               atol=1e-15)
    g = log_grid(0.5, 50.0, 3)
    np.testing.assert_allclose(g, [0.5, 5.0, 50.0], rtol=1e-15)
    assert log_grid().size == 2000
    assert log_grid()[0] == pytest.approx(0.1, rel=1e-15)
    assert log_grid()[-1] == pytest.approx(300.0, rel=1e-15)
    assert log_grid(1.0, 2.0, frf.MAX_POINTS).size == frf.MAX_POINTS
    assert log_grid(1.0, 2.0, 2).size == 2
    for bad in ((0.0, 1.0, 10), (2.0, 1.0, 10), (1.0, 1.0, 10), (1.0, 2.0, 1), (1.0, 2.0, frf.MAX_POINTS + 1)):
        with pytest.raises(ParameterError, match=r"^frequency grid: need 0 < f_min < f_max and 2 <= points <= 1000000"):
            log_grid(*bad)


@pytest.mark.parametrize(("f", "needle"), [
    ([], r"^freq: expected a non-empty 1-D array of frequencies in Hz, got shape \(0,\)$"),
    ([[1.0, 2.0]], r"got shape \(1, 2\)$"),
    ([1.0, 0.0], r"^freq: every frequency must be finite and > 0 Hz$"),
    ([1.0, -2.0], "must be finite and > 0"),
    ([1.0, np.nan], "must be finite and > 0"),
    ([1.0, np.inf], "must be finite and > 0"),
])
def test_a_grid_that_is_not_frequencies_is_refused(f: list[float], needle: str) -> None:
    with pytest.raises(ParameterError, match=needle):
        check_freq(f)


def test_check_freq_keeps_a_good_grid() -> None:
    np.testing.assert_array_equal(check_freq([1, 2.5]), [1.0, 2.5])
    assert check_freq([3]).dtype == np.float64


def test_the_pid_is_its_formula() -> None:
    w = np.array([0.5, 3.0, 40.0])
    g = Gains(kp=1.5, ki=75.0, kd=0.75, tf=0.01)
    want = g.kp + g.ki / (1j * w) + g.kd * 1j * w / (g.tf * 1j * w + 1.0)
    np.testing.assert_allclose(pid_response(g, w), want, rtol=1e-14)
    rows = np.array([[1.5, 75.0, 0.75, 0.01], [2.0, 0.0, 0.0, 1.0]])
    got = pid_response(rows, w)
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got[0], want, rtol=1e-14)
    np.testing.assert_allclose(got[1], 2.0 + 0j, rtol=1e-15)
    per_row = pid_response(rows, np.array([[1.0, 2.0], [3.0, 4.0]]))          # a grid per set
    np.testing.assert_allclose(per_row[1], [2.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(per_row[0], pid_response(Gains(1.5, 75.0, 0.75, 0.01), np.array([1.0, 2.0])),
                               rtol=1e-15)


def test_the_closed_loop_curves_are_their_formulas() -> None:
    P = RNG.standard_normal((2, 2, 5)) + 1j * RNG.standard_normal((2, 2, 5))
    Cs = RNG.standard_normal(5) + 1j * RNG.standard_normal(5)
    tau2 = 3.2
    L = P[1, 1] * Cs
    want = {"G6_RST": L / (1 + L), "G4_RST": tau2 * P[0, 1] * Cs / (1 + L), "G6_DR": P[1, 0] / (1 + L),
            "G4_DR": P[0, 0] - P[0, 1] * Cs * P[1, 0] / (1 + L)}
    got = closed_loop_from_plant(P, Cs, tau2)
    assert set(got) == set(want) == set(CURVE_CHANNELS)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-13, err_msg=k)
    with pytest.raises(ParameterError, match=r"^curve: expected one of G6_RST, G4_RST, G6_DR, G4_DR, got 'G5'$"):
        closed_loop_curve("G5", [P[1, 1]], Cs, tau2)


def test_the_plant_algebra_equals_the_14_state_closed_loop() -> None:
    gears = GearPair(3, 4)
    f = np.geomspace(0.2, 250.0, 300)
    plant = make_plant(TABLE1, gears)
    alg = closed_loop_from_plant(plant.evaluate(2 * np.pi * f), pid_response(TABLE3, 2 * np.pi * f), plant.tau2)
    rst = closed_loop_frf(TABLE1, gears, TABLE3, f, "rst")
    dr = closed_loop_frf(TABLE1, gears, TABLE3, f, "dr")
    np.testing.assert_allclose(alg["G6_RST"], rst["G6_RST"], rtol=1e-8)
    np.testing.assert_allclose(alg["G4_RST"], rst["G4_RST"], rtol=1e-8)
    np.testing.assert_allclose(alg["G6_DR"], dr["G6_DR"], rtol=1e-8)
    np.testing.assert_allclose(alg["G4_DR"], dr["G4_DR"], rtol=1e-8)
    assert rst.inputs == ("omega_ref",)
    assert dr.inputs == ("T1",)
    assert rst.H.shape == dr.H.shape == (2, 1, 300)
    np.testing.assert_array_equal(rst.freq, f)
    np.testing.assert_array_equal(dr.freq, f)
    assert plant.gears == gears
    lam = np.linalg.eigvals(open_loop(TABLE1, gears).A)
    want = np.sort(lam.imag[lam.imag > 1e-6]) / (2 * np.pi)         # the oscillating open-loop modes [Hz]
    np.testing.assert_allclose(plant.ol_freq_hz, want, rtol=1e-9)
    assert plant.ol_freq_hz.size == 5                     # the rigid one left out
    with pytest.raises(ParameterError, match=r"^response: expected 'rst' or 'dr', got 'ol'$"):
        closed_loop_frf(TABLE1, gears, TABLE3, f, "ol")


def test_speed_frfs_and_their_refusals() -> None:
    gears = GearPair(5, 5)
    f = np.array([1.0, 10.0, 60.0])
    ol = open_loop(TABLE1, gears)
    h = speed_frf(ol, ("w1", "w6"), "T6", f)
    o = open_loop_frf(TABLE1, gears, f)
    assert o.H.shape == (3, 1, 3)
    assert o.inputs == ("T6",)
    np.testing.assert_array_equal(o.freq, f)
    np.testing.assert_allclose(h[0], o["w1_T6"], rtol=1e-12)
    np.testing.assert_allclose(h[1], o["w6_T6"], rtol=1e-12)
    cl = closed_loop(TABLE1, gears, TABLE3)
    ref = speed_frf(cl, ("w6",), "w_ref", f)
    np.testing.assert_allclose(ref[0], closed_loop_frf(TABLE1, gears, TABLE3, f, "rst")["G6_RST"], rtol=1e-10)
    with pytest.raises(ParameterError, match=r"^output: expected speeds w1..w6, got 'w7'$"):
        speed_frf(ol, ("w1", "w7"), "T6", f)
    with pytest.raises(ParameterError, match=r"^input: 'w_ref' is not an input of this system \(T1, T6\)$"):
        speed_frf(ol, ("w1",), "w_ref", f)


def test_an_frf_is_read_by_name() -> None:
    H = np.arange(12, dtype=complex).reshape(2, 2, 3)
    r = FRF(np.array([1.0, 2.0, 3.0]), H, ("a", "b"), ("x", "y"))
    np.testing.assert_array_equal(r["b"], H[1, 0])
    np.testing.assert_array_equal(r["b/y"], H[1, 1])
    np.testing.assert_array_equal(r["a/x"], H[0, 0])
