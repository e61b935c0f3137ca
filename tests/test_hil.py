"""The HiL engine and vehicle models, alone and in the loop with the bench: physics checks that can fail."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.errors import ParameterError
from pipeline.hil.models import PRESETS, RPM, Engine, EngineParams, Vehicle, VehicleParams, road_load
from pipeline.hil.simulate import Maneuver, maneuvers, simulate_hil
from pipeline.model.params import TABLE1, TABLE3, GearPair, stage_values
from pipeline.model.statespace import mck

# a bench whose drag to ground is small: Table 1's absolute damping, read as steady drag, would take
# hundreds of N m at the wheels (c2 = 2 N m s/rad at the DCT input), which is vibration damping, not drag
LOW_DRAG = TABLE1.with_values(c1=0.01, c2=0.01, c3=0.01, c4=0.01, c5=0.01, c6=0.0, c_GB1=0.0, c_GB2=0.01)
GEARS = GearPair(2, 2)


def test_turbo_lag_delays_the_torque_rise_by_its_time_constant() -> None:
    for p in PRESETS.values():
        dt = 1e-3
        e = Engine(p, dt)
        w = 2500 * RPM
        T = np.array([e.step(0.1 if k < 1000 else 1.0, w, True) for k in range(4000)])
        tmin, tmax = p.map_min(w), p.map_max(w)
        span = tmax - tmin
        k0 = 1000 + round(p.combustion_delay / dt)            # the step, after the combustion delay
        assert T[k0 - 1] == pytest.approx(tmin + 0.1 * span)
        b0 = 0.1                                              # the boost it had
        at_tau = T[k0 + round(p.turbo_lag / dt)]
        expected = tmin + ((1 - p.turbo_fraction) + p.turbo_fraction * (1 - (1 - b0) * np.exp(-1))) * span
        assert at_tau == pytest.approx(expected, rel=0.01)
        assert T[-1] == pytest.approx(tmax, rel=0.01)


def test_fuel_cut_off_redline_and_starter() -> None:
    p = EngineParams()
    e = Engine(p, 1e-3)
    for _ in range(50):
        T = e.step(0.0, 3000 * RPM, True)
    assert T == pytest.approx(p.map_min(3000 * RPM))          # foot off above idle: drag only
    for _ in range(50):
        T = e.step(1.0, (p.redline_rpm + 50) * RPM, True)
    assert T == pytest.approx(p.map_min((p.redline_rpm + 50) * RPM))
    cold = Engine(p, 1e-3, running=False)
    assert cold.step(0.0, 100 * RPM, True) == 0.0              # the delay line still empty
    for _ in range(30):
        T = cold.step(0.0, 100 * RPM, True)
    assert T == pytest.approx(p.map_min(100 * RPM) + p.starter_torque)
    with pytest.raises(ParameterError, match="kind"):
        EngineParams(kind="steam")
    assert EngineParams.from_mapping({"preset": "diesel", "idle_rpm": 700.0}).redline_rpm == 4600.0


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


def test_constant_speed_engine_torque_balances_road_load_through_the_ratios() -> None:
    veh = VehicleParams(mass=300.0, rotating_inertia=0.5)
    eng = EngineParams()
    first = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, Maneuver("cruise", 60.0, 8.0, lambda t: 0.12,
                                                                     lambda t: True))
    # again from where it settled, so that the whole run is at the equilibrium speed
    r = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, Maneuver("cruise", 10.0, float(first.v[-1]),
                                                                 lambda t: 0.12, lambda t: True))
    sv = stage_values(LOW_DRAG, GEARS)
    tail = slice(-2000, None)
    acc = np.gradient(r.v, r.t)[tail]
    assert np.max(np.abs(acc)) < 2e-3                          # steady
    w_wheel = r.omega[tail, 3].mean()
    m = mck(LOW_DRAG, GEARS)
    up = np.array([sv.tau1, sv.tau1, 1.0, 1.0, 1.0, 0.0])       # the rigid motion of the engine side
    losses = up @ m.C[:, :5] @ up[:5] * w_wheel                  # drag of the driveline upstream of the MT
    lhs = r.T1[tail].mean() * sv.tau1
    rhs = float(road_load(r.v[tail].mean(), veh)) * veh.wheel_radius + losses
    assert lhs == pytest.approx(rhs, rel=0.01)
    assert r.wheel_torque[tail].mean() == pytest.approx(float(road_load(r.v[tail].mean(), veh)) * veh.wheel_radius,
                                                       rel=0.01)


def test_coast_down_follows_the_road_load_equation() -> None:
    veh, eng = VehicleParams(), EngineParams()
    man = maneuvers(eng, veh, GEARS, LOW_DRAG)["coast-down"]
    r = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, man)
    assert np.all(np.diff(r.v) < 0)                            # it slows all the time
    # an independent integration of m dv/dt = T_wheel/r - F(v) with the logged wheel torque
    sol = solve_ivp(lambda t, v: (np.interp(t, r.t, r.wheel_torque) / veh.wheel_radius
                                  - road_load(v, veh)) / veh.equivalent_mass,
                    (0.0, r.t[-1]), [r.v[0]], t_eval=r.t[::100], rtol=1e-8, max_step=1e-3)
    np.testing.assert_allclose(r.v[::100], sol.y[0], rtol=2e-3)


def test_redline_limiter_and_idle_governor() -> None:
    veh, eng = VehicleParams(), EngineParams()
    mans = maneuvers(eng, veh, GEARS, LOW_DRAG)
    run = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, mans["run-up"])
    rpm = run.omega[:, 0] / RPM
    assert rpm.max() > eng.redline_rpm - eng.redline_band_rpm   # it gets there
    assert rpm.max() < eng.redline_rpm * 1.03                  # and is held there
    start = Maneuver("start", 20.0, mans["engine-start"].v0, lambda t: 0.0, lambda t: t >= 1.0,
                     engine_running=False)
    r = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, start)
    rpm = r.omega[:, 0] / RPM
    assert rpm[:900].max() < eng.firing_rpm                    # nothing before the key
    tail = rpm[-3000:]
    assert np.all(np.abs(tail - eng.idle_rpm) < 0.05 * eng.idle_rpm), (tail.min(), tail.max())


def test_every_maneuver_runs_and_backlash_shows_in_tip_out() -> None:
    veh, eng = VehicleParams(), EngineParams()
    for name, man in maneuvers(eng, veh, GEARS, LOW_DRAG).items():
        r = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, man)
        assert np.all(np.isfinite(r.omega)), name
    man = maneuvers(eng, veh, GEARS, LOW_DRAG)["tip-out"]
    lin = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, man)
    bl = simulate_hil(LOW_DRAG, GEARS, TABLE3, veh, eng, man, backlash=0.01)
    assert lin.wheel_torque.min() < 0 < lin.wheel_torque.max()  # the tip-out reverses the MT torque
    assert (bl.contact == 0).any()
    assert np.all(bl.wheel_torque[bl.contact == 0] == 0.0)


def test_hil_simulate_logs_a_test_that_ingest_reads(tmp_path, capsys) -> None:
    import tomllib

    from pipeline.cli import main
    from pipeline.io.store import read_test_record
    from tests.stagecalls import ingest_campaign

    out = tmp_path / "raw" / "hil"
    assert main(["hil", "simulate", "--maneuver", "tip-in", "--out", str(out)]) == 0
    assert main(["hil", "simulate", "--maneuver", "coast-down", "--out", str(out), "--backlash", "0.005"]) == 0
    assert main(["hil", "simulate", "--maneuver", "tip-in", "--out", str(out)]) == 2      # exists: --force
    assert "--force" in capsys.readouterr().err
    doc = tomllib.loads((out / "campaign.toml").read_text())
    assert [t["id"] for t in doc["tests"]] == ["hil_tip_in", "hil_coast_down"]
    assert doc["tests"][1]["backlash_rad"] == 0.005
    assert (out / "hil_tip_in.svg").is_file()
    res = ingest_campaign(out, tmp_path / "processed")
    assert not res.failed, res.failed
    rec = read_test_record(res.written["hil_tip_in"])
    assert {"pedal", "T_engine", "T_wheel", "v_vehicle", "w1", "w6"} <= set(rec.signals)
    t = rec.time()
    assert rec.signals["pedal"].values[t < 1.9].max() == pytest.approx(0.15)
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
