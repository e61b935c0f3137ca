"""Modal analysis: closed-form 2-DOF case, the rigid-body mode, normalisation (Eq. 5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from pipeline.model.modal import closed_loop_modes, m1_reduction, mode_rows, modes_of, open_loop_modes
from pipeline.model.params import TABLE1, TABLE3, BenchParameters, GearPair
from tests.strategies import bench_params, gear_pairs


def test_two_dof_proportional_damping_closed_form() -> None:
    """wall -k1- I1 -k2- I2, C = a K: w^2 from the 2x2 eigenproblem, zeta_i = a w_i / 2."""
    I1, I2, k1, k2, a = 0.3, 0.1, 2.0e4, 5.0e3, 2e-4
    M = np.diag([I1, I2])
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(M, K), -a * np.linalg.solve(M, K)]])
    # det(K - w^2 M) = 0: I1 I2 w^4 - (I1 k2 + I2 (k1 + k2)) w^2 + k1 k2 = 0
    b = I1 * k2 + I2 * (k1 + k2)
    disc = np.sqrt(b**2 - 4 * I1 * I2 * k1 * k2)
    w = np.sqrt(np.array([(b - disc), (b + disc)]) / (2 * I1 * I2))
    modes = modes_of(A, np.ones(2))
    assert [m.kind for m in modes] == ["oscillating", "oscillating"]
    for m, wi in zip(modes, w, strict=True):
        assert m.f_natural_hz == pytest.approx(wi / (2 * np.pi), rel=1e-12)
        assert m.damping_ratio == pytest.approx(a * wi / 2, rel=1e-10)
        assert m.f_damped_hz == pytest.approx(wi * np.sqrt(1 - (a * wi / 2) ** 2) / (2 * np.pi), rel=1e-12)
        # undamped mode shape: (k1 + k2 - w^2 I1) x1 = k2 x2
        ratio = (k1 + k2 - wi**2 * I1) / k2
        shape = m.shape
        assert np.max(np.abs(shape)) == pytest.approx(1.0)
        assert shape[1] / shape[0] == pytest.approx(ratio, rel=1e-8)


@settings(deadline=None, max_examples=30)
@given(p=bench_params(), gears=gear_pairs)
def test_open_loop_has_rigid_mode_and_five_torsional(p: BenchParameters, gears: GearPair) -> None:
    modes = open_loop_modes(p, gears)
    kinds = [m.kind for m in modes]
    assert kinds[0] == "rigid"
    assert kinds.count("rigid") == 1
    rigid = modes[0]
    assert rigid.f_natural_hz == 0.0
    assert np.isnan(rigid.damping_ratio)
    # reduced to the M1 shaft the rigid-body shape is uniform
    np.testing.assert_allclose(np.abs(rigid.shape), 1.0, rtol=1e-6)
    # its companion, where the damping to ground leaves one: the real pole of the speed decay (with a soft,
    # heavily damped DMF the decay can instead merge with the DMF mode into a near-critical pair)
    assert rigid.eigenvalue.real <= 0
    assert rigid.eigenvalue.imag == 0
    for mode in modes:
        assert np.max(np.abs(mode.shape)) == pytest.approx(1.0)
        k = int(np.argmax(np.abs(mode.shape)))
        assert mode.shape[k] == pytest.approx(1.0 + 0j)
    # every eigenvalue is accounted for (the rigid row stands for the zero and its real companion)
    n_rigid = 2 if rigid.eigenvalue != 0 else 1
    assert n_rigid + sum(1 if x.kind == "real" else 2 for x in modes[1:]) == 12


def test_closed_loop_adds_a_low_mode_and_keeps_the_high_ones() -> None:
    ol = [m for m in open_loop_modes(TABLE1, GearPair(5, 5)) if m.kind == "oscillating"]
    cl = [m for m in closed_loop_modes(TABLE1, GearPair(5, 5), TABLE3) if m.kind == "oscillating"]
    assert len(ol) == 5
    assert len(cl) == 6
    assert cl[0].f_damped_hz < ol[0].f_damped_hz / 2          # the new low mode of the speed loop
    for o, c in zip(ol[-3:], cl[-3:], strict=True):           # the last three modes barely move
        assert c.f_natural_hz == pytest.approx(o.f_natural_hz, rel=1e-3)


def test_reduction_and_rows() -> None:
    red = m1_reduction(TABLE1, GearPair(3, 4))
    t1, t2 = 1.43 * 4.118, 0.95 * 4.222
    np.testing.assert_allclose(red, [1, 1, t1, t1, t1, t1 / t2])
    rows = mode_rows(open_loop_modes(TABLE1, GearPair(3, 4)))
    assert rows[0]["kind"] == "rigid"
    assert rows[0]["mode"] == 1
    assert set(rows[1]) >= {"f_damped_hz", "f_natural_hz", "damping_ratio", "psi6_abs", "psi1_deg"}


def test_modes_are_tracked_through_a_sweep_by_their_shapes() -> None:
    """MAC by hand, and tracks that follow the shapes, not the frequency order: two modes that cross keep
    their tracks, a mode seen at one step only gets a track of its own, and a shape that changes past the
    threshold is a new mode."""
    import numpy as np

    from pipeline.model.modal import mac, track_modes

    a, b = np.array([1.0, 1.0, 0.0]), np.array([1.0, -1.0, 0.0])
    assert mac(a, a) == pytest.approx(1.0)
    assert mac(a, b) == pytest.approx(0.0)
    assert mac(a, np.array([1.0, 0.0, 0.0])) == pytest.approx(0.5)
    assert mac(a, 2j * a) == pytest.approx(1.0)                    # scale and phase do not matter
    assert mac(a, np.zeros(3)) == 0.0
    c = np.array([0.0, 0.0, 1.0])
    steps = [np.array([a, b]), np.array([b, a]), np.array([b, a, c]), np.array([c, b])]
    assert track_modes(steps) == [[0, 1], [1, 0], [1, 0, 2], [2, 1]]
    # a shape that turned (MAC 0.5 < 0.6) is another mode
    assert track_modes([np.array([a]), np.array([[1.0, 0.0, 0.0]])], threshold=0.6) == [[0], [1]]
    assert track_modes([np.zeros((0, 3)), np.array([a])]) == [[], [0]]


def test_the_sweep_figures_order_the_gears_and_join_only_adjacent_ones() -> None:
    """Fig. 7-13 on the model: the gear axis reads 1-6 in order, every line's gears increase, and a line never
    joins two gears with another between them (a gap is a break); the legend covers no panel."""
    import numpy as np

    from pipeline.model.params import TABLE1, TABLE3
    from pipeline.report.figures import modal_sweep_figure
    from pipeline.report.render import render_svg
    from pipeline.report.ticks import tick_labels
    from pipeline.tune.analysis import default_sweep, modal_table

    rows = modal_table(TABLE1, default_sweep(), TABLE3)
    for loop in ("open", "closed"):
        fig = modal_sweep_figure(rows, "g1", "g2", loop)
        ax = fig.axes[0]
        assert tick_labels(ax, "x") == ["1", "2", "3", "4", "5", "6"]
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(), dtype=float)
            y = np.asarray(line.get_ydata(), dtype=float)
            seen = x[np.isfinite(y)]
            assert np.all(np.diff(seen) > 0)
            joined = np.isfinite(y[:-1]) & np.isfinite(y[1:])
            assert np.all(np.diff(x)[joined] == 1.0)
        render_svg(fig)                                        # drawn: the legend's place is known
        (legend,) = fig.legends
        box = legend.get_window_extent()
        assert not any(box.overlaps(a.get_window_extent()) for a in fig.axes)
        assert len(legend.get_texts()) == len(ax.get_lines())
    # a sweep with a gear left out: no line across the gap
    gapped = [r for r in rows if not (r["g1"] == "3" and r["g2"] == "5")]
    for line in modal_sweep_figure(gapped, "g1", "g2", "closed").axes[0].get_lines():
        x, y = np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)
        joined = np.isfinite(y[:-1]) & np.isfinite(y[1:])
        assert np.all(np.diff(x)[joined] == 1.0)
