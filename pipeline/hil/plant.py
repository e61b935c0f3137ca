"""The bench in a large-signal manoeuvre: the identified damping on the vibration, the losses apart.

Table 1's damping to ground (c1..c6, c_GB1, c_GB2) was identified from small vibrations about an operating
point.  Read as a drag on the absolute speed, c2 = 2 N m s/rad at the DCT input alone would cost 420 N m at
2000 rpm.  Here that damping acts on the *vibration*, the motion relative to the configuration's rigid-body
modes, through the Rayleigh dissipation function

    D = 1/2 (Q w)^T C_g (Q w),    Q = I - Phi (Phi^T M Phi)^-1 Phi^T M,

where ``Phi`` spans the rigid-body modes (the null space of K) and ``Q w`` is the velocity with its
rigid-body part (the mass-weighted projection) removed.  Its damping matrix ``Q^T C_g Q`` is symmetric and
positive semi-definite, vanishes on every rigid-body motion (no drag at steady speed or under uniform
acceleration) and exerts no net torque on a rigid-body mode; the dampers between bodies (c_DMF, c_SA1,
c_SA2) act on relative speeds and are kept as they are.  The driveline's steady losses come from the
separate loss model :class:`LossParams`.  The small-signal model, its FRFs and the fit are untouched.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import scipy.linalg

from pipeline.errors import ParameterError
from pipeline.hil.models import from_mapping_of
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import MCK, StateSpace, close_speed_loop, mck, second_order_state_space


@dataclass(frozen=True, slots=True)
class LossParams:
    """The driveline's losses in a large-signal manoeuvre (defaults: a wet DCT and a bench MT).

    Each gearbox loses a spin torque ``drag + drag_per_speed |w|`` at its input and the share
    ``1/efficiency - 1`` of the torque it transmits, both against the direction of rotation (the sign is
    smoothed over ``smoothing`` rad/s through standstill).  The DCT's act on theta2 (its input, after the
    DMF), the MT's on theta6 (its input on the M2 side, where M2 supplies them): the torque the vehicle
    model reads at the MT output is the DCT's output less the inertia between.
    """

    dct_drag: float = 2.0                 # N m at the DCT input: clutch drag, seals, bearings
    dct_drag_per_speed: float = 0.01      # N m s/rad at the DCT input: churning (2.1 N m at 2000 rpm)
    dct_efficiency: float = 0.96          # gear mesh and final drive, of the transmitted torque
    mt_drag: float = 1.0                  # N m at the MT input (theta6)
    mt_drag_per_speed: float = 0.005      # N m s/rad at the MT input
    mt_efficiency: float = 0.97
    smoothing: float = 1.0                # rad/s

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                msg = f"loss parameter {f.name!r}: expected a number >= 0, got {v!r}"
                raise ParameterError(msg)
        for name in ("dct_efficiency", "mt_efficiency"):
            if not 0.5 < getattr(self, name) <= 1.0:
                msg = f"loss parameter {name!r}: expected an efficiency in (0.5, 1], got {getattr(self, name)!r}"
                raise ParameterError(msg)
        if self.smoothing <= 0:
            msg = f"loss parameter 'smoothing': expected > 0 rad/s, got {self.smoothing!r}"
            raise ParameterError(msg)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "losses") -> LossParams:
        """From a TOML mapping of the attribute names; omitted keys take the defaults."""
        out: LossParams = from_mapping_of(cls, data, source)
        return out

    def loss(self, omega: float, torque: float, *, dct: bool) -> float:
        """The loss torque [N m] on a gearbox input turning at ``omega`` [rad/s] transmitting ``torque`` [N m]."""
        if dct:
            d0, dv, eta = self.dct_drag, self.dct_drag_per_speed, self.dct_efficiency
        else:
            d0, dv, eta = self.mt_drag, self.mt_drag_per_speed, self.mt_efficiency
        return -math.tanh(omega / self.smoothing) * (d0 + dv * abs(omega) + (1.0 / eta - 1.0) * abs(torque))


#: No losses at all (the checks that isolate one effect).
NO_LOSSES = LossParams(dct_drag=0.0, dct_drag_per_speed=0.0, dct_efficiency=1.0, mt_drag=0.0,
                       mt_drag_per_speed=0.0, mt_efficiency=1.0)


def ground_damping(params: BenchParameters, gears: GearPair) -> np.ndarray:
    """The diagonal of Eq. (1)'s damping to ground [N m s/rad] (the gearbox terms on theta2 and theta6)."""
    sv = stage_values(params, gears)
    p = params
    return np.array([p.c1, p.c2 + p.c_GB1 / sv.tau1**2, p.c3, p.c4, p.c5, p.c6 + p.c_GB2 / sv.tau2**2])


def rigid_modes(m: MCK) -> np.ndarray:
    """The rigid-body modes (columns) of a configuration: the null space of its stiffness matrix."""
    scale = np.sqrt(np.diag(m.M))
    # in mass-scaled coordinates the stiffness is well conditioned for the null-space tolerance
    ks = m.K / np.outer(scale, scale)
    phi = scipy.linalg.null_space(ks, rcond=1e-9) / scale[:, None]
    return np.asarray(phi)


def vibration_mck(params: BenchParameters, gears: GearPair, *, mt_contact: bool = True,
                  dct_engaged: bool = True) -> MCK:
    """Eq. (1)'s matrices with the damping to ground acting on the vibration only (see the module).

    ``dct_engaged=False`` is the DCT in neutral (its clutches open): the k_GB1 spring is dropped and the
    engine side turns on its own.  ``mt_contact=False`` drops the MT spring (inside its backlash).
    """
    m = mck(params, gears, mt_contact=mt_contact)
    K = m.K.copy()
    if not dct_engaged:
        a = np.zeros(6)
        a[2], a[1] = 1.0, -1.0 / m.tau1
        K -= stage_values(params, gears).k_GB1 * np.outer(a, a)
    cg = np.diag(ground_damping(params, gears))
    between = m.C - cg
    free = MCK(M=m.M, C=between, K=K, E=m.E, tau1=m.tau1, tau2=m.tau2)
    phi = rigid_modes(free)
    Q = np.eye(6) - phi @ np.linalg.solve(phi.T @ m.M @ phi, phi.T @ m.M)
    return MCK(M=m.M, C=between + Q.T @ cg @ Q, K=K, E=m.E, tau1=m.tau1, tau2=m.tau2)


def torque_columns(params: BenchParameters, dofs: tuple[int, ...]) -> np.ndarray:
    """Open-loop input columns (12 rows) of external torques [N m] on the coordinates ``dofs`` (0-based).

    A torque on coordinate i accelerates it by 1/I_i; :func:`pipeline.model.statespace.closed_loop_columns`
    carries them into the closed loop (where the derivative filter, and the drive, see them too).
    """
    inertia = np.array([params.I1, params.I2, params.I3, params.I4, params.I5, params.I6])
    B = np.zeros((12, len(dofs)))
    for j, i in enumerate(dofs):
        B[6 + i, j] = 1.0 / inertia[i]
    return B


def large_signal_open_loop(params: BenchParameters, gears: GearPair, *, mt_contact: bool = True,
                           dct_engaged: bool = True) -> StateSpace:
    """The open loop (Eq. 4) of the bench with :func:`vibration_mck`'s damping."""
    return second_order_state_space(vibration_mck(params, gears, mt_contact=mt_contact, dct_engaged=dct_engaged))


def large_signal_loop(params: BenchParameters, gears: GearPair, gains: Gains, *, mt_contact: bool = True,
                      dct_engaged: bool = True, drive: Drive | None = None) -> StateSpace:
    """The closed loop (Eq. 9) of the bench with :func:`vibration_mck`'s damping, through ``drive``."""
    return close_speed_loop(large_signal_open_loop(params, gears, mt_contact=mt_contact, dct_engaged=dct_engaged),
                            gains, drive)
