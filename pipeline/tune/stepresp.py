"""Time-domain metrics of many gain sets at once: the Fig. 24 reference and T1 steps in closed form.

The closed loop of Eq. (9) is linear, so the responses of theta6' to a speed-reference step and to a
T1 step are sums of its modes.  With ``A = V diag(lam) V^-1`` and the reference step of height 1
(theta_ref a unit ramp, omega_ref a unit step, alpha_ref a unit impulse):

    y_ref(t) = c [ e^{lam t} w_alpha + (e^{lam t} - 1)/lam w_omega + (e^{lam t} - 1 - lam t)/lam^2 w_theta ]
    y_T1(t)  = c (e^{lam t} - 1)/lam w_T1

with ``c = C V`` and ``w = V^-1 B``.  Every gain set's closed loop is built and diagonalised in one
batched call, and the responses are evaluated on a uniform time grid for all sets together (no loop over
samples).  The metrics use the definitions of :func:`pipeline.signals.stepinfo.stepinfo` and
:func:`~pipeline.signals.stepinfo.disturbance_info` on the scenario of
:func:`pipeline.tune.timecheck.delayed_step_check` (a 10 rad/s step at 20 rad/s, then a 20 N m T1 step
2 s later, measured over 3 s): they equal that simulation's to its sampling (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.model.drive import IDEAL, Drive
from pipeline.model.linalg import balanced_eig
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.statespace import open_loop

#: The time-domain metrics (reference step of theta6', then its response to the T1 step); their units are
#: in :data:`pipeline.model.requirements.METRIC_UNITS`.
TIME_METRICS: tuple[str, ...] = (
    "step_overshoot_pct", "step_rise_time_s", "step_settling_time_s", "dist_peak_deviation_pct",
    "dist_recovery_time_s",
)
_CHUNK_ELEMENTS = 2_000_000      # complex elements of one (sets, times, modes) block: 32 MB


@dataclass(frozen=True, slots=True)
class Scenario:
    """The Fig. 24 check: a speed step, then a T1 step (SI units).

    Attributes
    ----------
    speed : float
        Speed before the reference step [rad/s].
    step : float
        Height of the reference step [rad/s].
    torque_step : float
        Height of the T1 step [N m].
    delay : float
        Time from the reference step to the T1 step [s]: the step metrics' window.
    after : float
        Time measured after the T1 step [s].
    fs : float
        Rate of the time grid [Hz].
    settling_band : float
        Settling band of the step, and the recovery band of the T1 step, as a fraction of ``step``.
    """

    speed: float = 20.0
    step: float = 10.0
    torque_step: float = 20.0
    delay: float = 2.0
    after: float = 3.0
    fs: float = 1000.0
    settling_band: float = 0.02


FIG24 = Scenario()


def closed_loop_batch(params: BenchParameters, gears: GearPair, gains: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The 14-state closed loop of Eq. (9) for every gain set: A (n, 14, 14) and B (n, 14, 4).

    The same matrices as :func:`pipeline.model.statespace.closed_loop`, built for all rows of ``gains``
    ([kp, ki, kd, tf]) at once.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : (n, 4) ndarray
        Rows [Kp, Ki, Kd, tF].

    Returns
    -------
    A : (n, 14, 14) ndarray
    B : (n, 14, 4) ndarray
    """
    ol = open_loop(params, gears)
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    n = g.shape[0]
    kp, ki, kd, tf = g.T
    b1, b6 = ol.B[:, 0], ol.B[:, 1]
    F = np.zeros((n, 14))
    F[:, 5], F[:, 11], F[:, 12], F[:, 13] = -ki, -kp, -kd, kd
    G = np.zeros((n, 4))
    G[:, 1], G[:, 2] = ki, kp
    A = np.zeros((n, 14, 14))
    B = np.zeros((n, 14, 4))
    A[:, :12, :12] = ol.A
    A[:, :12, :] += b6[None, :, None] * F[:, None, :]
    B[:, :12, 0] = b1
    B[:, :12, :] += b6[None, :, None] * G[:, None, :]
    A[:, 12, :] = A[:, 11, :] / tf[:, None]
    A[:, 12, 12] -= 1.0 / tf
    B[:, 12, :] = B[:, 11, :] / tf[:, None]
    A[:, 13, 13] = -1.0 / tf
    B[:, 13, 3] = 1.0 / tf
    return A, B


def _modes(A: np.ndarray, B: np.ndarray, out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (n, 13), output row c = C V (n, 13) and w = V^-1 [b_T1, b_theta, b_omega, b_alpha] (n, 13, 4).

    The reference's filter state (the 14th) is left out: for a step it is known in closed form,
    alpha_ref_F = e^{-t/tF}/tF, and it enters the other 13 states through A's last column (``b_alpha``).
    Its pole -1/tF would otherwise meet the plant's filter pole and make the eigenbasis defective.  All
    matrices share the balancing of the first (a power-of-two diagonal similarity: exact).
    """
    A13 = A[:, :13, :13]
    Bu = np.concatenate([B[:, :13, :3], A[:, :13, 13:14]], axis=2)
    scale = balanced_eig(A13[0]).scale
    As = A13 * scale[None, None, :] / scale[None, :, None]          # D^-1 A D
    lam, V = np.linalg.eig(As)
    W = np.linalg.solve(V, (Bu / scale[None, :, None]).astype(complex))
    c = scale[out] * V[:, out, :]
    return lam, c, W


def _first_crossing(t: np.ndarray, z: np.ndarray, level: np.ndarray) -> np.ndarray:
    """First time each row of ``z`` reaches ``level`` (linear interpolation; nan if never)."""
    above = z >= level[:, None]
    has = above.any(axis=1)
    k = np.argmax(above, axis=1)
    rows = np.arange(z.shape[0])
    k0 = np.maximum(k - 1, 0)
    z0, z1 = z[rows, k0], z[rows, k]
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = np.where(k == 0, t[0], t[k0] + (level - z0) * (t[k] - t[k0]) / (z1 - z0))
    return np.where(has, tc, np.nan)


def _last_exit(t: np.ndarray, dev: np.ndarray, band: np.ndarray) -> np.ndarray:
    """When each row of ``|dev|`` last leaves ``band`` (interpolated); 0 if never outside, inf if outside at the end."""
    outside = np.abs(dev) > band[:, None]
    n = t.size
    k = n - 1 - np.argmax(outside[:, ::-1], axis=1)
    rows = np.arange(dev.shape[0])
    k1 = np.minimum(k + 1, n - 1)
    e0, e1 = np.abs(dev[rows, k]), np.abs(dev[rows, k1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(e0 != e1, t[k] + (e0 - band) / (e0 - e1) * (t[k1] - t[k]), t[k1])
    ts = np.where(outside[rows, -1], np.inf, ts)
    return np.where(outside.any(axis=1), ts, 0.0)


def _expm1_parts(lam: np.ndarray, t: np.ndarray) -> np.ndarray:
    """expm1(lam t) accurate where |lam t| is small, in real arithmetic: (n, m, k) complex for t of shape (m,).

    expm1(a + ib) = expm1(a) cos b - 2 sin^2(b/2) + i e^a sin b, with cos b and sin b from the half angle.
    """
    a = lam.real[:, None, :] * t[None, :, None]
    h = 0.5 * lam.imag[:, None, :] * t[None, :, None]
    sh, ch = np.sin(h), np.cos(h)
    em1 = np.expm1(a)
    s2 = sh * sh
    return (em1 * (1.0 - 2.0 * s2) - 2.0 * s2) + 1j * ((em1 + 1.0) * (2.0 * sh * ch))


def _expm1_grid(lam: np.ndarray, dt: float, m: int) -> np.ndarray:
    """expm1(lam t) on the uniform grid t = 0, dt, ..., (m - 1) dt: (n, m, k) complex.

    e^{lam (t0 + tau)} = e^{lam t0} e^{lam tau} over sqrt(m) block starts t0 and sqrt(m) offsets tau: one
    complex product per element instead of a transcendental call.  The first block is expm1 itself, so that
    the values stay accurate where |lam t| is small; beyond it e^{lam t} - 1 loses at most 1e-13 relative.
    """
    b = max(1, math.isqrt(m - 1) + 1)
    nb = -(-m // b)
    tau = np.arange(b) * dt
    first = _expm1_parts(lam, tau)                                    # (n, b, k)
    starts = np.exp(lam[:, None, :] * (np.arange(nb) * b * dt)[None, :, None])  # (n, nb, k)
    E = (starts[:, :, None, :] * (first + 1.0)[:, None, :, :]).reshape(lam.shape[0], nb * b, lam.shape[1])
    E -= 1.0
    E[:, :b] = first
    return E[:, :m]


def _responses(lam: np.ndarray, c: np.ndarray, W: np.ndarray, tf: np.ndarray, t: np.ndarray, m_step: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """theta6' per unit reference step on ``t[:m_step]`` and per N m of T1 on ``t`` (n, m_step), (n, len(t)).

    Every response is sum_k coef_k expm1(lam_k t) plus terms in t alone, so one pass over the modes serves both:

    - the T1 step: coef = c w_T1/lam;
    - the reference ramp and step: coef = c w_theta/lam^2 + c w_omega/lam, plus -t sum c w_theta/lam;
    - the filtered reference acceleration e^{mu t}/tF (mu = -1/tF) through mode k,
      int_0^t e^{lam (t - s)} e^{mu s} ds = (expm1(lam t) - expm1(mu t))/(lam - mu), or t e^{mu t} where
      lam = mu.
    """
    mu = -1.0 / tf                                                    # (n,)
    a3 = c * W[:, :, 3] / tf[:, None]
    d = lam - mu[:, None]
    near = np.abs(d) * t[-1] < 1e-6                                   # a mode at the filter's own pole
    with np.errstate(divide="ignore", invalid="ignore"):
        via_d = np.where(near, 0.0, a3 / d)
    coef_ref = c * W[:, :, 1] / lam**2 + c * W[:, :, 2] / lam + via_d
    coef_dist = c * W[:, :, 0] / lam
    coef = np.stack([coef_ref, coef_dist], axis=2)                    # (n, k, 2)
    y = (_expm1_grid(lam, float(t[1] - t[0]), t.size) @ coef).real     # (n, m, 2)
    ts = t[:m_step][None, :]
    mt = mu[:, None] * ts
    y_ref = (y[:, :m_step, 0] - (c * W[:, :, 1] / lam).sum(axis=1).real[:, None] * ts
             - via_d.sum(axis=1).real[:, None] * np.expm1(mt)
             + np.where(near, a3, 0.0).sum(axis=1).real[:, None] * ts * np.exp(mt))
    return y_ref, y[:, :, 1]


def _simulated(params: BenchParameters, gears: GearPair, gains: np.ndarray, t: np.ndarray, m_step: int,
               s: Scenario, drive: Drive) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_responses` (per unit reference step, per N m of T1), simulated through a drive, set by set.

    The loop through a drive is not the batched 14-state form of Eq. 9; each set's response is the exact
    piecewise-constant simulation of :func:`pipeline.model.timeresp.step_response`.
    """
    from pipeline.model.params import Gains
    from pipeline.model.timeresp import StepScenario, step_response

    ref = StepScenario(step=1.0, torque_step=0.0, delay=m_step / s.fs, after=0.0, fs=s.fs)
    dist = StepScenario(step=0.0, torque_step=1.0, delay=0.0, after=(t.size - 1) / s.fs, fs=s.fs)
    y = np.empty((gains.shape[0], m_step))
    yd = np.empty((gains.shape[0], t.size))
    for i, g in enumerate(gains):                   # each set its own loop: there is no batched form of it
        gs = Gains(*map(float, g))
        y[i] = step_response(params, gears, gs, drive, ref).omega6[:m_step]
        yd[i] = step_response(params, gears, gs, drive, dist).omega6[:t.size]
    return y, yd


def time_metrics(params: BenchParameters, gears: GearPair, gains: np.ndarray, scenario: Scenario = FIG24,
                 drive: Drive = IDEAL) -> dict[str, np.ndarray]:
    """The :data:`TIME_METRICS` of theta6' for every gain set (rows [kp, ki, kd, tf]) on one gear pair.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : (n, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    scenario : Scenario
        The steps (default Fig. 24's).
    drive : Drive
        The drive around the PID: the ideal one in closed form; another simulated set by set (:func:`_simulated`).

    Returns
    -------
    dict of str to (n_sets,) ndarray
        Overshoot [%], 10-90 % rise time [s], settling time [s] (2 % band) of the reference step; the
        largest deviation after the T1 step [% of the speed] and the time it is back inside the band
        [s].  A response that has not settled (or recovered) inside its window gives ``inf``.
    """
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    s = scenario
    t_step = np.arange(0.0, s.delay, 1.0 / s.fs)
    t_dist = np.arange(0.0, s.after, 1.0 / s.fs)
    t = t_step if t_step.size > t_dist.size else t_dist
    per = max(1, _CHUNK_ELEMENTS // (13 * t.size))
    parts: dict[str, list[np.ndarray]] = {k: [] for k in TIME_METRICS}
    for a in range(0, g.shape[0], per):
        if drive.ideal:
            A, B = closed_loop_batch(params, gears, g[a : a + per])
            lam, c, W = _modes(A, B, out=11)
            y, yd = _responses(lam, c, W, g[a : a + per, 3], t, t_step.size)
        else:
            y, yd = _simulated(params, gears, g[a : a + per], t, t_step.size, s, drive)
        yd = yd[:, : t_dist.size]
        yf = y[:, -max(1, y.shape[1] // 20):].mean(axis=1)          # as stepinfo: the last 5 % of the window
        sign = np.sign(yf)
        z = y * sign[:, None]
        span = np.abs(yf)
        rise = _first_crossing(t_step, z, 0.9 * span) - _first_crossing(t_step, z, 0.1 * span)
        parts["step_overshoot_pct"].append(np.maximum(0.0, 100.0 * (z.max(axis=1) - span) / span))
        parts["step_rise_time_s"].append(np.where(np.isfinite(rise), rise, np.inf))
        parts["step_settling_time_s"].append(_last_exit(t_step, y - yf[:, None], s.settling_band * span))
        dev = s.torque_step * yd
        level = s.speed + s.step
        parts["dist_peak_deviation_pct"].append(100.0 * np.abs(dev).max(axis=1) / abs(level))
        band = np.full(dev.shape[0], s.settling_band * abs(s.step))
        parts["dist_recovery_time_s"].append(_last_exit(t_dist, dev, band))
    return {k: np.concatenate(v) for k, v in parts.items()}
