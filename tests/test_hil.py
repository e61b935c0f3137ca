"""The HiL engine and vehicle models, alone and in the loop with the bench: physics checks that can fail.

The closed forms are independent of the time stepping: the acceleration of a rigid driveline under the engine
torque, the road load and the documented loss law; the coast-down under the engine's drag; the road-load ODE
integrated by scipy with the logged wheel torque.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.errors import BenchcalError, ParameterError
from pipeline.hil.compare import compare_gains, oscillation, shaft_torques
from pipeline.hil.models import RPM, Engine, EngineParams, Vehicle, VehicleParams, road_load
from pipeline.hil.plant import (
    NO_LOSSES,
    LossParams,
    ground_damping,
    large_signal_open_loop,
    rigid_modes,
    torque_columns,
    vibration_mck,
)
from pipeline.hil.simulate import MANEUVER_NAMES, HilResult, Maneuver, Phase, maneuvers, simulate_hil
from pipeline.io.hilpresets import load_engine, load_losses, load_vehicle
from pipeline.model.drive import Drive
from pipeline.model.params import TABLE1, TABLE3, Gains, GearPair, stage_values
from pipeline.model.statespace import close_speed_loop, closed_loop_columns, mck

GEARS = GearPair(2, 2)
VEH = VehicleParams()
ENGINES = {"gasoline": load_engine("gasoline"), "diesel": load_engine("diesel")}


def _run(engine: str, gear: int, name: str, **kw: object) -> HilResult:
    eng = ENGINES[engine]
    return simulate_hil(TABLE1, GearPair(gear, gear), TABLE3, VEH, eng, maneuvers(eng)[name], **kw)  # type: ignore[arg-type]


# ---- presets ---------------------------------------------------------------------------------------------
def test_the_shipped_presets_are_the_documented_defaults_and_files_override_them(tmp_path) -> None:
    assert load_engine("gasoline") == EngineParams()
    assert load_vehicle("midsize") == VehicleParams()
    assert load_losses("wet-dct") == LossParams()
    assert load_losses("none") == NO_LOSSES
    diesel = load_engine("diesel")
    assert (diesel.kind, diesel.idle_rpm, diesel.redline_rpm) == ("diesel", 750.0, 4600.0)
    assert max(t for _, t in diesel.torque_max) == 350.0
    mine = tmp_path / "mine.toml"
    mine.write_text('preset = "diesel"\nidle_rpm = 700.0\n')
    e = load_engine(mine)
    assert (e.idle_rpm, e.redline_rpm, e.kind) == (700.0, 4600.0, "diesel")
    car = tmp_path / "car.toml"
    car.write_text("mass = 1800.0\n")
    assert load_vehicle(car).mass == 1800.0
    assert load_vehicle(car).wheel_radius == VEH.wheel_radius
    bad = tmp_path / "bad.toml"
    bad.write_text("idle_rmp = 700.0\n")
    with pytest.raises(BenchcalError, match=r"bad\.toml.*idle_rmp"):
        load_engine(bad)
    with pytest.raises(BenchcalError, match="--vehicle: expected midsize or a TOML file"):
        load_vehicle("lorry")
    with pytest.raises(ParameterError, match="stall_rpm < firing_rpm"):
        EngineParams(stall_rpm=500.0)


# ---- the engine and vehicle models alone -------------------------------------------------------------------
def test_turbo_lag_delays_the_torque_rise_by_its_time_constant() -> None:
    for p in ENGINES.values():
        dt = 1e-3
        e = Engine(p, dt)
        w = 2500 * RPM
        T = np.array([e.step(0.1 if k < 1000 else 1.0, w, True) for k in range(4000)])
        tmin, tmax = p.drag(w), p.map_max(w)
        span = tmax - tmin
        k0 = 1000 + round(p.combustion_delay / dt)            # the step, after the combustion delay
        assert T[k0 - 1] == pytest.approx(tmin + 0.1 * span)
        b0 = 0.1                                              # the boost it had
        at_tau = T[k0 + round(p.turbo_lag / dt)]
        expected = tmin + ((1 - p.turbo_fraction) + p.turbo_fraction * (1 - (1 - b0) * np.exp(-1))) * span
        assert at_tau == pytest.approx(expected, rel=0.01)
        assert T[-1] == pytest.approx(tmax, rel=0.01)


def test_fuel_cut_off_redline_starter_stall_and_drag_through_standstill() -> None:
    p = EngineParams()
    e = Engine(p, 1e-3)
    for _ in range(50):
        T = e.step(0.0, 3000 * RPM, True)
    assert T == pytest.approx(p.map_min(3000 * RPM))
    assert T < 0
    for _ in range(50):
        T = e.step(1.0, (p.redline_rpm + 50) * RPM, True)
    assert T == pytest.approx(p.map_min((p.redline_rpm + 50) * RPM))
    cold = Engine(p, 1e-3, running=False)
    assert cold.step(0.0, 100 * RPM, True) == 0.0              # the delay line still empty
    for _ in range(30):
        T = cold.step(0.0, 100 * RPM, True)
    assert T == pytest.approx(p.drag(100 * RPM) + p.starter_torque)
    # the drag opposes the rotation and vanishes at standstill (a stopped engine is not driven backwards)
    assert p.drag(0.0) == 0.0
    assert p.drag(-50 * RPM) > 0 > p.drag(50 * RPM)
    # running below the stall speed, it stalls and does not crank again until the key has been off
    warm = Engine(p, 1e-3)
    for _ in range(30):
        warm.step(0.0, (p.stall_rpm - 10) * RPM, True)
    assert warm.stalled
    assert not warm.running
    for _ in range(30):
        T = warm.step(0.0, (p.stall_rpm - 10) * RPM, True)
    assert T == pytest.approx(p.drag((p.stall_rpm - 10) * RPM))
    with pytest.raises(ParameterError, match="kind"):
        EngineParams(kind="steam")


def test_vehicle_road_load_and_integration() -> None:
    p = VehicleParams()
    assert road_load(0.0, p) == pytest.approx(0.0)
    v = 30.0
    assert road_load(v, p) == pytest.approx(0.5 * 1.2 * 0.3 * 2.2 * v * v + 0.012 * 1500 * 9.81, rel=1e-3)
    uphill = VehicleParams(slope=0.05)
    assert road_load(v, uphill) - road_load(v, p) == pytest.approx(1500 * 9.81 * np.sin(0.05), rel=1e-2)
    veh = Vehicle(p, 10.0)
    veh.step(0.0, 0.01)
    assert veh.v == pytest.approx(10.0 - 0.01 * road_load(10.0, p) / p.equivalent_mass)
    with pytest.raises(ParameterError, match="mass"):
        VehicleParams(mass=0.0)


# ---- the vibration damping and the losses ------------------------------------------------------------------
def test_vibration_damping_vanishes_on_rigid_motion_and_keeps_the_dampers_between_bodies() -> None:
    for gears in (GearPair(2, 2), GearPair(5, 1)):
        for engaged in (True, False):
            m = vibration_mck(TABLE1, gears, dct_engaged=engaged)
            phi = rigid_modes(m)
            assert phi.shape[1] == (1 if engaged else 2)
            np.testing.assert_allclose(m.C, m.C.T, atol=1e-12)               # a Rayleigh dissipation function
            assert np.linalg.eigvalsh(m.C).min() > -1e-9                     # that dissipates
            np.testing.assert_allclose(m.C @ phi, 0.0, atol=1e-9)            # no drag on any rigid motion
        sv = stage_values(TABLE1, gears)
        rigid = np.array([sv.tau1, sv.tau1, 1, 1, 1, sv.tau2])
        small = mck(TABLE1, gears)
        # the small-signal model reads the same damping as drag: c^T r w at steady speed
        assert rigid @ small.C @ rigid > 0.5 * ground_damping(TABLE1, gears)[1] * sv.tau1**2
        # between the bodies nothing changes: the relative motion of the DMF's two masses is damped by c_DMF
        a = np.array([1.0, -1.0, 0, 0, 0, 0])
        assert a @ vibration_mck(TABLE1, gears).C @ a >= TABLE1.c_DMF


def test_loss_law_is_drag_and_efficiency_against_the_rotation() -> None:
    p = LossParams()
    w = 2000 * RPM
    assert p.loss(w, 0.0, dct=True) == pytest.approx(-(2.0 + 0.01 * w), rel=1e-6)
    assert p.loss(w, 100.0, dct=True) - p.loss(w, 0.0, dct=True) == pytest.approx(-(1 / 0.96 - 1) * 100.0, rel=1e-6)
    assert p.loss(-w, 100.0, dct=False) > 0                                   # against the rotation
    assert p.loss(0.0, 100.0, dct=True) == 0.0
    with pytest.raises(ParameterError, match="dct_efficiency"):
        LossParams(dct_efficiency=1.2)


# ---- manoeuvres ------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("engine", list(ENGINES))
def test_every_maneuver_starts_in_equilibrium(engine: str) -> None:
    eng = ENGINES[engine]
    for gear in (2, 5):
        for name, man in maneuvers(eng).items():
            first = min(ph.t for ph in man.phases[1:])
            r = simulate_hil(TABLE1, GearPair(gear, gear), TABLE3, VEH, eng, man)
            before = r.t < first
            w = r.omega[before]
            # the state's derivatives at t = 0 are ~0: nothing moves before the first phase change
            drift = np.max(np.abs(w - w[0]))
            assert drift < 2e-3 * max(1.0, float(np.abs(w[0]).max())), (engine, gear, name, drift)
            assert np.ptp(r.v[before]) < 1e-4 * first, (engine, gear, name)
            assert np.ptp(r.T1[before]) < 1e-3 * abs(r.T1[0]) + 1e-9, (engine, gear, name)
            if not man.neutral:                 # the wheel torque holds the road load at the start speed
                assert r.wheel_torque[0] == pytest.approx(float(road_load(r.v[0], VEH)) * VEH.wheel_radius, rel=1e-6)


def _rigid_acceleration(r: HilResult, sl: np.ndarray, gears: GearPair, losses: LossParams) -> np.ndarray:
    """The closed form: a rigid driveline under the engine torque, the DCT's loss law and the road load [m/s^2].

    At the DCT input the mesh torque is eta (T1 - spin - (I1 + I2) tau1 a/r) in drive and
    (T1 - spin - ...)/(2 - 1/eta) in coast; at the wheel it is tau1 times that, less (I3 + I4 + I5) a/r, and it
    drives m_eq a = T_wheel/r - F_road.
    """
    p, sv, rw = TABLE1, stage_values(TABLE1, gears), VEH.wheel_radius
    we, T1 = r.omega[sl, 1], r.T1[sl]
    spin = losses.dct_drag + losses.dct_drag_per_speed * we
    eta = np.where(T1 - spin > 0, losses.dct_efficiency, 1 / (2 - 1 / losses.dct_efficiency))
    F = road_load(r.v[sl], VEH)
    J = (eta * sv.tau1**2 * (p.I1 + p.I2) + p.I3 + p.I4 + p.I5) / rw**2
    return np.asarray((sv.tau1 * eta * (T1 - spin) / rw - F) / (VEH.equivalent_mass + J))


def test_full_load_acceleration_in_second_gear_matches_the_closed_form() -> None:
    r = _run("gasoline", 2, "run-up")
    sl = (r.t >= 3.0) & (r.t < 4.0)                          # transients settled, below the limiter
    a_sim = np.polyfit(r.t[sl], r.v[sl], 1)[0]
    a = _rigid_acceleration(r, sl, GEARS, LossParams()).mean()
    assert a_sim == pytest.approx(a, rel=0.02)
    assert 2.5 < a_sim < 5.0                                 # a mid-size car in 2nd at full load, m/s^2
    # without the losses it would be quicker, by about the efficiency
    bare = _run("gasoline", 2, "run-up", losses=NO_LOSSES)     # (it reaches the limiter, and ends, sooner)
    at = (bare.t >= 3.0) & (bare.t < 4.0)
    assert np.polyfit(bare.t[at], bare.v[at], 1)[0] > 1.02 * a_sim


@pytest.mark.parametrize("gear", [2, 5])
def test_coast_down_decelerates_by_road_load_and_engine_drag(gear: int) -> None:
    r = _run("gasoline", gear, "coast-down")
    off = r.t > 1.2
    assert np.all(np.diff(r.v[off]) < 0)                      # it slows all the time
    assert np.all(r.T1[r.t > 1.1] < 0)                        # fuel cut off: the engine brakes
    sl = (r.t >= 4.0) & (r.t < 8.0)
    a_sim = np.polyfit(r.t[sl], r.v[sl], 1)[0]
    assert a_sim == pytest.approx(_rigid_acceleration(r, sl, GearPair(gear, gear), LossParams()).mean(), rel=0.01)
    # an independent integration of m dv/dt = T_wheel/r - F(v) with the logged wheel torque
    sol = solve_ivp(lambda t, v: (np.interp(t, r.t, r.wheel_torque) / VEH.wheel_radius
                                  - road_load(v, VEH)) / VEH.equivalent_mass,
                    (0.0, r.t[-1]), [r.v[0]], t_eval=r.t[::100], rtol=1e-8, max_step=1e-3)
    np.testing.assert_allclose(r.v[::100], sol.y[0], rtol=2e-3)


def test_tip_out_brakes_with_negative_torque_then_the_governor_holds_idle() -> None:
    for engine, eng in ENGINES.items():
        r = _run(engine, 2, "tip-out")
        rpm = r.omega[:, 0] / RPM
        cut = (r.t > 2.7) & (rpm > eng.idle_rpm + 150)
        assert cut.sum() > 3000, engine
        assert np.all(r.T1[cut] < 0), engine                          # engine braking while above idle
        tail = r.t > r.t[-1] - 3.0
        assert np.all(np.abs(rpm[tail] - eng.idle_rpm) < 0.05 * eng.idle_rpm), (engine, rpm[tail].min())
        assert rpm.min() > eng.stall_rpm


def test_redline_limiter_caps_the_speed_and_engine_start_and_stop() -> None:
    for engine, eng in ENGINES.items():
        run = _run(engine, 2, "run-up")
        rpm = run.omega[:, 0] / RPM
        assert rpm.max() > eng.redline_rpm - eng.redline_band_rpm   # it gets there
        assert rpm.max() < eng.redline_rpm + 250.0                # and is held there (the DMF swings the engine)
        tail = rpm[run.t > run.t[-1] - 2.0]
        assert np.all(tail > eng.redline_rpm - 3 * eng.redline_band_rpm)
        start = _run(engine, 2, "engine-start")
        rpm = start.omega[:, 0] / RPM
        assert np.all(rpm[start.t < 0.5] == 0.0)                   # nothing before the key
        assert start.running[-1]
        assert np.all(np.abs(rpm[-1000:] - eng.idle_rpm) < 0.02 * eng.idle_rpm)
        assert np.all(start.v == 0.0)                              # in neutral the car stands
        stop = _run(engine, 2, "engine-stop")
        rpm = stop.omega[:, 0] / RPM
        assert not stop.running[-1]
        assert abs(rpm[-1]) < 5.0
        assert rpm.min() > -1.0


@pytest.mark.slow
def test_seven_maneuvers_gasoline_and_diesel_in_second_and_fifth_are_plausible() -> None:
    for engine, eng in ENGINES.items():
        for gear in (2, 5):
            for name in MANEUVER_NAMES:
                man = maneuvers(eng)[name]
                r = _run(engine, gear, name)
                rpm = r.omega[:, 0] / RPM
                where = (engine, gear, name)
                assert np.all(np.isfinite(r.omega)), where
                assert rpm.max() < eng.redline_rpm + 250.0, where
                assert rpm.min() > -1.0, where
                assert np.all(rpm[r.running] > eng.stall_rpm), where      # never stalls in a default manoeuvre
                assert r.running.any(), where
                assert r.running[0] == man.engine_running, where
                drag = min(t for _, t in eng.torque_min)
                peak = max(t for _, t in eng.torque_max)
                assert np.all(r.T1 >= drag - 1e-9), where
                assert np.all(r.T1 <= peak + eng.starter_torque + 1e-9), where
                assert np.all(r.v >= 0), where
                assert r.v.max() < 70.0, where
                end = man.phases[-1].t + man.phases[-1].ramp
                after = (r.t > end + 0.5) & (np.arange(r.t.size) % 100 == 0)    # every 0.1 s
                dv = np.diff(r.v[after])
                if name in ("tip-in", "run-up", "start-up"):
                    limiter = rpm[after][1:] > eng.redline_rpm - 3 * eng.redline_band_rpm
                    assert np.all((dv > 0) | limiter), where                # accelerates until the limiter
                if name == "coast-down":
                    assert np.all(dv < 0), where
                if man.neutral:
                    assert np.all(r.v == 0.0), where
                    assert np.all(r.wheel_torque == 0.0), where


def test_backlash_shows_in_tip_out() -> None:
    lin = _run("gasoline", 2, "tip-out")
    bl = _run("gasoline", 2, "tip-out", backlash=0.01)
    assert lin.wheel_torque.min() < 0 < lin.wheel_torque.max()  # the tip-out reverses the MT torque
    assert (bl.contact == 0).any()
    assert np.all(bl.wheel_torque[bl.contact == 0] == 0.0)


def test_a_start_the_engine_cannot_hold_is_a_clear_error() -> None:
    eng = ENGINES["gasoline"]
    fast = Maneuver("fast", 1.0, 6000.0, (Phase(0.0, "cruise"),))   # 6000 rpm in 2nd needs more than full load?
    slow = Maneuver("crawl", 1.0, 900.0, (Phase(0.0, "idle", 0.0),))  # the governor holds idle, not 900 rpm
    with pytest.raises(ParameterError, match="idle governor holds 800 rpm"):
        simulate_hil(TABLE1, GearPair(1, 1), TABLE3, VEH, eng, slow)
    r = simulate_hil(TABLE1, GearPair(1, 1), TABLE3, VEH, eng, fast)   # 6000 rpm in 1st is a slow cruise
    assert r.pedal[0] < 0.5
    with pytest.raises(ParameterError, match="first phase must start at t = 0"):
        Maneuver("late", 1.0, 1500.0, (Phase(1.0, "cruise"),))


# ---- the gains judged in the manoeuvres --------------------------------------------------------------------
def test_oscillation_metrics_of_a_damped_sinusoid_after_a_step() -> None:
    t = np.arange(0.0, 5.0, 1e-3)
    f, z = 3.0, 0.05
    wd = 2 * math.pi * f
    decay = np.exp(-z * wd / math.sqrt(1 - z * z) * (t - 1.0))
    y = np.where(t < 1.0, 0.0, 100.0 * (1.0 - decay * np.cos(wd * (t - 1))))
    osc = oscillation(t, y, 1.0)
    assert osc.freq_hz == pytest.approx(f, rel=1e-3)
    assert osc.damping_ratio == pytest.approx(z, rel=0.02)
    # the largest swing is the first, from the first overshoot to the first undershoot
    k = np.exp(-z / math.sqrt(1 - z * z) * math.pi)
    assert osc.ptp == pytest.approx(100.0 * (k + k * k), rel=0.01)
    flat = oscillation(t, np.ones_like(t), 1.0)
    assert flat.ptp == 0.0
    assert math.isnan(flat.freq_hz)


def test_compare_runs_each_gain_set_and_stiffer_gains_track_the_vehicle_closer() -> None:
    eng = ENGINES["gasoline"]
    sets = {"current": TABLE3, "stiff": Gains(kp=6.0, ki=150.0, kd=0.0, tf=100.0)}
    runs = compare_gains(TABLE1, GearPair(5, 5), sets, VEH, eng)
    assert [(c.maneuver, c.gains_label) for c in runs] == [("tip-in", "current"), ("tip-in", "stiff"),
                                                           ("tip-out", "current"), ("tip-out", "stiff")]
    by = {(c.maneuver, c.gains_label): c for c in runs}
    for man in ("tip-in", "tip-out"):
        cur, stiff = by[(man, "current")], by[(man, "stiff")]
        err = cur.result.omega[:, 5] - cur.result.omega_ref
        assert cur.metrics["speed_error_max"] == pytest.approx(np.abs(err).max())
        assert stiff.metrics["speed_error_rms"] < cur.metrics["speed_error_rms"]
        assert cur.metrics["peak_MT"] == pytest.approx(np.abs(shaft_torques(cur.result, TABLE1)["MT"]).max())
        assert 0.5 < cur.metrics["shuffle_freq"] < 10.0
        assert 0 < cur.metrics["shuffle_damping"] < 1
        cut = min(maneuvers(eng)[man].duration, cur.t_event + 4.0)              # cut 4 s after the event
        assert cur.result.t[-1] == pytest.approx(cut, abs=2e-3)
    same = compare_gains(TABLE1, GearPair(5, 5), {"a": TABLE3, "b": TABLE3}, VEH, eng, names=("tip-in",))
    assert same[0].metrics == same[1].metrics


def test_hil_simulate_logs_a_test_that_ingest_reads(tmp_path, capsys) -> None:
    import tomllib

    from pipeline.cli import main
    from pipeline.io.store import read_test_record
    from tests.stagecalls import ingest_campaign

    out = tmp_path / "raw" / "hil"
    assert main(["hil", "simulate", "--maneuver", "tip-in", "--out", str(out)]) == 0
    assert "engine 1500 ->" in capsys.readouterr().out
    assert main(["hil", "simulate", "--maneuver", "coast-down", "--out", str(out), "--backlash", "0.005",
                 "--engine", "diesel"]) == 0
    assert main(["hil", "simulate", "--maneuver", "tip-in", "--out", str(out)]) == 2      # exists: --force
    assert "--force" in capsys.readouterr().err
    assert main(["hil", "simulate", "--maneuver", "tip-in", "--out", str(out), "--engine", "steam"]) == 2
    assert "--engine: expected gasoline, diesel or a TOML file, got 'steam'" in capsys.readouterr().err
    doc = tomllib.loads((out / "campaign.toml").read_text())
    assert [t["id"] for t in doc["tests"]] == ["hil_tip_in", "hil_coast_down"]
    assert doc["tests"][1]["backlash_rad"] == 0.005
    assert doc["tests"][1]["engine_kind"] == "diesel"
    assert (out / "hil_tip_in.svg").is_file()
    res = ingest_campaign(out, tmp_path / "processed")
    assert not res.failed, res.failed
    rec = read_test_record(res.written["hil_tip_in"])
    assert {"pedal", "T_engine", "T_wheel", "v_vehicle", "w1", "w6"} <= set(rec.signals)
    t = rec.time()
    cruise = rec.signals["pedal"].values[t < 1.9]
    assert cruise.min() == pytest.approx(cruise.max())
    assert 0.05 < cruise.min() < 0.5
    assert rec.signals["pedal"].values[t > 2.1].min() == pytest.approx(0.8)
    # the runner takes a HiL-only campaign to a report with the manoeuvres plotted; nothing to fit is no
    # failure
    rc = main(["run", str(out), "--processed", str(tmp_path / "p"), "--reports", str(tmp_path / "r"),
               "--only", "ingest,frf,fit,report"])
    assert rc == 0
    html = (tmp_path / "r" / "hil" / "index.html").read_text()
    hil = html[html.index('<section id="hil">'):html.index('<section id="provenance">')]
    assert hil.count("<figure") == 2
    assert "hil_coast_down" in hil
    assert "hil_tip_in" in hil


def test_the_maneuver_figure_gives_m2_its_axis_and_scales_km_h_by_the_overall_ratio() -> None:
    """T6, the torque of the drive being calibrated, is on an axis of its own; the vehicle-speed axis is the
    engine-speed axis times the overall ratio (the lines coincide while the driveline turns as one); the
    legends sit outside the data."""
    from pipeline.report.figures import maneuver_figure, overall_ratio

    man = maneuvers(ENGINES["gasoline"])["tip-in"]
    r = simulate_hil(TABLE1, GearPair(2, 2), TABLE3, VEH, ENGINES["gasoline"], man)
    ratio = overall_ratio(r)
    rpm = r.omega[:, 0] * 60 / (2 * np.pi)
    # the vehicle turns with the DCT's output: km/h per rpm is r_wheel / tau1 (the DCT's gear and final drive)
    sv = stage_values(TABLE1, GearPair(2, 2))
    kinematic = VEH.wheel_radius * 3.6 * 2 * np.pi / 60 / abs(sv.tau1)
    assert ratio == pytest.approx(kinematic, rel=0.02)
    fig = maneuver_figure(r, "tip-in")
    t6 = [a for a in fig.axes if a.get_ylabel() == "M2 torque T6 [N m]"]
    assert len(t6) == 1
    assert [ln.get_label() for ln in t6[0].get_lines() if not ln.get_label().startswith("_")] == ["M2 torque T6"]
    speed = next(a for a in fig.axes if a.get_ylabel() == "engine speed [rpm]")
    twin = next(a for a in fig.axes if a.get_ylabel().startswith("vehicle speed [km/h]"))
    assert np.allclose(np.array(twin.get_ylim()) / np.array(speed.get_ylim()), ratio)
    assert np.median(np.abs(r.v * 3.6 - rpm * ratio)) < 0.03 * np.ptp(r.v * 3.6)   # one line but the shuffle
    for a in fig.axes:
        legend = a.get_legend()
        if legend is not None:
            assert legend.get_bbox_to_anchor().x0 >= a.get_window_extent().x1 - 1.0    # right of the data


def test_the_run_up_reaches_the_limiter_it_names_or_says_it_cannot() -> None:
    """In 2nd gear the run-up ends 2 s after the limiter first cuts (marked as a phase); in 6th the road load holds
    the engine below the redline, so it runs its 60 s and no limiter is claimed."""
    from pipeline.hil.simulate import describe

    eng = ENGINES["gasoline"]
    second = _run("gasoline", 2, "run-up")
    [(at, _)] = [p for p in second.phases if p[1] == "limiter"]
    assert second.t[-1] == pytest.approx(at + 2.0, abs=2e-3)
    rpm = second.omega[:, 0] / RPM
    assert rpm[second.t < at].max() < eng.redline_rpm + 1.0 < rpm[second.t <= at + 0.01].max() + 250.0
    assert "the redline limiter cut in at" in describe(second)
    sixth = _run("gasoline", 6, "run-up")
    assert sixth.t[-1] == pytest.approx(60.0, abs=2e-3)
    assert "limiter" not in [label for _, label in sixth.phases]
    assert (sixth.omega[:, 0] / RPM).max() < eng.redline_rpm - eng.redline_band_rpm
    assert "limiter" not in describe(sixth)


# ---- the drive model in the loop (issue 36) ----------------------------------------------------------------
LAGGED = Drive(torque_lag_s=0.003, delay_s=0.0005, speed_filter_s=0.001)


def test_external_torques_enter_the_loop_through_the_drive_as_the_equations_say() -> None:
    """A torque w on theta6 accelerates it by w/I6; the derivative filter reads the bench's acceleration
    (w/(I6 tF) on alpha6_F), unless a speed filter stands between (then it reads the filtered speed's rate,
    which no torque moves at once); the lagged torque and the filters' states never see it directly."""
    ol = large_signal_open_loop(TABLE1, GEARS)
    col = torque_columns(TABLE1, (1, 5))
    ideal = closed_loop_columns(ol, TABLE3, None, col)
    assert ideal[:, 1] @ ideal[:, 1] == pytest.approx((1 / TABLE1.I6) ** 2 * (1 + 1 / TABLE3.tf**2), rel=1e-12)
    assert ideal[7, 0] == 1 / TABLE1.I2
    assert ideal[11, 1] == 1 / TABLE1.I6
    assert ideal[12, 1] == pytest.approx(1 / (TABLE1.I6 * TABLE3.tf), rel=1e-12)
    lag = close_speed_loop(ol, TABLE3, Drive(torque_lag_s=0.003))
    c = closed_loop_columns(ol, TABLE3, Drive(torque_lag_s=0.003), col)
    assert c.shape == (lag.n_states, 2)
    assert c[12, 1] == pytest.approx(1 / (TABLE1.I6 * TABLE3.tf), rel=1e-12)
    assert c[lag.states.index("T6_applied"), 1] == 0.0
    filt = closed_loop_columns(ol, TABLE3, Drive(speed_filter_s=0.001), col)
    assert filt[11, 1] == 1 / TABLE1.I6
    assert filt[12, 1] == 0.0
    assert np.count_nonzero(filt[:, 1]) == 1


def test_a_manoeuvre_through_a_drive_starts_in_equilibrium_and_a_vanishing_lag_is_the_ideal_drive() -> None:
    eng = ENGINES["gasoline"]
    man = replace(maneuvers(eng)["tip-in"], duration=3.0)
    ideal = simulate_hil(TABLE1, GearPair(5, 5), TABLE3, VEH, eng, man)
    lagged = simulate_hil(TABLE1, GearPair(5, 5), TABLE3, VEH, eng, man, drive=LAGGED)
    tiny = simulate_hil(TABLE1, GearPair(5, 5), TABLE3, VEH, eng, man, drive=Drive(torque_lag_s=1e-7))
    before = lagged.t < 2.0
    w = lagged.omega[before]
    assert np.max(np.abs(w - w[0])) < 2e-3 * float(np.abs(w[0]).max())     # as the ideal drive's runs
    assert lagged.T6[0] == pytest.approx(ideal.T6[0] - TABLE3.ki * 0.5 * w[0, 5] / 1000.0, rel=1e-6)
    # the ideal drive's T6 is a sawtooth of Ki omega dt (the held reference angle), logged where it jumps;
    # the lag smooths it: the two agree to that stair, before the tip-in
    cruise = (lagged.t > 1.0) & before
    stair = TABLE3.ki * w[0, 5] / 1000.0
    assert abs(lagged.T6[cruise].mean() - ideal.T6[cruise].mean()) < stair
    assert np.ptp(lagged.T6[cruise]) < 0.02 * abs(lagged.T6[0])
    # (a lagged torque is logged just before the stair, the ideal one just after: compare the motion)
    assert np.max(np.abs(tiny.wheel_torque - ideal.wheel_torque)) < 1e-4 * np.ptp(ideal.wheel_torque)
    assert np.max(np.abs(tiny.omega - ideal.omega)) < 1e-6 * np.abs(ideal.omega).max()
    after = ~before
    assert np.max(np.abs(lagged.wheel_torque[after] - ideal.wheel_torque[after])) > 0.02 * np.ptp(ideal.wheel_torque)
    # the applied torque lags: after the tip-in it moves later than the ideal drive's
    t_move = [float(r.t[np.argmax(np.abs(r.T6 - r.T6[0]) > 0.05 * np.ptp(r.T6))]) for r in (ideal, lagged)]
    assert t_move[1] > t_move[0]


def test_hil_simulate_declares_the_drive_in_a_new_campaign_and_keeps_it(tmp_path, capsys) -> None:
    import tomllib

    from pipeline.cli import main

    drive = tmp_path / "drive.toml"
    drive.write_text("torque_lag_s = 0.002\n")
    out = tmp_path / "raw" / "hil"
    base = ["hil", "simulate", "--out", str(out), "--g1", "5", "--g2", "5"]
    assert main([*base, "--maneuver", "tip-in", "--drive", str(drive)]) == 0
    assert tomllib.loads((out / "bench.toml").read_text())["drive"] == {"torque_lag_s": 0.002}
    assert main([*base, "--maneuver", "tip-out"]) == 0                      # the campaign's drive is kept
    other = tmp_path / "other.toml"
    other.write_text("torque_lag_s = 0.004\n")
    capsys.readouterr()
    assert main([*base, "--maneuver", "coast-down", "--drive", str(other)]) == 2
    err = capsys.readouterr().err
    assert "torque_lag_s = 0.002" in err
    assert "one drive" in err
    assert "Traceback" not in err


def test_a_manoeuvre_through_a_sampled_drive_is_the_continuous_one_as_its_period_shrinks() -> None:
    """The HiL steps a sampled drive one period at a time (pipeline.model.sampled), from its own steady
    motion, with the backlash: at 0.1 ms it is the continuous loop's manoeuvre to 0.1 % of the wheel torque's
    swing; at 1 ms with a 1 ms delay it differs by more than that."""
    eng = ENGINES["gasoline"]
    man = replace(maneuvers(eng)["tip-in"], duration=2.6)
    runs = {name: simulate_hil(TABLE1, GearPair(5, 5), TABLE3, VEH, eng, man, drive=d, rate=rate, backlash=0.004)
            for name, d, rate in (("cont", Drive(torque_lag_s=0.003), 10000.0),
                                  ("fast", Drive(torque_lag_s=0.003, sample_time_s=1e-4), 10000.0),
                                  ("slow", Drive(torque_lag_s=0.003, sample_time_s=1e-3, delay_s=1e-3), 1000.0))}
    swing = np.ptp(runs["cont"].wheel_torque)
    assert np.max(np.abs(runs["fast"].wheel_torque - runs["cont"].wheel_torque)) < 1e-3 * swing
    slow, cont = runs["slow"], runs["cont"]
    assert np.max(np.abs(slow.wheel_torque - cont.wheel_torque[::10])) > 2e-3 * swing
    before = slow.t < 2.0
    assert np.ptp(slow.omega[before], axis=0).max() < 1e-6              # its own steady motion
    with pytest.raises(ParameterError, match="give --rate 1000"):
        simulate_hil(TABLE1, GearPair(5, 5), TABLE3, VEH, eng, man, drive=Drive(sample_time_s=1e-3), rate=2000.0)
