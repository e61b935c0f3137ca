"""Time-domain simulation: exact ZOH against scipy's dlsim, backlash, steady states, chirp FRFs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model.frf import closed_loop_frf, open_loop_frf, zoh_factor
from pipeline.model.params import TABLE1, TABLE3, BenchParameters, Gains, GearPair
from pipeline.model.statespace import closed_loop, open_loop
from pipeline.signals.benchtest import open_loop_balance_T6, simulate_test, steady_state
from pipeline.signals.excitation import LogChirp, Step
from pipeline.signals.simulate import Regime, simulate, simulate_deadband, zoh
from tests.strategies import bench_params, gain_sets, gear_pairs


def dlsim_states(A: np.ndarray, B: np.ndarray, u: np.ndarray, dt: float, x0: np.ndarray) -> np.ndarray:
    Ad, Bd = zoh(A, B, dt)
    n = A.shape[0]
    _, _, x = scipy.signal.dlsim((Ad, Bd, np.eye(n), np.zeros((n, B.shape[1])), dt), u, x0=x0)
    return x


@settings(deadline=None, max_examples=12)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets, seed=st.integers(0, 2**31), closed=st.booleans())
def test_modal_simulation_equals_dlsim_on_the_zoh_system(p: BenchParameters, gears: GearPair, g: Gains,
                                                         seed: int, closed: bool) -> None:
    ss = closed_loop(p, gears, g) if closed else open_loop(p, gears)
    rng = np.random.default_rng(seed)
    n, m = ss.B.shape
    u = rng.normal(size=(3000, m)) * 10
    x0 = rng.normal(size=n)
    x = simulate(ss.A, ss.B, u, 1e-4, x0)
    ref = dlsim_states(ss.A, ss.B, u, 1e-4, x0)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-8 * np.abs(ref).max())
    y = simulate(ss.A, ss.B, u, 1e-4, x0, C=ss.C[[3, 5]])
    np.testing.assert_allclose(y, x[:, [3, 5]], rtol=0, atol=1e-12 * np.abs(ref).max())


def test_scan_method_and_automatic_fallback_on_a_defective_matrix() -> None:
    cl = closed_loop(TABLE1, GearPair(5, 5), TABLE3)
    u = np.random.default_rng(0).normal(size=(5000, 4))
    ref = dlsim_states(cl.A, cl.B, u, 1e-4, np.zeros(14))
    np.testing.assert_allclose(simulate(cl.A, cl.B, u, 1e-4, method="scan"), ref, atol=1e-9 * np.abs(ref).max())
    # a Jordan block: no eigenbasis at all
    A = np.array([[-2.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.0, 0.0, -2.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    u = np.ones((4000, 1))
    ref = dlsim_states(A, B, u, 1e-3, np.zeros(3))
    np.testing.assert_allclose(simulate(A, B, u, 1e-3), ref, rtol=1e-10, atol=1e-14)


def test_deadband_with_zero_clearance_is_the_linear_simulation() -> None:
    """The regime-switching machinery with identical flanks and no free band changes nothing."""
    cl = closed_loop(TABLE1, GearPair(5, 5), TABLE3)
    t = np.arange(20000) * 1e-4
    u = np.column_stack([30 * np.sin(2 * np.pi * 3 * t), np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)])
    reg = Regime(cl.A, cl.B, np.zeros(14))
    twist = np.zeros(14)
    twist[4], twist[5] = 1.0, -1.0 / (0.69 * 4.222)
    x, contact = simulate_deadband({1: reg, 0: reg, -1: reg}, twist, 0.0, u, 1e-4, np.zeros(14), window=256)
    assert set(np.unique(contact)) == {-1, 1}           # it did switch flanks, many times
    ref = simulate(cl.A, cl.B, u, 1e-4)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def test_backlash_shows_dead_band_and_impacts_and_vanishes_with_the_clearance() -> None:
    p, gears, gains = TABLE1, GearPair(5, 5), Gains(kp=7.5)        # Fig. 27's gains
    t = np.arange(0, 6.0, 1e-4)
    ref = Step(1.0, 5.0, 20.0)(t)
    T1 = Step(3.0, -30.0, 72.0)(t)                                # MT torque crosses zero: no preload
    lin = simulate_test(p, gears, t, T1, omega_ref=ref, gains=gains)
    assert lin.T_GB2.min() < 0 < lin.T_GB2.max()
    bl = simulate_test(p, gears, t, T1, omega_ref=ref, gains=gains, backlash=0.01)
    free = bl.contact == 0
    assert free.any()
    assert np.all(bl.T_GB2[free] == 0.0)
    assert (np.diff(bl.contact) != 0).sum() > (np.diff(lin.contact) != 0).sum()   # rattling
    assert bl.T_GB2.min() < 1.5 * lin.T_GB2.min()                     # impact peaks beyond the linear
    tiny = simulate_test(p, gears, t, T1, omega_ref=ref, gains=gains, backlash=1e-12)
    np.testing.assert_allclose(tiny.omega, lin.omega, atol=1e-6)
    np.testing.assert_allclose(tiny.T_GB2, lin.T_GB2, atol=1e-4)


@pytest.mark.parametrize("closed", [False, True])
def test_tests_start_in_steady_state(closed: bool) -> None:
    p = TABLE1
    t = np.arange(0, 2.0, 1e-4)
    if closed:
        sim = simulate_test(p, GearPair(5, 5), t, np.full(t.size, 60.0), omega_ref=np.full(t.size, 20.0),
                            gains=TABLE3)
    else:
        gears = GearPair(3, 4)
        T6 = open_loop_balance_T6(p, gears, 20.0, 60.0)
        sim = simulate_test(p, gears, t, np.full(t.size, 60.0), T6=np.full(t.size, T6))
    # steady to 1e-5 in speed and 1e-4 in shaft torque: a start from rest would swing by the full speed;
    # what remains is the ripple of the held angle ramp (Ki * omega * dt / 2 = 0.04 N m per step in T6)
    np.testing.assert_allclose(sim.omega[:, 5], 20.0, rtol=1e-5)
    np.testing.assert_allclose(sim.omega - sim.omega[0], 0.0, atol=1e-5 * np.abs(sim.omega).max())
    np.testing.assert_allclose(sim.T_GB2 - sim.T_GB2[0], 0.0, atol=1e-4 * abs(sim.T_GB2[0]))
    if not closed:
        # the power balance: what the motors put in, the damping to ground takes out
        ss = open_loop(p, GearPair(3, 4))
        x0, x1 = steady_state(ss.A, ss.B, np.array([60.0, sim.T6[0]]), np.zeros(2))
        np.testing.assert_allclose(x0[6:], sim.omega[0], rtol=1e-9)
        np.testing.assert_allclose(x1[6:], 0.0, atol=1e-9)
        np.testing.assert_allclose(x1[:6], sim.omega[0], rtol=1e-9)


def _assert_frf_match(H: np.ndarray, model: np.ndarray) -> None:
    """95 % of the bins within 3 % and 2 deg, all within 15 % and 6 deg (Welch bias near sharp peaks)."""
    mag = np.abs(np.abs(H) / np.abs(model) - 1)
    ph = np.abs(np.degrees(np.angle(H / model)))
    assert np.quantile(mag, 0.95) < 0.03, (np.quantile(mag, 0.95), mag.max())
    assert mag.max() < 0.15, (np.quantile(mag, 0.95), mag.max())
    assert np.quantile(ph, 0.95) < 2.0, (np.quantile(ph, 0.95), ph.max())
    assert ph.max() < 6.0, (np.quantile(ph, 0.95), ph.max())


def _welch_frf(u: np.ndarray, y: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nper = 2**14
    f, Puu = scipy.signal.welch(u, fs=fs, nperseg=nper)
    _, Puy = scipy.signal.csd(u, y, fs=fs, nperseg=nper)
    _, coh = scipy.signal.coherence(u, y, fs=fs, nperseg=nper)
    return f, Puy / Puu, coh


def test_chirp_responses_match_the_model_frfs() -> None:
    fs = 10_000.0
    t = np.arange(0, 40.0, 1 / fs)
    # open-loop torsional test: omega3/T6 (Fig. 16)
    gears = GearPair(3, 4)
    ch = LogChirp(0.5, 250.0, 40.0, mean=open_loop_balance_T6(TABLE1, gears, 20.0, 100.0), amplitude=5.0)
    sim = simulate_test(TABLE1, gears, t, np.full(t.size, 100.0), T6=ch(t))
    f, H, coh = _welch_frf(sim.T6, sim.omega[:, 2], fs)
    band = (f > 2.0) & (f < 200.0) & (coh > 0.99)
    assert band.sum() > 250
    _assert_frf_match(H[band], open_loop_frf(TABLE1, gears, f[band])["w3_T6"] * zoh_factor(f[band], fs))
    # reference-tracking chirp: G6_RST (Fig. 25)
    ch = LogChirp(0.2, 100.0, 40.0, mean=20.0, amplitude=2.0)
    sim = simulate_test(TABLE1, GearPair(5, 5), t, np.full(t.size, 100.0), omega_ref=ch(t), gains=TABLE3)
    f, H, coh = _welch_frf(sim.omega_ref, sim.omega[:, 5], fs)
    band = (f > 1.0) & (f < 80.0) & (coh > 0.99)
    assert band.sum() > 100
    model = closed_loop_frf(TABLE1, GearPair(5, 5), TABLE3, f[band], "rst")["G6_RST"]
    _assert_frf_match(H[band], model * zoh_factor(f[band], fs))
