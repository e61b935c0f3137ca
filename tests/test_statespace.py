"""The matrices against the equations of motion, Eq. (1), and the PID closed loop, Eq. (6-7)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model.params import TABLE1, BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import closed_loop, mck, open_loop
from tests.strategies import bench_params, gain_sets, gear_pairs


def eq1_accelerations(p: BenchParameters, gears: GearPair, q: np.ndarray, qd: np.ndarray,
                      T1: float, T6: float) -> np.ndarray:
    """The six printed equations of motion (Eq. 1) solved for the accelerations, term by term."""
    sv = stage_values(p, gears)
    t1, t2, kgb1 = sv.tau1, sv.tau2, sv.k_GB1
    th1, th2, th3, th4, th5, th6 = q
    w1, w2, w3, w4, w5, w6 = qd
    a1 = (T1 - p.c_DMF * (w1 - w2) - p.c1 * w1 - p.k_DMF * (th1 - th2)) / p.I1
    a2 = (-(p.c2 + p.c_GB1 / t1**2) * w2 + p.c_DMF * (w1 - w2) + kgb1 / t1 * (th3 - th2 / t1)
          + p.k_DMF * (th1 - th2)) / p.I2
    a3 = (-p.c3 * w3 - p.c_SA1 * (w3 - w4) - kgb1 * (th3 - th2 / t1) - p.k_SA1 * (th3 - th4)) / p.I3
    a4 = (-p.c4 * w4 - p.c_SA1 * (w4 - w3) - p.c_SA2 * (w4 - w5) - p.k_SA1 * (th4 - th3)
          - p.k_SA2 * (th4 - th5)) / p.I4
    a5 = (-p.c5 * w5 - p.c_SA2 * (w5 - w4) - p.k_GB2 * (th5 - th6 / t2) - p.k_SA2 * (th5 - th4)) / p.I5
    a6 = (T6 - (p.c6 + p.c_GB2 / t2**2) * w6 + p.k_GB2 / t2 * (th5 - th6 / t2)) / p.I6
    return np.array([a1, a2, a3, a4, a5, a6])


@settings(deadline=None, max_examples=60)
@given(p=bench_params(), gears=gear_pairs, seed=st.integers(0, 2**32 - 1))
def test_open_loop_matches_eq1(p: BenchParameters, gears: GearPair, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=12)
    u = rng.normal(size=2) * 50
    ss = open_loop(p, gears)
    xdot = ss.A @ x + ss.B @ u
    np.testing.assert_allclose(xdot[:6], x[6:], rtol=0, atol=0)
    expected = eq1_accelerations(p, gears, x[:6], x[6:], u[0], u[1])
    np.testing.assert_allclose(xdot[6:], expected, rtol=1e-11, atol=1e-11 * np.abs(expected).max())


@settings(deadline=None, max_examples=60)
@given(p=bench_params(), gears=gear_pairs, g=gain_sets, seed=st.integers(0, 2**32 - 1))
def test_closed_loop_matches_eq1_and_pid(p: BenchParameters, gears: GearPair, g: Gains, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=14)
    u = rng.normal(size=4) * [50, 1, 10, 100]
    ss = closed_loop(p, gears, g)
    xdot = ss.A @ x + ss.B @ u
    q, qd, a6F, arF = x[:6], x[6:12], x[12], x[13]
    T1, th_ref, w_ref, a_ref = u
    T6 = g.kp * (w_ref - qd[5]) + g.ki * (th_ref - q[5]) + g.kd * (arF - a6F)     # Eq. (6)
    acc = eq1_accelerations(p, gears, q, qd, T1, T6)
    expected = np.concatenate([qd, acc, [(acc[5] - a6F) / g.tf, (a_ref - arF) / g.tf]])  # Eq. (7)
    np.testing.assert_allclose(xdot, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


@settings(deadline=None, max_examples=40)
@given(p=bench_params(), gears=gear_pairs)
def test_mck_symmetric_and_rigid_body_mode(p: BenchParameters, gears: GearPair) -> None:
    m = mck(p, gears)
    for X in (m.M, m.C, m.K):
        np.testing.assert_array_equal(X, X.T)
    assert np.all(np.linalg.eigvalsh(m.K) > -1e-9 * np.abs(m.K).max())
    # rigid rotation through the gears: theta2 = tau1 theta3, theta6 = tau2 theta5
    rigid = np.array([m.tau1, m.tau1, 1.0, 1.0, 1.0, m.tau2])
    np.testing.assert_allclose(m.K @ rigid, 0.0, atol=1e-9 * np.abs(m.K).max())
    assert np.linalg.matrix_rank(m.K, tol=1e-9 * np.abs(m.K).max()) == 5


def test_errata_entries() -> None:
    """The corrected entries of model-notes.md, for Table 1 at 5:5."""
    m = mck(TABLE1, GearPair(5, 5))
    t1, t2 = m.tau1, m.tau2
    assert m.K[1, 1] == pytest.approx(TABLE1.k_DMF + TABLE1.k_GB1[4] / t1**2, rel=1e-14)   # not k_GB1/tau1
    assert m.K[4, 4] == pytest.approx(TABLE1.k_SA2 + TABLE1.k_GB2, rel=1e-14)          # no -k_GB2/tau2
    assert m.K[5, 5] == pytest.approx(TABLE1.k_GB2 / t2**2, rel=1e-14)                 # not k_GB2/tau2
    assert m.C[1, 1] == pytest.approx(TABLE1.c_DMF + TABLE1.c2 + TABLE1.c_GB1 / t1**2, rel=1e-14)
    assert m.C[5, 5] == pytest.approx(TABLE1.c6 + TABLE1.c_GB2 / t2**2, rel=1e-14)
    ss = open_loop(TABLE1, GearPair(5, 5))
    assert ss.B[6, 0] == 1 / TABLE1.I1 > 0
    assert ss.B[11, 1] == 1 / TABLE1.I6 > 0
