"""Frequency response functions of the bench model: open loop (Fig. 15-17) and closed loop (Eq. 12-13).

The core evaluator, :func:`freqresp`, diagonalises A once and sums the modal terms for every frequency
with one matrix product.  It bounds its own round-off error per element (the size of the modal terms
that cancel, times the condition number of the eigenbasis) and re-evaluates, with a batched direct
solve, every frequency where that bound exceeds the requested accuracy: an ill-conditioned or defective
eigenbasis costs speed, never accuracy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.linalg import balanced_eig, exprel
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.sampled import lagged_bench
from pipeline.model.statespace import StateSpace, closed_loop, open_loop

#: Relative accuracy (per element) that :func:`freqresp` guarantees before falling back to a solve.
FRF_RTOL = 1e-8

RESPONSES: dict[str, tuple[str, ...]] = {
    "ol": ("w1_T6", "w3_T6", "w6_T6"),
    "rst": ("G4_RST", "G6_RST"),
    "dr": ("G4_DR", "G6_DR"),
}


@dataclass(frozen=True, eq=False)
class FRF:
    """A frequency response: ``H[i_out, i_in, i_freq]`` (complex), frequencies in Hz.

    Attributes
    ----------
    freq : (n_freq,) ndarray
        Frequencies [Hz].
    H : (n_out, n_in, n_freq) complex ndarray
        Response; the unit is that of the output over the input (e.g. (rad/s)/(N m)).
    outputs, inputs : tuple of str
        Names of the output and input signals.
    """

    freq: np.ndarray
    H: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        """The response named ``OUT`` (single input) or ``OUT/IN``, as a (n_freq,) array."""
        out, _, inp = name.partition("/")
        i_in = self.inputs.index(inp) if inp else 0
        return self.H[self.outputs.index(out), i_in]


def zoh_factor(freq_hz: np.ndarray, fs: float) -> np.ndarray:
    """What a zero-order hold at ``fs`` [Hz] does to an FRF seen through its samples: exp(-j pi f/fs) sinc(f/fs).

    A signal held over each sample reaches the system half a sample late: multiply a continuous model FRF
    by this factor to compare it with an FRF estimated from the samples of a held input.

    Parameters
    ----------
    freq_hz : (n,) ndarray
        Frequencies [Hz].
    fs : float
        The hold's rate [Hz].

    Returns
    -------
    (n,) complex ndarray
        The factor (dimensionless).
    """
    r = np.asarray(freq_hz, dtype=float) / fs
    return np.exp(-1j * np.pi * r) * np.sinc(r)


def check_freq(freq_hz: np.ndarray | list[float]) -> np.ndarray:
    """Validate a frequency grid [Hz]: 1-D, finite, > 0.

    Parameters
    ----------
    freq_hz : array_like
        The grid [Hz].

    Returns
    -------
    (n,) ndarray
        The grid as float64.

    Raises
    ------
    ParameterError
        Not 1-D, not finite, or a frequency <= 0.
    """
    f = np.asarray(freq_hz, dtype=float)
    if f.ndim != 1 or f.size == 0:
        msg = f"freq: expected a non-empty 1-D array of frequencies in Hz, got shape {f.shape}"
        raise ParameterError(msg)
    if not np.all(np.isfinite(f)) or np.any(f <= 0.0):
        msg = "freq: every frequency must be finite and > 0 Hz"
        raise ParameterError(msg)
    return f


#: The most points a frequency grid may have (a million: 16 MB per complex FRF).
MAX_POINTS = 1_000_000


def log_grid(f_min: float = 0.1, f_max: float = 300.0, points: int = 2000) -> np.ndarray:
    """Logarithmic frequency grid [Hz] from ``f_min`` to ``f_max`` with ``points`` points.

    Parameters
    ----------
    f_min, f_max : float
        The ends [Hz], 0 < f_min < f_max.
    points : int
        How many (>= 2).

    Returns
    -------
    (points,) ndarray
        The frequencies [Hz].
    """
    if not (0.0 < f_min < f_max) or not 2 <= points <= MAX_POINTS:
        msg = (f"frequency grid: need 0 < f_min < f_max and 2 <= points <= {MAX_POINTS}, got {f_min}, {f_max}, "
               f"{points}")
        raise ParameterError(msg)
    return np.geomspace(f_min, f_max, int(points))


@dataclass(frozen=True, eq=False)
class ModalForm:
    """Pole-residue form of C (sI - A)^-1 B + D: ``H(s) = sum_k R[:, :, k] / (s - lam[k]) + D``."""

    lam: np.ndarray       # (n,) complex poles [rad/s]
    R: np.ndarray         # (n_out, n_in, n) complex residues
    D: np.ndarray         # (n_out, n_in)
    cond: float           # 2-norm condition number of the eigenbasis

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """Evaluate at angular frequencies ``omega`` [rad/s] of any shape -> (n_out, n_in, *omega.shape)."""
        w = np.asarray(omega, dtype=float)
        terms = 1.0 / (1j * w[..., None] - self.lam)            # (*shape, n)
        out = np.tensordot(self.R, terms, axes=([2], [w.ndim]))  # (n_out, n_in, *shape)
        return out + self.D.reshape(self.D.shape + (1,) * w.ndim)


def modal_form(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> ModalForm:
    """Diagonalise ``A`` and return the pole-residue form of the system (no accuracy check).

    ``A`` is first balanced by an exact power-of-two diagonal similarity (LAPACK ``dgebal``: positions
    and speeds differ by the modal frequencies, up to 1e3 here), which improves the conditioning of the
    eigenbasis ten-fold.  ``cond`` is the 1-norm condition number of the eigenbasis.

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    C : (p, n) ndarray
        Output matrix.
    D : (p, m) ndarray
        Feedthrough.

    Returns
    -------
    ModalForm
        The poles ``lam`` (n,), the residues ``R`` (p, m, n), ``D`` and ``cond``.
    """
    e = balanced_eig(A)
    WB = e.Vinv @ (B / e.scale[:, None])        # (n, n_in)
    CV = (C * e.scale) @ e.V                    # (n_out, n)
    R = CV[:, None, :] * WB.T[None, :, :]
    return ModalForm(lam=e.lam, R=R, D=np.asarray(D, dtype=complex), cond=e.cond)


def _solve_frf(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Direct evaluation C (jw I - A)^-1 B + D by one batched LAPACK solve -> (n_out, n_in, n_freq)."""
    n = A.shape[0]
    Z = 1j * omega[:, None, None] * np.eye(n) - A               # (n_f, n, n)
    X = np.linalg.solve(Z, np.broadcast_to(B.astype(complex), (omega.size, *B.shape)))
    H = np.einsum("oi,fik->okf", C, X)
    return H + D[:, :, None]


#: Frequencies per block of the modal sum: keeps the work arrays in cache (and off the mmap path of malloc).
_BLOCK = 256


def _modal_eval(mf: ModalForm, omega: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Sum the modal terms on ``omega`` [rad/s]; return H (n_out, n_in, n_f) and the uncertified mask."""
    n_out, n_in, n = mf.R.shape
    m = n_out * n_in
    Rf = mf.R.reshape(m, n)
    # 1/(jw - lam) = (Tr - j Ti) with Tr = -lr/den, Ti = (w - li)/den, den = lr^2 + (w - li)^2;
    # R (Tr - j Ti) = (Rr Tr + Ri Ti) + j (Ri Tr - Rr Ti): one real product whose output columns
    # interleave real and imaginary parts, so that it reads as complex without a copy.
    M = np.empty((2 * n, m, 2))
    M[:n, :, 0], M[n:, :, 0] = Rf.real.T, Rf.imag.T
    M[:n, :, 1], M[n:, :, 1] = Rf.imag.T, -Rf.real.T
    M = M.reshape(2 * n, 2 * m)
    rnorm = np.sqrt(np.sum(np.abs(Rf) ** 2, axis=1))        # (m,)
    neg_lr, lr2, li = -mf.lam.real, mf.lam.real**2, mf.lam.imag
    Hf = np.empty((omega.size, m), dtype=complex)
    tnorm = np.empty(omega.size)
    ones = np.ones(n)
    T = np.empty((min(_BLOCK, omega.size), 2 * n))
    for start in range(0, omega.size, _BLOCK):
        w = omega[start : start + _BLOCK]
        Tb = T[: w.size]
        dw = np.subtract(w[:, None], li)
        den = np.square(dw)
        den += lr2
        np.reciprocal(den, out=den)
        np.multiply(den, neg_lr, out=Tb[:, :n])
        np.multiply(dw, den, out=Tb[:, n:])
        np.matmul(Tb, M, out=Hf[start : start + w.size].view(float))
        # round-off bound: the size of the modal terms that may cancel, sum_k |R_k| / |jw - lam_k|,
        # bounded by Cauchy-Schwarz as ||R|| * ||1/(jw - lam)|| (at most sqrt(n) looser, 4x cheaper)
        np.sqrt(den @ ones, out=tnorm[start : start + w.size])
    if np.any(mf.D):
        Hf += mf.D.reshape(1, m)
    # certified where bound <= rtol * max(|H|, 1e-3 max|H| of its FRF): an element far below its FRF's
    # largest value (an exact zero, a 140 dB notch) is held to 1e-3 of that value instead of itself.
    # With bound = c tnorm_f rnorm_m this is tnorm_f * c <= min_m(threshold_fm / rnorm_m).
    absH = np.abs(Hf)
    thresh = np.maximum(absH, 1e-3 * absH.max(axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = thresh / rnorm                        # inf where a channel has no residue at all
    ratio[:, rnorm == 0.0] = np.inf
    uncertified = tnorm * (np.finfo(float).eps * mf.cond / rtol) > ratio.min(axis=1)
    return Hf.T.reshape(n_out, n_in, omega.size), uncertified


def freqresp_certified(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, freq_hz: np.ndarray, *, rtol: float = FRF_RTOL,
) -> tuple[np.ndarray, np.ndarray]:
    """Frequency response of a state space on a grid, exact to round-off, and where it needed a direct solve.

    Each element is certified to ``rtol`` relative to itself, or to ``1e-3 * rtol`` relative to the
    largest magnitude of its FRF where it lies more than 60 dB below that maximum; frequencies that the
    modal sum cannot certify are evaluated again by a direct (batched) solve.

    Parameters
    ----------
    A, B, C, D : ndarray
        System matrices, (n, n), (n, n_in), (n_out, n), (n_out, n_in).
    freq_hz : (n_freq,) array_like
        Frequencies [Hz], > 0.
    rtol : float
        Relative accuracy per element that the modal evaluation must certify.

    Returns
    -------
    H : (n_out, n_in, n_freq) complex ndarray
        The response, in the output's unit over the input's.
    fallback : (n_freq,) bool ndarray
        The frequencies that fell back to the direct solve.
    """
    f = check_freq(freq_hz)
    omega = 2.0 * np.pi * f
    A, B, C, D = (np.asarray(X, dtype=float) for X in (A, B, C, D))
    try:
        mf: ModalForm | None = modal_form(A, B, C, D)
    except np.linalg.LinAlgError:
        mf = None
    if mf is None or not np.isfinite(mf.cond):
        return _solve_frf(A, B, C, D, omega), np.ones(f.size, dtype=bool)
    H, fallback = _modal_eval(mf, omega, rtol)
    if fallback.any():
        H = np.array(H)
        H[:, :, fallback] = _solve_frf(A, B, C, D, omega[fallback])
    return H, fallback


def freqresp(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, freq_hz: np.ndarray, *,
             rtol: float = FRF_RTOL) -> np.ndarray:
    """Frequency response (n_out, n_in, n_freq) of a state space on a grid [Hz], exact to round-off.

    See :func:`freqresp_certified`, which also says where the modal sum needed a direct solve.

    Parameters
    ----------
    A, B, C, D : ndarray
        The state space, (n, n), (n, m), (p, n), (p, m).
    freq_hz : (k,) ndarray
        Frequencies [Hz].
    rtol : float
        Relative accuracy the modal sum must reach before a direct solve replaces it.

    Returns
    -------
    (p, m, k) complex ndarray
        H(j 2 pi f), in the units of the outputs per unit of the inputs.
    """
    return freqresp_certified(A, B, C, D, freq_hz, rtol=rtol)[0]


def open_loop_frf(params: BenchParameters, gears: GearPair, freq_hz: np.ndarray) -> FRF:
    """Open-loop FRFs of the speeds omega1, omega3, omega6 to the M2 torque T6 [(rad/s)/(N m)] (Fig. 15-17).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.

    Returns
    -------
    FRF
        ``H`` (3, 1, k): w1_T6, w3_T6, w6_T6 [(rad/s)/(N m)], with ``freq_hz`` and their names.
    """
    sys = open_loop(params, gears).select_outputs(("omega1", "omega3", "omega6"))
    f = check_freq(freq_hz)
    H = freqresp(sys.A, sys.B[:, 1:2], sys.C, sys.D[:, 1:2], f)
    return FRF(freq=f, H=H, outputs=RESPONSES["ol"], inputs=("T6",))


def closed_loop_frf(
    params: BenchParameters, gears: GearPair, gains: Gains, freq_hz: np.ndarray, response: str,
    drive: Drive = IDEAL,
) -> FRF:
    """Closed-loop FRFs from the 14-state system of Eq. (9), as Eq. (12) (``"rst"``) or (13) (``"dr"``).

    ``"rst"``: G4_RST = tau2 omega4/omega_ref, G6_RST = omega6/omega_ref (dimensionless), input vector
    [0, 1/(jW), 1, jW].  ``"dr"``: G4_DR = omega4/T1, G6_DR = omega6/T1 [(rad/s)/(N m)], input [1, 0, 0, 0].

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        The drive PID: Kp [N m/(rad/s)], Ki [N m/rad], Kd [N m/(rad/s^2)], tF [s].
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.
    response : {"rst", "dr"}
        Reference tracking or disturbance rejection.
    drive : Drive
        The drive around the PID (:mod:`pipeline.model.drive`).  The ideal one: the state space of Eq. 9;
        another: the open loop's FRF closed through the drive's responses, its delay exact; a sampled speed
        loop exactly, as the fundamental of the response (:func:`sampled_terms`).

    Returns
    -------
    FRF
        ``H`` (2, 1, k): G4 and G6 of ``response``.
    """
    if response not in ("rst", "dr"):
        msg = f"response: expected 'rst' or 'dr', got {response!r}"
        raise ParameterError(msg)
    f = check_freq(freq_hz)
    tau2 = stage_values(params, gears).tau2
    if not drive.ideal:
        ol = open_loop(params, gears).select_outputs(("omega4", "omega6"))
        P = freqresp(ol.A, ol.B, ol.C, ol.D, f)                      # (2, 2, k): rows omega4, omega6
        w = 2.0 * np.pi * f
        if drive.sampled:
            Cs, Cref, L = sampled_terms(gains, w, drive, pulse_form(params, gears, drive)(w))
            curves = closed_loop_from_plant(P, Cs, tau2, Cref, L)
        else:
            Cs, Cref = loop_terms(gains, w, drive)
            curves = closed_loop_from_plant(P, Cs, tau2, Cref)
        keys = ("G4_RST", "G6_RST") if response == "rst" else ("G4_DR", "G6_DR")
        name = "omega_ref" if response == "rst" else "T1"
        return FRF(freq=f, H=np.stack([curves[k] for k in keys])[:, None, :], outputs=RESPONSES[response],
                   inputs=(name,))
    scale = (tau2, 1.0) if response == "rst" else (1.0, 1.0)
    sys = closed_loop(params, gears, gains).select_outputs(("omega4", "omega6"), scale)
    jw = 2j * np.pi * f
    if response == "dr":
        H = freqresp(sys.A, sys.B[:, :1], sys.C, sys.D[:, :1], f)
    else:
        H4 = freqresp(sys.A, sys.B[:, 1:], sys.C, sys.D[:, 1:], f)   # inputs theta_ref, omega_ref, alpha_ref
        v = np.stack([1.0 / jw, np.ones_like(jw), jw])               # (3, n_f)
        H = np.einsum("oif,if->of", H4, v)[:, None, :]
    name = "omega_ref" if response == "rst" else "T1"
    return FRF(freq=f, H=H, outputs=RESPONSES[response], inputs=(name,))


@dataclass(frozen=True, eq=False)
class Plant:
    """The open-loop bench seen by the M2 speed loop, for fast closed-loop evaluation of many gain sets.

    Holds the pole-residue form of the speeds omega4 and omega6 in response to T1 and T6, so that the
    closed-loop RST and DR FRFs of any gain set follow algebraically from the plant FRF:
    with the PID ``Cs(s) = Kp + Ki/s + Kd s/(tF s + 1)`` and ``L = P66 Cs``,
    G6_RST = L/(1+L), G4_RST = tau2 P46 Cs/(1+L), G6_DR = P16/(1+L), G4_DR = P14 - P46 Cs P16/(1+L).
    """

    gears: GearPair | None  # the paper's gear pair (None: a described bench's, pipeline.model.benchfrf.bench_plant)
    tau2: float
    modal: ModalForm        # outputs (omega4, omega6), inputs (T1, T6)
    ol_freq_hz: np.ndarray  # damped natural frequencies of the oscillating open-loop modes [Hz]
    drive: Drive = IDEAL    # the drive around the PID (pipeline.model.drive): its loop closes through it
    pulse: PulseForm | None = None   # a sampled speed loop's view of the bench (pulse_form), else None

    def evaluate(self, omega: np.ndarray) -> np.ndarray:
        """Plant FRF at angular frequencies ``omega`` [rad/s] -> (2, 2, *omega.shape).

        Parameters
        ----------
        omega : ndarray
            Angular frequencies [rad/s], any shape.

        Returns
        -------
        (2, 2, *omega.shape) complex ndarray
            Rows omega4, omega6 [rad/s]; columns T1, T6 [N m].
        """
        return self.modal(omega)


def make_plant(params: BenchParameters, gears: GearPair, drive: Drive = IDEAL) -> Plant:
    """Build the :class:`Plant` of a gear pair (one 12x12 eigendecomposition).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    drive : Drive
        The drive around the PID whose loop the plant closes (default: the ideal drive of Eq. 6).

    Returns
    -------
    Plant
    """
    sys = open_loop(params, gears).select_outputs(("omega4", "omega6"))
    mf = modal_form(sys.A, sys.B, sys.C, sys.D)
    lam = mf.lam
    osc = lam[(lam.imag > 0) & (np.abs(lam) > 1e-9 * np.max(np.abs(lam)))]
    return Plant(gears=gears, tau2=stage_values(params, gears).tau2, modal=mf,
                 ol_freq_hz=np.sort(osc.imag / (2.0 * np.pi)), drive=drive,
                 pulse=pulse_form(params, gears, drive) if drive.sampled else None)


GainValue = float | np.ndarray


def _gain_columns(gains: Gains | np.ndarray) -> tuple[GainValue, GainValue, GainValue, GainValue]:
    """Kp, Ki, Kd, tF of one gain set (floats), or of rows [kp, ki, kd, tf] as (n_sets, 1) columns."""
    if isinstance(gains, Gains):
        return gains.kp, gains.ki, gains.kd, gains.tf
    g = np.asarray(gains, dtype=float).reshape(-1, 4)
    return g[:, 0:1], g[:, 1:2], g[:, 2:3], g[:, 3:4]


def pid_response(gains: Gains | np.ndarray, omega: np.ndarray) -> np.ndarray:
    """PID frequency response Cs(jw) = Kp + Ki/(jw) + Kd jw/(tF jw + 1) [N m/(rad/s)].

    Parameters
    ----------
    gains : Gains or (n_sets, 4) array_like
        One gain set, or rows of [kp, ki, kd, tf].
    omega : ndarray
        Angular frequencies [rad/s]: (n_freq,) shared by all sets, or (n_sets, k) one row per set.

    Returns
    -------
    ndarray
        Same shape as ``omega`` for a :class:`Gains`, else (n_sets, n_freq) or (n_sets, k).

    Notes
    -----
    Evaluated in real arithmetic: Re = Kp + Kd tF w^2 / (1 + tF^2 w^2), Im = -Ki/w + Kd w / (1 + tF^2 w^2).
    """
    w = np.asarray(omega, dtype=float)
    kp, ki, kd, tf = _gain_columns(gains)
    q = 1.0 / (1.0 + (tf * w) ** 2)
    out = np.empty(np.broadcast_shapes(np.shape(kp), w.shape), dtype=complex)
    out.real = kp + kd * tf * w * w * q
    out.imag = -ki / w + kd * w * q
    return out


def loop_terms(gains: Gains | np.ndarray, omega: np.ndarray, drive: Drive = IDEAL) -> tuple[np.ndarray, np.ndarray]:
    """The drive's feedback and reference paths ``(D M C_fb, D C_ref)`` [N m/(rad/s)] (:mod:`pipeline.model.drive`).

    Parameters
    ----------
    gains : Gains or (n_sets, 4) array_like
        One gain set, or rows of [kp, ki, kd, tf] (:func:`pid_response`).
    omega : ndarray
        Angular frequencies [rad/s]: (n_freq,) shared by all sets, or (n_sets, k).
    drive : Drive
        The drive; the ideal one gives ``(C_fb, C_fb)``, the PID of Eq. 6 twice.

    Returns
    -------
    feedback, reference : complex ndarray
        Shaped as :func:`pid_response`'s result.
    """
    c_fb = pid_response(gains, omega)
    if drive.ideal:
        return c_fb, c_fb
    w = np.asarray(omega, dtype=float)
    kp, ki, kd, tf = _gain_columns(gains)
    jw = 1j * w
    D, M, R = drive.responses(w)
    integral = ki / jw
    c_ref = (drive.setpoint_weight_p * kp + drive.setpoint_weight_d * kd * jw / (tf * jw + 1.0)) * R \
        + integral * (R if drive.reference_integrates == "filtered" else 1.0)
    return D * M * c_fb, D * c_ref


@dataclass(frozen=True, eq=False)
class PulseForm:
    """What a sampled speed loop sees of the bench: its samples of [theta6, omega6] per held command.

    The drive computes its command c_k at t_k = k T from the samples, applies it ``delay_s`` = ell T + d
    later (0 <= d < T) and holds it for T (zero-order hold); the torque lag and the bench are continuous.
    Each pole lam_i (residue R_i from the command to [theta6, omega6]) then contributes exactly
    (the step-invariant transform with a fractional delay)

        P_d(z) = z^-ell sum_i R_i (g0_i + g1_i z^-1) / (z - mu_i),   mu_i = exp(lam_i T),
        g0_i = (exp(lam_i (T - d)) - 1)/lam_i,   g1_i = exp(lam_i (T - d)) (exp(lam_i d) - 1)/lam_i.
    """

    T: float                # sample time [s]
    ell: int                # whole samples of the delay
    mu: np.ndarray          # (n,) discrete poles
    g0: np.ndarray          # (2, n) R_i g0_i: rows theta6 [rad/(N m)], omega6 [(rad/s)/(N m)]
    g1: np.ndarray          # (2, n) R_i g1_i

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """P_d(exp(j omega T)) at angular frequencies ``omega`` [rad/s] of any shape -> (2, *omega.shape)."""
        w = np.asarray(omega, dtype=float)
        out = pulse_values(self.mu[None], self.g0[None], self.g1[None], self.ell, self.T, w.reshape(1, -1))
        return out.reshape(2, *w.shape)


def pulse_values(mu: np.ndarray, g0: np.ndarray, g1: np.ndarray, ell: int, T: float, omega: np.ndarray
                 ) -> np.ndarray:
    """Stacked :class:`PulseForm` s at angular frequencies ``omega`` [rad/s].

    Parameters
    ----------
    mu : (p, n) complex ndarray
        The discrete poles of each of p plants.
    g0, g1 : (p, 2, n) complex ndarray
        Their weighted residues.
    ell : int
        Whole samples of the delay.
    T : float
        The sample time [s].
    omega : (p or 1, k) ndarray
        Angular frequencies [rad/s], per plant or shared.

    Returns
    -------
    (2, p, k) complex ndarray
        theta6 [rad/(N m)] and omega6 [(rad/s)/(N m)] per command.
    """
    zi = np.exp(-1j * omega * T)[..., None]                    # (rows, k, 1)
    inv = zi / (1.0 - mu[:, None, :] * zi)                     # 1/(z - mu), (rows, k, n)
    out = np.einsum("pon,pkn->opk", g0, inv) + np.einsum("pon,pkn->opk", g1, inv * zi)
    return out * zi[..., 0] ** ell


def pulse_form(params: BenchParameters, gears: GearPair, drive: Drive) -> PulseForm:
    """The :class:`PulseForm` of a gear pair through a sampled drive (``drive.sample_time_s`` > 0).

    The bench's open loop (Eq. 4) from T6, with the drive's torque lag in series, diagonalised once.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    drive : Drive
        A sampled drive.

    Returns
    -------
    PulseForm
    """
    A, b, _ = lagged_bench(open_loop(params, gears), drive)
    C = np.zeros((2, A.shape[0]))
    C[0, 5] = C[1, 11] = 1.0                         # theta6, omega6
    mf = modal_form(A, b, C, np.zeros((2, 1)))
    T = drive.sample_time_s
    ell, d = drive.delay_samples()
    lam = mf.lam
    g0 = (T - d) * exprel(lam * (T - d))
    g1 = np.exp(lam * (T - d)) * d * exprel(lam * d)
    R = mf.R[:, 0, :]
    return PulseForm(T=T, ell=ell, mu=np.exp(lam * T), g0=R * g0, g1=R * g1)


def sampled_terms(gains: Gains | np.ndarray, omega: np.ndarray, drive: Drive, pd: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sampled speed loop's feedback path, reference path and loop gain ``(Cs, Cref, L)``.

    The drive samples theta6, omega6 and the reference at t_k = k T (``drive.sample_time_s``) and runs
    Eq. 6 discretely: Ki on the sampled angle error (exact), Kp on the speed, Kd on the backward difference
    of the speed through the derivative filter, ``Dd(z) = (1 - 1/z)/(T + tF (1 - 1/z))``; the speed
    filter and the reference prefilter are first-order digital filters ``(1 - a)/(1 - a/z)`` with
    ``a = exp(-T/tau)``.  The command is held (and delayed) as :class:`PulseForm` says, through the
    continuous torque lag.  At z = exp(j omega T), with the hold's fundamental
    ``H = exp(-j omega delay) (1 - 1/z)/(j omega T)`` and the lag ``1/(1 + j omega torque_lag_s)``:

        Cs   = lag H M_d (Ki/(j omega) + Kp + Kd Dd),
        Cref = lag H ((b Kp + c Kd Dd) R_d + (Ki/(j omega)) (R_d, or 1 if theta_ref integrates the raw
               command)),
        L    = M_d (Ki P_theta + (Kp + Kd Dd) P_omega),

    ``P_theta``, ``P_omega`` the sampled bench (``pd``).  These give the response's fundamental (the
    component at the input's frequency; the hold adds components at omega + m 2 pi/T, which no FRF
    estimate at omega sees) exactly: :func:`closed_loop_curve` with ``L``.

    Parameters
    ----------
    gains : Gains or (n_sets, 4) array_like
        The PID (:func:`pid_response`).
    omega : ndarray
        Angular frequencies [rad/s] (:func:`pid_response`).
    drive : Drive
        A sampled drive.
    pd : (2, ...) complex ndarray
        :class:`PulseForm` at ``omega``.

    Returns
    -------
    Cs, Cref, L : complex ndarray
        Shaped as :func:`pid_response`'s result.
    """
    w = np.asarray(omega, dtype=float)
    kp, ki, kd, tf = _gain_columns(gains)
    T = drive.sample_time_s
    jw = 1j * w
    zi = np.exp(-jw * T)
    dd = (1.0 - zi) / (T + tf * (1.0 - zi))

    def digital(tau: float) -> np.ndarray | float:
        return 1.0 if tau == 0 else (1.0 - math.exp(-T / tau)) / (1.0 - math.exp(-T / tau) * zi)

    M, R = digital(drive.speed_filter_s), digital(drive.reference_filter_s)
    hold = np.exp(-jw * drive.delay_s) * (1.0 - zi) / (jw * T) / (1.0 + jw * drive.torque_lag_s)
    integral = ki / jw
    p_term = kp + kd * dd
    c_ref = (drive.setpoint_weight_p * kp + drive.setpoint_weight_d * kd * dd) * R \
        + integral * (R if drive.reference_integrates == "filtered" else 1.0)
    return hold * M * (integral + p_term), hold * c_ref, M * (ki * pd[0] + p_term * pd[1])


def sampled_closed_loop(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive, inp: str,
                        C: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """The fundamental FRF of any outputs ``C x`` of the bench to ``inp`` through a sampled drive.

    With the open loop's ``P_y1``, ``P_y6`` (the outputs from T1 and T6) and ``P_61`` (omega6 from T1),
    and :func:`sampled_terms`: ``y/w_ref = P_y6 Cref/(1+L)``, ``y/T1 = P_y1 - P_y6 Cs P_61/(1+L)``.

    Parameters
    ----------
    params, gears, gains, drive
        The bench, its gear pair, the PID and a sampled drive.
    inp : {"w_ref", "T1"}
        The input.
    C : (n_out, 12) ndarray
        Output rows over the open loop's states (Eq. 4).
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.

    Returns
    -------
    (n_out, k) complex ndarray
    """
    if inp not in ("w_ref", "T1"):
        msg = f"input: a sampled loop's closed-loop FRF is to w_ref or T1, got {inp!r}"
        raise ParameterError(msg)
    ol = open_loop(params, gears)
    f = check_freq(freq_hz)
    w = 2.0 * np.pi * f
    P = freqresp(ol.A, ol.B, np.vstack([C, np.eye(12)[11]]), np.zeros((C.shape[0] + 1, 2)), f)
    Cs, Cref, L = sampled_terms(gains, w, drive, pulse_form(params, gears, drive)(w))
    Py1, Py6, P61 = P[:-1, 0], P[:-1, 1], P[-1, 0]
    return Py6 * Cref / (1.0 + L) if inp == "w_ref" else Py1 - Py6 * Cs * P61 / (1.0 + L)


#: Plant channels (output, input) each closed-loop curve needs: output 0 = omega4, 1 = omega6; input 0 = T1,
#: 1 = T6.  P66 is always last.
CURVE_CHANNELS: dict[str, tuple[tuple[int, int], ...]] = {
    "G6_RST": ((1, 1),), "G4_RST": ((0, 1), (1, 1)), "G6_DR": ((1, 0), (1, 1)),
    "G4_DR": ((0, 0), (1, 0), (0, 1), (1, 1)),
}


def closed_loop_curve(name: str, P: list[np.ndarray], Cs: np.ndarray, tau2: float | np.ndarray,
                      Cref: np.ndarray | None = None, L: np.ndarray | None = None) -> np.ndarray:
    """One closed-loop curve from its plant channels (``CURVE_CHANNELS[name]``, P66 last) and the PID response.

    With L = P66 Cs: G6_RST = L/(1+L), G4_RST = tau2 P46 Cs/(1+L), G6_DR = P16/(1+L),
    G4_DR = P14 - P46 Cs P16/(1+L).  With a drive (:func:`pipeline.model.drive.loop_terms`), ``Cs`` is its
    feedback path and ``Cref`` its reference path, which replaces ``Cs`` in the numerators of the RST curves.

    Parameters
    ----------
    name : {"G6_RST", "G4_RST", "G6_DR", "G4_DR"}
        The curve.
    P : list of ndarray
        The plant channels of ``CURVE_CHANNELS[name]`` at the frequencies, P66 last.
    Cs : ndarray
        The PID's response C(j omega) [N m/(rad/s)], broadcasting against the channels.
    tau2 : float or ndarray
        The MT stage's overall ratio.
    Cref : ndarray, optional
        The reference path [N m/(rad/s)]; None: ``Cs`` (Eq. 6).
    L : ndarray, optional
        The loop gain, where it is not ``P66 Cs``: a sampled speed loop's (:func:`sampled_terms`), whose
        feedback sees the sampled speed; then G6_DR = P16 - P66 Cs P16/(1+L).

    Returns
    -------
    complex ndarray
        The curve at the frequencies (G*_RST dimensionless, G*_DR [(rad/s)/(N m)]).
    """
    sampled = L is not None
    if L is None:
        L = P[-1] * Cs
    if name == "G6_RST":
        return L / (1.0 + L) if Cref is None else P[-1] * Cref / (1.0 + L)
    if name == "G4_RST":
        return tau2 * P[0] * (Cs if Cref is None else Cref) / (1.0 + L)
    if name == "G6_DR":
        return P[0] - P[1] * Cs * P[0] / (1.0 + L) if sampled else P[0] / (1.0 + L)
    if name == "G4_DR":
        return P[0] - P[2] * Cs * P[1] / (1.0 + L)
    msg = f"curve: expected one of {', '.join(CURVE_CHANNELS)}, got {name!r}"
    raise ParameterError(msg)


def closed_loop_from_plant(P: np.ndarray, Cs: np.ndarray, tau2: float, Cref: np.ndarray | None = None,
                           L: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Closed-loop RST and DR FRFs from the plant FRF ``P`` (2, 2, ...) and the PID response ``Cs``.

    ``P[0]`` is omega4, ``P[1]`` omega6; ``P[:, 0]`` from T1, ``P[:, 1]`` from T6.  ``Cs`` broadcasts
    against ``P[i, j]``.  Returns G4_RST, G6_RST, G4_DR, G6_DR (see :func:`closed_loop_curve`).

    Parameters
    ----------
    P : (2, 2, ...) complex ndarray
        The plant FRF (rows omega4, omega6; columns T1, T6).
    Cs : complex ndarray
        The PID's response [N m/(rad/s)].
    tau2 : float
        The MT stage's overall ratio.
    Cref : complex ndarray, optional
        A drive's reference path (:func:`closed_loop_curve`); None: ``Cs``.
    L : complex ndarray, optional
        A sampled loop's loop gain (:func:`closed_loop_curve`); None: ``P66 Cs``.

    Returns
    -------
    dict of str to complex ndarray
        ``G4_RST``, ``G6_RST``, ``G4_DR``, ``G6_DR``, each of the shape of ``P[0, 0]``.
    """
    return {name: closed_loop_curve(name, [P[o, i] for o, i in chans], Cs, tau2, Cref, L)
            for name, chans in CURVE_CHANNELS.items()}


def speed_frf(sys: StateSpace, outputs: tuple[str, ...], inp: str, freq_hz: np.ndarray) -> np.ndarray:
    """FRFs of speeds ``outputs`` (``w1``..``w6``) to ``inp`` (``T1``, ``T6`` or, closed loop, ``w_ref``).

    ``w_ref`` drives the closed loop with the RST input vector [0, 1/(jW), 1, jW] of Eq. (12).

    Parameters
    ----------
    sys : StateSpace
        The open or closed loop.
    outputs : tuple of str
        Speed names, ``w1`` .. ``w6``.
    inp : {"T1", "T6", "w_ref"}
        The input.
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.

    Returns
    -------
    (len(outputs), k) complex ndarray
        [(rad/s)/(N m)] from a torque, dimensionless from ``w_ref``.
    """
    f = check_freq(freq_hz)
    names = tuple("omega" + o[1:] for o in outputs)
    bad = [o for o, n in zip(outputs, names, strict=True) if n not in sys.states[:12]]
    if bad:
        msg = f"output: expected speeds w1..w6, got {bad[0]!r}"
        raise ParameterError(msg)
    s = sys.select_outputs(names)
    if inp in s.inputs:
        j = s.inputs.index(inp)
        return freqresp(s.A, s.B[:, j : j + 1], s.C, s.D[:, j : j + 1], f)[:, 0]
    if inp == "w_ref" and s.inputs[1:] == ("theta_ref", "omega_ref", "alpha_ref"):
        H = freqresp(s.A, s.B[:, 1:], s.C, s.D[:, 1:], f)
        jw = 2j * np.pi * f
        return np.einsum("oif,if->of", H, np.stack([1.0 / jw, np.ones_like(jw), jw]))
    msg = f"input: {inp!r} is not an input of this system ({', '.join(s.inputs)})"
    raise ParameterError(msg)
