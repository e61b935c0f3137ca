"""Modal analysis of the open- and closed-loop bench (Sect. 3.1-3.2, Eq. 5).

For every eigenvalue pair the damped natural frequency Im(lam)/2pi, the natural frequency |lam|/2pi, the
damping ratio -Re(lam)/|lam| and the complex mode shape, reduced to the M1 shaft
(psi_M1 = [psi1, psi2, psi3 tau1, psi4 tau1, psi5 tau1, psi6 tau1/tau2]) and scaled so that its largest
element is 1 (modulus 1, phase 0).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import closed_loop, open_loop

#: A real pole whose displacement shape has at least this MAC with the rigid-body shape is its companion.
RIGID_COMPANION_MAC = 0.9
#: |lam| below this fraction of the largest |lam| counts as a zero (rigid-body) eigenvalue.
ZERO_EIG_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class Mode:
    """One mode of the bench.

    Attributes
    ----------
    kind : str
        ``"rigid"`` (the zero eigenvalue; its real companion, the decay of the rigid-body speed through the
        damping to ground, is folded into the same mode and given as ``eigenvalue``), ``"real"`` (a
        non-oscillating, e.g. derivative-filter, pole), ``"oscillating"`` (a conjugate pair) or ``"delay"``
        (a pole of the Padé approximant that stands for a drive's delay in the state space: not the bench's).
    eigenvalue : complex
        The pole [rad/s] (the one with positive imaginary part for a pair).
    f_damped_hz, f_natural_hz : float
        Im(lam)/2pi and |lam|/2pi [Hz]; 0 for the rigid-body mode.
    damping_ratio : float
        -Re(lam)/|lam| (1 for a stable real pole, NaN for the rigid-body mode).
    shape : (6,) complex ndarray
        Position part of the eigenvector reduced to the M1 shaft and normalised (NaN where the mode has no
        displacement, e.g. the reference-filter pole).
    """

    kind: str
    eigenvalue: complex
    f_damped_hz: float
    f_natural_hz: float
    damping_ratio: float
    shape: np.ndarray


def _reduce_and_normalise(psi: np.ndarray, reduction: np.ndarray, scale: float) -> np.ndarray:
    red = psi * reduction
    k = int(np.argmax(np.abs(red)))
    if np.abs(red[k]) <= 1e-12 * scale:
        return np.full(red.shape, np.nan + 0j)
    return red / red[k]


def modes_of(A: np.ndarray, reduction: np.ndarray) -> list[Mode]:
    """Modes of a state matrix whose first ``n_dof`` states are the coordinates [rad].

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix [1/s]; states ``[q (n_dof), ...]``.
    reduction : (n_dof,) array_like
        Factor that reduces each coordinate to the reference shaft (Eq. 5), e.g.
        ``[1, 1, tau1, tau1, tau1, tau1/tau2]`` for the bench reduced to M1.

    Returns
    -------
    list of Mode
        The rigid-body mode(s), then real poles, then oscillating modes, each group by frequency.
    """
    lam, V = np.linalg.eig(A)
    return modes_from(lam, V, reduction)


def modes_from(lam: np.ndarray, V: np.ndarray, reduction: np.ndarray) -> list[Mode]:
    """:func:`modes_of` from eigenvalues ``lam`` [1/s] and eigenvectors ``V`` (columns, coordinates first).

    A sampled loop's are its discrete eigenvalues as ln(mu)/T (:func:`pipeline.model.sampled.loop_eigenvalues`).

    Parameters
    ----------
    lam : (m,) complex ndarray
        Eigenvalues [1/s].
    V : (n, m) complex ndarray
        Their eigenvectors, the coordinates [rad] first.
    reduction : (n_dof,) array_like
        As :func:`modes_of`'s.

    Returns
    -------
    list of Mode
    """
    reduction = np.asarray(reduction, dtype=float)
    n_dof = reduction.size
    lam_max = float(np.max(np.abs(lam)))
    zero = np.abs(lam) <= ZERO_EIG_RTOL * lam_max
    real = (np.abs(lam.imag) <= ZERO_EIG_RTOL * lam_max) & ~zero
    out: list[Mode] = []
    used_real: set[int] = set()
    for i in np.flatnonzero(zero):
        shape = _reduce_and_normalise(V[:n_dof, i], reduction, float(np.linalg.norm(V[:, i])))
        # the rigid mode's real companion: the real pole whose displacement shape matches best (MAC)
        companion, best = None, 0.0
        for j in np.flatnonzero(real):
            s_j = _reduce_and_normalise(V[:n_dof, j], reduction, float(np.linalg.norm(V[:, j])))
            if np.all(np.isfinite(s_j)):
                mac = abs(np.vdot(shape, s_j)) ** 2 / (np.vdot(shape, shape).real * np.vdot(s_j, s_j).real)
                if mac > best:
                    companion, best = j, mac
        if companion is not None and best > RIGID_COMPANION_MAC:
            used_real.add(int(companion))
        ev = complex(lam[companion].real) if companion is not None and best > RIGID_COMPANION_MAC else 0j
        out.append(Mode("rigid", ev, 0.0, 0.0, float("nan"), shape))
    for i in np.flatnonzero(real):
        if int(i) in used_real:
            continue
        shape = _reduce_and_normalise(V[:n_dof, i], reduction, float(np.linalg.norm(V[:, i])))
        w = abs(lam[i].real)
        zeta = 1.0 if lam[i].real < 0 else -1.0
        out.append(Mode("real", complex(lam[i].real), 0.0, w / (2 * np.pi), zeta, shape))
    for i in np.flatnonzero((lam.imag > 0) & ~zero & ~real):
        w = abs(lam[i])
        shape = _reduce_and_normalise(V[:n_dof, i], reduction, float(np.linalg.norm(V[:, i])))
        out.append(Mode("oscillating", complex(lam[i]), lam[i].imag / (2 * np.pi), w / (2 * np.pi),
                        -lam[i].real / w, shape))
    order = {"rigid": 0, "real": 1, "oscillating": 2}
    out.sort(key=lambda m: (order[m.kind], m.f_natural_hz))
    return out


def m1_reduction(params: BenchParameters, gears: GearPair) -> np.ndarray:
    """Factors of Eq. (5) that reduce theta1..theta6 to the M1 shaft: [1, 1, tau1, tau1, tau1, tau1/tau2].

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.

    Returns
    -------
    (6,) ndarray
        The factors (dimensionless).
    """
    sv = stage_values(params, gears)
    return np.array([1.0, 1.0, sv.tau1, sv.tau1, sv.tau1, sv.tau1 / sv.tau2])


def open_loop_modes(params: BenchParameters, gears: GearPair) -> list[Mode]:
    """Modes of the open-loop bench, Eq. (4): the rigid-body mode, then 5 torsional modes.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.

    Returns
    -------
    list of Mode
        Each with its frequencies [Hz], damping ratio and shape reduced to the M1 shaft.
    """
    return modes_of(open_loop(params, gears).A, m1_reduction(params, gears))


def closed_loop_modes(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive | None = None
                      ) -> list[Mode]:
    """Modes of the closed-loop bench, Eq. (9): the derivative-filter poles, then 6 oscillating modes.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        The drive PID.
    drive : Drive, optional
        The drive around it (its lag and filters add real poles; the poles at and above those of its delay's
        Padé approximant are that approximant's, of kind ``"delay"``); None: the ideal drive of Eq. 6.

    Returns
    -------
    list of Mode
    """
    if drive is not None and drive.sampled:
        from pipeline.model.sampled import discrete_loop, loop_eigenvalues

        lam, V = loop_eigenvalues(discrete_loop(params, gears, gains, drive))
        return modes_from(lam, V, m1_reduction(params, gears))
    modes = modes_of(closed_loop(params, gears, gains, drive=drive).A, m1_reduction(params, gears))
    if drive is None or drive.delay_s == 0.0:
        return modes
    from dataclasses import replace

    from pipeline.model.statespace import pade_state_space

    lowest = float(np.min(np.abs(np.linalg.eigvals(pade_state_space(drive.delay_s)[0]))))
    return [replace(m, kind="delay") if abs(m.eigenvalue) >= 0.5 * lowest else m for m in modes]


MODE_COLUMNS: tuple[str, ...] = (
    "mode", "f_damped_hz", "f_natural_hz", "damping_ratio",
    *(f"psi{i}_abs" for i in range(1, 7)), *(f"psi{i}_deg" for i in range(1, 7)),
    "kind", "lambda_re", "lambda_im",
)


def mode_rows(modes: list[Mode]) -> list[dict[str, float | int | str]]:
    """One flat row per mode with the columns of :data:`MODE_COLUMNS` (phase in degrees).

    Parameters
    ----------
    modes : list of Mode
        From :func:`open_loop_modes` or :func:`closed_loop_modes`.

    Returns
    -------
    list of dict
        One row per mode (frequencies [Hz], damping ratio, shape magnitudes and phases [deg]).
    """
    rows: list[dict[str, float | int | str]] = []
    for i, m in enumerate(modes, start=1):
        row: dict[str, float | int | str] = {
            "mode": i, "f_damped_hz": float(m.f_damped_hz), "f_natural_hz": float(m.f_natural_hz),
            "damping_ratio": float(m.damping_ratio),
        }
        for k in range(6):
            row[f"psi{k + 1}_abs"] = float(np.abs(m.shape[k]))
        for k in range(6):
            row[f"psi{k + 1}_deg"] = float(np.degrees(np.angle(m.shape[k]))) if np.isfinite(m.shape[k]) \
                else float("nan")
        row["kind"] = m.kind
        row["lambda_re"] = float(m.eigenvalue.real)
        row["lambda_im"] = float(m.eigenvalue.imag)
        rows.append(row)
    return rows


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """The modal assurance criterion of two mode shapes, |a^H b|^2 / ((a^H a)(b^H b)): 1 for the same shape.

    Parameters
    ----------
    a, b : (n,) ndarray
        Mode shapes (complex), on the same coordinates.

    Returns
    -------
    float
        In [0, 1]; 0 where either shape is zero, nan for a shape that is not finite.
    """
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    den = float(np.real(np.vdot(a, a)) * np.real(np.vdot(b, b)))
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def row_shape(row: Mapping[str, Any]) -> np.ndarray:
    """A mode's shape (6,) from its row of :func:`mode_rows` (``psi<k>_abs`` and ``psi<k>_deg``), as it is there.

    Parameters
    ----------
    row : mapping
        A modal table's row.

    Returns
    -------
    (6,) complex ndarray
        Non-finite where the row's shape is.

    Raises
    ------
    KeyError, TypeError, ValueError
        A row without the shape's columns, or with one that is not a number.
    """
    mag = np.array([float(row[f"psi{k}_abs"]) for k in range(1, 7)])
    deg = np.array([float(row[f"psi{k}_deg"]) for k in range(1, 7)])
    return mag * np.exp(1j * np.deg2rad(deg))


def track_modes(shapes: list[np.ndarray], threshold: float = 0.5) -> list[list[int]]:
    """Follow modes through a sweep by their shapes: the track of each mode at each step.

    Consecutive steps are paired by the assignment that maximises the summed MAC (scipy's
    ``linear_sum_assignment``); a pair below ``threshold`` is not the same mode, and the later one starts a
    new track, as does a mode the earlier step has no partner for.

    Parameters
    ----------
    shapes : list of (n_k, n) ndarray
        The mode shapes (rows) at each step of the sweep, in the sweep's order.
    threshold : float
        The least MAC of one mode seen at two steps.

    Returns
    -------
    list of list of int
        ``tracks[k][i]``: the track of mode ``i`` at step ``k``; tracks are numbered as they start.
    """
    from scipy.optimize import linear_sum_assignment

    tracks: list[list[int]] = []
    n_tracks = 0
    for k, cur in enumerate(shapes):
        ids = [-1] * len(cur)
        if k and len(cur) and len(shapes[k - 1]):
            prev = shapes[k - 1]
            # a shape's non-finite entries count as 0 (a partly known shape still pairs by the rest)
            m = np.array([[mac(np.nan_to_num(p), np.nan_to_num(c)) for c in cur] for p in prev])
            rows, cols = linear_sum_assignment(-m)
            for r, c in zip(rows, cols, strict=True):
                if m[r, c] >= threshold:
                    ids[c] = tracks[k - 1][r]
        for i, t in enumerate(ids):
            if t < 0:
                ids[i], n_tracks = n_tracks, n_tracks + 1
        tracks.append(ids)
    return tracks
