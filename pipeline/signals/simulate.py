"""Time-domain simulation of linear and piecewise-linear (backlash) state spaces, exact for ZOH inputs.

The linear simulator discretises in modal coordinates: with A = V diag(lam) V^-1 (after an exact
power-of-two balancing), each mode obeys z[k+1] = exp(lam dt) z[k] + dt exprel(lam dt) (V^-1 B u)[k], which
is the zero-order-hold discretisation of the system, run as a first-order recursive filter
(``scipy.signal.lfilter``) per mode: a Python loop over at most n/2 + (real poles) modes, never over
samples.  A conjugate pair is run once and doubled.  Where the eigenbasis is too ill-conditioned for
that, a vectorised doubling scan over the exact ZOH matrices takes over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from pipeline.errors import ParameterError
from pipeline.model.linalg import balanced_eig, exprel

#: Eigenbasis condition number above which the modal simulator hands over to the doubling scan.
MODAL_COND_MAX = 1e8


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: Ad = exp(A dt), Bd = int_0^dt exp(A s) ds B.

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    dt : float
        The step [s].

    Returns
    -------
    Ad : (n, n) ndarray
    Bd : (n, m) ndarray
    """
    n, m = A.shape[0], B.shape[1]
    Z = np.zeros((n + m, n + m))
    Z[:n, :n] = A * dt
    Z[:n, n:] = B * dt
    E = scipy.linalg.expm(Z)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True, eq=False)
class ModalDiscrete:
    """Real modal ZOH discretisation of (A, B) at step ``dt`` [s].

    The modal coordinates q are real: one per real pole (z itself) and two per conjugate pair (Re z, Im z
    of the mode with Im(lam) > 0).  Each obeys a real recursion driven by ``P @ [u[k]; u[k-1]]``:
    first order ``q[k+1] = lam q[k] + ...`` for a real pole, and, for a pair, the all-pole second-order
    filter ``1 / (1 - 2 Re(lam) q^-1 + |lam|^2 q^-2)`` applied to the real and imaginary parts of
    ``w[k] - conj(lam) w[k-1]`` (w the complex modal drive), which yields Re z and Im z exactly.
    """

    dt: float
    scale: np.ndarray     # balancing: x = scale * xb
    lam_d: np.ndarray     # (n_modes,) discrete poles, one per real pole or conjugate pair
    is_pair: np.ndarray   # (n_modes,) bool
    rows: np.ndarray      # (n_modes,) first row of each mode in q
    P: np.ndarray         # (n_q, 2 n_in) real: filter inputs from [u[k]; u[k-1]]
    X: np.ndarray         # (n, n_q) real: states (unbalanced) from q
    W: np.ndarray         # (n_modes, n) complex rows of V^-1 (balanced coordinates), for the initial state
    cond: float


def modal_discrete(A: np.ndarray, B: np.ndarray, dt: float) -> ModalDiscrete:
    """Diagonalise (A, B) for simulation at step ``dt`` [s].

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    dt : float
        The step [s].

    Returns
    -------
    ModalDiscrete
        Eigenvalues, eigenbasis and the discretised input, for :func:`simulate`.
    """
    e = balanced_eig(A)
    lam, V, Winv, s, cond = e.lam, e.V, e.Vinv, e.scale, e.cond
    tol = 1e-12 * max(1.0, float(np.abs(lam).max()))
    keep = lam.imag >= -tol
    pair = (lam.imag > tol)[keep]
    lam_c = lam[keep]
    V, Winv = V[:, keep], Winv[keep]
    lam_d = np.exp(lam_c * dt)
    n_in = B.shape[1]
    G = (dt * exprel(lam_c * dt))[:, None] * (Winv @ (np.asarray(B, dtype=float) / s[:, None]))
    n_q = int(np.sum(np.where(pair, 2, 1)))
    P = np.zeros((n_q, 2 * n_in))
    X = np.zeros((A.shape[0], n_q))
    rows = np.zeros(lam_c.size, dtype=int)
    r = 0
    for i in range(lam_c.size):
        rows[i] = r
        if pair[i]:
            lr, li = lam_d[i].real, lam_d[i].imag
            gr, gi = G[i].real, G[i].imag
            P[r, :n_in], P[r, n_in:] = gr, -lr * gr - li * gi           # Re(w[k] - conj(lam) w[k-1])
            P[r + 1, :n_in], P[r + 1, n_in:] = gi, -lr * gi + li * gr   # Im(...)
            X[:, r], X[:, r + 1] = 2.0 * V[:, i].real, -2.0 * V[:, i].imag
            r += 2
        else:
            P[r, :n_in] = G[i].real
            X[:, r] = V[:, i].real
            r += 1
    return ModalDiscrete(dt=dt, scale=s, lam_d=lam_d, is_pair=pair, rows=rows, P=P, X=X * s[:, None],
                         W=Winv, cond=cond)


def _modal_run(md: ModalDiscrete, u: np.ndarray, x0: np.ndarray, C: np.ndarray | None = None
               ) -> np.ndarray:
    """States (or outputs C x) at samples 0..N-1 of the modal simulation from x[0] = x0 -> (N, n_out)."""
    N, n_in = u.shape
    z0 = md.W @ (x0 / md.scale)
    # filter inputs for steps 0..N-2: P1 u[k] + P2 u[k-1], with u[-1] = 0 (transposed views: no copy)
    F = md.P[:, :n_in] @ u[:-1].T
    if N > 2 and np.any(md.P[:, n_in:]):
        F[:, 1:] += md.P[:, n_in:] @ u[:-2].T
    Q = np.empty((md.P.shape[0], N))
    for i in range(md.lam_d.size):
        r = md.rows[i]
        lam = md.lam_d[i]
        if md.is_pair[i]:
            a1, a2 = -2.0 * lam.real, abs(lam) ** 2
            zm1 = z0[i] / lam                      # z[-1], with w[-1] = 0
            y1 = np.array([z0[i].real, z0[i].imag])
            y2 = np.array([zm1.real, zm1.imag])
            Q[r : r + 2, 0] = y1
            if N > 1:
                zi = np.column_stack([-a1 * y1 - a2 * y2, -a2 * y1])
                Q[r : r + 2, 1:] = scipy.signal.lfilter([1.0], [1.0, a1, a2], F[r : r + 2], axis=-1, zi=zi)[0]
        else:
            q0 = z0[i].real
            Q[r, 0] = q0
            if N > 1:
                Q[r, 1:] = scipy.signal.lfilter([1.0], [1.0, -lam.real], F[r], zi=[lam.real * q0])[0]
    Xo = md.X if C is None else C @ md.X
    return (Xo @ Q).T


def scan_run(Ad: np.ndarray, Bd: np.ndarray, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """States by a vectorised doubling scan of x[k+1] = Ad x[k] + Bd u[k] (no eigenbasis needed).

    Parameters
    ----------
    Ad, Bd : ndarray
        (n, n) and (n, n_in) discrete-time matrices.
    u : (N, n_in) ndarray
        The inputs.
    x0 : (n,) ndarray
        x[0].

    Returns
    -------
    (N, n) ndarray
        x[0..N-1].
    """
    N = u.shape[0]
    s = np.empty((N, Ad.shape[0]))
    s[0] = x0
    s[1:] = u[:-1] @ Bd.T
    P = Ad.copy()
    step = 1
    while step < N:
        s[step:] = s[step:] + s[:-step] @ P.T
        P = P @ P
        step *= 2
    return s


def simulate(A: np.ndarray, B: np.ndarray, u: np.ndarray, dt: float, x0: np.ndarray | None = None,
             *, C: np.ndarray | None = None, method: str = "auto") -> np.ndarray:
    """Simulate dx/dt = A x + B u with ``u`` held constant over each step (ZOH), exactly.

    Parameters
    ----------
    A, B : ndarray
        (n, n) and (n, n_in) continuous-time matrices (time in s).
    u : (N, n_in) array_like
        Input samples; u[k] acts on [k dt, (k+1) dt).
    dt : float
        Step [s].
    x0 : (n,) array_like, optional
        State at t = 0 (default zero).
    C : (n_out, n) array_like, optional
        Return the outputs C x instead of the states (cheaper when n_out < n).
    method : {"auto", "modal", "scan"}
        ``auto``: modal unless its eigenbasis is ill-conditioned.

    Returns
    -------
    (N, n) or (N, n_out) ndarray
        States (or outputs) at t = k dt, k = 0..N-1 (x[0] = x0), as ``scipy.signal.dlsim`` on the ZOH
        system.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if u.shape[1] != B.shape[1]:
        msg = f"inputs: expected {B.shape[1]} columns, got {u.shape[1]}"
        raise ParameterError(msg)
    if not dt > 0:
        msg = f"dt: the time step must be > 0 s, got {dt}"
        raise ParameterError(msg)
    x0 = np.zeros(A.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
    if method not in ("auto", "modal", "scan"):
        msg = f"method: expected 'auto', 'modal' or 'scan', got {method!r}"
        raise ParameterError(msg)
    if method != "scan":
        md = modal_discrete(A, B, dt)
        if method == "modal" or md.cond <= MODAL_COND_MAX:
            return _modal_run(md, u, x0, None if C is None else np.asarray(C, dtype=float))
    Ad, Bd = zoh(A, B, dt)
    x = scan_run(Ad, Bd, u, x0)
    return x if C is None else x @ np.asarray(C, dtype=float).T


@dataclass(frozen=True, eq=False)
class Regime:
    """One linear regime of a piecewise-linear system: dx/dt = A x + B u + f."""

    A: np.ndarray
    B: np.ndarray
    f: np.ndarray


def simulate_deadband(regimes: dict[int, Regime], twist: np.ndarray, clearance: float, u: np.ndarray,
                      dt: float, x0: np.ndarray, *, window: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a system whose spring has a dead band (backlash), switching regimes at the samples.

    Parameters
    ----------
    regimes : dict
        ``+1``: contact on the positive flank, ``0``: free (inside the clearance), ``-1``: negative flank.
    twist : (n,) ndarray
        Row that gives the spring's twist delta = twist @ x [rad].
    clearance : float
        Total angular clearance b [rad]; the spring carries torque only for |delta| > b/2.
    u : (N, n_in) ndarray
        Inputs (ZOH), as for :func:`simulate`.
    dt : float
        Step [s].
    x0 : (n,) ndarray
        Initial state.
    window : int
        Samples simulated ahead before looking for the next regime change.

    Returns
    -------
    x : (N, n) ndarray
        States.
    regime : (N,) int8 ndarray
        Regime in force over each step.

    Notes
    -----
    Within a regime the simulation is exact (ZOH); a change of regime takes effect at the first sample
    where the twist has crossed the flank, so the switching instant is resolved to one step.
    """
    u = np.asarray(u, dtype=float)
    mds = {r: modal_discrete(g.A, np.column_stack([g.B, g.f]), dt) for r, g in regimes.items()}
    return _deadband_run(mds, np.column_stack([u, np.ones(u.shape[0])]), twist, clearance,
                         np.asarray(x0, dtype=float), window)


def _regime_of(delta: np.ndarray, current: np.ndarray, clearance: float) -> np.ndarray:
    """The regime (+1, 0, -1) of each twist ``delta`` [rad]; ``current`` where no free band decides (b = 0)."""
    half = 0.5 * clearance
    out = np.where(delta > half, 1, np.where(delta < -half, -1, 0))
    if clearance == 0.0:       # no free band: stay on the current flank at delta == 0
        out = np.where(delta == 0.0, current, out)
    return out


def _deadband_run(mds: dict[int, ModalDiscrete], u1: np.ndarray, twist: np.ndarray, clearance: float, state: np.ndarray,
                  window: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`simulate_deadband` on the regimes' discretisations ``mds``, inputs ``u1`` (N, n_in + 1)."""
    N = u1.shape[0]
    x = np.empty((N, state.size))
    reg = np.empty(N, dtype=np.int8)
    k = 0
    r = int(_regime_of(np.array([twist @ state]), np.array([1]), clearance)[0])
    w = window
    while k < N:
        end = min(N, k + w + 1)                 # simulate states k .. end-1
        seg = _modal_run(mds[r], u1[k:end], state)
        d = seg @ twist
        other = _regime_of(d, np.full(d.shape, r), clearance) != r
        other[0] = False
        hits = np.flatnonzero(other)
        if hits.size:
            j = int(hits[0])                    # first sample in another regime
            x[k:k + j] = seg[:j]
            reg[k:k + j] = r
            k += j
            state = seg[j]
            r = int(_regime_of(d[j : j + 1], np.array([r]), clearance)[0])
            w = window
        elif end == N:
            x[k:] = seg
            reg[k:] = r
            k = N
        else:
            x[k:end - 1] = seg[:-1]
            reg[k:end - 1] = r
            k = end - 1
            state = seg[-1]
            w = min(4 * w, 1 << 20)
    return x, reg

