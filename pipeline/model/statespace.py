"""Mass, damping and stiffness matrices from Eq. (1), the open-loop (Eq. 4) and closed-loop (Eq. 6-9) state spaces.

Every matrix is assembled from the equations of motion, Eq. (1), not copied from the printed matrices,
which carry typesetting errors (``docs/model.md`` lists the errata).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values

OPEN_LOOP_STATES: tuple[str, ...] = (
    "theta1", "theta2", "theta3", "theta4", "theta5", "theta6",
    "omega1", "omega2", "omega3", "omega4", "omega5", "omega6",
)
CLOSED_LOOP_STATES: tuple[str, ...] = (*OPEN_LOOP_STATES, "alpha6_F", "alpha_ref_F")
OPEN_LOOP_INPUTS: tuple[str, ...] = ("T1", "T6")
CLOSED_LOOP_INPUTS: tuple[str, ...] = ("T1", "theta_ref", "omega_ref", "alpha_ref")


@dataclass(frozen=True, eq=False)
class StateSpace:
    """A continuous-time LTI system dx/dt = A x + B u, y = C x + D u (SI units; time in s).

    By default the outputs are the full state (``C`` = identity, ``D`` = 0).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def select_outputs(self, names: tuple[str, ...], scale: tuple[float, ...] | None = None) -> StateSpace:
        """Return the system whose outputs are the named states (each optionally scaled).

        Parameters
        ----------
        names : tuple of str
            State names (``theta1`` .. ``omega6``, and the closed loop's filter states).
        scale : tuple of float, optional
            A factor per output (default 1).

        Returns
        -------
        StateSpace
        """
        idx = [self.states.index(n) for n in names]
        C = np.zeros((len(names), self.n_states))
        C[np.arange(len(names)), idx] = 1.0 if scale is None else np.asarray(scale, dtype=float)
        return StateSpace(self.A, self.B, C, np.zeros((len(names), self.B.shape[1])),
                          self.states, self.inputs, tuple(names))


@dataclass(frozen=True, eq=False)
class MCK:
    """Second-order form of Eq. (2): M q'' + C q' + K q = E [T1, T6]."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    E: np.ndarray
    tau1: float
    tau2: float


def mck(params: BenchParameters, gears: GearPair, *, mt_contact: bool = True) -> MCK:
    """Assemble M, C, K and E of Eq. (2) from the equations of motion, Eq. (1).

    Parameters
    ----------
    params : BenchParameters
        Inertias [kg m^2], stiffnesses [N m/rad], damping [N m s/rad], ratios.
    gears : GearPair
        The engaged DCT (g1) and MT (g2) gears.
    mt_contact : bool
        ``False`` drops the MT stage spring k_GB2 (the teeth inside their backlash, no contact).

    Returns
    -------
    MCK
        Matrices in SI units (6x6, and E 6x2) plus the overall ratios tau1, tau2.
    """
    p = params
    sv = stage_values(p, gears)
    t1, t2, kgb1 = sv.tau1, sv.tau2, sv.k_GB1
    M = np.diag([p.I1, p.I2, p.I3, p.I4, p.I5, p.I6])

    # Stiffness: each spring contributes k * (a.q)^2 / 2 with a the spring's relative-twist vector.
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    springs = (
        (p.k_DMF, p.c_DMF, {0: 1.0, 1: -1.0}),            # k_DMF (th1 - th2)
        (kgb1, 0.0, {2: 1.0, 1: -1.0 / t1}),               # k_GB1 (th3 - th2/tau1)
        (p.k_SA1, p.c_SA1, {2: 1.0, 3: -1.0}),            # k_SA1 (th3 - th4)
        (p.k_SA2, p.c_SA2, {3: 1.0, 4: -1.0}),            # k_SA2 (th4 - th5)
        (p.k_GB2 if mt_contact else 0.0, 0.0, {4: 1.0, 5: -1.0 / t2}),  # k_GB2 (th5 - th6/tau2)
    )
    for k, c, twist in springs:
        a = np.zeros(6)
        for i, v in twist.items():
            a[i] = v
        K += k * np.outer(a, a)
        C += c * np.outer(a, a)
    # Absolute (to ground) damping; the gearbox damping acts on the absolute speed of th2 and th6 (Eq. 1).
    C += np.diag([p.c1, p.c2 + p.c_GB1 / t1**2, p.c3, p.c4, p.c5, p.c6 + p.c_GB2 / t2**2])
    E = np.zeros((6, 2))
    E[0, 0] = 1.0
    E[5, 1] = 1.0
    return MCK(M=M, C=C, K=K, E=E, tau1=t1, tau2=t2)


def open_loop(params: BenchParameters, gears: GearPair, *, mt_contact: bool = True) -> StateSpace:
    """Open-loop state space of Eq. (4), x = [theta1..6, omega1..6], u = [T1, T6] [N m].

    ``B_OL = [0; +M^-1 E]`` (the printed minus sign is an erratum).  ``mt_contact=False``: see :func:`mck`.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    mt_contact : bool
        Whether the MT stage's teeth are in contact (its spring acts).

    Returns
    -------
    StateSpace
        12 states, 2 inputs, the states as outputs.
    """
    return second_order_state_space(mck(params, gears, mt_contact=mt_contact))


def second_order_state_space(m: MCK) -> StateSpace:
    """The state space of M q'' + C q' + K q = E [T1, T6]: x = [q, q'], u = [T1, T6] (Eq. 4's form).

    Parameters
    ----------
    m : MCK
        Inertia, damping and stiffness matrices (6, 6) and the input map E (6, 2).

    Returns
    -------
    StateSpace
        12 states, 2 inputs.
    """
    Minv = np.diag(1.0 / np.diag(m.M))
    A = np.zeros((12, 12))
    A[:6, 6:] = np.eye(6)
    A[6:, :6] = -Minv @ m.K
    A[6:, 6:] = -Minv @ m.C
    B = np.zeros((12, 2))
    B[6:, :] = Minv @ m.E
    return StateSpace(A, B, np.eye(12), np.zeros((12, 2)), OPEN_LOOP_STATES, OPEN_LOOP_INPUTS,
                      OPEN_LOOP_STATES)


def closed_loop(params: BenchParameters, gears: GearPair, gains: Gains, *, mt_contact: bool = True,
                drive: Drive | None = None) -> StateSpace:
    """Closed-loop state space of Eq. (9): the bench with the M2 drive's speed PID (Eq. 6-7).

    States ``x_a = [theta1..6, omega1..6, alpha6_F, alpha_ref_F]`` (alpha = band-limited angular
    acceleration [rad/s^2]); inputs ``u_a = [T1 (N m), theta_ref (rad), omega_ref (rad/s),
    alpha_ref (rad/s^2)]``.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        Kp [N m/(rad/s)], Ki [N m/rad], Kd [N m/(rad/s^2)], tF [s].
    mt_contact : bool
        Whether the MT stage's teeth are in contact.
    drive : Drive, optional
        The drive around the PID (:mod:`pipeline.model.drive`); None: the ideal drive of Eq. 6.

    Returns
    -------
    StateSpace
        14 states (more with a drive), 4 inputs.

    Notes
    -----
    T6 = Kp (omega_ref - omega6) + Ki (theta_ref - theta6) + Kd (alpha_ref_F - alpha6_F), and
    tF d(alpha_F)/dt + alpha_F = alpha for both the reference and theta6, where alpha6 is the right-hand
    side of the sixth row of Eq. (1) with that T6: T6 depends on the filter state, so there is no
    algebraic loop.  ``mt_contact=False``: see :func:`mck`.
    """
    return close_speed_loop(open_loop(params, gears, mt_contact=mt_contact), gains, drive)


def pid_torque(gains: Gains) -> tuple[np.ndarray, np.ndarray]:
    """Rows (F, G) of the M2 torque in the closed loop: T6 = F x_a + G u_a [N m] (Eq. 6).

    Parameters
    ----------
    gains : Gains
        The drive PID.

    Returns
    -------
    F : (14,) ndarray
        Over the closed loop's states.
    G : (4,) ndarray
        Over its inputs.
    """
    F = np.zeros(14)
    F[5], F[11], F[12], F[13] = -gains.ki, -gains.kp, -gains.kd, gains.kd
    G = np.array([0.0, gains.ki, gains.kp, 0.0])
    return F, G


def close_speed_loop(ol: StateSpace, gains: Gains, drive: Drive | None = None) -> StateSpace:
    """Close the M2 drive's speed PID (Eq. 6-7) around an open-loop bench state space (Eq. 4).

    Parameters
    ----------
    ol : StateSpace
        The open loop of Eq. (4): 12 states, inputs [T1, T6].
    gains : Gains
        The drive PID.
    drive : Drive, optional
        The drive around the PID (:mod:`pipeline.model.drive`); None or the ideal drive: Eq. 6 as it is.

    Returns
    -------
    StateSpace
        The closed loop of Eq. (9): 14 states, inputs [T1, theta_ref, omega_ref, alpha_ref] (and the drive's
        own states after them, :func:`pipeline.model.drive.close_loop_with_drive`).
    """
    if drive is not None and drive.sampled:
        msg = (f"drive sample_time_s = {drive.sample_time_s:g}: a sampled speed loop has no continuous state space "
               f"(Eq. 9); its responses are pipeline.model.sampled's and pipeline.model.frf.sampled_terms'")
        raise ParameterError(msg)
    if drive is not None and not drive.ideal:
        return close_loop_with_drive(ol, gains, drive)
    n = 14
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    A[:12, :12] = ol.A
    b1 = ol.B[:, 0]  # column of T1
    b6 = ol.B[:, 1]  # column of T6
    F, G = pid_torque(gains)
    A[:12, :] += np.outer(b6, F)
    B[:12, :] += np.outer(b1, [1.0, 0.0, 0.0, 0.0]) + np.outer(b6, G)
    # filters: d(alpha6_F)/dt = (alpha6 - alpha6_F)/tF with alpha6 = row 11 of the closed-loop dynamics
    A[12, :] = A[11, :] / gains.tf
    A[12, 12] -= 1.0 / gains.tf
    B[12, :] = B[11, :] / gains.tf
    A[13, 13] = -1.0 / gains.tf
    B[13, 3] = 1.0 / gains.tf
    return StateSpace(A, B, np.eye(n), np.zeros((n, 4)), CLOSED_LOOP_STATES, CLOSED_LOOP_INPUTS,
                      CLOSED_LOOP_STATES)


def closed_loop_columns(ol: StateSpace, gains: Gains, drive: Drive | None, columns: np.ndarray) -> np.ndarray:
    """The closed loop's input columns of further open-loop inputs (external torques, forces on the bench).

    A column ``b`` of the open loop (12 rows: ``x' = A x + b w``) enters the closed loop as T1's column does,
    and wherever the loop reads the bench's acceleration (the derivative filter, through the drive) it sees
    ``b w`` too; closing the loop with ``b`` in T1's place gives that column, whatever the drive.

    Parameters
    ----------
    ol : StateSpace
        The open loop of Eq. 4 (12 states, inputs [T1, T6]).
    gains : Gains
        The PID of Eq. 6.
    drive : Drive or None
        The drive around it (None: the ideal drive).
    columns : (12, m) ndarray
        The open-loop input columns, m >= 1.

    Returns
    -------
    (n, m) ndarray
        Over the closed loop's n states (:func:`close_speed_loop`).
    """
    return np.column_stack([close_speed_loop(replace(ol, B=np.column_stack([b, ol.B[:, 1]])), gains, drive).B[:, 0]
                            for b in np.asarray(columns, dtype=float).T])


def close_loop_with_drive(ol: StateSpace, gains: Gains, drive: Drive) -> StateSpace:
    """The closed loop of an open-loop bench ``ol`` (12 states, inputs [T1, T6]) with the PID and an LTI drive.

    The states are the 14 of Eq. 9 (the derivative filters of the measured and of the reference
    acceleration) and, where the drive has them: ``theta6_m`` (the filtered angle of M2, whose rate is the
    filtered speed), ``theta_ref_F`` (the prefiltered reference angle), ``T6_applied`` (the lagged torque)
    and ``delay_1`` .. ``delay_6`` (the Pade approximant of the delay, :func:`pade_state_space`).
    The inputs are those of Eq. 9, ``[T1, theta_ref, omega_ref, alpha_ref]``, consistent (theta_ref the
    integral of omega_ref, alpha_ref its rate).

    Parameters
    ----------
    ol : StateSpace
        The open loop of Eq. 4.
    gains : Gains
        The PID of Eq. 6.
    drive : Drive
        The drive (a delay as a Pade approximant of order :data:`PADE_ORDER`).

    Returns
    -------
    StateSpace
        14 to 17 states, 4 inputs, every state an output.
    """
    f, _ = _drive_forms(ol, gains, drive)
    n = len(f.states)
    return StateSpace(f.A, f.B, np.eye(n), np.zeros((n, f.B.shape[1])), f.states, CLOSED_LOOP_INPUTS, f.states)


def m2_torque_rows(ol: StateSpace, gains: Gains, drive: Drive | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows (F, G) of the torque M2 applies, T6 = F x + G u, over the closed loop's states and inputs.

    With the ideal drive, :func:`pid_torque` (Eq. 6); with a torque lag, the lagged torque's state; else the
    drive's PID command.

    Parameters
    ----------
    ol : StateSpace
        The open loop (Eq. 4).
    gains : Gains
        The PID.
    drive : Drive, optional
        The drive (None: the ideal one).

    Returns
    -------
    F, G : ndarray
        Over :func:`close_speed_loop`'s states and its 4 inputs.
    """
    if drive is None or drive.ideal:
        return pid_torque(gains)
    _, T6 = _drive_forms(ol, gains, drive)
    return T6


def _drive_forms(ol: StateSpace, gains: Gains, drive: Drive) -> tuple[_Forms, tuple[np.ndarray, np.ndarray]]:
    """The loop through the drive as linear forms: its A and B, and the applied torque's form."""
    extra = [k for k, lag in (("theta6_m", drive.speed_filter_s), ("theta_ref_F", drive.reference_filter_s),
                              ("T6_applied", drive.torque_lag_s)) if lag > 0]
    if drive.delay_s > 0:
        extra += [f"delay_{i + 1}" for i in range(PADE_ORDER)]
    f = _Forms((*CLOSED_LOOP_STATES, *extra), CLOSED_LOOP_INPUTS)
    theta_m, omega_m = _measured(f, drive)
    theta_r, omega_rf, alpha_rf = _reference(f, drive)
    b, c, tf = drive.setpoint_weight_p, drive.setpoint_weight_d, gains.tf
    u = f.lin((gains.kp * b, omega_rf), (-gains.kp, omega_m), (gains.ki, theta_r), (-gains.ki, theta_m),
              (gains.kd * c, f.state("alpha_ref_F")), (-gains.kd, f.state("alpha6_F")))
    if drive.delay_s > 0:                            # the command delayed: a Pade approximant's states
        Ap, Bp, Cp, Dp = pade_state_space(drive.delay_s, PADE_ORDER)
        k = [f.states.index(f"delay_{i + 1}") for i in range(PADE_ORDER)]
        for r in range(PADE_ORDER):
            f.A[k[r], k] = Ap[r]
            f.A[k[r]] += Bp[r] * u[0]
            f.B[k[r]] += Bp[r] * u[1]
        z = np.zeros(len(f.states))
        z[k] = Cp
        command = f.lin((1.0, (z, np.zeros(len(f.inputs)))), (Dp, u))
    else:
        command = u
    T6 = f.state("T6_applied") if drive.torque_lag_s > 0 else command
    # the bench: x' = A_ol x + b1 T1 + b6 T6
    f.A[:12, :12] = ol.A
    f.A[:12, :] += np.outer(ol.B[:, 1], T6[0])
    f.B[:12, :] += np.outer(ol.B[:, 1], T6[1])
    f.B[:12, 0] += ol.B[:, 0]
    if drive.speed_filter_s > 0:
        f.lag("theta6_m", f.state("theta6"), drive.speed_filter_s)
        alpha_m = f.lin((1.0 / drive.speed_filter_s, f.state("omega6")), (-1.0 / drive.speed_filter_s, omega_m))
    else:
        alpha_m = f.rate("omega6")                   # the bench's own acceleration (row 11, T6 substituted)
    if drive.reference_filter_s > 0:
        f.lag("theta_ref_F", f.inp("theta_ref"), drive.reference_filter_s)
    if drive.torque_lag_s > 0:
        f.lag("T6_applied", command, drive.torque_lag_s)
    f.lag("alpha6_F", alpha_m, tf)
    f.lag("alpha_ref_F", alpha_rf, tf)
    return f, T6


#: The order of the Pade approximant that stands for a drive's delay in a state space (its time responses and
#: modes); its frequency responses and requirement metrics use the exact exp(-j omega delay).
PADE_ORDER = 6


def pade_state_space(delay: float, order: int = PADE_ORDER) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The [order/order] Pade approximant of exp(-s delay) as a state space (A, B, C, D), SISO.

    N(s)/D(s) with D(s) = sum_k c_k (s delay)^k, N(s) = sum_k (-1)^k c_k (s delay)^k and
    c_k = (2n - k)! n! / ((2n)! k! (n - k)!), in controllable canonical form in the scaled variable
    x = s delay (A = A_x/delay, B = B_x/delay): its coefficients stay of order 1/delay, where the form in s
    holds delay^-n (1e18 for 1 ms and order 6), and a matrix exponential of it is no longer accurate.

    Parameters
    ----------
    delay : float
        The delay [s], > 0.
    order : int
        The approximant's order n.

    Returns
    -------
    A : (n, n) ndarray
    B : (n,) ndarray
    C : (n,) ndarray
    D : float
    """
    from math import factorial

    n = order
    c = np.array([factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
                  for k in range(n + 1)])
    den = c                                               # ascending powers of x = s delay
    num = den * (-1.0) ** np.arange(n + 1)
    a, b = den / den[-1], num / den[-1]                   # monic denominator
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1] = -a[:-1]
    B = np.zeros(n)
    B[-1] = 1.0
    D = float(b[-1])
    C = b[:-1] - D * a[:-1]
    return A / delay, B / delay, C, D


#: A signal as a linear form: (row over the states, row over the inputs).
Form = tuple[np.ndarray, np.ndarray]


class _Forms:
    """Signals of a loop as linear forms ``(row over its states, row over its inputs)``, and its A and B."""

    def __init__(self, states: tuple[str, ...], inputs: tuple[str, ...]) -> None:
        self.states, self.inputs = states, inputs
        self.A, self.B = np.zeros((len(states), len(states))), np.zeros((len(states), len(inputs)))

    def state(self, k: str) -> Form:
        z = np.zeros(len(self.states))
        z[self.states.index(k)] = 1.0
        return z, np.zeros(len(self.inputs))

    def inp(self, k: str) -> Form:
        v = np.zeros(len(self.inputs))
        v[self.inputs.index(k)] = 1.0
        return np.zeros(len(self.states)), v

    def lin(self, *terms: tuple[float, Form]) -> Form:
        return (sum((c * t[0] for c, t in terms), np.zeros(len(self.states))),
                sum((c * t[1] for c, t in terms), np.zeros(len(self.inputs))))

    def rate(self, k: str) -> Form:
        """The state's derivative as it stands in A and B."""
        i = self.states.index(k)
        return self.A[i].copy(), self.B[i].copy()

    def lag(self, k: str, of: Form, tau: float) -> None:
        """State ``k`` a first-order lag of ``of``: k' = (of - k)/tau."""
        i = self.states.index(k)
        self.A[i], self.B[i] = self.lin((1.0 / tau, of), (-1.0 / tau, self.state(k)))


def _measured(f: _Forms, drive: Drive) -> tuple[Form, Form]:
    """theta_m = M theta6 and its rate omega_m (the fed-back angle and speed)."""
    if drive.speed_filter_s > 0:
        tau = drive.speed_filter_s
        return f.state("theta6_m"), f.lin((1.0 / tau, f.state("theta6")), (-1.0 / tau, f.state("theta6_m")))
    return f.state("theta6"), f.state("omega6")


def _reference(f: _Forms, drive: Drive) -> tuple[Form, Form, Form]:
    """The integral term's angle, the prefiltered speed and its rate (the D term's reference acceleration)."""
    theta_ref, omega_ref = f.inp("theta_ref"), f.inp("omega_ref")
    if drive.reference_filter_s > 0:
        tau, theta_rf = drive.reference_filter_s, f.state("theta_ref_F")
        omega_rf = f.lin((1.0 / tau, theta_ref), (-1.0 / tau, theta_rf))
        alpha_rf = f.lin((1.0 / tau, omega_ref), (-1.0 / tau, omega_rf))
    else:
        theta_rf, omega_rf, alpha_rf = theta_ref, omega_ref, f.inp("alpha_ref")
    return (theta_rf if drive.reference_integrates == "filtered" else theta_ref), omega_rf, alpha_rf
