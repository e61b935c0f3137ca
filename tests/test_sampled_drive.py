"""A sampled speed loop (``sample_time_s``, issue 36) against an independent simulation.

The simulation here shares no code with :mod:`pipeline.model.sampled` or :func:`pipeline.model.frf.sampled_terms`:
the bench (with the torque lag) is discretised by scipy's ``cont2discrete`` at T/N, and the drive is written
out as the difference equations of docs/model.md, run sample by sample with its command applied
``delay_s`` later and held over T.  Its response to a sinusoidal reference, once settled, gives the
sampled loop's FRF; its step response the Fig. 24 numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from pipeline.model.drive import Drive
from pipeline.model.frf import closed_loop_frf, make_plant, pulse_form, sampled_terms
from pipeline.model.params import TABLE1, TABLE3, Gains, GearPair
from pipeline.model.requirements import requirement_metrics
from pipeline.model.statespace import open_loop
from pipeline.model.timeresp import StepScenario, step_response

GEARS = GearPair(5, 5)


def _simulate(drive: Drive, gains: Gains, n_sub: int, t_end: float, w_ref, T1=None):  # type: ignore[no-untyped-def]
    """omega6 and theta6 at every T/n_sub, the drive's difference equations run at every T (test-only loop)."""
    T = drive.sample_time_s
    h = T / n_sub
    ol = open_loop(TABLE1, GEARS)
    n = 12
    A = np.zeros((13, 13))
    A[:n, :n], A[:n, n], A[n, n] = ol.A, ol.B[:, 1], -1.0 / drive.torque_lag_s
    B = np.zeros((13, 2))
    B[n, 0], B[:n, 1] = 1.0 / drive.torque_lag_s, ol.B[:, 0]      # inputs: the command, T1
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(13), np.zeros((13, 2))), h, method="zoh")
    lag_subs = round(drive.delay_s / h)
    assert abs(lag_subs * h - drive.delay_s) < 1e-12
    steps = round(t_end / h)
    x = np.zeros(13)
    am = math.exp(-T / drive.speed_filter_s) if drive.speed_filter_s else 0.0
    th_m = w_m = d_m = w_r_prev = d_r = 0.0
    commands = [0.0]                       # c_k, k = 0, 1, ...
    out = np.empty((steps, 2))
    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    for m in range(steps):
        t = m * h
        if m % n_sub == 0:                 # the drive's sample instant
            k = m // n_sub
            th_m = am * th_m + (1 - am) * x[5]
            w_m_new = am * w_m + (1 - am) * x[11]
            d_m = (tf * d_m + kd * (w_m_new - w_m)) / (T + tf)
            w_m = w_m_new
            wr, thr = w_ref(t)
            d_r = (tf * d_r + kd * (wr - w_r_prev)) / (T + tf)
            w_r_prev = wr
            c = ki * (thr - th_m) + kp * (wr - w_m) + d_r - d_m
            commands.append(c) if k else commands.__setitem__(0, c)
        applied_at = (m - lag_subs) // n_sub                 # the command held over this sub-step
        u = commands[applied_at] if 0 <= applied_at < len(commands) else 0.0
        out[m] = x[5], x[11]
        x = Ad @ x + Bd @ np.array([u, T1(t) if T1 else 0.0])
    return np.arange(steps) * h, out


def _phasor(t: np.ndarray, y: np.ndarray, w: float) -> complex:
    a, b = np.linalg.lstsq(np.column_stack([np.cos(w * t), np.sin(w * t)]), y, rcond=None)[0]
    return complex(a, -b)


DRIVES = [Drive(torque_lag_s=0.002, sample_time_s=0.001, delay_s=0.001, speed_filter_s=0.0005),
          Drive(torque_lag_s=0.002, sample_time_s=0.001, delay_s=0.0005)]


@pytest.mark.parametrize("drive", DRIVES, ids=lambda d: d.describe())
def test_the_sampled_loops_frf_equals_a_simulation_of_the_difference_equations(drive: Drive) -> None:
    """At the drive's sample instants (what its own speed log shows) to 1e-6; between them, the fundamental
    of the continuous speed (closed_loop_frf's G6_RST) to the aliases the simulation's grid folds in."""
    n_sub = round(drive.sample_time_s / math.gcd(round(drive.delay_s * 1e7), round(drive.sample_time_s * 1e7)) * 1e7)
    n_sub = max(n_sub, 8)
    for f in (4.0, 25.0):
        w = 2 * np.pi * f

        def ref(t: float, w: float = w) -> tuple[float, float]:
            return math.sin(w * t), (1 - math.cos(w * t)) / w

        t, y = _simulate(drive, TABLE3, n_sub, 16.0, ref)
        settled = t >= 12.0
        inst = settled & (np.arange(t.size) % n_sub == 0)
        sampled = _phasor(t[inst], y[inst, 1], w) / complex(0, -1)        # sin = Im: the phasor of -j
        pd = pulse_form(TABLE1, GEARS, drive)(np.array([w]))
        _, Cref, L = sampled_terms(TABLE3, np.array([w]), drive, pd)
        hold = np.exp(-1j * w * drive.delay_s) * (1 - np.exp(-1j * w * drive.sample_time_s)) / (
            1j * w * drive.sample_time_s) / (1 + 1j * w * drive.torque_lag_s)
        expect = (pd[1] * Cref / hold / (1 + L))[0]
        assert abs(sampled / expect - 1) < 1e-6, (f, sampled, expect)
        fundamental = _phasor(t[settled], y[settled, 1], w) / complex(0, -1)
        G6 = closed_loop_frf(TABLE1, GEARS, TABLE3, np.array([f]), "rst", drive)["G6_RST"][0]
        assert abs(fundamental / G6 - 1) < 2e-4, (f, fundamental, G6)
        # T1 held over the simulation's sub-steps h: its fundamental is the sinusoid's times the hold's
        h = drive.sample_time_s / n_sub
        t, y = _simulate(drive, TABLE3, n_sub, 16.0, lambda t: (0.0, 0.0), T1=lambda t, w=w: math.sin(w * t))
        held = (1 - np.exp(-1j * w * h)) / (1j * w * h)
        dr = _phasor(t[settled], y[settled, 1], w) / complex(0, -1) / held
        G6_DR = closed_loop_frf(TABLE1, GEARS, TABLE3, np.array([f]), "dr", drive)["G6_DR"][0]
        assert abs(dr / G6_DR - 1) < 2e-4, (f, dr, G6_DR)


def test_the_sampled_step_response_equals_the_simulation_and_tends_to_the_continuous_loop() -> None:
    drive = DRIVES[1]
    gains = Gains(7.5, TABLE3.ki, TABLE3.kd, TABLE3.tf)
    sc = StepScenario(delay=1.0, after=1.0, fs=2000.0)
    r = step_response(TABLE1, GEARS, gains, drive, sc)
    n_sub = 2                                            # 1 kHz loop seen at 2 kHz

    def ref(t: float) -> tuple[float, float]:
        return sc.step, sc.step * t

    t, y = _simulate(drive, gains, n_sub, r.t[-1] + 1e-9 + 0.5e-3, ref,
                     T1=lambda t: sc.torque_step if t >= sc.delay - 1e-12 else 0.0)
    np.testing.assert_allclose(r.t, t[:r.t.size], atol=1e-12)
    np.testing.assert_allclose(r.omega6, y[:r.t.size, 1], atol=1e-8 * sc.step)
    # a fast loop is the continuous one
    fast = step_response(TABLE1, GEARS, gains, Drive(torque_lag_s=0.002, sample_time_s=2e-5), sc)
    cont = step_response(TABLE1, GEARS, gains, Drive(torque_lag_s=0.002), sc)
    np.testing.assert_allclose(fast.omega6[::25][:cont.t.size // 1], cont.omega6[:fast.omega6[::25].size],
                               atol=2e-3 * sc.step)


def test_a_sampled_loop_in_the_requirements_and_its_cost_at_5_5() -> None:
    """The requirement metrics through a 1 kHz loop: the fundamental's curves (closed_loop_frf) at their
    peaks; 1 kHz with a 1 ms delay moves G4_RST's peak past its 1.5 (1.406 continuous)."""
    g = np.array([[TABLE3.kp, TABLE3.ki, TABLE3.kd, TABLE3.tf]])
    for drive in (Drive(torque_lag_s=0.002, sample_time_s=0.001),
                  Drive(torque_lag_s=0.002, sample_time_s=0.001, delay_s=0.001)):
        m = requirement_metrics(make_plant(TABLE1, GEARS, drive), g)
        f = np.linspace(57.0, 60.0, 30001)                  # about the 58 Hz mode, where G4_RST peaks
        G4 = np.abs(closed_loop_frf(TABLE1, GEARS, TABLE3, f, "rst", drive)["G4_RST"])
        assert m["G4_RST_peak"][0] == pytest.approx(G4.max(), rel=1e-6)
    assert m["G4_RST_peak"][0] > 1.5
    cont = requirement_metrics(make_plant(TABLE1, GEARS, Drive(torque_lag_s=0.002)), g)["G4_RST_peak"][0]
    assert cont == pytest.approx(1.406, abs=1e-3)


def test_a_test_simulated_through_a_sampled_drive_equals_the_difference_equations() -> None:
    """simulate_test (what synth, the fit's estimator correction and tune's time check run) through a 1 kHz
    loop with a fractional delay, on a 4 kHz record: a reference step and a T1 sweep from rest."""
    from pipeline.signals.benchtest import simulate_test

    drive = DRIVES[1]
    fs = 4000.0
    t = np.arange(round(1.5 * fs)) / fs
    w_ref = np.where(t >= 0.1, 5.0, 0.0)
    T1 = 10.0 * np.sin(2 * np.pi * (2.0 + 10.0 * t) * t)
    sim = simulate_test(TABLE1, GEARS, t, T1, omega_ref=w_ref, gains=TABLE3, drive=drive)

    def ref(tt: float) -> tuple[float, float]:
        k = round(tt * fs)
        return float(w_ref[k]), float(np.concatenate([[0.0], np.cumsum(0.5 * (w_ref[1:] + w_ref[:-1]) / fs)])[k])

    _, y = _simulate(drive, TABLE3, 4, t.size / fs, ref, T1=lambda tt: float(T1[round(tt * fs)]))
    np.testing.assert_allclose(sim.omega[:, 5], y[:t.size, 1], atol=1e-9 * 5.0)
    np.testing.assert_allclose(sim.theta[:, 5], y[:t.size, 0], atol=1e-9)
    with pytest.raises(Exception, match="sample interval"):
        simulate_test(TABLE1, GEARS, np.arange(100) / 3500.0, np.zeros(100), omega_ref=np.zeros(100),
                      gains=TABLE3, drive=drive)


def test_a_sampled_drive_reads_its_reference_at_its_instants_so_the_records_hold_is_not_the_benchs() -> None:
    from pipeline.model.frf import zoh_factor
    from pipeline.signals.chain import MeasurementChain

    chain = MeasurementChain(hold_hz=10_000.0, commands=frozenset({"w_ref"}))
    f = np.array([10.0, 80.0])
    np.testing.assert_allclose(chain.through(Drive(torque_lag_s=0.002)).response(f, "w_ref", "w6"),
                               zoh_factor(f, 10_000.0))
    np.testing.assert_allclose(chain.through(DRIVES[1]).response(f, "w_ref", "w6"), 1.0)
    np.testing.assert_allclose(chain.through(DRIVES[1]).response(f, "T1", "w6"), chain.response(f, "T1", "w6"))


def test_every_closed_loop_output_through_a_sampled_drive_and_the_plan() -> None:
    """Any speed's FRF through the sampled loop (model_response's general path) agrees with the named
    curves where they overlap; the plan predicts a closed-loop chirp through the sampled drive."""
    from pipeline.identify.plan import Candidate, predict
    from pipeline.model.params import stage_values
    from pipeline.model.responses import model_response, mt_torque_response

    drive = DRIVES[1]
    f = np.geomspace(1.0, 80.0, 40)
    rst = closed_loop_frf(TABLE1, GEARS, TABLE3, f, "rst", drive)
    dr = closed_loop_frf(TABLE1, GEARS, TABLE3, f, "dr", drive)
    tau2 = stage_values(TABLE1, GEARS).tau2
    w4, w1 = model_response(TABLE1, "closed", "w_ref", ("w4", "w1"), GEARS, TABLE3, f, drive)
    np.testing.assert_allclose(w4 * tau2, rst["G4_RST"], rtol=1e-9)
    g4 = model_response(TABLE1, "closed", "T1", ("w4", "w3"), GEARS, TABLE3, f, drive)[0]
    np.testing.assert_allclose(g4, dr["G4_DR"], rtol=1e-9)
    assert np.all(np.isfinite(w1))
    mt = mt_torque_response(TABLE1, "closed", "w_ref", GEARS, TABLE3, f, drive)
    w5, w6 = model_response(TABLE1, "closed", "w_ref", ("w5", "w6"), GEARS, TABLE3, f, drive)
    np.testing.assert_allclose(mt, TABLE1.k_GB2 * (w5 - w6 / tau2) / (2j * np.pi * f), rtol=1e-8)
    p = predict(TABLE1, Candidate("rst_chirp", GEARS, 20.0, drive=drive))
    np.testing.assert_allclose(p.data[0].H, closed_loop_frf(TABLE1, GEARS, TABLE3, p.data[0].freq, "rst",
                                                            drive)["G6_RST"], rtol=1e-9)
