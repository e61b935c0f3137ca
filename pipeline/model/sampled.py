"""A sampled speed loop at its sample instants: the discrete closed loop, its step response and its modes.

The drive of :mod:`pipeline.model.drive` with ``sample_time_s`` = T > 0 computes its command c_k at
t_k = k T from the samples of theta6 and omega6 (through its digital speed filter) and of the reference
(through its digital prefilter), applies it ``delay_s`` = ell T + d later and holds it over T; the torque
lag and the bench are continuous.  Over one period the bench advances exactly,

    x_{k+1} = Phi x_k + G0 c_{k-ell} + G1 c_{k-ell-1} + Gd T1_k,
    Phi = exp(A T),  G0 = int_0^{T-d} exp(A s) ds b,  G1 = exp(A (T-d)) int_0^d exp(A s) ds b,

and the controller (:func:`pipeline.model.frf.sampled_terms`, written as difference equations) closes
the loop: z_{k+1} = Phi_cl z_k + B u_k over the state z = [x, the commands held back, the filters' and
derivatives' last values] and the inputs u_k = [theta_ref(t_k), omega_ref(t_k), T1 over each of N
sub-steps of the period].  Lifted to the period, the loop is linear and time-invariant, and a test of
any inputs is simulated by a vectorised scan over the periods; the bench's states at every sub-step
t_k + j T/N follow exactly from z_k and u_k.  The modes are the eigenvalues mu of Phi_cl as
lam = ln(mu)/T (the commands held back add mu = 0, which is no mode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from pipeline.errors import ParameterError
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.model.statespace import StateSpace, open_loop

#: The controller's memory, after the bench's states and the commands held back.
_MEMORY = ("theta_m", "omega_m", "D_m", "theta_r", "omega_r", "D_r")


@dataclass(frozen=True, eq=False)
class DiscreteLoop:
    """The sampled loop over one drive period of N sub-steps h = T/N (module doc).

    ``z_{k+1} = Phi z_k + B u_k`` with ``u_k = [theta_ref(t_k), omega_ref(t_k), T1 over each sub-step,
    further held inputs]`` (n_u = 2 + N + m), and the bench's states at t_k + j h
    ``x_j = C[j] z_k + D[j] u_k``, the torque M2 applies there ``T6_j = F[j] z_k + G[j] u_k``.

    Attributes
    ----------
    Phi, B : ndarray
        (nz, nz), (nz, n_u).
    C, D : ndarray
        (N, n_x, nz), (N, n_x, n_u): the bench's states [theta1..6, omega1..6, (T6 applied)].
    F, G : ndarray
        (N, nz), (N, n_u) [N m].
    states : tuple of str
        The names of z.
    T : float
        The period [s].
    """

    Phi: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    G: np.ndarray
    states: tuple[str, ...]
    T: float

    @property
    def substeps(self) -> int:
        """N, the sub-steps per period."""
        return self.C.shape[0]


def _hold(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(exp(A t), int_0^t exp(A s) ds B), from one exponential of the augmented matrix (A may be singular)."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * t)
    return E[:n, :n], E[:n, n:]


def lagged_bench(ol: StateSpace, drive: Drive, held: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An open-loop bench (Eq. 4, inputs [T1, T6]) with the drive's torque lag as a 13th state.

    Parameters
    ----------
    ol : StateSpace
        The open loop (12 states, inputs [T1, T6]).
    drive : Drive
        The drive (its ``torque_lag_s``).
    held : (12, m) ndarray, optional
        Further open-loop input columns.

    Returns
    -------
    A : (n, n) ndarray
        theta1..6, omega1..6 first, then the lagged torque if there is a lag.
    b : (n, 1) ndarray
        The command's column.
    held : (n, 1 + m) ndarray
        T1's column and those of ``held``.
    """
    A, b6 = ol.A, ol.B[:, 1]
    b1 = ol.B[:, :1] if held is None else np.column_stack([ol.B[:, 0], held])
    if drive.torque_lag_s == 0:
        return A, b6[:, None], b1
    tau, n = drive.torque_lag_s, A.shape[0]
    Ap = np.zeros((n + 1, n + 1))
    Ap[:n, :n], Ap[:n, n], Ap[n, n] = A, b6, -1.0 / tau
    bc = np.zeros((n + 1, 1))
    bc[n, 0] = 1.0 / tau
    return Ap, bc, np.vstack([b1, np.zeros((1, b1.shape[1]))])


def discrete_loop(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive, substeps: int = 1, *,
                  ol: StateSpace | None = None, held: np.ndarray | None = None) -> DiscreteLoop:
    """The sampled loop of a gear pair over one period of ``substeps`` sub-steps (module doc).

    ``ol``: the open loop to close (default Eq. 4 of ``params`` and ``gears``; the HiL passes its large-signal
    bench); ``held``: further open-loop input columns (12 rows; the HiL's flank force and losses), held over
    the whole period, after T1's in the inputs.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        The PID of Eq. 6.
    drive : Drive
        A sampled drive (``sample_time_s`` > 0).
    substeps : int
        N >= 1: the sub-steps per period at which T1 is held and the bench's states are given.

    Returns
    -------
    DiscreteLoop
    """
    if not drive.sampled:
        msg = "discrete loop: the drive has no sample_time_s (a continuous loop is pipeline.model.statespace's)"
        raise ParameterError(msg)
    T, N = drive.sample_time_s, int(substeps)
    h = T / N
    ell, d = drive.delay_samples()
    A, bc, bd = lagged_bench(open_loop(params, gears) if ol is None else ol, drive, held)
    n_p, n_held = A.shape[0], bd.shape[1] - 1
    names = (*(f"x{i}" for i in range(n_p)), *(f"c_minus_{j + 1}" for j in range(ell + 1)), *_MEMORY)
    nz, nu = len(names), 2 + N + n_held
    # every signal as a row over v = [z_k, u_k]
    def e(i: int) -> np.ndarray:
        v = np.zeros(nz + nu)
        v[i] = 1.0
        return v

    def z(name: str) -> np.ndarray:
        return e(names.index(name))

    theta_ref, omega_ref = e(nz), e(nz + 1)
    x = np.eye(n_p, nz + nu)
    am, ar = (math.exp(-T / tau) if tau > 0 else 0.0 for tau in (drive.speed_filter_s, drive.reference_filter_s))
    theta_m = am * z("theta_m") + (1 - am) * x[5]
    omega_m = am * z("omega_m") + (1 - am) * x[11]
    theta_r = ar * z("theta_r") + (1 - ar) * theta_ref
    omega_r = ar * z("omega_r") + (1 - ar) * omega_ref
    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    D_m = (tf * z("D_m") + kd * (omega_m - z("omega_m"))) / (T + tf)
    D_r = (tf * z("D_r") + drive.setpoint_weight_d * kd * (omega_r - z("omega_r"))) / (T + tf)
    theta_i = theta_r if drive.reference_integrates == "filtered" else theta_ref
    c = ki * (theta_i - theta_m) + kp * (drive.setpoint_weight_p * omega_r - omega_m) + D_r - D_m
    c_now = c if ell == 0 else z(f"c_minus_{ell}")          # c_{k-ell}, from t_k + d
    c_old = z(f"c_minus_{ell + 1}")                          # c_{k-ell-1}, until t_k + d
    C, F = np.empty((N, n_p, nz + nu)), np.empty((N, nz + nu))
    for j in range(N):                                       # the sub-steps of one period (N is small)
        C[j] = x
        held = c_old if j * h < d else c_now
        F[j] = x[n_p - 1] if drive.torque_lag_s > 0 else held
        t0, t1 = j * h, (j + 1) * h
        E, Gd = _hold(A, bd, h)
        x = E @ x + np.outer(Gd[:, 0], e(nz + 2 + j))
        for i in range(n_held):
            x = x + np.outer(Gd[:, 1 + i], e(nz + 2 + N + i))
        if t1 <= d or t0 >= d:                               # one command over the sub-step
            x = x + np.outer(_hold(A, bc, h)[1][:, 0], c_old if t1 <= d else c_now)
        else:                                                # the command changes at t_k + d within it
            E2, G2 = _hold(A, bc, t1 - d)
            x = x + np.outer((E2 @ _hold(A, bc, d - t0)[1])[:, 0], c_old) + np.outer(G2[:, 0], c_now)
    nxt = np.zeros((nz, nz + nu))
    nxt[:n_p] = x
    nxt[n_p] = c
    for j in range(1, ell + 1):
        nxt[n_p + j] = z(f"c_minus_{j}")
    for name, form in zip(_MEMORY, (theta_m, omega_m, D_m, theta_r, omega_r, D_r), strict=True):
        nxt[names.index(name)] = form
    return DiscreteLoop(Phi=nxt[:, :nz], B=nxt[:, nz:], C=C[:, :, :nz], D=C[:, :, nz:], F=F[:, :nz], G=F[:, nz:],
                        states=names, T=T)


def simulate_sampled(loop: DiscreteLoop, theta_ref: np.ndarray, omega_ref: np.ndarray, T1: np.ndarray,
                     z0: np.ndarray | None = None, held: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The bench's states and M2's torque at every sub-step, from the drive's references and T1.

    Parameters
    ----------
    loop : DiscreteLoop
        The loop, N sub-steps per period.
    theta_ref, omega_ref : (K,) ndarray
        The references at the drive's instants t_k [rad, rad/s].
    T1 : (K N,) ndarray
        M1's torque over each sub-step [N m].
    z0 : (nz,) ndarray, optional
        The loop's state at t_0 (default: zero).
    held : (K, m) ndarray, optional
        The loop's further held inputs over each period (:func:`discrete_loop`'s ``held`` columns), in their
        units; required when the loop has them.

    Returns
    -------
    x : (K N, n_x) ndarray
        The bench's states at t_0 + i h.
    T6 : (K N,) ndarray
        M2's applied torque there [N m].
    """
    from pipeline.signals.simulate import scan_run

    N, K = loop.substeps, theta_ref.size
    u = np.column_stack([theta_ref, omega_ref, np.asarray(T1, dtype=float).reshape(K, N),
                         *([] if held is None else [np.asarray(held, dtype=float).reshape(K, -1)])])
    if u.shape[1] != loop.B.shape[1]:
        msg = (f"simulate_sampled: the loop has {loop.B.shape[1] - 2 - N} further held inputs, "
               f"{u.shape[1] - 2 - N} given")
        raise ParameterError(msg)
    Z = scan_run(loop.Phi, loop.B, u, np.zeros(loop.Phi.shape[0]) if z0 is None else z0)
    x = np.einsum("jxn,kn->kjx", loop.C, Z) + np.einsum("jxu,ku->kjx", loop.D, u)
    T6 = Z @ loop.F.T + u @ loop.G.T
    return x.reshape(K * N, -1), T6.reshape(K * N)


def steady_motion(loop: DiscreteLoop, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """The loop's state at t_0 in the steady motion under the inputs u_k = u0 + k u1 (u1 per period).

    z_k = z0 + k z1: (I - Phi) z1 = B u1 and (I - Phi) z0 = B u0 - z1 (least squares where I - Phi is
    singular).  A ramp of theta_ref at omega_ref has u1[0] = omega_ref T.

    Parameters
    ----------
    loop : DiscreteLoop
        The loop.
    u0, u1 : (n_u,) ndarray
        The inputs at t_0 and their change per period.

    Returns
    -------
    (nz,) ndarray
        z0.
    """
    M = np.eye(loop.Phi.shape[0]) - loop.Phi
    z1 = np.linalg.lstsq(M, loop.B @ u1, rcond=None)[0]
    return np.linalg.lstsq(M, loop.B @ u0 - z1, rcond=None)[0]


def ramp_inputs(loop: DiscreteLoop, omega_ref: float, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u0, u1) of :func:`steady_motion` for a reference ramp at ``omega_ref`` [rad/s] from theta_ref = 0.

    The ``held`` inputs (T1 over each sub-step, then any further ones) stay constant.

    Parameters
    ----------
    loop : DiscreteLoop
        The loop.
    omega_ref : float
        [rad/s]
    held : (n_u - 2,) ndarray
        The held inputs.

    Returns
    -------
    u0, u1 : (n_u,) ndarray
    """
    u0 = np.concatenate([[0.0, omega_ref], held])
    u1 = np.zeros_like(u0)
    u1[0] = omega_ref * loop.T
    return u0, u1


def loop_eigenvalues(loop: DiscreteLoop) -> tuple[np.ndarray, np.ndarray]:
    """The loop's modes as continuous eigenvalues lam = ln(mu)/T [1/s] and their eigenvectors (over z).

    The commands held back (mu = 0) are no modes and are left out.

    Parameters
    ----------
    loop : DiscreteLoop
        The loop.

    Returns
    -------
    lam : (m,) complex ndarray
        [1/s]
    V : (nz, m) complex ndarray
    """
    mu, V = np.linalg.eig(loop.Phi)
    keep = np.abs(mu) > 1e-12
    return np.log(mu[keep].astype(complex)) / loop.T, V[:, keep]
