"""The driveline described as data (#38): the builder against Eq. 1 and against openTorsion, and bad descriptions."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import ConfigError
from pipeline.io.benchfile import load_bench, shipped_benches, shipped_text
from pipeline.model.bench import Bench
from pipeline.model.benchdoc import parse_bench
from pipeline.model.params import GEAR_LABELS, TABLE1, BenchParameters, GearPair
from pipeline.model.statespace import mck
from pipeline.report.benchfig import line_order


def _table1_values(p: BenchParameters) -> dict:
    return {f.name: getattr(p, f.name) for f in fields(p)}


def test_the_paper_bench_as_data_is_eq_1_in_every_gear_pair() -> None:
    """Eq. 1's M, C, K and E (``statespace.mck``, checked against an independent derivation elsewhere) for
    the 42 pairs Table 1 gives (the DCT's reverse has no stiffness there), to 1e-12; and a bench file's
    values (another damping and stiffness) reach the builder by their Table 1 names."""
    bench = load_bench("paper-dct-mt")
    assert bench.damping_names == ("c1", "c2", "c3", "c4", "c5", "c6", "c_DMF", "c_GB1", "c_GB2", "c_SA1", "c_SA2")
    other = TABLE1.with_values(c4=0.9, c_GB1=0.3, c_SA2=0.25, k_SA1=1.1e4)
    for params in (TABLE1, other):
        for g1 in GEAR_LABELS[:6]:
            for g2 in GEAR_LABELS:
                ref = mck(params, GearPair(g1, g2))
                a = bench.mck({"g1": g1, "g2": g2}, _table1_values(params))
                assert a.coordinates == ("I1", "I2", "I3", "I4", "I5", "I6")
                for got, want in ((a.M, ref.M), (a.C, ref.C), (a.K, ref.K), (a.E, ref.E)):
                    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
                assert a.ratios == pytest.approx({"DCT": ref.tau1, "MT": ref.tau2}, rel=1e-15)
    open_mt = bench.mck({"g1": "2", "g2": "5"}, open_couplings=("GB2",))
    np.testing.assert_allclose(open_mt.K, mck(TABLE1, GearPair(2, 5), mt_contact=False).K, rtol=0, atol=1e-7)


def test_the_dct_reverse_is_selectable_once_the_description_gives_its_stiffness() -> None:
    doc = tomllib.loads(shipped_text("paper-dct-mt"))
    doc["stages"]["g1"]["labels"].append("R")
    doc["parameters"]["tau_G1"].append(-4.0)
    doc["parameters"]["k_GB1"].append(2.0e5)
    bench = parse_bench(doc, "test")
    p = TABLE1.with_values(k_GB1=(*TABLE1.k_GB1, 2.0e5))
    for g2 in GEAR_LABELS:
        np.testing.assert_allclose(bench.mck({"g1": "R", "g2": g2}).K, mck(p, GearPair("R", g2)).K, rtol=1e-14)


def test_every_shipped_bench_loads_and_moves() -> None:
    assert set(shipped_benches()) >= {"paper-dct-mt", "back-to-back", "thruster"}
    sizes = {}
    for name in shipped_benches():
        bench = load_bench(name)
        a = bench.mck()
        sizes[name] = a.M.shape[0]
        f = bench.modes_hz()
        assert f[0] < 1e-3 * f[1]                 # one rigid-body mode (both machines free), then the others
        assert np.all(np.diff(f) >= 0)
    assert sizes == {"paper-dct-mt": 6, "back-to-back": 12, "thruster": 22}


def _opentorsion(bench: Bench, chosen: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    """The same driveline assembled by openTorsion: a Disk per body, a Shaft per coupling (its inertia as
    openTorsion's element mass, a sixth of the whole), a parent and a child Gear per gear."""
    import opentorsion as ot

    sel = bench.selection(chosen)
    line = line_order(bench)                  # openTorsion numbers the nodes along the line
    node = {n: i for i, n in enumerate(line)}
    val = bench.parameters
    disks = [ot.Disk(node[b.name], I=b.inertia.value(val, sel), c=b.damping.value(val, sel) if b.damping else 0.0)
             for b in bench.bodies]
    shafts = [ot.Shaft(*sorted((node[c.a], node[c.b])), None, None, k=c.stiffness.value(val, sel),
                       I=c.inertia.value(val, sel) / 6.0 if c.inertia else 0.0,
                       c=c.damping.value(val, sel) if c.damping else 0.0) for c in bench.couplings]
    gears = []
    for g in bench.gears:
        parent = ot.Gear(node[g.a], 0.0, 1.0)
        # openTorsion's constraint is R_a phi_a + R_b phi_b = 0: R_b = -ratio gives phi_b = phi_a / ratio
        gears += [parent, ot.Gear(node[g.b], 0.0, -g.ratio.value(val, sel), parent=parent)]
    return ot.Assembly(shafts, disk_elements=disks, gear_elements=gears or None)


@pytest.mark.parametrize(("name", "chosen"), [("thruster", None), ("back-to-back", None),
                                              ("paper-dct-mt", {"g1": "3", "g2": "4"}),
                                              ("paper-dct-mt", {"g1": "6", "g2": "R"})])
def test_the_builder_agrees_with_opentorsion(name: str, chosen: dict[str, str] | None) -> None:
    """openTorsion (test-only) assembles the same description: its M, C and K (after its gear
    elimination) equal the builder's, and so do the undamped eigenfrequencies, to 1e-9 relative."""
    import scipy.linalg

    bench = load_bench(name)
    ours = bench.mck(chosen)
    asm = _opentorsion(bench, chosen)
    # openTorsion keeps every node but each gear's output: the same coordinates, in the line's order
    theirs_order = [n for n in line_order(bench) if n not in {g.b for g in bench.gears}]
    p = [ours.coordinates.index(n) for n in theirs_order]
    for got, want in ((ours.M[np.ix_(p, p)], asm.M), (ours.K[np.ix_(p, p)], asm.K), (ours.C[np.ix_(p, p)], asm.C)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    lam, _ = asm.undamped_modal_analysis()
    theirs = np.sort(np.sqrt(np.abs(lam.real))) / (2 * np.pi)
    f = bench.modes_hz(chosen)
    np.testing.assert_allclose(f[1:], theirs[1:], rtol=1e-9)
    wn, _, _ = asm.modal_analysis()                     # the damped system's poles, from its state matrix
    A = np.block([[np.zeros_like(ours.M), np.eye(len(ours.M))],
                  [-np.linalg.solve(ours.M, ours.K), -np.linalg.solve(ours.M, ours.C)]])
    poles = np.sort(np.abs(scipy.linalg.eigvals(A)))
    big = poles > 1e-6 * poles.max()
    np.testing.assert_allclose(poles[big], np.sort(np.asarray(wn))[big], rtol=1e-6)


_SMALL = """
format = "benchcal-bench"
version = 1
name = "small"

[[bodies]]
name = "A"
inertia = 0.1

[[bodies]]
name = "B"
inertia = 0.2

[[bodies]]
name = "C"
inertia = 0.05

[[couplings]]
name = "AB"
between = ["A", "B"]
stiffness = 1000.0
damping = 0.5

[[gears]]
name = "G"
between = ["B", "C"]
ratio = 2.0

[[motors]]
name = "M"
body = "A"
control = "speed"

[[sensors]]
name = "wA"
kind = "encoder"
body = "A"
ppr = 1024
"""


def _small(edit: str = "", replace: tuple[str, str] | None = None) -> Bench:
    text = _SMALL if replace is None else _SMALL.replace(*replace)
    return parse_bench(tomllib.loads(text + edit), "small.toml")


def test_a_small_bench_is_its_closed_form() -> None:
    """Two inertias through a spring, and a third behind a rigid 2:1 gear: M = diag(I_A, I_B + I_C / 4)."""
    a = _small().mck()
    assert a.coordinates == ("A", "B")
    np.testing.assert_allclose(a.M, np.diag([0.1, 0.2 + 0.05 / 4]), rtol=1e-15)
    np.testing.assert_allclose(a.K, 1000.0 * np.array([[1, -1], [-1, 1]]), rtol=1e-15)
    f = _small().modes_hz()
    mu = 0.1 * 0.2125 / (0.1 + 0.2125)
    assert f[1] == pytest.approx(np.sqrt(1000.0 / mu) / (2 * np.pi), rel=1e-12)
    assert _small().damping_names == ("AB.damping",)
    assert _small().mck(values={"AB.damping": 2.0}).C[0, 0] == 2.0
    with pytest.raises(ConfigError, match=r"bench 'small': no parameter 'AB\.dampnig' to set"):
        _small().mck(values={"AB.dampnig": 2.0})


@pytest.mark.parametrize(("edit", "replace", "says"), [
    ('\n[[bodies]]\nname = "D"\ninertia = 1.0\n', None, "small.toml: bodies.D: no coupling or gear connects it"),
    ('\n[[gears]]\nname = "G2"\nbetween = ["A", "C"]\nratio = 3.0\n'
     '\n[[gears]]\nname = "G3"\nbetween = ["A", "B"]\nratio = 1.0\n', None,
     "small.toml: gears.G3.between: the gear closes a loop of gears"),
    ('\n[[sensors]]\nname = "wX"\nkind = "encoder"\nbody = "X"\nppr = 10\n', None,
     "small.toml: sensors.wX.body: an encoder turns with a body"),
    ("", ('name = "B"\ninertia = 0.2', 'name = "B"\ninertia = -0.2'), "small.toml: bodies.B.inertia: must be >= 0"),
    ("", ("stiffness = 1000.0", "stiffness = nan"), "small.toml: couplings.AB.stiffness: expected a finite number"),
    ("", ("ratio = 2.0", "ratio = 0.0"), "small.toml: gears.G.ratio: must be != 0"),
    ("", ("stiffness = 1000.0", 'stiffness = "k_AB"'), "small.toml: couplings.AB.stiffness: 'k_AB' is not in"),
    ("", ('control = "speed"', 'control = "position"'), "small.toml: motors.M.control: expected torque or speed"),
    ("", ("damping = 0.5", "dampnig = 0.5"), "small.toml: couplings.AB.dampnig: unknown key"),
    ("", ('body = "A"\nppr = 1024', 'body = "A"\nppr = 0'), "small.toml: sensors.wA.ppr"),
    ("", ('version = 1', 'version = 2'), "small.toml: expected format = 'benchcal-bench' and version = 1"),
    ('\n[[bodies]]\nname = "E"\ninertia = 1.0\n\n[[bodies]]\nname = "F"\ninertia = 1.0\n'
     '\n[[couplings]]\nname = "EF"\nbetween = ["E", "F"]\nstiffness = 5.0\n', None,
     "small.toml: bodies.E: not connected to 'A' (two drivelines in one description?)"),
    ('\n[parameters]\nk = [1.0, 2.0]\n\n[stages.s]\nlabels = ["1", "2", "3"]\n',
     ("stiffness = 1000.0", 'stiffness = "k[s]"'), "parameter 'k' has 2 values for the 3 gears of stage 's'"),
    ('\n[parameters]\nk = [1.0, 2.0]\n', ("stiffness = 1000.0", 'stiffness = "k"'),
     "parameter 'k' holds one value per gear: write k[STAGE]"),
    ('\n[[sensors]]\nname = "T"\nkind = "torque"\n', None,
     "small.toml: sensors.T: a torque meter sits on one coupling or one motor"),
    ('\n[calibration]\nbounded = "Z"\n', None, "small.toml: calibration.bounded: expected one of the bodies"),
    ('\n[calibration]\ndisturbance = "M"\n', None,
     "small.toml: calibration.disturbance: expected a torque-controlled motor (none), got 'M'"),
    ('\n[[bodies]]\nname = "E"\ninertia = 0.0\n\n[[couplings]]\nname = "CE"\nbetween = ["C", "E"]\nstiffness = 5.0\n',
     None, "the inertia matrix is not positive definite"),
])
def test_a_bad_description_gets_one_line_naming_the_key(edit: str, replace: tuple[str, str] | None,
                                                        says: str) -> None:
    with pytest.raises(ConfigError) as err:
        _small(edit, replace)
    assert says in str(err.value)
    assert "\n" not in str(err.value)


def test_a_bench_file_and_a_missing_one(tmp_path: Path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text(_SMALL)
    assert load_bench(f).name == "small"
    with pytest.raises(ConfigError, match=r"--bench: expected one of back-to-back, "
                                        r"paper-dct-mt, thruster or a TOML file, got .*nope.toml"):
        load_bench(tmp_path / "nope.toml")
    f.write_text("format = 'benchcal-bench'\nversion = [")
    with pytest.raises(ConfigError, match=r"mine\.toml: invalid TOML"):
        load_bench(f)


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from pipeline.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_paper_benchs_modes_are_the_models(capsys: pytest.CaptureFixture[str]) -> None:
    """``benchcal bench modes paper-dct-mt`` gives ``model modes`` (Eq. 4's poles) in every gear pair tried."""
    import json

    from pipeline.model.bench import bench_modes
    from pipeline.model.modal import mode_rows, open_loop_modes

    bench = load_bench("paper-dct-mt")
    for g1, g2 in (("1", "1"), ("3", "4"), ("5", "5"), ("6", "R")):
        ours = bench_modes(bench, {"g1": g1, "g2": g2})
        ref = mode_rows(open_loop_modes(TABLE1, GearPair(g1, g2)))
        assert [r["kind"] for r in ours] == [r["kind"] for r in ref]
        for a, b in zip(ours[1:], ref[1:], strict=True):
            assert a["f_natural_hz"] == pytest.approx(b["f_natural_hz"], rel=1e-10)
            assert a["damping_ratio"] == pytest.approx(b["damping_ratio"], rel=1e-8)
    rc, out, _ = _run(capsys, "bench", "modes", "paper-dct-mt", "--gear", "g1=5", "--gear", "g2=5", "--format", "json")
    assert rc == 0
    rows = json.loads(out)
    assert rows[3]["peak_body"] == "I4"
    ref55 = mode_rows(open_loop_modes(TABLE1, GearPair(5, 5)))
    assert rows[3]["f_natural_hz"] == pytest.approx(ref55[3]["f_natural_hz"])


def test_bench_list_show_and_bad_gears(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, out, _ = _run(capsys, "bench", "list")
    assert rc == 0
    for name in ("paper-dct-mt", "back-to-back", "thruster"):
        assert name in out
    svg = tmp_path / "t.svg"
    rc, out, err = _run(capsys, "bench", "show", "thruster", "--out", str(svg))
    assert rc == 0
    assert "24 bodies (22 coordinates after the gears)" in out
    assert "S9.damping" in out
    text = svg.read_text()
    for name in ("J1", "J22", "GB1_out", "S21", "T_S9", "w_drive", "speed PID", "torque"):
        assert f">{name}<" in text or name in text, name
    rc, _, err = _run(capsys, "bench", "show", "paper-dct-mt", "--gear", "g1=R", "--out", str(tmp_path / "p.png"))
    assert rc == 2
    assert "stage 'g1' has no gear 'R' (gears: 1, 2, 3, 4, 5, 6)" in err
    rc, _, err = _run(capsys, "bench", "modes", "paper-dct-mt", "--gear", "g3=1")
    assert rc == 2
    assert "no stage 'g3' (stages: g1, g2)" in err
    rc, _, err = _run(capsys, "bench", "show", "paper-dct-mt", "--out", str(tmp_path / "p.pdf"))
    assert rc == 2
    assert "--out: expected a .svg or .png file" in err


def test_the_picture_holds_every_element() -> None:
    """Every body, coupling, gear, motor and sensor is named in the figure, and no two body labels overlap."""
    from pipeline.report.benchfig import draw_bench

    for name in shipped_benches():
        bench = load_bench(name)
        fig = draw_bench(bench)
        texts = [t.get_text() for t in fig.axes[0].texts]
        flat = " ".join(texts)
        for e in (*bench.bodies, *bench.couplings, *bench.gears, *bench.motors, *bench.sensors):
            assert e.name in flat, (name, e.name)
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        r = FigureCanvasAgg(fig).get_renderer()
        boxes = [t.get_window_extent(r) for t in fig.axes[0].texts if t.get_text() in {b.name for b in bench.bodies}]
        for a, b in itertools.pairwise(boxes):
            assert a.x1 <= b.x0, (name, a, b)


def test_a_loop_of_couplings_is_a_bench() -> None:
    """A four-square bench: two shafts in parallel between the same bodies add their stiffness."""
    b = _small('\n[[couplings]]\nname = "AB2"\nbetween = ["B", "A"]\nstiffness = 500.0\n')
    np.testing.assert_allclose(b.mck().K, 1500.0 * np.array([[1, -1], [-1, 1]]), rtol=1e-15)


def test_the_paper_benchs_closed_loop_is_eq_12_and_13() -> None:
    """The generic loop around the speed-controlled motor gives G4/G6 of RST (reduced to M2's shaft) and
    DR (``frf.closed_loop_frf``: Eq. 9's state space, or a drive's loop) in pairs with and without gears
    reversed, through the ideal drive and a lagged one."""
    from pipeline.model.benchfrf import closed_loop_frfs
    from pipeline.model.drive import Drive
    from pipeline.model.frf import closed_loop_frf, log_grid
    from pipeline.model.params import TABLE3

    bench = load_bench("paper-dct-mt")
    f = log_grid(0.1, 300.0, 400)
    for drive in (Drive(), Drive(torque_lag_s=0.002)):
        for g1, g2 in (("3", "4"), ("5", "5"), ("1", "R")):
            rst, dr = closed_loop_frfs(bench, f, TABLE3, drive, {"g1": g1, "g2": g2})
            assert dr.inputs == ("T1",)
            i4, i6 = rst.outputs.index("w_I4"), rst.outputs.index("w_I6")
            for got, kind in ((rst, "rst"), (dr, "dr")):
                ref = closed_loop_frf(TABLE1, GearPair(g1, g2), TABLE3, f, kind, drive).H[:, 0]
                for k, i in enumerate((i4, i6)):
                    np.testing.assert_allclose(got.H[i, 0], ref[k], rtol=0, atol=1e-9 * np.abs(ref[k]).max())


def test_the_thruster_closed_loop_against_python_control() -> None:
    """44 states: the open loop and the loop through the drive's PID on J1 against python-control
    (``feedback`` of its own state spaces, ``frequency_response``): RST and DR of every body to 1e-9 of
    each curve's peak, the open loop within the modal sum's certified 1e-8."""
    import control

    from pipeline.model.benchfrf import closed_loop_frfs, open_loop_frf, speed_state_space
    from pipeline.model.frf import log_grid
    from pipeline.model.params import Gains

    bench = load_bench("thruster")
    gains = Gains(kp=0.05, ki=1.0, kd=0.0005, tf=0.002)
    f = log_grid(0.5, 2000.0, 300)
    w = 2 * np.pi * f
    A, B, C, _ = speed_state_space(bench.mck())
    n_out = C.shape[0]
    b = bench.mck().bodies.index("J1")
    plant = control.ss(A, B, C, np.zeros((n_out, 2)))                       # inputs [T_drive, T_load]
    pid = control.ss(control.tf([gains.kd + gains.kp * gains.tf, gains.kp + gains.ki * gains.tf, gains.ki],
                                [gains.tf, 1.0, 0.0]))
    sel = np.zeros((1, n_out))
    sel[0, b] = 1.0
    ctrl = control.ss(pid.A, pid.B @ sel, np.vstack([pid.C, np.zeros_like(pid.C)]),
                      np.vstack([pid.D @ sel, np.zeros((1, n_out))]))      # y -> [C y_b, 0]
    closed = control.feedback(plant, ctrl)                                  # u = ext - ctrl(y)
    H = control.frequency_response(closed, w, squeeze=False).complex        # (n_out, 2, k)
    c_pid = gains.kp + gains.ki / (1j * w) + gains.kd * 1j * w / (gains.tf * 1j * w + 1)
    ref_rst = H[:, 0] * c_pid
    ref_dr = H[:, 1]
    rst, dr = closed_loop_frfs(bench, f, gains)
    names = bench.mck().bodies                    # J1..J22, then GB1_out (J12 / 3), GB2_out (J17 / 12)
    red = np.array([12.0 if n in ("GB2_out",) or (n[1:].isdigit() and int(n[1:]) >= 18) else
                    3.0 if n == "GB1_out" or (n[1:].isdigit() and int(n[1:]) >= 13) else 1.0 for n in names])
    for got, ref in ((rst.H[:, 0], ref_rst * red[:, None]), (dr.H[:, 0], ref_dr)):
        peak = np.abs(ref).max(axis=-1, keepdims=True)
        assert np.max(np.abs(got - ref) / peak) < 1e-9
    batch = np.array([[gains.kp, gains.ki, gains.kd, gains.tf], [0.1, 2.0, 0.0, 0.01]])
    rst2, dr2 = closed_loop_frfs(bench, f, batch)
    assert rst2.H.shape == (n_out, 1, 2, f.size)
    np.testing.assert_allclose(rst2.H[:, :, 0], rst.H, rtol=1e-13, atol=0)
    np.testing.assert_allclose(dr2.H[:, :, 0], dr.H, rtol=1e-13, atol=0)
    ol = open_loop_frf(bench, f)          # the modal sum is certified to FRF_RTOL (1e-8) per element
    H_ol = control.frequency_response(plant, w, squeeze=False).complex
    assert np.max(np.abs(ol.H - H_ol) / np.abs(H_ol).max(axis=-1, keepdims=True)) < 2e-8


def test_bench_frf_csv_is_the_models(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``bench frf paper-dct-mt`` (open loop) holds ``model frf --response ol``'s w1_T6, w3_T6 and w6_T6."""
    import csv

    from pipeline.model.frf import log_grid, open_loop_frf

    out = tmp_path / "b.csv"
    rc, _, _ = _run(capsys, "bench", "frf", "paper-dct-mt", "--gear", "g1=3", "--gear", "g2=4", "--points", "60",
                    "--out", str(out))
    assert rc == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    f = np.array([float(r["f_hz"]) for r in rows])
    np.testing.assert_allclose(f, log_grid(0.1, 300.0, 60))
    ref = open_loop_frf(TABLE1, GearPair(3, 4), f)
    for name, body in (("w1_T6", "I1"), ("w3_T6", "I3"), ("w6_T6", "I6")):
        got = np.array([float(r[f"w_{body}/T6_re"]) + 1j * float(r[f"w_{body}/T6_im"]) for r in rows])
        want = ref.H[ref.outputs.index(name), 0]
        np.testing.assert_allclose(got, want, rtol=1e-9)
    rc, _, err = _run(capsys, "bench", "frf", "back-to-back", "--loop", "closed", "--points", "5")
    assert rc == 0
    doc = tomllib.loads(shipped_text("back-to-back"))
    doc["motors"][0]["control"] = "speed"
    del doc["calibration"]
    f2 = tmp_path / "two.toml"
    import tomli_w

    f2.write_text(tomli_w.dumps(doc))
    rc, _, err = _run(capsys, "bench", "frf", str(f2), "--loop", "closed", "--points", "5")
    assert rc == 2
    assert "needs exactly one speed-controlled motor, got 2 (load, drive)" in err


def test_table_2_metrics_of_a_described_bench(capsys: pytest.CaptureFixture[str]) -> None:
    """On the paper's bench the described plant gives ``make_plant``'s metrics (200 gain sets, 3 pairs, two
    drives); on the thruster they are the closed-loop curves' own peaks and -3 dB crossing on a dense grid."""
    import json

    from pipeline.model.benchfrf import bench_plant, closed_loop_frfs
    from pipeline.model.drive import Drive
    from pipeline.model.frf import make_plant
    from pipeline.model.params import Gains
    from pipeline.model.requirements import requirement_metrics

    paper = load_bench("paper-dct-mt")
    rng = np.random.default_rng(1)
    G = np.column_stack([rng.uniform(0.5, 5, 200), rng.uniform(10, 200, 200), rng.uniform(0, 2, 200),
                         rng.uniform(0.01, 100, 200)])
    for drive in (Drive(), Drive(torque_lag_s=0.002)):
        for g1, g2 in (("5", "5"), ("3", "4"), ("1", "R")):
            ours = requirement_metrics(bench_plant(paper, {"g1": g1, "g2": g2}, drive=drive), G)
            ref = requirement_metrics(make_plant(TABLE1, GearPair(g1, g2), drive), G)
            for k in ref:
                np.testing.assert_allclose(ours[k], ref[k], rtol=1e-12, err_msg=k)
    thr = load_bench("thruster")
    gains = Gains(0.05, 1.0, 0.0005, 0.002)
    m = requirement_metrics(bench_plant(thr), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    f = np.geomspace(0.05, 300.0, 40_000)
    rst, dr = closed_loop_frfs(thr, f, gains)
    g6, g4 = np.abs(rst.H[rst.outputs.index("w_J1"), 0]), np.abs(rst.H[rst.outputs.index("w_J22"), 0])
    assert m["G6_RST_peak"][0] == pytest.approx(g6.max(), rel=1e-6)
    assert m["G4_RST_peak"][0] == pytest.approx(g4.max(), rel=1e-6)
    assert m["G6_DR_peak"][0] == pytest.approx(np.abs(dr.H[dr.outputs.index("w_J1"), 0]).max(), rel=1e-6)
    k = int(np.argmax(g6 < 1 / np.sqrt(2)))
    assert m["G6_RST_bandwidth_hz"][0] == pytest.approx(f[k], rel=1e-3)
    rc, out, _ = _run(capsys, "bench", "requirements", "paper-dct-mt", "--gear", "g1=5", "--gear", "g2=5",
                      "--format", "json")
    rc_model, out_model, _ = _run(capsys, "model", "requirements", "--g1", "5", "--g2", "5", "--format", "json")
    assert rc == rc_model == 1
    a, b = json.loads(out), json.loads(out_model)
    assert a["requirements"] == b["requirements"]
    rc, _, err = _run(capsys, "bench", "requirements", "back-to-back", "--drive", "/nonexistent.toml")
    assert rc == 2
    assert "nonexistent.toml" in err


def test_table_2_needs_the_calibration_outputs() -> None:
    from pipeline.model.benchfrf import bench_plant

    with pytest.raises(ConfigError, match=r"bench 'small': Table 2's metrics need \[calibration\] bounded"):
        bench_plant(_small())


@pytest.mark.parametrize(("model", "rc", "says"), [
    ("thruster", 1, "test 'ol' (ol_chirp): the channel map has no channel 'T_drive'"),
    ("../../x.toml", 2, "campaign.bench_model: expected a shipped bench description (back-to-back, paper-dct-mt, "
                        "thruster), got '../../x.toml'"),
])
def test_a_campaign_names_its_bench(tmp_path: Path, capsys: pytest.CaptureFixture[str], model: str, rc: int,
                                    says: str) -> None:
    """``[campaign] bench_model``: the paper's (the default) is ingested; another shipped one is the bench the
    tests must have been logged on (the paper's channel map lacks the thruster's motor torques: the test fails,
    by name); a name that is not a shipped description is refused before any test is read, nothing written."""
    from pipeline.stages.synth import synth_campaign
    from pipeline.synth import chirp_test, spec_entry

    spec = chirp_test(TABLE1, "ol", "ol_chirp", GearPair(3, 4), 1.0, f0=1.0, f1=20.0, amplitude=20.0)
    raw = tmp_path / "raw" / "c"
    synth_campaign(raw, plan={"tests": [spec_entry(spec) | {"file": "ol.csv"}]}, fmt="csv")
    manifest = raw / "campaign.toml"
    text = manifest.read_text()
    manifest.write_text(text.replace("[campaign]\n", '[campaign]\nbench_model = "paper-dct-mt"\n', 1))
    got, _, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "p"))
    assert got == 0, err
    manifest.write_text(text.replace("[campaign]\n", f'[campaign]\nbench_model = "{model}"\n', 1))
    got, out, err = _run(capsys, "ingest", str(raw), "--processed", str(tmp_path / "q"))
    assert got == rc
    assert says in out + err
    assert (tmp_path / "q" / "c").exists() == (rc == 1)


def test_the_closed_loop_state_space_and_the_step(capsys: pytest.CaptureFixture[str]) -> None:
    """Eq. 9 for any bench: on ``paper-dct-mt`` exactly ``statespace.closed_loop`` and ``step_response``;
    on the thruster its FRF (the state space's, through the reference's theta/omega/alpha inputs) is the
    plant algebra's RST and DR, and the step settles on the reference (the PID's integral) within the 2 %
    band before the torque step."""
    import json

    from pipeline.model.benchfrf import bench_step, closed_loop_frfs, closed_loop_state_space
    from pipeline.model.frf import freqresp, log_grid
    from pipeline.model.params import TABLE3, Gains
    from pipeline.model.statespace import closed_loop
    from pipeline.model.timeresp import step_response

    paper = load_bench("paper-dct-mt")
    for g1, g2 in (("5", "5"), ("1", "R")):
        ours = closed_loop_state_space(paper, TABLE3, {"g1": g1, "g2": g2})
        ref = closed_loop(TABLE1, GearPair(g1, g2), TABLE3)
        assert ours.inputs == ref.inputs
        np.testing.assert_allclose(ours.A, ref.A, rtol=1e-14, atol=0)
        np.testing.assert_allclose(ours.B, ref.B, rtol=1e-14, atol=0)
        np.testing.assert_allclose(bench_step(paper, TABLE3, chosen={"g1": g1, "g2": g2}).omega6,
                                   step_response(TABLE1, GearPair(g1, g2), TABLE3).omega6, rtol=1e-12, atol=1e-12)
    thr = load_bench("thruster")
    gains = Gains(0.05, 1.0, 0.0005, 0.002)
    sys = closed_loop_state_space(thr, gains)
    f = log_grid(0.5, 300.0, 200)
    jw = 2j * np.pi * f
    i = sys.states.index("omega_J1")
    H = freqresp(sys.A, sys.B, sys.C[[i]], sys.D[[i]], f)[0]
    rst, dr = closed_loop_frfs(thr, f, gains)
    for got, want in ((H[1] / jw + H[2] + H[3] * jw, rst.H[rst.outputs.index("w_J1"), 0]),
                      (H[0], dr.H[dr.outputs.index("w_J1"), 0])):
        assert np.max(np.abs(got - want)) < 1e-8 * np.abs(want).max()
    r = bench_step(thr, gains)
    before = r.t < r.t_disturbance
    assert abs(r.omega6[before][-1] - 10.0) < 0.02 * 10.0          # inside the 2 % band by the torque step
    rc, out, _ = _run(capsys, "bench", "step", "thruster", "--kp", "0.05", "--ki", "1", "--kd", "0.0005", "--tf",
                      "0.002", "--format", "json")
    assert rc == 0
    doc = json.loads(out)
    assert "J1's speed" in doc["metrics"]["overshoot_pct"]["definition"]
    assert "load's torque step" in doc["metrics"]["dist_recovery_time_s"]["definition"]
    rc, _, err = _run(capsys, "bench", "step", "thruster", "--step", "0")
    assert rc == 2
    assert "--step" in err
